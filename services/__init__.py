"""humanav services: thin processes around the shared/ library (``humanav run <name>``)."""
