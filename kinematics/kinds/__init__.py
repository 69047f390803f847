"""Machine kinds: one module per kind, chosen by the config's ``kind`` (Klipper-style).

A kind module defines ``load_kinematics(config) -> Kinematics`` (see ``kinematics.kind``);
adding a machine kind is adding a file here.
"""
from __future__ import annotations

import importlib
import pkgutil


def kind_names() -> list[str]:
    return sorted(i.name for i in pkgutil.iter_modules(__path__) if not i.name.startswith("_"))


def load_kind(config):
    return importlib.import_module(f"{__name__}.{config.kind}").load_kinematics(config)
