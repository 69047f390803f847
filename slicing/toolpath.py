"""The tool-path file (interfaces.md): part-frame bead centrelines with per-point attributes."""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path as FsPath

import numpy as np


@dataclass
class Path:
    kind: str                 # perimeter | infill | gapfill
    points: np.ndarray        # (N, 3) on the surface
    normals: np.ndarray       # (N, 3) outward unit normals
    widths: np.ndarray        # (N,)
    heights: np.ndarray
    speeds: np.ndarray
    layer: int | None = None  # of a skin of several layers: which, from 1 (the part's surface)
    offset: float = 0.0       # ... and how far its surface lies above the part's, mm

    def to_dict(self, decimals: int = 5) -> dict:
        out = {"kind": self.kind,
               "points": np.round(self.points, decimals).tolist(),
               "normals": np.round(self.normals, 7).tolist(),
               "widths": np.round(self.widths, decimals).tolist(),
               "heights": np.round(self.heights, decimals).tolist(),
               "speeds": np.round(self.speeds, 4).tolist()}
        if self.layer is not None:
            out["layer"], out["offset"] = int(self.layer), round(float(self.offset), 9)
        return out

    @classmethod
    def from_dict(cls, d: dict) -> "Path":
        return cls(d["kind"], *(np.asarray(d[k], dtype=np.float64)
                                for k in ("points", "normals", "widths", "heights", "speeds")),
                   layer=d.get("layer"), offset=float(d.get("offset", 0.0)))


@dataclass
class Toolpath:
    paths: list[Path]
    report: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"units": "mm", "frame": "part", "paths": [p.to_dict() for p in self.paths],
                "report": self.report}

    @classmethod
    def from_dict(cls, d: dict) -> "Toolpath":
        return cls([Path.from_dict(p) for p in d["paths"]], d.get("report", {}))

    def write(self, path) -> None:
        FsPath(path).write_text(json.dumps(self.to_dict(), separators=(",", ":")))

    @classmethod
    def read(cls, path) -> "Toolpath":
        return cls.from_dict(json.loads(FsPath(path).read_text()))

    @property
    def n_points(self) -> int:
        return sum(len(p.points) for p in self.paths)
