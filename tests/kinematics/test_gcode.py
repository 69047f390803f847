"""G-code writing: flavours, header, templates, feed models, extrusion, travel, collisions."""
from __future__ import annotations

import re

import numpy as np
import pytest
import trimesh

from kinematics import KinematicsError, load_machine
from kinematics.extrusion import filament_length
from kinematics.flavours import flavour_names
from kinematics.gcode import toolpath_to_gcode
from kinematics.verify import verify_gcode
from tests.kinematics.conftest import machine_path, raw_config
from tests.kinematics.synthetic import pole_line, rings, zigzag

E3D = load_machine(machine_path("e3d-toolchanger.yaml"))


def _flat(points, z=5.0):
    m = len(points)
    return {"units": "mm", "frame": "part",
            "paths": [{"kind": "infill", "points": [[x, y, z] for x, y in points], "normals": [[0, 0, 1]] * m,
                       "widths": [0.5] * m, "heights": [0.2] * m, "speeds": [20.0] * m}]}


@pytest.mark.parametrize("flavour", flavour_names())
def test_header_templates_and_progress(flavour):
    r = toolpath_to_gcode(zigzag(r_max=8.0), E3D, job_name="buzzer-top", flavour=flavour)
    text = r.text
    assert f"; job: buzzer-top" in text and f"; flavour: {flavour}" in text
    m = re.search(r"estimated printing time \(normal mode\) = (?:(\d+)m )?(\d+)s", text)
    assert m and int(m.group(1) or 0) * 60 + int(m.group(2)) == round(r.report["time_s"])
    assert f"; filament used [mm] = {r.report['filament_mm']:.2f}" in text
    assert r.report["filament_mm"] > 0 and r.report["time_s"] > r.report["print_time_s"] > 0
    progress = re.findall(r"^M73 P(\d+)", text, re.M)
    assert progress[0] == "0" and progress[-1] == "100" and len(progress) > 3
    assert [int(p) for p in progress] == sorted(int(p) for p in progress)
    # the start template, filled in for the conformal tool, before relative extrusion starts
    start = text.index("M568 P1 S205.0 A2")
    assert text.index("G28") < text.index("T1\n") < text.index("M83") and start < text.index("M83")
    assert ("G93" in text) == (r.report["feed_model"] == "inverse_time")


def test_extrusion_follows_the_cross_section():
    r = toolpath_to_gcode(_flat([(0, 0), (10, 0)]), E3D)
    e = float(re.search(r"^G1 X160\.000 E([\d.]+)", r.text, re.M).group(1))
    a = (0.5 - 0.2) * 0.2 + np.pi * 0.1**2
    assert e == pytest.approx(a * 10 / (np.pi * 1.75**2 / 4), abs=1e-6)
    assert e == pytest.approx(float(filament_length(10.0, 0.5, 0.2, 1.75, 1.0)), abs=1e-6)


@pytest.mark.parametrize("model", ["xyz", "all", "inverse_time"])
def test_feed_models_give_the_requested_tip_speed(model, buzzer):
    raw = raw_config()
    raw["feed"]["model"] = model
    m = load_machine(raw)
    tp = zigzag(r_max=12.0)
    r = toolpath_to_gcode(tp, m)
    v = verify_gcode(buzzer, m, r.text, toolpath=tp)
    assert v["checks"]["speed_error"]["worst"] <= 0.01
    assert v["ok"]
    if model == "inverse_time":
        assert "G93" in r.text and "G94" in r.text


def test_feed_words_match_each_model_by_hand():
    """One flat 10 mm move at 20 mm/s: 0.5 s. xyz and all read 1200 mm/min; G93 reads 120/min."""
    for model, expect in (("xyz", 1200.0), ("all", 1200.0), ("inverse_time", 120.0)):
        raw = raw_config()
        raw["feed"]["model"] = model
        text = toolpath_to_gcode(_flat([(0, 0), (10, 0)]), load_machine(raw)).text
        f = float(re.search(r"^G1 X160\.000 E[\d.]+ F([\d.]+)", text, re.M).group(1))
        assert f == pytest.approx(expect, rel=1e-6)


def test_clamped_feeds_are_reported():
    r = toolpath_to_gcode(rings(r_max=3.0), E3D)  # tiny rings: B would need > 360°/s
    assert r.report["feed"]["clamped_moves"] > 0
    assert any("slowed to the axis speed limits" in w for w in r.report["warnings"])


def test_travel_retracts_lifts_moves_lowers_unretracts():
    r = toolpath_to_gcode(zigzag(r_max=8.0), E3D)
    block = [l for l in r.text.split("; path 1 ")[1].splitlines()[1:7] if not l.startswith("M73")]
    retract, lift, move, lower, unretract = block[:5]
    assert retract.startswith("G1 E-0.8")
    assert re.fullmatch(r"G0 Z[\d.]+ F[\d.]+", lift)
    z_up = float(lift.split("Z")[1].split()[0])
    assert f"Z{z_up:.3f}" in move and " A" in move and " B" in move
    z_bead = r.plan.paths[1].poses[0, 2]
    assert float(lower.split("Z")[1].split()[0]) == pytest.approx(z_bead, abs=1e-3)
    assert z_bead < z_up - 1.0
    assert unretract.startswith("G1 E0.8")
    kin = E3D.kinematics
    for pp in r.plan.paths:
        for mv in pp.travel:
            if mv.pose is not None:
                assert kin.check_limits(mv.pose[None])[0] is None


