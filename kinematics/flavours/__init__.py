"""G-code flavours: one module per firmware, chosen by name from the machine config.

A flavour module defines ``FLAVOUR``: a Flavour with the firmware's reading of F, how it shows
progress, what it calls inverse-time mode, what it must be told before it moves the extra
axes, and its motion planner's rules (``motion``: how long a move takes there). Adding a firmware is adding a file here.
"""
from __future__ import annotations

import importlib
import pkgutil
from dataclasses import dataclass

from kinematics.errors import MachineConfigError
from kinematics.motion import Rules


@dataclass(frozen=True)
class Flavour:
    name: str
    title: str
    feed_model: str  # default when the machine config does not say
    inverse_time: bool  # firmware understands G93/G94
    comment_prefix: str = ";"
    # moves the firmware plans ahead beyond the lines it has yet to answer (Marlin's
    # BLOCK_BUFFER_SIZE): the streamer's motion clock takes it as an upper bound
    # (c5xd/link/motion.py), so too many only weakens a correction, too few would not be safe
    planner_moves: int = 16
    # the firmware bounds its own queue by time (Klipper: buffer_time_high, 2 s), so the host
    # adds no motion clock of its own
    bounds_queue_time: bool = False
    # how its motion planner times moves (kinematics/motion.py): what the estimates follow
    motion: Rules = Rules()

    @property
    def rotation_only_stops(self) -> bool:
        """An extrusion move with no X/Y/Z motion starts and stops at zero speed
        (kinematics/rotation_only.py): its planner's rule, said once there."""
        return self.motion.stops_without_xyz

    def progress(self, percent: int, minutes_left: float) -> str:
        return f"M73 P{percent} R{max(0, round(minutes_left))}"

    def register_axes(self, axes) -> list[str]:
        """Lines that make the rotary axes G-code axes, run after homing (none: the firmware's
        config already has them)."""
        return []

    def release_axes(self, axes) -> list[str]:
        """Lines that hand the rotary axes back at the end of a job or a cancel."""
        return []

    def axis_fields(self, axes) -> dict[str, str]:
        """The start/end templates' {register_axes} and {release_axes}."""
        return {"register_axes": "\n".join(self.register_axes(axes)),
                "release_axes": "\n".join(self.release_axes(axes))}


def flavour_names() -> list[str]:
    return sorted(i.name for i in pkgutil.iter_modules(__path__) if not i.name.startswith("_"))


def get_flavour(name: str) -> Flavour:
    if name not in flavour_names():
        raise MachineConfigError(f"unknown G-code flavour {name!r} (known: {', '.join(flavour_names())})")
    return importlib.import_module(f"{__name__}.{name}").FLAVOUR
