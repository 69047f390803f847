"""Machines described by URDF, as the thesis's Rhino plugin (Neo5x) loads them.

A machine YAML may say ``urdf: file.urdf``; the joint chain then supplies ``geometry`` (c_A,
u_A, c_B, u_B) and the axis ranges, and the YAML the rest (letters, speeds, tools, G-code).
URDF is in SI units (m, rad); the model is in mm and degrees. Conventions:

- link ``machine``: the machine frame M (what G-code X/Y/Z address), on the bed carriage
- joint ``tilt`` (revolute) and joint ``rotate`` (revolute or continuous), the platter below
  the cradle in the chain
- link ``platter_top``: the platter frame P (B axis centre on the platter's top surface)
- joints ``x``, ``y``, ``z`` (prismatic): their limits are the travel ranges

``chain_pose`` evaluates the joint chain itself with homogeneous transforms, independently of
the rotary-bed formula; the tests compare the two.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kinematics.errors import MachineConfigError
from kinematics.rotation import rotation_matrix

M_TO_MM = 1000.0


@dataclass
class Joint:
    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray  # 4x4, mm
    axis: np.ndarray
    lower: float | None
    upper: float | None


def _floats(text, n, what):
    try:
        v = [float(x) for x in (text or "").split()]
    except ValueError:
        v = []
    if len(v) != n:
        raise MachineConfigError(f"{what}: expected {n} numbers, got {text!r}")
    return np.array(v)


def _rpy(r, p, y) -> np.ndarray:
    d = np.degrees
    return rotation_matrix([0, 0, 1], d(y)) @ rotation_matrix([0, 1, 0], d(p)) @ rotation_matrix([1, 0, 0], d(r))


def read_urdf(path) -> dict[str, Joint]:
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise MachineConfigError(f"{path.name}: not a readable URDF ({exc})") from None
    joints = {}
    for j in root.findall("joint"):
        name = j.get("name")
        where = f"{path.name}: joint {name}"
        o = j.find("origin")
        T = np.eye(4)
        if o is not None:
            T[:3, 3] = _floats(o.get("xyz", "0 0 0"), 3, f"{where} origin xyz") * M_TO_MM
            T[:3, :3] = _rpy(*_floats(o.get("rpy", "0 0 0"), 3, f"{where} origin rpy"))
        a = j.find("axis")
        axis = _floats(a.get("xyz"), 3, f"{where} axis") if a is not None else np.array([1.0, 0, 0])
        if np.linalg.norm(axis) < 1e-12:
            raise MachineConfigError(f"{where}: zero axis")
        lim = j.find("limit")
        lower = float(lim.get("lower")) if lim is not None and lim.get("lower") is not None else None
        upper = float(lim.get("upper")) if lim is not None and lim.get("upper") is not None else None
        joints[name] = Joint(name, j.get("type"), j.find("parent").get("link"), j.find("child").get("link"),
                             T, axis / np.linalg.norm(axis), lower, upper)
    return joints


def _motion(j: Joint, value: float) -> np.ndarray:
    """The joint's own transform at ``value`` (mm or degrees)."""
    T = np.eye(4)
    if j.type == "prismatic":
        T[:3, 3] = j.axis * value
    elif j.type in ("revolute", "continuous"):
        T[:3, :3] = rotation_matrix(j.axis, value)
    return T


def link_transform(joints: dict[str, Joint], link: str, values: dict[str, float], path_name: str) -> np.ndarray:
    """Pose of ``link`` in its chain's root frame, joints at ``values`` (missing: 0)."""
    by_child = {j.child: j for j in joints.values()}
    T = np.eye(4)
    seen = set()
    while link in by_child:
        if link in seen:
            raise MachineConfigError(f"{path_name}: the joint chain loops at link {link}")
        seen.add(link)
        j = by_child[link]
        T = j.origin @ _motion(j, values.get(j.name, 0.0)) @ T
        link = j.parent
    return T


def chain_pose(joints, tilt: float, rotate: float, path_name: str = "urdf") -> np.ndarray:
    """platter_top's pose (4x4) in the machine frame at the given tilt and rotate angles."""
    vals = {"tilt": tilt, "rotate": rotate}
    M = link_transform(joints, "machine", vals, path_name)
    P = link_transform(joints, "platter_top", vals, path_name)
    return np.linalg.inv(M) @ P


def geometry_from_urdf(path) -> tuple[dict, dict]:
    """(geometry, axis ranges) of the model, read from the URDF's joint chain."""
    path = Path(path)
    joints = read_urdf(path)
    for name, kinds in (("tilt", ("revolute",)), ("rotate", ("revolute", "continuous"))):
        if name not in joints or joints[name].type not in kinds:
            raise MachineConfigError(f"{path.name}: needs a {' or '.join(kinds)} joint named {name!r}")
    M_inv = np.linalg.inv(link_transform(joints, "machine", {}, path.name))

    def in_M(T):
        return M_inv @ T

    tilt, rot = joints["tilt"], joints["rotate"]
    T_tilt = in_M(link_transform(joints, tilt.parent, {}, path.name) @ tilt.origin)
    T_rot = in_M(link_transform(joints, rot.parent, {}, path.name) @ rot.origin)
    T_top = in_M(link_transform(joints, "platter_top", {}, path.name))
    u_A, u_B = T_tilt[:3, :3] @ tilt.axis, T_rot[:3, :3] @ rot.axis
    c_A, c_B = T_tilt[:3, 3], T_top[:3, 3]
    off_axis = np.linalg.norm(np.cross(c_B - T_rot[:3, 3], u_B))
    if off_axis > 1e-6:
        raise MachineConfigError(f"{path.name}: platter_top is {off_axis:.4f} mm off the rotate axis")
    if not np.allclose(T_top[:3, :3], np.eye(3), atol=1e-9):
        raise MachineConfigError(f"{path.name}: platter_top must be parallel to the machine frame at zero")
    geometry = {"c_A": c_A.tolist(), "u_A": u_A.tolist(), "c_B": c_B.tolist(), "u_B": u_B.tolist()}
    ranges = {}
    for name, key, scale in (("x", "x", M_TO_MM), ("y", "y", M_TO_MM), ("z", "z", M_TO_MM),
                             ("tilt", "tilt", np.degrees(1.0)), ("rotate", "rotate", np.degrees(1.0))):
        j = joints.get(name)
        if j is not None and j.type != "continuous" and j.lower is not None and j.upper is not None:
            ranges[key] = {"min": j.lower * scale, "max": j.upper * scale}
    return geometry, ranges


def merge_urdf(raw: dict, path, source: str) -> dict:
    """The YAML's dict with geometry and axis ranges from the URDF; both given is an error."""
    if raw.get("geometry") is not None:
        raise MachineConfigError(f"{source}: geometry: given both here and by urdf {raw['urdf']}")
    geometry, ranges = geometry_from_urdf(path)
    out = dict(raw)
    out["geometry"] = geometry
    axes = {k: dict(v) for k, v in (raw.get("axes") or {}).items()}
    for key, rng in ranges.items():
        ax = axes.setdefault(key, {})
        for bound, value in rng.items():
            if bound in ax:
                raise MachineConfigError(f"{source}: axes.{key}.{bound}: given both here and by urdf")
            ax[bound] = round(value, 9)
    out["axes"] = axes
    return out
