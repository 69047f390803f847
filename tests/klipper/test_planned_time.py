"""Our time estimate against the real klippy's planner: the G-code header's and the progress
model's figure (kinematics/motion.py over the file) is what Klipper plans for the job after
homing, within the issue's 5 % (benchmarks/bench_motion.py measures all three jobs; here the
contour and the zig-zag, whose planning differ most: rotation-only moves from rest to rest, and
corners held to B's and C's corner velocity)."""
from __future__ import annotations

import re

import pytest

from c5xd.printer.progress import planned_seconds
from kinematics import gcode_words, load_machine

from .klippy import REPO, planned_after_homing

pytestmark = pytest.mark.firmware


@pytest.mark.parametrize("job", ["contour", "zigzag"])
def test_our_estimate_is_what_klipper_plans(klippy, sliced, job, tmp_path):
    path = sliced[job]
    theirs = planned_after_homing(klippy, path, tmp_path)
    machine = load_machine(REPO / "config" / "klipper-5axis.yaml")
    table, _ = planned_seconds(path, machine)
    commands = [c for _, raw in gcode_words.lines(path.read_text()) if (c := gcode_words.clean(raw))]
    home = commands.index("G28")
    ours = float(table[-1] - table[home])
    assert ours == pytest.approx(theirs, rel=0.05), (ours, theirs)
    # the file's header says the same (whole seconds); F alone said a quarter of it
    header = int(re.search(r"^;TIME:(\d+)$", path.read_text(), re.M).group(1))
    assert abs(header - ours) <= 1.0, (header, ours)
    assert theirs > 3 * 137      # the F-only estimate (128 s contour, 137 s zig-zag) was far off
