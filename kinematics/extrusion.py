"""Filament for a bead: the spec's cross-section, a rectangle with round ends."""
from __future__ import annotations

import numpy as np


def cross_section(w, h):
    """a = (w − h)·h + π (h/2)², mm²."""
    return (w - h) * h + np.pi * (h / 2.0) ** 2


def filament_length(length, w, h, filament_diameter: float, flow: float):
    """E (mm of filament) for a bead of tip-path length, mean width w and height h."""
    return cross_section(w, h) * length / (np.pi * filament_diameter**2 / 4.0) * flow


def implied_width(e, length, h, filament_diameter: float, flow: float):
    """The width a move's E implies: the cross-section solved for w."""
    with np.errstate(divide="ignore", invalid="ignore"):
        a = e / flow * (np.pi * filament_diameter**2 / 4.0) / length
        return (a - np.pi * (h / 2.0) ** 2) / h + h
