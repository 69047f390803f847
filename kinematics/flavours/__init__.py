"""G-code flavours: one module per firmware, chosen by name from the machine config.

A flavour module defines ``FLAVOUR``: a Flavour with the firmware's reading of F, how it shows
progress, and what it calls inverse-time mode. Adding a firmware is adding a file here.
"""
from __future__ import annotations

import importlib
import pkgutil
from dataclasses import dataclass

from kinematics.errors import MachineConfigError


@dataclass(frozen=True)
class Flavour:
    name: str
    title: str
    feed_model: str  # default when the machine config does not say
    inverse_time: bool  # firmware understands G93/G94
    comment_prefix: str = ";"

    def progress(self, percent: int, minutes_left: float) -> str:
        return f"M73 P{percent} R{max(0, round(minutes_left))}"


def flavour_names() -> list[str]:
    return sorted(i.name for i in pkgutil.iter_modules(__path__) if not i.name.startswith("_"))


def get_flavour(name: str) -> Flavour:
    if name not in flavour_names():
        raise MachineConfigError(f"unknown G-code flavour {name!r} (known: {', '.join(flavour_names())})")
    return importlib.import_module(f"{__name__}.{name}").FLAVOUR
