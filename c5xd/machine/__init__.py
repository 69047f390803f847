"""The machine model and the bundled machine configs."""