def test_large_rotations_travel_at_the_safe_height():
    r = toolpath_to_gcode(rings(r_max=10.0), E3D)  # rings end 360° apart from the next start
    safe = r.report["safe_z"]
    assert safe > max(pp.poses[:, 2].max() for pp in r.plan.paths)
    for pp in r.plan.paths[1:]:
        lifts = [m.pose[2] for m in pp.travel if m.pose is not None]
        if abs(pp.travel[2].pose[4] - pp.travel[1].pose[4]) > E3D.config.motion.small_rotation:
            assert max(lifts) >= safe - 1e-9


def test_tool_offsets_in_the_gcode_and_verify_agrees(buzzer):
    m = load_machine(machine_path("klipper-5axis.yaml")).with_calibration({"tool_offsets": {"T0": [0.5, -0.25, 0.1]}})
    tp = zigzag(r_max=10.0)
    r = toolpath_to_gcode(tp, m)
    base = toolpath_to_gcode(tp, load_machine(machine_path("klipper-5axis.yaml")))
    x = lambda t: float(re.search(r"^G0 X([-\d.]+)", t, re.M).group(1))
    assert x(r.text) == pytest.approx(x(base.text) - 0.5, abs=1e-3)
    assert verify_gcode(buzzer, m, r.text, toolpath=tp)["ok"]


def _wall():
    return trimesh.creation.box(bounds=[[3.0, -10.0, 0.0], [4.0, 10.0, 30.0]])


def test_collision_names_the_first_colliding_point():
    tp = _flat([(0, 0), (1, 0), (2, 0)])
    with pytest.raises(KinematicsError, match=r"collision at travel to path 0: head solid 'heater block' hits the part"):
        toolpath_to_gcode(tp, E3D, mesh=_wall())
    r = toolpath_to_gcode(tp, E3D, mesh=_wall(), allow_collision=True)
    assert r.report["collision"]["first"]["solid"] == "heater block" and "G1 X" in r.text
    clear = toolpath_to_gcode(_flat([(-12, 0), (-10, 0)]), E3D, mesh=_wall())
    assert clear.report["collision"]["first"] is None and clear.report["collision"]["part_checked"]


def test_collision_along_a_bead_names_the_tool_path_point():
    tp = _flat([(x, 0) for x in range(-10, 3)])  # towards the wall at x = 3: the block reaches 8.2 mm
    with pytest.raises(KinematicsError, match=r"collision at path 0 point 5: head solid 'heater block'"):
        toolpath_to_gcode(tp, E3D, mesh=_wall())


def test_collision_with_the_platter():
    # a point just above the platter's edge whose normal lies almost flat: tilting it up
    # swings the platter into the heater block
    n = np.array([1.0, 0.0, 0.15])
    n /= np.linalg.norm(n)
    tp = {"units": "mm", "paths": [{"kind": "perimeter", "points": [[22.0, 0, 0.5], [22.0, 0.5, 0.5]],
                                    "normals": [n.tolist()] * 2, "widths": [0.5] * 2,
                                    "heights": [0.2] * 2, "speeds": [20] * 2}]}
    with pytest.raises(KinematicsError, match="hits the platter"):
        toolpath_to_gcode(tp, E3D)


def test_worst_mid_segment_deviation_is_reported_and_met():
    r = toolpath_to_gcode(pole_line(length=30.0, spacing=2.0, angle_deg=10), E3D)
    sub = r.report["subdivision"]
    assert sub["inserted_points"] > 0 and 0 < sub["worst_deviation_mm"] <= 0.01
    assert f"{sub['worst_deviation_mm']:.5f}" in r.text


@pytest.mark.parametrize("edit, message", [
    (lambda p: p.pop("normals"), r"paths\[0\]: missing 'normals'"),
    (lambda p: p["widths"].pop(), r"paths\[0\].widths: 2 values for 3 points"),
    (lambda p: p["speeds"].__setitem__(1, -5), r"paths\[0\].speeds\[1\]: must be positive, got -5"),
    (lambda p: p["normals"].__setitem__(2, [0, 0, 0]), r"paths\[0\].normals\[2\]: zero normal"),
    (lambda p: p["points"].__setitem__(1, [1, "x", 0]), r"paths\[0\].points: values must be numbers"),
    (lambda p: p["points"].__setitem__(1, [1, float("nan"), 0]), r"paths\[0\].points: expected finite"),
])
def test_bad_toolpath_names_path_and_field(edit, message):
    tp = _flat([(0, 0), (1, 0), (2, 0)])
    edit(tp["paths"][0])
    with pytest.raises(KinematicsError, match=message):
        toolpath_to_gcode(tp, E3D)


def test_bad_placement_is_refused():
    with pytest.raises(KinematicsError, match="placement: must be a rigid transform"):
        toolpath_to_gcode(_flat([(0, 0), (1, 0)]), E3D, placement=np.diag([2.0, 1, 1, 1]))


def test_placement_moves_the_part_on_the_platter():
    shift = np.eye(4)
    shift[:3, 3] = [3.0, -2.0, 0.0]
    a = toolpath_to_gcode(_flat([(0, 0), (1, 0)]), E3D)
    b = toolpath_to_gcode(_flat([(0, 0), (1, 0)]), E3D, placement=shift)
    np.testing.assert_allclose(b.plan.poses[:, :3] - a.plan.poses[:, :3], [[3.0, -2.0, 0.0]] * 2, atol=1e-9)
    assert "; placement: [[1.0, 0.0, 0.0, 3.0]" in b.text
