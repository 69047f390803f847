"""Placement: the part on the platter, from its own flat face, from the machine's bed
coordinates, or from what a base part's planar slicer G-code printed."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from kinematics import KinematicsError, load_machine
from kinematics.placement import (base_extents, base_mismatch, check_on_base, machine_placement,
                                  placement_on_base, resting_placement)
from tests.slicer_gcode import cura_style_box, prusa_style_disc

ROOT = Path(__file__).resolve().parents[2]
BUZZER = ROOT / "examples" / "buzzer" / "buzzer.stl"
MACHINES = ["e3d-toolchanger", "klipper-5axis", "open5x-prusa"]


def _rigid(deg_x: float, deg_y: float, deg_z: float, shift) -> np.ndarray:
    T = trimesh.transformations.euler_matrix(*np.radians([deg_x, deg_y, deg_z]), "sxyz")
    T[:3, 3] = shift
    return T


def _placed(mesh, T):
    return mesh.vertices @ T[:3, :3].T + T[:3, 3]


def test_a_tilted_buzzer_is_stood_back_on_its_base_centred_on_the_b_axis():
    buzzer = trimesh.load(BUZZER)
    moved = buzzer.copy().apply_transform(_rigid(20.0, -25.0, 70.0, (13.0, -40.0, 7.5)))
    T, facts = resting_placement(moved.vertices, moved.faces)
    v = _placed(moved, T)
    # upright again: every height as in the original (its base at z = 0), the base on the axis
    assert np.allclose(np.sort(v[:, 2]), np.sort(buzzer.vertices[:, 2]), atol=1e-9)
    bottom = v[np.abs(v[:, 2]) < 1e-9]
    assert np.allclose((bottom.min(axis=0) + bottom.max(axis=0))[:2] / 2, 0.0, atol=1e-6)
    assert facts["face_area_mm2"] == pytest.approx(np.pi * 20 ** 2, rel=0.01)
    assert 30.0 < facts["turned_deg"] < 35.0  # 20 and 25 degrees about X and Y


def test_a_part_lying_on_no_down_face_stands_on_its_biggest_flat_face():
    # a regular tetrahedron balanced on a vertex: every face 70.5 degrees from down
    tet = trimesh.Trimesh(20.0 * np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]),
                          [[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])
    tet.fix_normals()
    lying = tet.copy().apply_transform(trimesh.geometry.align_vectors(tet.face_normals[3],
                                                                      [0, 0, 1]))
    lying.apply_translation([5.0, -3.0, 40.0])
    assert (-lying.face_normals[:, 2] < np.cos(np.radians(45))).all()
    T, facts = resting_placement(lying.vertices, lying.faces)
    v = _placed(lying, T)
    assert v[:, 2].min() == pytest.approx(0.0, abs=1e-9)
    assert (np.abs(v[:, 2]) < 1e-9).sum() == 3  # the biggest face flat on the platter
    assert facts["face_area_mm2"] == pytest.approx(lying.area_faces.max())


def test_a_sphere_has_nothing_to_stand_on_and_says_so():
    ball = trimesh.creation.icosphere(4, radius=10.0)
    with pytest.raises(KinematicsError, match="no flat face to stand on"):
        resting_placement(ball.vertices, ball.faces)


@pytest.mark.parametrize("name", MACHINES)
def test_machine_placement_is_the_bed_seen_from_the_platter(name):
    machine = load_machine(ROOT / "config" / f"{name}.yaml")
    kin = machine.kinematics
    T = machine_placement(machine)
    bed = np.array([[10.0, 20.0, 0.2], [120.0, 80.0, 15.0]])
    zero = np.zeros((2, len(kin.axes)))
    p = bed @ T[:3, :3].T + T[:3, 3]
    assert np.allclose(kin.place(p, zero), bed, atol=1e-9)


def _header_box(text):
    h = {k: float(v) for k, v in (ln[1:].split(":") for ln in text.splitlines()
                                  if ln[:5] in (";MINX", ";MINY", ";MINZ", ";MAXX", ";MAXY", ";MAXZ"))}
    return np.array([h["MINX"], h["MINY"], h["MINZ"]]), np.array([h["MAXX"], h["MAXY"], h["MAXZ"]])


@pytest.mark.parametrize("name", MACHINES)
def test_base_extents_match_what_cura_says_it_printed(name):
    machine = load_machine(ROOT / "config" / f"{name}.yaml")
    T = machine_placement(machine)
    text = cura_style_box(40, 30, 80, 55, height=6.0, z0=-T[2, 3])
    base = base_extents(text, machine)
    low, high = _header_box(text)  # Cura's own account of its extrusion, in bed coordinates
    to_p = lambda p: p @ T[:3, :3].T + T[:3, 3]  # noqa: E731
    assert np.allclose(base.low, to_p(low), atol=1e-9)
    assert np.allclose(base.high, to_p(high), atol=1e-9)
    assert base.moves == 30 * (4 + 1)  # walls and fill; not the prime lines or the skirt


@pytest.mark.parametrize("name", MACHINES)
def test_a_slicers_gcode_replays_in_the_preview_where_it_prints(name):
    # a slicer's planar G-code is in the machine's bed coordinates (rotary axes at home, its Z
    # offset on the platter top): the preview's replay puts it in P where base_extents, and
    # the printer, put it; a disc sliced over the platter centre is about P's origin
    from kinematics.replay import part_paths
    machine = load_machine(ROOT / "config" / f"{name}.yaml")
    T = machine_placement(machine)
    centre = np.linalg.solve(T[:3, :3], -T[:3, 3])   # the platter centre in bed coordinates
    text = prusa_style_disc(centre[0] + 3.0, centre[1], 12.0, 1.0, z0=centre[2])
    base = base_extents(text, machine)
    replay = part_paths(machine, text)
    assert replay["placement"] is None      # a plain G-code: its moves are in P
    pts = np.array([p for path in replay["paths"] for p in path["points"]])
    part = pts[np.hypot(pts[:, 0] - 3.0, pts[:, 1]) < 12.0]     # not the purge line or skirt
    assert np.allclose(part.min(axis=0), base.low, atol=0.02), (part.min(axis=0), base.low)
    assert np.allclose(part.max(axis=0), base.high, atol=0.02), (part.max(axis=0), base.high)
    assert np.allclose((base.low[:2] + base.high[:2]) / 2, [3.0, 0.0], atol=0.02)
    assert base.low[2] == pytest.approx(0.2, abs=1e-6)


def test_base_extents_count_an_arcs_bulge_and_skip_skirt_support_and_purge():
    machine = load_machine(ROOT / "config" / "e3d-toolchanger.yaml")
    T = machine_placement(machine)
    base = base_extents(prusa_style_disc(150.0, 100.0, 10.0, 1.0, z0=52.0), machine)
    r = 10.0 - 0.45 / 2
    low = np.array([150 - r, 100 - r, 52.2]) @ T[:3, :3].T + T[:3, 3]
    high = np.array([150 + r, 100 + r, 53.0]) @ T[:3, :3].T + T[:3, 3]
    assert np.allclose(base.low, low, atol=0.02) and np.allclose(base.high, high, atol=0.02)


def test_a_base_gcode_sliced_for_a_bed_at_z0_is_refused_with_the_offset_it_needs():
    machine = load_machine(ROOT / "config" / "e3d-toolchanger.yaml")  # platter top at Z 52
    with pytest.raises(KinematicsError, match=r"first layer is 51\.80 mm below the platter.*"
                                              r"Z offset of 52 mm"):
        base_extents(cura_style_box(40, 30, 80, 55, height=1.0), machine)


def test_extruding_with_a_rotary_axis_turned_is_not_a_base_part():
    machine = load_machine(ROOT / "config" / "e3d-toolchanger.yaml")
    with pytest.raises(KinematicsError, match="line 3: extrudes with B at 30"):
        base_extents("M83\nG1 X150 Y100 Z52.2 B30\nG1 X160 E1\n", machine)


def _box_mesh(x0, y0, x1, y1, height):
    return trimesh.creation.box(bounds=[[x0, y0, 0.0], [x1, y1, height]])


def test_a_mesh_placed_on_its_base_print_agrees_and_a_wrong_one_is_refused():
    machine = load_machine(ROOT / "config" / "e3d-toolchanger.yaml")
    T_bed = machine_placement(machine)
    text = cura_style_box(140 - 20, 100 - 12.5, 140 + 20, 100 + 12.5, height=6.0, z0=52.0)
    base = base_extents(text, machine)
    part = _box_mesh(-20, -12.5, 20, 12.5, 6.0)  # the STL that was sliced, as exported from CAD
    T = placement_on_base(part.vertices, base)
    m = check_on_base(part.vertices, T, base, width=0.4)
    assert m["worst_mm"] < 1e-6
    # the box was sliced 10 mm off the platter centre: the placement found says so
    assert np.allclose(T[:3, 3], [-10.0, 0.0, 0.0], atol=1e-9)
    # the mesh as the slicer had it on its bed, through the machine's bed placement: the same
    on_bed = _box_mesh(120, 87.5, 160, 112.5, 6.0).apply_translation([0, 0, 52.0])
    assert check_on_base(on_bed.vertices, T_bed, base, width=0.4)["worst_mm"] < 1e-6
    # 2 mm off in y: refused, saying which side and by how much
    T_off = T.copy()
    T_off[1, 3] += 2.0
    with pytest.raises(KinematicsError, match=r"y max side is 2\.00 mm beyond what the base"):
        check_on_base(part.vertices, T_off, base, width=0.4)
    # a different part (2 mm taller) on the right place: refused too
    taller = _box_mesh(-20, -12.5, 20, 12.5, 8.0)
    with pytest.raises(KinematicsError, match=r"z max side is 2\.00 mm beyond"):
        check_on_base(taller.vertices, placement_on_base(taller.vertices, base), base, width=0.4)
    assert base_mismatch(taller.vertices, T, base, 0.4)["sides_mm"]["z max"] == pytest.approx(2.0)


def test_a_slicers_arcs_replay_as_chords_on_their_circles():
    # G2/G3 as the firmware draws them: every chord's ends on the arc's circle, at most 10
    # degrees apart, the arc's E shared among them, the last ending where the arc does; lines
    # and the other axes as they were (the arcs are made into chords all at once, not per arc)
    from kinematics.gcode_parse import parse_gcode
    text = ("G28\nM83\nG1 X150 Y100 Z52.2 A0 B0 F600\nG2 X160 Y100 I5 J0 E1.8\n"
            "G1 X165 Y100 E0.3\nG3 X165 Y100 I-3 J4 E5 F900\nG1 B10\nG2 X160 Y101 Z53 I-2.5 J0.5 E1\n")
    mv = parse_gcode(text, ("X", "Y", "Z", "A", "B"), planar=True)
    lines = mv.line
    half = lines == 4                  # a half circle, clockwise about (155, 100)
    assert half.sum() == 18 and np.isclose(mv.e[half].sum(), 1.8) and np.allclose(mv.e[half], 0.1)
    r = np.hypot(mv.start[half, 0] - 155, mv.start[half, 1] - 100)
    assert np.allclose(r, 5.0) and np.allclose(np.hypot(mv.end[half, 0] - 155, mv.end[half, 1] - 100), 5.0)
    assert (mv.start[half, 1] >= 100 - 1e-9).all()     # clockwise from the left: over the top
    assert np.allclose(mv.end[half][-1], [160, 100, 52.2, 0, 0]) and np.allclose(mv.start[half][1:], mv.end[half][:-1])
    line = lines == 5
    assert line.sum() == 1 and np.allclose(mv.end[line], [[165, 100, 52.2, 0, 0]])
    circle = lines == 6                # the same start and end: a whole circle about (162, 104)
    assert circle.sum() == 36 and np.allclose(mv.feed[circle], 900)
    assert np.allclose(np.hypot(mv.end[circle, 0] - 162, mv.end[circle, 1] - 104), 5.0)
    helix = lines == 8                 # with B turned: kept on every chord; z rises evenly
    assert np.allclose(mv.start[helix, 4], 10) and np.allclose(mv.end[helix, 4], 10)
    assert np.allclose(mv.end[helix][-1], [160, 101, 53, 0, 10])
    assert np.all(np.diff(mv.end[helix, 2]) > 0)


def test_a_preview_draws_a_base_of_many_arcs_with_chords_within_a_tolerance():
    # a base whose arcs at 10 degrees are past the preview's move budget is still drawn: its
    # chords coarser, each within the tolerance the preview says (10^4 arcs, a 40,000-move
    # budget: the shape of 10^5 arcs and the preview's 400,000)
    import sys
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_arcs import base
    from kinematics.gcode_parse import parse_gcode
    from kinematics.replay import part_paths
    machine = load_machine(ROOT / "config" / "e3d-toolchanger.yaml")
    text = base(10_000)
    assert len(parse_gcode(text, machine.kinematics.letters, planar=True).e) > 180_000
    small = part_paths(machine, base(100))            # a small file: every 10 degrees, as before
    assert small["chord_mm"] is None and small["moves"] == 1800
    shown = part_paths(machine, text, max_points=40_000)
    assert shown["moves"] <= 40_000 and shown["chord_mm"] is not None
    tol = shown["chord_mm"]
    for path in shown["paths"][:200]:
        p = np.array(path["points"])[:, :2]
        r = np.hypot(*p.T)        # rings about the platter's centre (machine X150 Y100): P's axis
        sag = r.max() - np.hypot(*((p[1:] + p[:-1]) / 2).T)   # a chord's middle, off its arc
        assert np.allclose(r, r.mean(), atol=1e-3) and sag.max() <= tol + 1e-3
