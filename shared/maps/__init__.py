"""The floor-map block: the map model and one module per file format."""
