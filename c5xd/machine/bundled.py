"""The bundled machine configs, and turning a ``machine:`` value into a file.

The repository keeps them in ``config/`` at its top level; an installed c5xd carries the same
folder as the package ``c5xd.bundled`` (``pyproject.toml`` maps it), read through
``importlib.resources``. A machine is named either by a path to a YAML file or by the name of a
bundled config (``e3d-toolchanger``, with or without ``.yaml``); a file of that name where it is
looked for comes first, so a user's own copy wins.
"""
from __future__ import annotations

import importlib.resources
from dataclasses import dataclass
from pathlib import Path

import yaml

DEFAULT = "e3d-toolchanger"
_CHECKOUT = Path(__file__).resolve().parents[2]
_SUFFIXES = (".yaml", ".yml")


@dataclass(frozen=True)
class Bundled:
    name: str     # what ``machine:`` and ``--machine`` take
    title: str    # the config's own ``name:``
    path: Path


def bundled_dir() -> Path:
    """The folder of bundled configs: ``config/`` of the checkout this code runs from, else the
    installed package data. pip installs packages as plain folders, so it is a real path (the
    configs name their URDF and base config by relative path)."""
    if (_CHECKOUT / "pyproject.toml").is_file() and (_CHECKOUT / "config").is_dir():
        return _CHECKOUT / "config"
    return Path(str(importlib.resources.files("c5xd.bundled")))


def bundled() -> list[Bundled]:
    """Every bundled machine config (a YAML file with a ``name:``; the example daemon config
    ``c5xd.yaml`` has none), by name."""
    out = []
    for path in sorted(bundled_dir().iterdir(), key=lambda p: p.stem):
        if path.suffix in _SUFFIXES:
            raw = yaml.safe_load(path.read_text()) or {}
            if isinstance(raw, dict) and isinstance(raw.get("name"), str):
                out.append(Bundled(path.stem, raw["name"], path))
    return out


def resolve(value: str, bases: tuple[Path, ...] = (), option: str = "machine") -> Path:
    """The machine config file ``value`` names: a path (absolute, or relative to one of
    ``bases``, tried in order), else a bundled config's name. ValueError naming ``option``."""
    path = Path(value).expanduser()
    if path.is_absolute():
        if path.is_file():
            return path
    else:
        for base in bases:
            if (base / path).is_file():
                return base / path
    # a bare name, or config/NAME.yaml as the repository's docs and older configs write it
    if not path.is_absolute() and str(path.parent) in (".", "config"):
        stem = path.name[:-len(path.suffix)] if path.suffix in _SUFFIXES else path.name
        for entry in bundled():
            if entry.name == stem:
                return entry.path
    where = f" in {', '.join(str(b) for b in bases)}" if bases and not path.is_absolute() else ""
    raise ValueError(f"option '{option}': {value!r} is neither a machine config file{where} "
                     f"nor a bundled machine ({', '.join(b.name for b in bundled())}; "
                     "`c5x machines` lists them)")
