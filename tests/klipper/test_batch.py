"""Our G-code for the Klipper machine, run by mainline klippy in batch mode: every line known,
and every stepper (B and C included) where the file sends it."""
from __future__ import annotations

import pytest

from .conftest import JOBS
from .klippy import position_errors, stepper_travel

pytestmark = pytest.mark.firmware


@pytest.mark.parametrize("job", list(JOBS))
def test_klipper_runs_the_job_and_every_stepper_ends_where_the_gcode_does(klippy, sliced, job,
                                                                           tmp_path):
    text = sliced[job].read_text()
    run = klippy.batch(sliced[job], serial=tmp_path / f"{job}.serial")
    assert run.returncode == 0, run.log[-3000:]
    assert run.unknown == []
    moved = stepper_travel(klippy.decode(run.serial))
    assert position_errors(moved, klippy.homing, text) == []


def test_a_file_that_does_not_register_b_and_c_fails_the_check(klippy, sliced, tmp_path):
    """Without MANUAL_STEPPER ... GCODE_AXIS Klipper ignores every B and C word and still exits
    0: the positions are what catches it."""
    text = sliced["contour"].read_text()
    bare = "".join(l for l in text.splitlines(keepends=True) if not l.startswith("MANUAL_STEPPER"))
    assert bare != text
    path = tmp_path / "unregistered.gcode"
    path.write_text(bare)
    run = klippy.batch(path)
    assert run.returncode == 0 and run.unknown == []
    errors = position_errors(stepper_travel(klippy.decode(run.serial)), klippy.homing, bare)
    assert {e.split()[0] for e in errors} == {"B", "C"}, errors
    assert any(e.startswith("C final: stepper at 0.0000") for e in errors), errors
