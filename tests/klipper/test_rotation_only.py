"""The example jobs' rotation-only extrusion moves on the Klipper machine: most of them are the
carriage's sub-micron motion rounded away, and joining each to a neighbour leaves the tip path
in tolerance and the filament the same, with far less dwell (docs/slicing.md has the figures)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from kinematics import load_machine
from kinematics.feed import feed_words
from kinematics.gcode import toolpath_to_gcode
from kinematics.rotation_only import rotation_only_report

from .conftest import JOBS
from .klippy import REPO, planned_after_homing

pytestmark = pytest.mark.firmware


@pytest.mark.parametrize("job", list(JOBS))
def test_rotation_only_moves_are_joined_to_a_neighbour_where_the_tip_path_allows(sliced, job):
    toolpath = json.loads(sliced[job].with_suffix(".json").read_text())
    m = load_machine(REPO / "config" / "klipper-5axis.yaml")
    klipper = toolpath_to_gcode(toolpath, m).report
    rrf = toolpath_to_gcode(toolpath, m, flavour="rrf").report    # no stops there: not joined
    k, r = klipper["rotation_only"], rrf["rotation_only"]
    assert r["moves"] == r["moves_before_merging"] == k["moves_before_merging"] > 100
    assert k["moves"] <= 0.12 * r["moves"]     # contour 2,169 -> 244, zig-zag 108 -> 6, skin 386 -> 40
    # the dwell Klipper's planner gives them (kinematics/motion.py): contour 8.14 s, zig-zag
    # 0.09 s, skin 0.79 s (0.83 s with the tips bent at the lines' depth, 0.90 s before any) (a simpler model without minimum_cruise_ratio said 7.56, 0.05, 0.84
    # joined and 46.6, 1.5, 5.7 unjoined; this bar was 8.0 on it); unjoined 50.2, 1.6, 6.0 s
    assert k["dwell_s"] < 8.5
    assert klipper["subdivision"]["worst_deviation_mm"] <= m.config.motion.tolerance
    assert klipper["filament_mm"] == pytest.approx(rrf["filament_mm"], rel=1e-5)
    assert klipper["extrusion_moves"] == rrf["extrusion_moves"] - k["merged_points"]


def test_klipper_runs_a_rotation_only_move_at_the_speed_we_plan_and_for_the_time_we_report(klippy, tmp_path):
    """Klipper reads F of a move with no X/Y/Z motion over its largest single B, C or E change
    (toolhead.py's extrude-only move), not over the norm of B and C: the F we write for it
    makes klippy take the seconds we planned (plus its accelerations), and the report's
    firmware time (our planner's) is klippy's own."""
    m = load_machine(REPO / "config" / "klipper-5axis.yaml")
    kin = m.kinematics
    b, c = kin.letters.index("B"), kin.letters.index("C")
    # B and C together (C the largest); E the largest (2 mm against 1 degree); B the largest
    steps = np.array([[20.0, 30.0, 0.5, 2.0], [0.0, 1.0, 2.0, 1.0], [10.0, -5.0, 0.1, 0.5]] * 2)
    steps[3:, :2] *= -1                 # and back
    delta = np.zeros((len(steps), len(kin.letters)))
    delta[:, b], delta[:, c] = steps[:, 0], steps[:, 1]
    e, seconds = steps[:, 2], steps[:, 3]
    feed = feed_words(delta, seconds, m.feed_model, kin.rotary, e, m.flavour.motion.length_without_xyz)
    pos = np.cumsum(delta, axis=0)
    lines = ["G28", *m.flavour.register_axes(m.config.axes), "G90", "M83"]
    lines += [f"G1 B{p[b]:.3f} C{p[c]:.3f} E{de:.5f} F{f:.3f}" for p, de, f in zip(pos, e, feed)]
    path = tmp_path / "rotation_only.gcode"
    path.write_text("\n".join(lines) + "\n")
    theirs = planned_after_homing(klippy, path, tmp_path)
    assert theirs == pytest.approx(seconds.sum(), rel=0.02), (theirs, seconds.sum())   # F over the norm: 8.3 s
    report = rotation_only_report(delta, e, feed, seconds, m)
    assert report["moves"] == len(steps)
    assert report["firmware_s"] == pytest.approx(theirs, rel=0.002), (report, theirs)
