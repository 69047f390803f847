"""Extrusion-width compensation of the projection error.

`greedy` is the seed thesis's pass (its eq. 4.1): curve by curve in the order the pattern made
them, each point's width becomes twice the gap left beside its neighbour's already-adjusted bead,
`w_new = 2·(d − w_nb/2)`, clipped to [lo, hi].
"""
from __future__ import annotations

import numpy as np

from .polyline import SegmentSet


def neighbour_gaps(points: list[np.ndarray], neighbours: list[list[int]], widths: list[np.ndarray], i: int):
    """Distance from each point of curve i to its neighbours' centrelines, and their width there."""
    nb = [j for j in neighbours[i] if len(points[j]) >= 2]
    if not nb or len(points[i]) == 0:
        return None, None
    segs = SegmentSet([points[j] for j in nb], [widths[j] for j in nb])
    return segs.nearest(points[i])


def greedy(points, neighbours, widths, lo: float, hi: float) -> list[np.ndarray]:
    widths = [w.copy() for w in widths]
    for i in range(len(points)):
        d, w_nb = neighbour_gaps(points, neighbours, widths, i)
        if d is not None:
            widths[i] = np.clip(2.0 * (d - 0.5 * w_nb), lo, hi)
    return widths
