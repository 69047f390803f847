"""`c5x gcode`: a tool-path file (as `c5x slice --toolpath` wrote it, edited or not) into G-code,
with the same kinematics, collision check, closing verify and report as `c5x slice --gcode`."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from clients.commands.slice import add_placement_arguments, write_gcode

NAME = "gcode"
HELP = "turn a tool-path file (edited or not) into G-code for a machine"


def add_arguments(p) -> None:
    p.add_argument("toolpath", help="tool-path file (JSON, part frame, mm)")
    p.add_argument("--mesh", required=True,
                   help="the part's mesh (STL, OBJ, PLY, 3MF): the head is checked against it")
    p.add_argument("--machine", required=True, metavar="NAME|FILE",
                   help="a bundled machine (c5x machines lists them) or a machine config YAML")
    p.add_argument("--units", choices=["mm", "inch", "m"],
                   help="the unit the mesh is drawn in (default mm; the tool-path file is in mm)")
    p.add_argument("--gcode", required=True, help="write G-code here")
    p.add_argument("--tool", help="the machine's tool to print with (default: its conformal tool)")
    p.add_argument("--material", help="one of the machine's materials (default: the tool's)")
    p.add_argument("--allow-collision", action="store_true",
                   help="write the G-code even when the print head would hit the part or platter "
                        "(recorded in the G-code header and the report)")
    add_placement_arguments(p)


def read_toolpath(path: str):
    from slicing.toolpath import Toolpath
    try:
        return Toolpath.read(path)
    except OSError as exc:
        raise ValueError(f"{path}: cannot read ({exc.strerror})") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not JSON (line {exc.lineno} column {exc.colno}: {exc.msg})") from None
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ValueError(f"{path}: not a tool-path file ({type(exc).__name__}: {exc})") from None


def run(args) -> int:
    from c5xd.machine import bundled as machines

    args.machine = str(machines.resolve(args.machine, (Path.cwd(),), option="--machine"))
    tp = read_toolpath(args.toolpath)
    import numpy as np
    # verify checks the tip against the heights the file asks for; an edited file may vary them
    heights = np.concatenate([np.asarray(p.heights, float) for p in tp.paths]) if tp.paths else []
    if not len(heights):
        raise ValueError(f"{args.toolpath}: the tool-path has no points")
    g = write_gcode(args, tp, layer_height=float(np.median(heights)), verify=True)
    col = g["collision"]
    summary = {"paths": len(tp.paths), "points": tp.n_points, "time_s": round(g["time_s"], 1),
               "filament_mm": round(g["filament_mm"], 2),
               "worst_deviation_mm": g["subdivision"]["worst_deviation_mm"],
               "clamped_moves": g["feed"]["clamped_moves"], "warnings": g["warnings"],
               "collision": ({"allowed": True, "first": col["first"]} if col.get("allowed")
                             else None),
               "placement": g["placement"]["how"]}
    json.dump(summary, sys.stdout)
    sys.stdout.write("\n")
    return 0
