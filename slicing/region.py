"""The flat region to fill: loops in the projection plane, checked, oriented and named.

Checks here give the errors a user sees for a bad boundary: a loop that crosses itself, a hole
outside the outer loop, holes that overlap.
"""
from __future__ import annotations

import numpy as np
import pyclipper

from . import clip
from .crossings import first_self_intersection
from .errors import SliceInputError
from .io import loop_name


def build_region(loops2d: list[np.ndarray], what: str = "boundary") -> list[np.ndarray]:
    """Check the flattened loops and orient them for Clipper: outer CCW, holes CW."""
    for k, loop in enumerate(loops2d):
        hit = first_self_intersection(loop)
        if hit is not None or len(clip.simplified(loop)) != 1:
            where = f" (edge {hit[0]}-{hit[0] + 1} crosses edge {hit[1]}-{(hit[1] + 1) % len(loop)})" if hit else ""
            raise SliceInputError(f"{what}: {loop_name(k)} crosses itself{where}")
        if abs(clip.area(loop)) < 1e-9:
            raise SliceInputError(f"{what}: {loop_name(k)} encloses no area in the projection plane")
    outer = clip.oriented(loops2d[0], ccw=True)
    holes = [clip.oriented(h, ccw=False) for h in loops2d[1:]]
    outer_area = clip.area(outer)
    for k, hole in enumerate(holes, start=1):
        outside = clip.total_area(clip.boolean([clip.oriented(hole, True)], [outer], pyclipper.CT_DIFFERENCE))
        if outside > 1e-6 * outer_area:
            raise SliceInputError(f"{what}: {loop_name(k)} is not inside the outer loop "
                                  f"({outside:.3g} mm² of it lies outside)")
    for k in range(len(holes)):
        for m in range(k + 1, len(holes)):
            shared = clip.total_area(clip.boolean([clip.oriented(holes[k], True)], [clip.oriented(holes[m], True)],
                                                  pyclipper.CT_INTERSECTION))
            if shared > 1e-9:
                raise SliceInputError(f"{what}: {loop_name(k + 1)} and {loop_name(m + 1)} overlap ({shared:.3g} mm²)")
    return [outer, *holes]
