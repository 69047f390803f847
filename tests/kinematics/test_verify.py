"""verify: the G-code replayed through forward kinematics, on the synthetic buzzer job."""
from __future__ import annotations

import json
import re

import numpy as np

import pytest

from clients.cli import main
from kinematics import KinematicsError, load_machine
from kinematics.flavours import flavour_names
from kinematics.gcode import toolpath_to_gcode
from kinematics.verify import verify_gcode
from tests.kinematics.conftest import MACHINES, machine_path
from tests.kinematics.synthetic import rings, zigzag

E3D = load_machine(machine_path("e3d-toolchanger.yaml"))


def _must_show(v):
    c = v["checks"]
    assert c["offset_error_mm"]["worst"] <= 0.01
    assert c["axis_angle_deg"]["worst"] <= 0.1
    assert c["mid_segment_deviation_mm"]["worst"] <= 0.01
    assert c["width_error"]["worst"] <= 0.005
    assert c["speed_error"]["worst"] <= 0.01
    assert v["ok"]


@pytest.mark.parametrize("pattern", [rings, zigzag])
def test_buzzer_job_verifies(pattern, buzzer):
    tp = pattern()
    r = toolpath_to_gcode(tp, E3D, mesh=buzzer)
    v = verify_gcode(buzzer, E3D, r.text, toolpath=tp)
    _must_show(v)
    assert v["extruding_moves"] == r.report["extrusion_moves"]
    # without the tool-path file the mesh's own normals and the layer height are the reference
    plain = verify_gcode(buzzer, E3D, r.text)
    assert plain["ok"] and plain["checks"]["axis_angle_deg"]["worst"] < 0.1


@pytest.mark.parametrize("name", MACHINES[1:])
def test_every_machine_verifies(name, buzzer):
    m = load_machine(machine_path(name))
    tp = zigzag(r_max=12.0)
    _must_show(verify_gcode(buzzer, m, toolpath_to_gcode(tp, m).text, toolpath=tp))


@pytest.mark.parametrize("flavour", flavour_names())
def test_every_flavour_verifies(flavour, buzzer):
    m = E3D.with_flavour(flavour)
    tp = zigzag(r_max=12.0, offset=0.1)
    _must_show(verify_gcode(buzzer, m, toolpath_to_gcode(tp, m).text, toolpath=tp))


