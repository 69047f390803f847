"""Conformal slicing: a mesh surface and a boundary in, part-frame tool-paths out.

A pure library: it knows nothing of HTTP, serial ports or machines.
"""
