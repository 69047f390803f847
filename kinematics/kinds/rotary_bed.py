"""The rotary-bed 3+2 machine of the spec: X/Y/Z linear, a tilting cradle (A, about u_A through
c_A) carrying a rotating platter (B, about u_B through c_B).

    p_M(A, B) = c_A + R(u_A, A) · (c_B − c_A + R(u_B, B) · p)

Inverse kinematics puts the surface normal on machine +Z. Of the two solutions per point the
choice is: limits first, then continuity of B; B is unwrapped. Near the B axis (the pole of a
dome) B is free or nearly so and would spin: there the tool axis may lean up to
``motion.singularity_deg`` from the normal, B is held at the pole and eases back to its exact
value by ten times that tilt; beyond it every pose is exact. A B axis off perpendicular to the
A axis by a skew (a calibrated ``u_B``) cannot reach normals within the skew of itself exactly:
there the lean allowed is ``singularity_deg`` plus the skew, and no pose leans further.
"""
from __future__ import annotations

import numpy as np

from kinematics.errors import KinematicsError, MachineConfigError
from kinematics.kind import Kinematics
from kinematics.rotation import Z, cross, dot, rotate, rotate_cs, rowdot, signed_angle, signed_angle_cs, wrap


EASE_FROM, EASE_TO = 5.0, 10.0


