"""The reference machine as URDF gives the same poses as its YAML."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from kinematics import MachineConfigError, load_machine
from kinematics.gcode import toolpath_to_gcode
from kinematics.urdf import chain_pose, read_urdf
from tests.kinematics.conftest import CONFIG, machine_path
from tests.kinematics.synthetic import rings, zigzag

YAML = load_machine(machine_path("e3d-toolchanger.yaml"))
URDF = load_machine(machine_path("e3d-toolchanger-urdf.yaml"))


def test_same_model_from_both():
    for key in ("c_A", "u_A", "c_B", "u_B"):
        np.testing.assert_allclose(getattr(URDF.config.geometry, key), getattr(YAML.config.geometry, key), atol=1e-9)
    for ax in ("x", "y", "z", "tilt"):
        a, b = getattr(URDF.config.axes, ax), getattr(YAML.config.axes, ax)
        assert (a.min, a.max) == pytest.approx((b.min, b.max), abs=1e-9)


@pytest.mark.parametrize("pattern", [rings, zigzag])
def test_identical_poses_on_a_job(pattern):
    tp = pattern(r_max=12.0)
    a, b = toolpath_to_gcode(tp, YAML), toolpath_to_gcode(tp, URDF)
    np.testing.assert_allclose(a.plan.poses, b.plan.poses, atol=1e-9)


@settings(max_examples=50, deadline=None)
@given(tilt=st.floats(-95, 95), rotate=st.floats(-720, 720),
       p=st.tuples(st.floats(-20, 20), st.floats(-20, 20), st.floats(0, 30)))
def test_joint_chain_matches_the_formula(tilt, rotate, p):
    """The URDF's joint chain, evaluated with homogeneous transforms, puts a platter point
    where the rotary-bed formula does."""
    joints = read_urdf(CONFIG / "e3d-toolchanger.urdf")
    T = chain_pose(joints, tilt, rotate)
    p = np.array(p)
    by_chain = T[:3, :3] @ p + T[:3, 3]
    by_formula = YAML.kinematics.to_machine(p[None], np.array([tilt]), np.array([rotate]))[0]
    np.testing.assert_allclose(by_chain, by_formula, atol=1e-9)


def _urdf_variant(tmp_path, edit):
    text = edit((CONFIG / "e3d-toolchanger.urdf").read_text())
    (tmp_path / "m.urdf").write_text(text)
    (tmp_path / "base.yaml").write_text(machine_path("e3d-toolchanger.yaml").read_text())
    (tmp_path / "m.yaml").write_text("base: base.yaml\nname: variant\nurdf: m.urdf\n")
    return tmp_path / "m.yaml"


def test_bad_urdf_messages(tmp_path):
    with pytest.raises(MachineConfigError, match="needs a revolute joint named 'tilt'"):
        load_machine(_urdf_variant(tmp_path, lambda t: t.replace('name="tilt"', 'name="a_axis"')))
    with pytest.raises(MachineConfigError, match="platter_top is 5.0000 mm off the rotate axis"):
        load_machine(_urdf_variant(tmp_path, lambda t: t.replace(
            '<parent link="platter"/><child link="platter_top"/>\n    <origin xyz="0 0 0"',
            '<parent link="platter"/><child link="platter_top"/>\n    <origin xyz="0.005 0 0"')))
    p = _urdf_variant(tmp_path, lambda t: t)
    p.write_text(p.read_text() + "geometry: {c_A: [0, 0, 0], c_B: [0, 0, 1]}\n")
    with pytest.raises(MachineConfigError, match="geometry: given both here and by urdf"):
        load_machine(p)
