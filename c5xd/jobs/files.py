"""A job's files on disk: fixed names in the job's folder, so nothing a client sends becomes a path."""
from __future__ import annotations

from pathlib import Path

MESH_TYPES = ("stl", "obj", "ply", "3mf", "off", "glb", "gltf")
FILES = {"boundary": "boundary.json", "gcode": "job.gcode", "toolpath": "toolpath.json",
         "report": "report.json", "base": "base.gcode",
         # a registered job's: the G-code sliced on the mesh before the part was probed, and
         # the registration (c5xd/probing/registrations.py)
         "nominal": "nominal.gcode", "registration": "registration.json"}


def mesh_file(job_dir: Path) -> Path | None:
    found = sorted(job_dir.glob("mesh.*"))
    return found[0] if found else None
