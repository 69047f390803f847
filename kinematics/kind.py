"""What every machine kind provides, and the pieces they share.

A kind is a module ``kinematics/<kind>.py`` with ``load_kinematics(config) -> Kinematics``.
Poses are (N, k) arrays, one column per axis in ``axes`` order: linear axes in mm, rotary axes
in degrees, right-hand rule about the configured direction, unwrapped. The G-code value of a
column is ``to_firmware`` of it (per-axis sign, optional modulo 360).

The interface (duck-typed, like Klipper's kinematics):
    inverse(tips, normals, path_starts, prev=None) -> poses        tool tip + surface normal in P
    forward(poses) -> (tips, tool_axes)                            back into P
    check_limits(poses) -> index of the first pose out of limits, or None (with a reason)
"""
from __future__ import annotations

import numpy as np

from kinematics.config import MachineConfig
from kinematics.rotation import rowdot


class Kinematics:
    axes: tuple[str, ...] = ("x", "y", "z")

    def __init__(self, config: MachineConfig):
        self.config = config
        ax = config.axes
        self.linear = [ax.x, ax.y, ax.z]
        self.lin_min = np.array([a.min for a in self.linear])
        self.lin_max = np.array([a.max for a in self.linear])
        # per-column facts the planner and writer need
        self._axis_configs = [getattr(ax, {"a": "tilt", "b": "rotate"}.get(n, n)) for n in self.axes]
        self.letters = tuple(a.letter.upper() for a in self._axis_configs)
        self.rotary = np.array([n in ("a", "b") for n in self.axes])
        self.max_speeds = np.array([a.max_speed for a in self._axis_configs], float)  # mm/s, deg/s

    def axis_configs(self):
        return self._axis_configs

    def to_firmware(self, poses: np.ndarray) -> np.ndarray:
        out = np.array(poses, float, copy=True)
        for j, a in enumerate(self.axis_configs()):
            if self.rotary[j]:
                out[:, j] *= a.sign
                if a.wrap:
                    out[:, j] %= 360.0
        return out

    def from_firmware(self, values: np.ndarray) -> np.ndarray:
        """G-code values -> model poses; a wrapping axis is unwrapped the short way, as the
        firmware moves it."""
        out = np.array(values, float, copy=True)
        for j, a in enumerate(self.axis_configs()):
            if self.rotary[j]:
                if a.wrap and len(out) > 1:
                    d = (np.diff(out[:, j]) + 180.0) % 360.0 - 180.0
                    out[1:, j] = out[0, j] + np.cumsum(d)
                out[:, j] *= a.sign
        return out

    def check_limits(self, poses: np.ndarray):
        """(first index out of limits, reason) or (None, '')."""
        lin = poses[:, :3]
        bad = (lin < self.lin_min - 1e-9) | (lin > self.lin_max + 1e-9)
        fw = self.to_firmware(poses)
        reasons = []
        for j, a in enumerate(self.axis_configs()):
            if self.rotary[j]:
                lo = -np.inf if a.min is None else a.min
                hi = np.inf if a.max is None else a.max
                bad_j = (fw[:, j] < lo - 1e-9) | (fw[:, j] > hi + 1e-9)
                bad = np.column_stack([bad, bad_j])
        rows = bad.any(axis=1)
        if not rows.any():
            return None, ""
        i = int(np.argmax(rows))
        for j in np.flatnonzero(bad[i]):
            a = self.axis_configs()[j]
            lo = "-inf" if a.min is None else f"{a.min:g}"
            hi = "inf" if a.max is None else f"{a.max:g}"
            reasons.append(f"{a.letter} {fw[i, j]:.3f} outside [{lo}, {hi}]")
        return i, ", ".join(reasons)

    def platter_origin(self) -> np.ndarray:
        g = self.config.geometry
        return np.array(g.c_B if g is not None else (0.0, 0.0, 0.0), float)

    # -- between poses: the machine interpolates every axis linearly ----------------------
    def deviation(self, P0, P1, q0, q1, ts=(0.25, 0.5, 0.75)) -> np.ndarray:
        """Worst distance, over the interpolation parameters ts, of the tool tip (in P) from
        the straight segment q0 -> q1 while the axes move linearly from P0 to P1."""
        worst = np.zeros(len(P0))
        d = q1 - q0
        dd = np.maximum(rowdot(d, d), 1e-300)
        for t in ts:
            tip = self.tips(P0 + t * (P1 - P0))
            u = np.clip(rowdot(tip - q0, d) / dd, 0.0, 1.0)
            worst = np.maximum(worst, np.linalg.norm(tip - q0 - u[:, None] * d, axis=1))
        return worst

    def deviation_bound(self, P0, P1) -> np.ndarray:
        """An upper bound of deviation() from the axis changes alone, without trigonometry
        (a machine that does not rotate follows its segments exactly)."""
        return np.zeros(len(P0))

    def mid_deviation(self, P0, P1, q0, q1, limit: float, exact_worst: bool = False) -> np.ndarray:
        """deviation() at mid-segment where the bound says it may exceed ``limit``, and the
        bound elsewhere; with exact_worst also measured wherever the bound exceeds the worst
        measured value, so the maximum is the true worst."""
        out = self.deviation_bound(P0, P1)

        def measure(i):
            t = (np.take(a, i, axis=0) for a in (P0, P1, q0, q1))
            out[i] = self.deviation(*t, ts=(0.5,))
        todo = np.flatnonzero(out > limit)
        if len(todo):
            measure(todo)
        if exact_worst:
            worst = out[todo].max() if len(todo) else 0.0
            more = np.setdiff1d(np.flatnonzero(out > worst), todo)
            if len(more):
                measure(more)
        return out

    def tips(self, poses: np.ndarray) -> np.ndarray:
        """Only the tool tips of forward(poses), in P."""
        return self.forward(poses)[0]

    def inverse_near(self, tips, normals, ref):
        """Poses for points inserted between poses already solved; ``ref`` holds the linear
        interpolation of their neighbours, which picks the solution; (poses, out of limits)."""
        poses = self.inverse(tips, normals)
        return poses, np.zeros(len(poses), bool)

    def swing_height(self, radius: float) -> float:
        """Lowest tip Z (machine frame) above anything within ``radius`` of the platter centre
        in every orientation; a machine that does not rotate only needs to clear the part."""
        return float(self.platter_origin()[2] + radius)
