"""The example jobs' rotation-only extrusion moves on the Klipper machine: most of them are the
carriage's sub-micron motion rounded away, and joining each to a neighbour leaves the tip path
in tolerance and the filament the same, with far less dwell (docs/slicing.md has the figures)."""
from __future__ import annotations

import json

import pytest

from kinematics import load_machine
from kinematics.gcode import toolpath_to_gcode

from .conftest import JOBS
from .klippy import REPO

pytestmark = pytest.mark.firmware


@pytest.mark.parametrize("job", list(JOBS))
def test_rotation_only_moves_are_joined_to_a_neighbour_where_the_tip_path_allows(sliced, job):
    toolpath = json.loads(sliced[job].with_suffix(".json").read_text())
    m = load_machine(REPO / "config" / "klipper-5axis.yaml")
    klipper = toolpath_to_gcode(toolpath, m).report
    rrf = toolpath_to_gcode(toolpath, m, flavour="rrf").report    # no stops there: not joined
    k, r = klipper["rotation_only"], rrf["rotation_only"]
    assert r["moves"] == r["moves_before_merging"] == k["moves_before_merging"] > 100
    assert k["moves"] <= 0.12 * r["moves"]     # contour 2,169 -> 244, zig-zag 109 -> 4, skin 389 -> 44
    assert k["dwell_s"] < 8.0        # contour 7.56 s, zig-zag 0.05 s, skin 0.84 s (46.6, 1.5, 5.7 unjoined)
    assert klipper["subdivision"]["worst_deviation_mm"] <= m.config.motion.tolerance
    assert klipper["filament_mm"] == pytest.approx(rrf["filament_mm"], rel=1e-5)
    assert klipper["extrusion_moves"] == rrf["extrusion_moves"] - k["merged_points"]