def _bend_one_a_word(text, degrees):
    lines = text.splitlines()
    beads = [i for i, l in enumerate(lines) if l.startswith("G1 ") and " A" in l and " E" in l]
    i = beads[len(beads) // 2]
    a = float(re.search(r" A(-?[\d.]+)", lines[i]).group(1))
    lines[i] = re.sub(r" A-?[\d.]+", f" A{a + degrees:.3f}", lines[i])
    return "\n".join(lines) + "\n", i + 1


def test_one_bent_a_word_fails(buzzer):
    tp = zigzag()
    text = toolpath_to_gcode(tp, E3D).text
    bent, line = _bend_one_a_word(text, 3.0)
    v = verify_gcode(buzzer, E3D, bent, toolpath=tp)
    assert not v["ok"]
    angle = v["checks"]["axis_angle_deg"]
    assert not angle["ok"] and angle["at_line"] == line and 2.0 < angle["worst"] < 3.5
    assert not v["checks"]["offset_error_mm"]["ok"]


def test_a_wrong_e_or_f_word_fails(buzzer):
    tp = zigzag(r_max=10.0)
    text = toolpath_to_gcode(tp, E3D).text
    fat = re.sub(r"(?m)^(G1 [^E\n]* E)(0\.\d+)", lambda m: m.group(1) + f"{float(m.group(2)) * 1.02:.6f}", text, count=1)
    v = verify_gcode(buzzer, E3D, fat, toolpath=tp)
    assert not v["checks"]["width_error"]["ok"] and v["checks"]["speed_error"]["ok"]
    fast = re.sub(r"(?m)^(G1 [^F\n]* F)([\d.]+)$", lambda m: m.group(1) + f"{float(m.group(2)) * 1.05:.3f}", text, count=1)
    assert not verify_gcode(buzzer, E3D, fast, toolpath=tp)["checks"]["speed_error"]["ok"]


def test_no_extrusion_is_an_error(buzzer):
    with pytest.raises(KinematicsError, match="no extruding moves"):
        verify_gcode(buzzer, E3D, "G28\nG1 X10 Y10 F3000\n")
    with pytest.raises(KinematicsError, match="line 3: arcs"):
        verify_gcode(buzzer, E3D, "G28\nM83\nG2 X10 Y10 I5 J0 E1\n")
    with pytest.raises(KinematicsError, match="line 2: extrusion with M82"):
        verify_gcode(buzzer, E3D, "M82\nG1 X10 Y10 E1\n")


def test_relative_positioning_is_replayed(buzzer):
    from kinematics.gcode_parse import parse_gcode
    tp = zigzag(r_max=6.0)
    text = toolpath_to_gcode(tp, E3D).text
    lines = text.splitlines()
    moves = parse_gcode(text, E3D.kinematics.letters)
    k = len(moves.line) // 2
    while moves.e[k] <= 0:
        k += 1
    i = moves.line[k] - 1
    delta = moves.end[k] - moves.start[k]
    words = " ".join(f"{L}{d:.3f}" for L, d in zip(E3D.kinematics.letters, delta))
    e = re.search(r" E[\d.]+", lines[i]).group(0)
    lines[i] = f"G91\nG1 {words}{e} F{moves.feed[k]:.3f}\nG90"
    assert verify_gcode(buzzer, E3D, "\n".join(lines) + "\n", toolpath=tp)["ok"]
    lines[i] = lines[i].replace("G91\n", "")  # the same numbers read as absolute: way off
    assert not verify_gcode(buzzer, E3D, "\n".join(lines) + "\n", toolpath=tp)["ok"]


def _write_job(tmp_path, buzzer, text=None):
    tp = zigzag(r_max=10.0)
    mesh = tmp_path / "buzzer.stl"
    buzzer.export(mesh)
    g = tmp_path / "job.gcode"
    g.write_text(text or toolpath_to_gcode(tp, E3D).text)
    t = tmp_path / "job.json"
    t.write_text(json.dumps(tp))
    return mesh, g, t


def test_cli_verify(tmp_path, buzzer, capsys):
    mesh, g, t = _write_job(tmp_path, buzzer)
    machine = str(machine_path("e3d-toolchanger.yaml"))
    assert main(["verify", str(mesh), "--machine", machine, "--gcode", str(g), "--toolpath", str(t)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["ok"] and out["checks"]["width_error"]["worst"] <= 0.005
    bent, _ = _bend_one_a_word(g.read_text(), 4.0)
    g.write_text(bent)
    assert main(["verify", str(mesh), "--machine", machine, "--gcode", str(g), "--layer-height", "0.2"]) == 1
    assert json.loads(capsys.readouterr().out)["ok"] is False


def test_cli_verify_bad_input(tmp_path, buzzer, capsys):
    mesh, g, _ = _write_job(tmp_path, buzzer)
    machine = str(machine_path("e3d-toolchanger.yaml"))
    assert main(["verify", str(tmp_path / "none.stl"), "--machine", machine, "--gcode", str(g)]) == 2
    assert "none.stl" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text(machine_path("e3d-toolchanger.yaml").read_text().replace("diameter: 45.0", "diameter: -45.0"))
    assert main(["verify", str(mesh), "--machine", str(bad), "--gcode", str(g)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "bad.yaml: platter.diameter" in err


def test_wrapping_b_axis_stays_in_one_turn_and_verifies(buzzer):
    from tests.kinematics.conftest import raw_config
    raw = raw_config()
    raw["axes"]["rotate"]["wrap"] = True  # firmware reads B modulo 360, the short way round
    m = load_machine(raw)
    tp = rings(r_max=8.0)
    text = toolpath_to_gcode(tp, m).text
    b = [float(x) for x in re.findall(r"^G[01] .*?B(-?[\d.]+)", text, re.M)]
    assert min(b) >= 0.0 and max(b) < 360.0
    _must_show(verify_gcode(buzzer, m, text, toolpath=tp))


@pytest.fixture(scope="module")
def sliced_zigzag():
    """The example buzzer's zig-zag as `c5x slice` plans it: its lines' tails loop across
    themselves by a few hundredths of a millimetre, where one point lies on two segments."""
    from pathlib import Path
    from slicing import SliceSettings, load_mesh, slice_files
    ex = Path(__file__).resolve().parents[2] / "examples" / "buzzer"
    tp = slice_files(str(ex / "buzzer.stl"), str(ex / "boundary.json"),
                     SliceSettings.parse({"pattern": "zigzag"})).to_dict()
    mesh = load_mesh(str(ex / "buzzer.stl"))
    return tp, mesh, toolpath_to_gcode(tp, E3D, mesh=mesh).text


def test_a_path_crossing_itself_verifies_and_a_wrong_e_there_is_still_caught(sliced_zigzag):
    tp, mesh, text = sliced_zigzag
    v = verify_gcode(mesh, E3D, text, toolpath=tp)
    _must_show(v)   # before: width_error 1.9 %, the crossing segment's width taken for the move's
    # 3 % more filament on a move where the path crosses itself is still a width error
    from kinematics.verify import _ToolpathIndex
    from kinematics.gcode_parse import parse_gcode
    kin = E3D.kinematics
    mv = parse_gcode(text, kin.letters)
    ix = mv.e > 0
    t0, _ = kin.forward(kin.from_firmware(mv.start[ix]))
    t1, _ = kin.forward(kin.from_firmware(mv.end[ix]))
    either = _ToolpathIndex(tp).at((t0 + t1) / 2)["w_either"]
    crossing = np.flatnonzero((np.isfinite(either).sum(axis=1) > 2)
                              & (np.nanmax(either, axis=1) - np.nanmin(either, axis=1) > 0.005))
    assert len(crossing)   # the case this test is about is really in the file
    line = int(mv.line[ix][crossing[0]])
    lines = text.splitlines()
    e = float(re.search(r" E([\d.]+)", lines[line - 1]).group(1))
    lines[line - 1] = re.sub(r" E[\d.]+", f" E{e * 1.03:.7f}", lines[line - 1])
    bad = verify_gcode(mesh, E3D, "\n".join(lines) + "\n", toolpath=tp)
    assert not bad["ok"] and bad["checks"]["width_error"]["at_line"] == line
