"""`c5x slice --placement / --base`: the part printed where it really sits on the platter."""
from __future__ import annotations

import json
import re

import numpy as np
import pytest
import trimesh

from tests.slicer_gcode import prusa_style_disc

from .conftest import EXAMPLE
from .test_cli import c5x

H = 0.2


def _tips(gcode: str) -> np.ndarray:
    """Where the nozzle tip is on every extruding move, in the platter frame (FK replay)."""
    from kinematics import load_machine
    from kinematics.gcode_parse import parse_gcode
    from tests.clients.conftest import REPO
    kin = load_machine(REPO / "config" / "e3d-toolchanger.yaml").kinematics
    mv = parse_gcode(gcode, kin.letters)
    tips, _ = kin.forward(kin.from_firmware(mv.end[mv.e > 1e-9]))
    return tips


@pytest.fixture(scope="module")
def tilted(tmp_path_factory):
    """The buzzer as a CAD tool might export it: tipped 30 degrees and moved; its boundary
    drawn on it there."""
    d = tmp_path_factory.mktemp("tilted")
    T = trimesh.transformations.rotation_matrix(np.radians(30.0), [1, 0, 0])
    T[:3, 3] = [30.0, -12.0, 5.0]
    mesh = trimesh.load(EXAMPLE / "buzzer.stl")
    mesh.apply_transform(T)
    mesh.export(d / "tilted.stl")
    boundary = json.loads((EXAMPLE / "boundary.json").read_text())
    boundary["boundaries"] = [(np.asarray(loop, float) @ T[:3, :3].T + T[:3, 3]).tolist()
                              for loop in boundary["boundaries"]]
    (d / "boundary.json").write_text(json.dumps(boundary))
    return d


@pytest.mark.slow
def test_auto_placement_prints_a_tipped_export_on_the_part_standing_upright(tilted, tmp_path):
    out = c5x("slice", str(tilted / "tilted.stl"), "--boundary", str(tilted / "boundary.json"),
              "--machine", "e3d-toolchanger", "--placement", "auto", "--gcode", str(tmp_path / "a.gcode"),
              "--layer-height", str(H), timeout=300)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["gcode"]["placement"] == "auto"
    from slicing import Surface, load_mesh
    upright = Surface(load_mesh(str(EXAMPLE / "buzzer.stl")))  # the part as it stands printed
    _, dist, _, _ = upright.closest(_tips((tmp_path / "a.gcode").read_text()))
    assert np.abs(dist - H).max() <= 0.01
    # drawn where it was exported (the default, identity), the same layer would be in the air
    out = c5x("slice", str(tilted / "tilted.stl"), "--boundary", str(tilted / "boundary.json"),
              "--machine", "e3d-toolchanger", "--gcode", str(tmp_path / "b.gcode"), timeout=300)
    if out.returncode == 0:  # (or out of the machine's reach, refused)
        _, dist, _, _ = upright.closest(_tips((tmp_path / "b.gcode").read_text()))
        assert np.median(dist) > 5.0


@pytest.mark.slow
def test_a_base_print_places_the_part_and_a_wrong_placement_is_refused(tmp_path):
    base = tmp_path / "base.gcode"
    # the buzzer's base print, sliced 12 mm right of the platter centre (X 150 Y 100 on this
    # machine, platter top at Z 52, set as the slicer's Z offset)
    base.write_text(prusa_style_disc(162.0, 100.0, 20.0, 18.0, z0=52.0))
    args = (str(EXAMPLE / "buzzer.stl"), "--boundary", str(EXAMPLE / "boundary.json"),
            "--machine", "e3d-toolchanger", "--base", str(base), "--layer-height", str(H))
    out = c5x("slice", *args, "--gcode", str(tmp_path / "on-base.gcode"), timeout=300)
    assert out.returncode == 0, out.stderr
    gcode = (tmp_path / "on-base.gcode").read_text()
    placement = json.loads(next(line for line in gcode.splitlines()
                                if line.startswith("; placement:")).split(":", 1)[1])
    assert np.allclose(np.array(placement)[:3, 3], [12.0, 0.0, 0.0], atol=1e-6)
    tips = _tips(gcode)
    assert abs(np.median(tips[:, 0]) - 12.0) < 2.0  # the layer is laid where the part is
    # the mesh as drawn (identity) is 12 mm from where the base was printed: refused
    out = c5x("slice", *args, "--placement", "identity", "--gcode", str(tmp_path / "x.gcode"),
              timeout=300)
    assert out.returncode == 2
    assert out.stderr.strip().count("\n") == 0
    assert re.search(r"x min side is 12\.0\d mm beyond what the base G-code printed", out.stderr)
    assert not (tmp_path / "x.gcode").exists()


@pytest.mark.slow
def test_a_bad_placement_is_one_line(tmp_path):
    out = c5x("slice", str(EXAMPLE / "buzzer.stl"), "--boundary", str(EXAMPLE / "boundary.json"),
              "--machine", "e3d-toolchanger", "--placement", "sideways", "--gcode",
              str(tmp_path / "x.gcode"))
    assert out.returncode == 2 and out.stderr.strip().count("\n") == 0
    assert "--placement sideways: not auto, machine, identity or base" in out.stderr
    (tmp_path / "p.json").write_text(json.dumps([[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]))
    out = c5x("slice", str(EXAMPLE / "buzzer.stl"), "--boundary", str(EXAMPLE / "boundary.json"),
              "--machine", "e3d-toolchanger", "--placement", str(tmp_path / "p.json"),
              "--gcode", str(tmp_path / "x.gcode"))
    assert out.returncode == 2 and "rigid transform" in out.stderr, out.stderr
