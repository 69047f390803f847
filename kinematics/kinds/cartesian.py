"""A plain 3-axis machine: the tool axis is always machine +Z, so it reaches only normals
that already point up. The null object of the kinematics interface and a good test double."""
from __future__ import annotations

import numpy as np

from kinematics.errors import KinematicsError
from kinematics.kind import Kinematics
from kinematics.rotation import Z

# A 3-axis machine cannot tilt at all; anything beyond rounding is a real tilt.
MAX_TILT = 1e-9


class Cartesian(Kinematics):
    axes = ("x", "y", "z")

    def inverse(self, tips, normals, path_starts=None, prev=None, where=None):
        n = np.atleast_2d(normals)
        tilted = np.linalg.norm(n - Z, axis=1) > MAX_TILT
        if tilted.any():
            i = int(np.argmax(tilted))
            name = where(i) if where else f"point {i}"
            raise KinematicsError(f"{name}: normal {np.round(n[i], 4).tolist()} is not +Z and a "
                                  "cartesian machine cannot tilt the tool", point=i)
        return np.atleast_2d(tips) + self.platter_origin()

    def place(self, p, poses):
        return p + self.platter_origin()

    def unplace(self, x, poses):
        return x - self.platter_origin()

    def forward(self, poses):
        tips = np.atleast_2d(poses)[:, :3] - self.platter_origin()
        return tips, np.broadcast_to(Z, tips.shape).copy()


def load_kinematics(config):
    return Cartesian(config)
