"""`c5x verify`: replay G-code through forward kinematics against the part's surface."""
from __future__ import annotations

import json
import sys
from pathlib import Path

NAME = "verify"
HELP = ("replay G-code through forward kinematics; JSON figures on stdout, exit 1 when a "
        "tolerance is broken")


def add_arguments(p) -> None:
    p.add_argument("mesh", help="the part's mesh (STL, OBJ, PLY, 3MF), part frame, mm")
    p.add_argument("--machine", required=True, metavar="NAME|FILE",
                   help="a bundled machine (c5x machines lists them) or a machine config YAML")
    p.add_argument("--gcode", required=True, help="the G-code file to replay")
    p.add_argument("--layer-height", type=float,
                   help="expected tip height above the surface, mm (default: the file's header, else 0.2)")
    p.add_argument("--toolpath", help="tool-path file (JSON): check widths, speeds and normals against it")


def _load_mesh(path: str):
    import trimesh
    try:
        mesh = trimesh.load(path, force="mesh")
    except (ValueError, KeyError, IndexError) as exc:
        raise ValueError(f"{path}: not a readable mesh ({exc})") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"{path}: no triangles in the mesh")
    return mesh


def run(args) -> int:
    from c5xd.machine import bundled as machines
    from kinematics import load_machine
    from kinematics.verify import verify_gcode

    if args.layer_height is not None and not args.layer_height > 0:
        raise ValueError(f"--layer-height must be positive, got {args.layer_height}")
    machine = load_machine(str(machines.resolve(args.machine, (Path.cwd(),), option="--machine")))
    mesh = _load_mesh(args.mesh)
    with open(args.gcode) as f:
        text = f.read()
    toolpath = None
    if args.toolpath:
        with open(args.toolpath) as f:
            try:
                toolpath = json.load(f)
            except json.JSONDecodeError as exc:
                raise ValueError(f"{args.toolpath}: not JSON ({exc})") from None
    result = verify_gcode(mesh, machine, text, layer_height=args.layer_height, toolpath=toolpath)
    json.dump(result, sys.stdout, indent=1)
    sys.stdout.write("\n")
    return 0 if result["ok"] else 1
