"""The printer: its connection, the print run, heaters, console, progress, G-code state."""
