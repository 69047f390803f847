"""Inverse kinematics: exact round trips, the choice of solution, B near the pole."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from kinematics import KinematicsError, load_machine
from kinematics.flavours import flavour_names
from kinematics.gcode import toolpath_to_gcode
from kinematics.kinds.rotary_bed import EASE_TO
from tests.kinematics.conftest import MACHINES, machine_path, raw_config
from tests.kinematics.synthetic import pole_line, rings

ROTARY = [load_machine(machine_path(n)) for n in MACHINES]


def _cone_normal(tilt_deg, azimuth_deg, u_B):
    """A unit normal `tilt` away from the B axis, at `azimuth` around it."""
    u_B = np.asarray(u_B)
    e1 = np.cross(u_B, [1.0, 0, 0] if abs(u_B[0]) < 0.9 else [0, 1.0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u_B, e1)
    t, a = np.radians(tilt_deg), np.radians(azimuth_deg)
    return np.cos(t) * u_B + np.sin(t) * (np.cos(a) * e1 + np.sin(a) * e2)


def _reach(m):
    t = m.config.axes.tilt
    return min(abs(t.min), abs(t.max)) - 0.5


point = st.tuples(*[st.floats(-18, 18)] * 2, st.floats(0, 25))


@pytest.mark.parametrize("flavour", flavour_names())
@pytest.mark.parametrize("m", ROTARY, ids=MACHINES)
@settings(max_examples=60, deadline=None)
@given(p=point, tilt=st.floats(0, 1), azimuth=st.floats(0, 360))
def test_forward_inverts_both_solutions(m, flavour, p, tilt, azimuth):
    m = m.with_flavour(flavour) if flavour != "rrf" or m.feed_model != "all" else m
    kin = m.kinematics
    p = np.array([p])
    n = _cone_normal(tilt * _reach(m), azimuth, kin.u_B)[None]
    (A1, B1), (A2, B2), ok = kin.solutions(n)
    assert ok.all()
    for A, B in ((A1, B1), (A2, B2)):
        pose = np.column_stack([kin.to_machine(p, A, B), A, B])
        tip, axis = kin.forward(pose)
        np.testing.assert_allclose(tip, p, atol=1e-9)
        np.testing.assert_allclose(axis, n, atol=1e-9)
        # and through the firmware's numbers (sign, wrap) and back
        np.testing.assert_allclose(kin.from_firmware(kin.to_firmware(pose)), pose, atol=1e-9)
    # the chosen solution, with limits and continuity, is one of the two; within the
    # singularity threshold B is held instead, and the axis is off by at most the tilt
    pose = kin.inverse(p, n)
    tip, axis = kin.forward(pose)
    np.testing.assert_allclose(tip, p, atol=1e-9)
    tilt_deg, eps = tilt * _reach(m), m.config.motion.singularity_deg
    if tilt_deg > EASE_TO * eps:
        np.testing.assert_allclose(axis, n, atol=1e-9)
        assert np.isclose(pose[0, 3], A1[0]) or np.isclose(pose[0, 3], A2[0])
    else:  # near the pole the axis may lean by the threshold, no more
        lean = np.degrees(np.arccos(np.clip(axis @ n[0], -1, 1)))[0]
        assert lean <= eps + 1e-9


def _cartesian():
    raw = raw_config()
    raw["kind"] = "cartesian"
    for k in ("tilt", "rotate"):
        raw["axes"].pop(k)
    return load_machine(raw)


@pytest.mark.parametrize("flavour", flavour_names())
@settings(max_examples=30, deadline=None)
@given(p=point)
def test_forward_inverts_on_the_cartesian_kind(flavour, p):
    """The reachable cone of a 3-axis machine is the single direction +Z."""
    kin = _cartesian().with_flavour(flavour).kinematics
    p, up = np.array([p]), np.array([[0.0, 0.0, 1.0]])
    tip, axis = kin.forward(kin.inverse(p, up))
    np.testing.assert_allclose(tip, p, atol=1e-9)
    np.testing.assert_allclose(axis, up, atol=1e-9)


def test_cartesian_kind_is_the_null_machine():
    m = _cartesian()
    kin = m.kinematics
    p = np.array([[1.0, 2.0, 3.0], [-4.0, 5.0, 6.0]])
    up = np.tile([0.0, 0.0, 1.0], (2, 1))
    tip, axis = kin.forward(kin.inverse(p, up))
    np.testing.assert_allclose(tip, p, atol=1e-12)
    np.testing.assert_allclose(axis, up, atol=1e-12)
    with pytest.raises(KinematicsError, match="cartesian machine cannot tilt"):
        kin.inverse(p, np.array([[0.0, 0.1, 0.995], [0, 0, 1]]))
    flat = {"units": "mm", "paths": [{"kind": "infill", "points": [[0, 0, 5], [10, 0, 5], [10, 10, 5]],
                                      "normals": [[0, 0, 1]] * 3, "widths": [0.5] * 3,
                                      "heights": [0.2] * 3, "speeds": [20] * 3}]}
    text = toolpath_to_gcode(flat, m).text
    beads = [l for l in text.splitlines() if l.startswith(("G1 X", "G1 Y"))]
    assert beads[0].startswith("G1 X160.000 E")  # 10 mm along X from the platter centre
    assert all(" A" not in l and " B" not in l for l in beads)


def _b_steps(result):
    poses = np.vstack([pp.poses for pp in result.plan.paths])
    per_path = [np.abs(np.diff(pp.poses[:, 4])) for pp in result.plan.paths]
    return poses, np.concatenate(per_path)


@pytest.mark.parametrize("offset", [0.0, 0.01, 0.3])
def test_pole_crossing_never_jumps_b(offset):
    m = load_machine(machine_path("e3d-toolchanger.yaml"))
    r = toolpath_to_gcode(pole_line(offset=offset, angle_deg=37.0), m)
    poses, steps = _b_steps(r)
    assert steps.max() <= m.config.motion.max_rotary_step + 1e-9
    if offset == 0.0:  # straight over the top: A passes through zero, B does not move at all
        assert np.ptp(poses[:, 4]) < 1e-6
        assert poses[0, 3] * poses[-1, 3] < 0


def test_b_held_at_the_pole_and_unwrapped_on_rings():
    m = load_machine(machine_path("e3d-toolchanger.yaml"))
    kin = m.kinematics
    n = np.array([[0.0, 0.2, 0.98], [0, 0, 1.0], [0, 1e-7, 1.0], [0.2, 0.0, 0.98]])
    n /= np.linalg.norm(n, axis=1)[:, None]
    poses = kin.inverse(np.zeros((4, 3)), n)
    assert poses[1, 4] == poses[0, 4] == poses[2, 4]  # B free at the pole: held, not spun
    r = toolpath_to_gcode(rings(r_max=6.0), m)
    poses, steps = _b_steps(r)
    assert steps.max() <= m.config.motion.max_rotary_step + 1e-9
    assert np.ptp(poses[:, 4]) > 360 * 5  # several rings: B keeps turning, never wraps back


def test_bounded_b_is_unwound_between_paths():
    m = load_machine(machine_path("open5x-prusa.yaml"))  # V within ±3600
    r = toolpath_to_gcode(rings(r_max=12.0), m)
    b = np.concatenate([pp.poses[:, 4] for pp in r.plan.paths])
    assert b.min() >= -3600 and b.max() <= 3600
    assert len(r.plan.paths) > 20  # more turns than the range holds, unwound during travel


def test_limits_pick_the_other_solution():
    raw = raw_config()
    raw["axes"]["tilt"].update(min=-10, max=95)  # only positive tilts beyond 10°
    m = load_machine(raw)
    n = _cone_normal(40, 123, [0, 0, 1])[None]
    pose = m.kinematics.inverse(np.zeros((1, 3)), n)
    assert pose[0, 3] > 0
    np.testing.assert_allclose(m.kinematics.forward(pose)[1], n, atol=1e-9)
    raw["axes"]["tilt"].update(min=-10, max=30)
    with pytest.raises(KinematicsError, match="point 0: unreachable.*A -?40.000 outside"):
        load_machine(raw).kinematics.inverse(np.zeros((1, 3)), n)


@pytest.mark.parametrize("m", ROTARY, ids=MACHINES)
def test_deviation_bound_is_an_upper_bound(m):
    """Subdivision measures only the segments the cheap bound cannot clear."""
    kin = m.kinematics
    rng = np.random.default_rng(7)
    P0 = np.column_stack([rng.uniform(50, 200, (4000, 3)), rng.uniform(-90, 90, 4000), rng.uniform(-720, 720, 4000)])
    P1 = P0 + np.column_stack([rng.normal(0, 1, (4000, 3)), rng.normal(0, 8, 4000), rng.normal(0, 8, 4000)])
    q0, q1 = kin.tips(P0), kin.tips(P1)
    exact = kin.deviation(P0, P1, q0, q1, ts=(0.5,))
    assert (kin.deviation_bound(P0, P1) >= exact - 1e-12).all()
    mixed = kin.mid_deviation(P0, P1, q0, q1, limit=0.01, exact_worst=True)
    assert mixed.max() == pytest.approx(exact.max(), rel=1e-12)
