"""The thesis's buzzer job, sliced by `slicing` from the example files, through kinematics and
back through verify: the figures the issue asks for."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from clients.cli import main
from kinematics import load_machine
from kinematics.gcode import toolpath_to_gcode
from kinematics.verify import verify_gcode
from tests.kinematics.conftest import machine_path
from tests.kinematics.test_verify import _bend_one_a_word, _must_show

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "buzzer"
MACHINE = load_machine(machine_path("e3d-toolchanger.yaml"))


@pytest.fixture(scope="module", params=["contour", "zigzag"])
def job(request):
    from slicing import SliceSettings, load_mesh, slice_files
    settings = SliceSettings(pattern=request.param, width=0.5, layer_height=0.2, speed=20)
    tp = slice_files(str(EXAMPLE / "buzzer.stl"), str(EXAMPLE / "boundary.json"), settings).to_dict()
    mesh = load_mesh(str(EXAMPLE / "buzzer.stl"))
    return tp, mesh, toolpath_to_gcode(tp, MACHINE, job_name=f"buzzer-{request.param}", mesh=mesh)


def test_sliced_buzzer_verifies(job):
    tp, mesh, result = job
    assert result.report["collision"]["first"] is None and result.report["collision"]["part_checked"]
    assert result.report["subdivision"]["worst_deviation_mm"] <= 0.01
    v = verify_gcode(mesh, MACHINE, result.text, toolpath=tp)
    _must_show(v)  # offset ≤ 0.01 mm, axis ≤ 0.1°, mid-segment ≤ 0.01 mm, widths 0.5%, speed 1%
    # over the dome's top too, B never jumps more than the configured step within a bead
    steps = np.concatenate([np.abs(np.diff(pp.poses[:, 4])) for pp in result.plan.paths])
    assert steps.max() <= MACHINE.config.motion.max_rotary_step + 1e-6


def test_sliced_buzzer_fails_with_one_bent_a_word(job):
    tp, mesh, result = job
    bent, line = _bend_one_a_word(result.text, 3.0)
    v = verify_gcode(mesh, MACHINE, bent, toolpath=tp)
    assert not v["ok"] and v["checks"]["axis_angle_deg"]["at_line"] == line


def test_c5x_slice_gcode_then_verify(tmp_path, capsys):
    gcode, toolpath = tmp_path / "buzzer.gcode", tmp_path / "buzzer.json"
    machine = str(machine_path("e3d-toolchanger.yaml"))
    assert main(["slice", str(EXAMPLE / "buzzer.stl"), "--boundary", str(EXAMPLE / "boundary.json"),
                 "--machine", machine, "--pattern", "contour", "--toolpath", str(toolpath),
                 "--gcode", str(gcode)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["gcode"]["worst_deviation_mm"] <= 0.01 and summary["gcode"]["filament_mm"] > 0
    assert "; flavour: rrf" in gcode.read_text()
    assert main(["verify", str(EXAMPLE / "buzzer.stl"), "--machine", machine, "--gcode", str(gcode),
                 "--toolpath", str(toolpath)]) == 0
    assert json.loads(capsys.readouterr().out)["ok"]
