"""The simulated machine's *true* geometry, and the solids on its platter.

Frames and formulas follow ``shared/spec/kinematics.md``: a point ``p`` of the platter frame P sits,
at angles (A, B), at ``c_A + R(u_A, A) (c_B - c_A + R(u_B, B) p)`` in the machine frame M. The
simulator answers probes from a :class:`MachineTruth` that may differ from the nominal config by a
few tenths of a millimetre, as a built machine differs from its drawing; calibration has to find
the difference.

Solids (all in P, all vectorised ``contains(points (n, 3)) -> bool (n,)``): the platter disc, a
cylindrical reference block standing on it, and an optional part (a dome) used to check that
pause/resume moves never take the nozzle through the print.

The real part a job prints on (``part_mesh``, a :class:`PartMesh` placed in P) is a surface, not
a solid: a probe moving along a segment touches it where the segment first crosses one of its
triangles (one vectorised Möller–Trumbore test over them all), with ``part_noise`` of repeatable
noise along the probe's direction, as a touch probe repeats to a few microns.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def rotation(axis, degrees) -> np.ndarray:
    """Right-hand rotation matrix about unit ``axis`` by ``degrees`` (Rodrigues)."""
    return _rotations(axis, np.array([float(degrees)]))[0]


@dataclass
class Cylinder:
    """A vertical cylinder standing on the platter: centre ``(x, y)`` in P."""
    x: float
    y: float
    radius: float
    height: float

    def contains(self, p: np.ndarray) -> np.ndarray:
        r2 = (p[:, 0] - self.x) ** 2 + (p[:, 1] - self.y) ** 2
        return (r2 < self.radius ** 2) & (p[:, 2] > 0) & (p[:, 2] < self.height)


@dataclass
class Dome:
    """A spherical cap on the platter: centre ``(x, y, z)`` in P (z <= 0 gives a cap)."""
    radius: float
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0

    def contains(self, p: np.ndarray) -> np.ndarray:
        d2 = ((p - [self.x, self.y, self.z]) ** 2).sum(axis=1)
        return (d2 < self.radius ** 2) & (p[:, 2] > 0)


@dataclass
class PartMesh:
    """A triangle mesh in P (already placed): the part really on the platter."""
    vertices: np.ndarray      # (n, 3)
    faces: np.ndarray         # (m, 3)

    def __post_init__(self):
        tri = np.asarray(self.vertices, float)[np.asarray(self.faces, np.int64)]
        self._v0 = tri[:, 0]
        self._e1, self._e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]

    def first_hit(self, start: np.ndarray, end: np.ndarray) -> float | None:
        """The fraction along start->end (P) where it first crosses a triangle, or None."""
        d = np.asarray(end, float) - np.asarray(start, float)
        p = np.cross(d, self._e2)
        det = np.einsum("ij,ij->i", self._e1, p)
        ok = np.abs(det) > 1e-12
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        s = np.asarray(start, float) - self._v0
        u = np.einsum("ij,ij->i", s, p) * inv
        q = np.cross(s, self._e1)
        v = (q @ d) * inv
        t = np.einsum("ij,ij->i", self._e2, q) * inv
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0) & (t <= 1)
        return float(t[hit].min()) if hit.any() else None


@dataclass
class MachineTruth:
    """Where the axes and the solids really are (machine frame M, mm)."""
    c_a: tuple = (0.0, 0.0, 0.0)
    u_a: tuple = (1.0, 0.0, 0.0)
    c_b: tuple = (0.0, 0.0, 40.0)
    u_b: tuple = (0.0, 0.0, 1.0)
    platter_radius: float = 22.5
    platter_thickness: float = 6.0
    block: Cylinder | None = field(default_factory=lambda: Cylinder(12.0, 0.0, 4.0, 8.0))
    part: Dome | None = None
    #: true tool-tip error per tool (mm, +z = tip higher than the firmware believes)
    tool_z_error: dict = field(default_factory=dict)
    probe_noise: float = 0.0
    part_mesh: PartMesh | None = None
    part_noise: float = 0.003       # mm (1 sigma) on a touch of part_mesh

    def to_platter(self, xyz: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Machine-frame tip points (n, 3) at angles (n,) -> platter-frame points (n, 3)."""
        xyz = np.atleast_2d(np.asarray(xyz, float))
        a = np.broadcast_to(np.asarray(a, float), (len(xyz),))
        b = np.broadcast_to(np.asarray(b, float), (len(xyz),))
        ca, cb = np.asarray(self.c_a, float), np.asarray(self.c_b, float)
        ra = _rotations(self.u_a, a)
        rb = _rotations(self.u_b, b)
        q = np.einsum("nji,nj->ni", ra, xyz - ca) - (cb - ca)   # R_A^T (p - c_A) - (c_B - c_A)
        return np.einsum("nji,nj->ni", rb, q)                    # R_B^T q

    def to_machine(self, p: np.ndarray, a: float, b: float) -> np.ndarray:
        ca, cb = np.asarray(self.c_a, float), np.asarray(self.c_b, float)
        return ca + rotation(self.u_a, a) @ (cb - ca + rotation(self.u_b, b) @ np.asarray(p, float))

    def solid_at(self, p: np.ndarray) -> np.ndarray:
        """Which platter-frame points lie inside any solid (platter, block, part)."""
        r2 = p[:, 0] ** 2 + p[:, 1] ** 2
        inside = (r2 < self.platter_radius ** 2) & (p[:, 2] < 0) & (p[:, 2] > -self.platter_thickness)
        for solid in (self.block, self.part):
            if solid is not None:
                inside |= solid.contains(p)
        return inside

    def first_contact(self, start, end, a: float, b: float, tool_error: float = 0.0):
        """First point on the machine-frame segment start->end where the true tip touches a solid
        or the part's surface: the commanded position at contact (numpy (3,)) or None."""
        return self.touch(start, end, a, b, tool_error)[0]

    def touch(self, start, end, a: float, b: float, tool_error: float = 0.0):
        """(commanded position at the first contact or None, whether it is the part's surface)."""
        start, end = np.asarray(start, float), np.asarray(end, float)
        offset = np.array([0.0, 0.0, tool_error])
        on_part = self._part_contact(start + offset, end + offset, a, b)
        if on_part is not None:     # a solid may still stand before the part along the way
            end = start + on_part * (end - start)
        solid = self._solid_contact(start, end, a, b, offset)
        if solid is not None or on_part is None:
            return solid, False
        return end, True

    def _solid_contact(self, start, end, a: float, b: float, offset):
        """Sampling then bisection against the solids: resolution far below a micron, no
        per-sample Python loop."""
        length = float(np.linalg.norm(end - start))
        n = max(2, int(length / 0.05) + 2)
        t = np.linspace(0.0, 1.0, n)
        pts = start + t[:, None] * (end - start) + offset
        hit = self.solid_at(self.to_platter(pts, a, b))
        if not hit.any():
            return None
        k = int(np.argmax(hit))
        if k == 0:
            return start
        lo, hi = t[k - 1], t[k]
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            p = start + mid * (end - start) + offset
            if self.solid_at(self.to_platter(p[None], a, b))[0]:
                hi = mid
            else:
                lo = mid
        return start + lo * (end - start)

    def _part_contact(self, start, end, a: float, b: float) -> float | None:
        if self.part_mesh is None:
            return None
        ends = self.to_platter(np.array([start, end]), a, b)
        return self.part_mesh.first_hit(ends[0], ends[1])


def _rotations(axis, degrees: np.ndarray) -> np.ndarray:
    k = np.asarray(axis, float)
    k = k / np.linalg.norm(k)
    t = np.radians(degrees)[:, None, None]
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(t) * kx + (1 - np.cos(t)) * (kx @ kx)
