"""Machine kinematics: part-frame tool-paths in, machine moves and G-code out."""
