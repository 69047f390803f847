"""The two errors kinematics raises; both are ValueErrors so the CLI prints them as one line."""
from __future__ import annotations


class MachineConfigError(ValueError):
    """A machine configuration is missing an option or holds a nonsensical value.

    The message names the file (when known) and the option, e.g.
    ``e3d.yaml: axes.tilt: min (90) must be below max (-90)``.
    """


class KinematicsError(ValueError):
    """A tool-path cannot be turned into machine moves (unreachable pose, limits, collision).

    The message names the path and point index in the tool-path file.
    """

    def __init__(self, message: str, *, path: int | None = None, point: int | None = None):
        super().__init__(message)
        self.path = path
        self.point = point
