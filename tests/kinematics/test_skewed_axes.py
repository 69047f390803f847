"""Slice and verify agree on a machine whose B axis is a few hundredths of a degree off square to
its A axis (as built, as calibrated): near the pole the normals within the skew of the B axis
cannot be reached exactly. Before, the held B there leaned the tool up to 0.17° and widths went
17 % wrong, and `c5x verify` rejected what `c5x slice` wrote; now slicing allows for the skew,
and checks its own G-code as its last step."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from clients.cli import main
from kinematics import KinematicsError, load_machine
from kinematics.gcode import toolpath_to_gcode
from kinematics.verify import require_verified
from tests.kinematics.conftest import raw_config

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "buzzer"


def skewed(lean_deg: float, toward_deg: float) -> dict:
    raw = raw_config("e3d-toolchanger.yaml")
    t, d = math.radians(lean_deg), math.radians(toward_deg)
    raw["geometry"]["u_B"] = [math.sin(t) * math.cos(d), math.sin(t) * math.sin(d), math.cos(t)]
    return raw


@pytest.fixture(scope="module")
def buzzer_job():
    from slicing import SliceSettings, load_mesh, slice_files
    # rings as separate paths here (each starts B afresh); joined, below
    settings = SliceSettings(pattern="contour", width=0.5, layer_height=0.2, speed=20, join_contours=False)
    tp = slice_files(str(EXAMPLE / "buzzer.stl"), str(EXAMPLE / "boundary.json"), settings).to_dict()
    return tp, load_mesh(str(EXAMPLE / "buzzer.stl"))


@pytest.mark.parametrize("lean_deg, toward_deg", [(0.1, 53.0), (0.05, 0.0), (0.1, 90.0)])
def test_gcode_for_a_skewed_b_axis_passes_verify_near_the_pole(buzzer_job, lean_deg, toward_deg):
    tp, mesh = buzzer_job
    machine = load_machine(skewed(lean_deg, toward_deg))
    res = toolpath_to_gcode(tp, machine, job_name="buzzer", mesh=mesh)
    checks = require_verified(mesh, machine, res.text, layer_height=0.2, toolpath=tp)["checks"]
    # the pole is in the region: the tool leans there, by no more than allowed (and the
    # G-code's 3 decimals of A and B)
    assert 0.0 < checks["axis_angle_deg"]["worst"] <= 0.05 + machine.kinematics.skew_deg + 0.002
    assert checks["width_error"]["worst"] < 0.005


def test_a_pose_near_the_pole_never_leans_past_the_allowance():
    machine = load_machine(skewed(0.1, 53.0))
    k = machine.kinematics
    for tilt in (0.0, 0.01, 0.03, 0.06, 0.1, 0.2, 0.5, 1.0):     # degrees from the part's +Z
        phi = np.linspace(0.0, 2 * np.pi, 360)
        t = math.radians(tilt)
        n = np.column_stack([np.sin(t) * np.cos(phi), np.sin(t) * np.sin(phi),
                             np.full_like(phi, np.cos(t))])
        _, axes = k.forward(k.inverse(np.tile([0.0, 0.0, 10.0], (len(n), 1)), n))
        lean = np.degrees(np.arccos(np.clip((axes * n).sum(axis=1), -1, 1)))
        assert lean.max() <= k.lean_deg + 1e-9, tilt
        # where an exact pose exists, holding B back leans the tool no more than singularity_deg
        # (the skew is no licence to lean further there)
        _, _, exact = k.solutions(n, tilts=False)
        assert lean[exact].max(initial=0.0) <= 0.05 + 1e-9, tilt


def test_slice_refuses_gcode_its_own_check_rejects(tmp_path, capsys, buzzer_job):
    """A B axis half a degree off square cannot be held within verify's 0.1° near the pole:
    `c5x slice` says so in one line, exits non-zero, and writes no G-code."""
    import yaml
    machine = tmp_path / "skewed.yaml"
    machine.write_text(yaml.safe_dump(skewed(0.5, 0.0)))
    out = tmp_path / "job.gcode"
    code = main(["slice", str(EXAMPLE / "buzzer.stl"), "--boundary", str(EXAMPLE / "boundary.json"),
                 "--machine", str(machine), "--gcode", str(out)])
    err = capsys.readouterr().err.strip()
    assert code != 0 and not out.exists()
    assert err.startswith("c5x slice: the G-code does not pass its own check (c5x verify): ")
    assert "axis_angle_deg" in err and "limit 0.1" in err and "\n" not in err
    with pytest.raises(KinematicsError):
        tp, mesh = buzzer_job
        m = load_machine(skewed(0.5, 0.0))
        require_verified(mesh, m, toolpath_to_gcode(tp, m, mesh=mesh).text, toolpath=tp)


def test_joined_rings_on_a_skewed_b_axis_print_within_verify():
    """The joined contour (one path, the innermost rings round the pole) on the skewed machines:
    it passes slicing's own check, the tool leaning no more than singularity_deg (0.05°, and the
    G-code's rounding). Before, B held back through the joins leaned it 0.100° on the 0.1°/53°
    skew, past verify's 0.1°, and slicing refused it."""
    from slicing import load_mesh, slice_files
    tp = slice_files(str(EXAMPLE / "buzzer.stl"), str(EXAMPLE / "boundary.json"), {}).to_dict()
    assert len(tp["paths"]) == 1
    mesh = load_mesh(str(EXAMPLE / "buzzer.stl"))
    for lean_deg, toward_deg in ((0.1, 53.0), (0.05, 0.0), (0.1, 90.0)):
        machine = load_machine(skewed(lean_deg, toward_deg))
        res = toolpath_to_gcode(tp, machine, job_name="buzzer", mesh=mesh)
        checks = require_verified(mesh, machine, res.text, layer_height=0.2, toolpath=tp)["checks"]
        assert checks["axis_angle_deg"]["worst"] <= 0.05 + 0.002, (lean_deg, toward_deg)
        assert checks["width_error"]["worst"] < 0.005
