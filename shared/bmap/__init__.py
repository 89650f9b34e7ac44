"""The behavioural-map block: the cell grid, behaviour modes per cell, the build, storage, the route reference."""