class RotaryBed(Kinematics):
    axes = ("x", "y", "z", "a", "b")

    def __init__(self, config):
        super().__init__(config)
        if config.axes.tilt is None or config.axes.rotate is None:
            raise MachineConfigError("axes: a rotary_bed machine needs axes.tilt and axes.rotate")
        if config.geometry is None:
            raise MachineConfigError("geometry: a rotary_bed machine needs c_A, c_B (and u_A, u_B)")
        g = config.geometry
        self.c_A, self.u_A = np.array(g.c_A, float), np.array(g.u_A, float)
        self.c_B, self.u_B = np.array(g.c_B, float), np.array(g.u_B, float)
        self.tilt, self.rot = config.axes.tilt, config.axes.rotate
        # A B axis a little off perpendicular to the A axis (as built, as calibrated) cannot
        # bring normals within that skew of itself to the tool axis exactly: near the pole the
        # lean allowed is the configured one plus the skew, and no pose leans further.
        self.skew_deg = float(np.degrees(np.arcsin(min(1.0, abs(float(self.u_A @ self.u_B))))))
        self.lean_deg = config.motion.singularity_deg + self.skew_deg
        # what easing B may add to the lean: singularity_deg, not lean_deg (the skew is the
        # lean no pose can avoid within the skew of the pole, not room for B to lag elsewhere:
        # lagging into it leaned joined rings round the pole 0.100°, past verify's 0.1°)
        self.hold_deg = config.motion.singularity_deg
        self.sin_singular = np.sin(np.radians(self.hold_deg))
        self.arm = float(np.linalg.norm(self.c_B - self.c_A))
        # The usual build (tilt axis horizontal, B axis vertical) gets the second solution by
        # symmetry; ``mirror`` is then the horizontal part of c_B − c_A.
        self.mirror = None
        if abs(self.u_A[2]) < 1e-12 and np.allclose(self.u_B, Z, atol=1e-12, rtol=0):
            h = self.c_B - self.c_A
            self.mirror = np.array([h[0], h[1], 0.0])

    # -- forward ---------------------------------------------------------------------------
    def to_machine(self, p: np.ndarray, A, B) -> np.ndarray:
        """Points given in P -> machine frame at angles (A, B)."""
        return self.c_A + rotate(self.c_B - self.c_A + rotate(p, self.u_B, B), self.u_A, A)

    def place(self, p: np.ndarray, poses: np.ndarray) -> np.ndarray:
        """Points given in P -> machine frame, row by row under poses."""
        return self.to_machine(p, poses[:, 3], poses[:, 4])

    def unplace(self, x: np.ndarray, poses: np.ndarray) -> np.ndarray:
        """Machine-frame points -> P, row by row under poses."""
        inner = rotate(x - self.c_A, self.u_A, -poses[:, 3]) - (self.c_B - self.c_A)
        return rotate(inner, self.u_B, -poses[:, 4])

    def deviation_bound(self, P0, P1) -> np.ndarray:
        # tip(t) = R(t)ᵀ·(X(t) − c_A) − const with both rotations' rates below ω = |ΔA| + |ΔB|:
        # |tip''| ≤ ω²·(|X − c_A| + |c_B − c_A|) + 2ω·|ΔX|, and a curve strays from its chord
        # by at most max|tip''| / 8.
        d = P1 - P0
        w = np.radians(np.abs(d[:, 3]) + np.abs(d[:, 4]))
        dx = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2 + d[:, 2] ** 2)
        r0 = P0[:, :3] - self.c_A
        r = np.sqrt(r0[:, 0] ** 2 + r0[:, 1] ** 2 + r0[:, 2] ** 2) + dx + self.arm
        return (w * w * r + 2.0 * w * dx) / 8.0

    def tips(self, poses: np.ndarray) -> np.ndarray:
        return self.unplace(poses[:, :3], poses)

    def inverse_near(self, tips, normals, ref):
        """The exact solution whose B is nearest the neighbours' interpolation, or near the
        pole the interpolated B as far as the allowance lets it stray; (poses, out of limits)."""
        n = np.atleast_2d(normals)
        (_, B1), (_, B2), ok = self.solutions(n, tilts=False)
        d1, d2 = wrap(B1 - ref[:, 4]), wrap(B2 - ref[:, 4])
        B = ref[:, 4] + np.where(np.abs(d1) <= np.abs(d2), d1, d2)
        room = self._allowance(n)
        B = B + np.clip(ref[:, 4] - B, -room, room)
        poses = self._pose_for(np.atleast_2d(tips), n, B)
        return poses, self._bad(poses) | ~ok

    def forward(self, poses: np.ndarray):
        poses = np.atleast_2d(poses)
        A, B = poses[:, 3], poses[:, 4]
        tips = self.unplace(poses[:, :3], poses)
        axes = rotate(rotate(np.broadcast_to(Z, tips.shape), self.u_A, -A), self.u_B, -B)
        return tips, axes

    def swing_height(self, radius: float) -> float:
        # |p_M − c_A| ≤ |c_B − c_A| + |p| in every orientation
        return float(self.c_A[2] + np.linalg.norm(self.c_B - self.c_A) + radius)

    # -- inverse ---------------------------------------------------------------------------
    def solutions(self, normals: np.ndarray, tilts: bool = True):
        """Both exact (A, B) per normal: ((A1, B1), (A2, B2), reachable mask); A is None
        with tilts=False.

        R(u_B, B)·n must lie on the circle m·u_B = n·u_B and R(u_A, A)·m = +Z on m·u_A = z·u_A;
        the two circles on the unit sphere meet in m = α u_A + β u_B ± γ (u_A × u_B)."""
        n = np.atleast_2d(normals)
        uA, uB = self.u_A, self.u_B
        if self.mirror is not None and not tilts:
            # horizontal tilt axis, vertical B: R(u_B, B)·n must point along w = u_A × Z
            w = np.cross(uA, uB)
            B1 = np.degrees(np.arctan2(n[:, 0] * w[1] - n[:, 1] * w[0], n[:, 0] * w[0] + n[:, 1] * w[1]))
            return (None, B1), (None, B1 + 180.0), np.ones(len(n), bool)
        c = uA @ uB
        a0, b0 = Z @ uA, dot(n, uB)
        alpha = (a0 - c * b0) / (1 - c * c)
        beta = (b0 - c * a0) / (1 - c * c)
        # γ² = (1 − |α u_A + β u_B|²) / (1 − c²), with 1 − b0² written as |n × u_B|²: near the
        # pole 1 − b0² cancels to nothing, while the cross product keeps every digit.
        nxu = cross(uB, n)
        s2 = rowdot(nxu, nxu)
        rad = (s2 - c * c - a0 * a0 + 2 * c * a0 * b0) / (1 - c * c) ** 2
        reachable = rad > -1e-12
        gamma = np.sqrt(np.clip(rad, 0.0, None))
        w = np.cross(uA, uB)
        base = alpha[:, None] * uA + beta[:, None] * uB
        sols = []
        for s in (1.0, -1.0):
            m = base + (s * gamma)[:, None] * w
            A = signed_angle(m, np.broadcast_to(Z, m.shape), uA) if tilts else None
            sols.append((A, signed_angle(n, m, uB)))
        return sols[0], sols[1], reachable

    def _pose_for(self, tips, n, B) -> np.ndarray:
        """Poses with the given B and the tilt that brings R(u_B, B)·n closest to +Z (exact
        when B is a solution), sharing the cosines and sines of both rotations."""
        t = np.radians(B)
        cB, sB = np.cos(t), np.sin(t)
        A, cA, sA = signed_angle_cs(rotate_cs(n, self.u_B, cB, sB), np.broadcast_to(Z, n.shape), self.u_A)
        inner = self.c_B - self.c_A + rotate_cs(tips, self.u_B, cB, sB)
        return np.column_stack([self.c_A + rotate_cs(inner, self.u_A, cA, sA), A, B])

    def inverse(self, tips, normals, path_starts=None, prev=None, where=None):
        """Poses (N, 5) for tool tips and unit normals in P.

        path_starts: indices where a new continuous path begins (travel in between, where the
        solution may change); prev: the pose before the first point; where(i): a name for point
        i in error messages."""
        tips, n = np.atleast_2d(tips).astype(float), np.atleast_2d(normals).astype(float)
        N = len(n)
        where = where or (lambda i: f"point {i}")
        starts = np.array([0] if path_starts is None else path_starts, int)
        (_, B1), (_, B2), ok = self.solutions(n, tilts=False)
        floor = np.zeros(N)   # the lean no pose avoids: the nearest approach, where none is exact
        if not ok.all():
            # where the circles miss each other (a skewed B axis, within its skew of the pole)
            # both solutions are the nearest approach: fine if it leans no more than allowed
            near = self._lean(self._pose_for(tips[~ok], n[~ok], B1[~ok]), n[~ok])
            far = near > self.lean_deg + 1e-9
            floor[~ok] = near
            if far.any():
                i = int(np.flatnonzero(~ok)[np.argmax(far)])
                raise KinematicsError(f"{where(i)}: normal {np.round(n[i], 4).tolist()} cannot be "
                                      "brought to the tool axis by these rotary axes")
        # Near the B axis the tool axis may lean up to singularity_deg from the normal: B
        # then lags its ideal value by up to ``allowed`` instead of spinning (held outright
        # at the pole itself). B modulo 180 is the same for both solutions, so this is done
        # once, and the continuous choice of B is a cumsum.
        allowed = self._allowance(n)
        soft = allowed > 0
        beta = B1 % 180.0
        if soft.any():
            beta = self._ease(beta, allowed, soft, None if prev is None else prev[4] % 180.0)
        U = beta[0] + np.concatenate([[0.0], np.cumsum(wrap(np.diff(beta), 90.0))])
        if prev is not None:
            U += 180.0 * np.round((prev[4] - U[0]) / 180.0)
        free = soft  # no snapping to the exact solution where B was eased

        branches = []
        for b in (0.0, 180.0):
            if b and self.mirror is not None:
                poses = self._mirrored(branches[0][0])
            else:
                T = U + b
                d1, d2 = wrap(B1 - T), wrap(B2 - T)
                exact = T + np.where(np.abs(d1) <= np.abs(d2), d1, d2)
                poses = self._pose_for(tips, n, np.where(free, T, exact))
                # the eased B assumes perpendicular axes; where a skewed machine would lean
                # further than allowed with it, the nearest exact solution instead
                over = free & (self._lean(poses, n) > np.maximum(self.hold_deg, floor) + 1e-9)
                if over.any():
                    poses[over] = self._pose_for(tips[over], n[over], exact[over])
            branches.append((poses, self._bad(poses)))
        return self._choose(branches, starts, N, prev, where)

    def _mirrored(self, poses):
        """The other solution, (−A, B + 180°), for a horizontal tilt axis and a vertical B
        axis: with D the half turn about machine Z, R(u_A, −A)·R(Z, B + 180°) = D·R(u_A, A)·R(Z, B),
        so the tip is mirrored through the tilt axis, less the cradle's horizontal offset h
        (c_B − c_A off vertical) turned by A."""
        out = poses.copy()
        rel = poses[:, :3] - self.c_A
        if self.mirror.any():
            rel = rel - 2.0 * rotate(np.broadcast_to(self.mirror, rel.shape), self.u_A, poses[:, 3])
        out[:, 0], out[:, 1] = self.c_A[0] - rel[:, 0], self.c_A[1] - rel[:, 1]
        out[:, 2] = self.c_A[2] + rel[:, 2]
        out[:, 3], out[:, 4] = -poses[:, 3], poses[:, 4] + 180.0
        return out

    def _lean(self, poses, n) -> np.ndarray:
        """Degrees between the tool axis at each pose and its normal."""
        _, axes = self.forward(poses)
        return np.degrees(np.arccos(np.clip(rowdot(axes, n), -1.0, 1.0)))

    def _allowance(self, n):
        """How far B may stray from its exact value at each normal, degrees. The lean allowed
        is singularity_deg; the allowance tapers to nothing between EASE_FROM and EASE_TO
        times that tilt, so B joins its exact value continuously and beyond it poses are exact."""
        sin_tilt = np.linalg.norm(cross(self.u_B, n), axis=1)
        tilt = np.degrees(np.arcsin(np.clip(sin_tilt, 0.0, 1.0)))
        eps = self.lean_deg
        with np.errstate(divide="ignore", invalid="ignore"):
            allowed = np.degrees(np.arcsin(np.clip(self.sin_singular / sin_tilt, 0.0, 1.0)))
            taper = np.clip((EASE_TO * eps - tilt) / ((EASE_TO - EASE_FROM) * eps), 0.0, 1.0)
        return np.where(sin_tilt > 0, allowed * taper, 90.0)

    @staticmethod
    def _ease(beta, allowed, soft, prev_beta):
        """B (mod 180) that moves only as far as the allowed lean forces it, at soft points."""
        out = beta.copy()
        idx = np.flatnonzero(soft)
        hard = np.flatnonzero(~soft)
        # the value each run of soft points starts from: the point before it, else the B
        # before the job, else the first exact B after the run
        run_start = np.r_[True, np.diff(idx) > 1]
        seed = np.where(idx > 0, beta[np.maximum(idx - 1, 0)], np.nan)
        if len(idx) and idx[0] == 0:
            after = hard[0] if len(hard) else 0
            seed[0] = prev_beta if prev_beta is not None else beta[after]
        b_list, a_list = beta[idx].tolist(), allowed[idx].tolist()
        starts, seeds = run_start.tolist(), seed.tolist()
        res = [0.0] * len(idx)
        b = 0.0
        for k in range(len(idx)):
            if starts[k]:
                b = seeds[k]
            d = (b_list[k] - b + 90.0) % 180.0 - 90.0
            room = a_list[k]
            if d > room:
                b += d - room
            elif d < -room:
                b += d + room
            res[k] = b
        out[idx] = res
        return out

    def _bad(self, poses):
        """Per pose: out of linear travel or tilt range (B range is met by 360° shifts)."""
        lin = poses[:, :3]
        bad = ((lin < self.lin_min - 1e-9) | (lin > self.lin_max + 1e-9)).any(axis=1)
        a = poses[:, 3] * self.tilt.sign
        if self.tilt.min is not None:
            bad |= a < self.tilt.min - 1e-9
        if self.tilt.max is not None:
            bad |= a > self.tilt.max + 1e-9
        return bad

    def _choose(self, branches, starts, N, prev, where):
        ends = np.append(starts[1:], N)
        out = np.empty((N, 5))
        (P0, bad0), (P1, bad1) = branches
        last_b = None if prev is None else prev[4]
        for s, e in zip(starts, ends):
            if s == e:
                continue
            ok0, ok1 = not bad0[s:e].any(), not bad1[s:e].any()
            if ok0 and ok1:
                pick = 0 if last_b is None or abs(P0[s, 4] - last_b) <= abs(P1[s, 4] - last_b) + 1e-9 else 1
            elif ok0 or ok1:
                pick = 0 if ok0 else 1
            else:
                both = bad0[s:e] & bad1[s:e]
                if both.any():
                    i = s + int(np.argmax(both))
                    _, why = self.check_limits(P0[i:i + 1])
                    _, why1 = self.check_limits(P1[i:i + 1])
                    raise KinematicsError(f"{where(i)}: unreachable, both solutions leave the limits "
                                          f"({why}; or {why1})", point=i)
                i0, i1 = s + int(np.argmax(bad0[s:e])), s + int(np.argmax(bad1[s:e]))
                raise KinematicsError(
                    f"{where(max(i0, i1))}: no continuous solution along the path: one solution "
                    f"leaves the limits at {where(i0)}, the other at {where(i1)}; split the path "
                    "or widen the tilt range", point=max(i0, i1))
            seg = (P0 if pick == 0 else P1)[s:e].copy()
            seg[:, 4] += 360.0 * self._turns(seg[:, 4], last_b, where(s))
            out[s:e] = seg
            last_b = seg[-1, 4]
        return out

    def _turns(self, B, last_b, name):
        """Whole turns to add to a path's B: nearest to the previous B, inside the B range."""
        k = 0.0 if last_b is None else np.round((last_b - B[0]) / 360.0)
        r = self.rot
        if r.wrap or (r.min is None and r.max is None):
            return k
        lo = -np.inf if r.min is None else r.min
        hi = np.inf if r.max is None else r.max
        if r.sign < 0:
            lo, hi = -hi, -lo
        k_lo = np.ceil((lo - B.min()) / 360.0 - 1e-12)
        k_hi = np.floor((hi - B.max()) / 360.0 + 1e-12)
        if k_lo > k_hi:
            raise KinematicsError(f"{name}: the path turns B through {B.max() - B.min():.1f}°, more "
                                  f"than the B range [{r.min}, {r.max}] allows")
        return float(np.clip(k, k_lo, k_hi))


def load_kinematics(config):
    return RotaryBed(config)
