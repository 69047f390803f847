"""Probing: calibration routines and the stored offsets."""
