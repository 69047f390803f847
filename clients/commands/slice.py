"""`c5x slice`: slice a surface region into a conformal tool-path (and G-code, with kinematics)."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

NAME = "slice"
HELP = "slice a bounded surface region into a conformal layer"


def add_arguments(p) -> None:
    p.add_argument("mesh", help="the part's mesh (STL, OBJ, PLY, 3MF), mm")
    p.add_argument("--boundary", required=True, help="boundary file (JSON: outer loop, then holes)")
    p.add_argument("--machine", metavar="NAME|FILE",
                   help="a bundled machine (c5x machines lists them) or a machine config YAML; needed for --gcode")
    add_slicing_options(p)
    p.add_argument("--toolpath", help="write the tool-path file (JSON) here")
    p.add_argument("--gcode", help="write G-code here (needs --machine)")
    p.add_argument("--allow-collision", action="store_true",
                   help="write the G-code even when the print head would hit the part or platter")


def add_slicing_options(p) -> None:
    """The slicing options, shared by `c5x slice` and `c5x submit`."""
    p.add_argument("--pattern", choices=["contour", "zigzag"])
    p.add_argument("--angle", type=float, help="zig-zag direction, degrees")
    p.add_argument("--perimeters", type=int, help="zig-zag: perimeter loops before the scan-lines")
    p.add_argument("--width", type=float, help="bead width w, mm (default 0.5)")
    p.add_argument("--layer-height", type=float, help="layer height, mm (default 0.2)")
    p.add_argument("--speed", type=float, help="tip speed, mm/s (default 20)")
    p.add_argument("--strategy",
                   help="geodesic (default: plans on the surface) or projection (the thesis's method)")
    p.add_argument("--split-angle", type=float,
                   help="projection: split a region whose normals spread further than this into sub-regions "
                        "with their own directions, degrees (default 55; 0: never)")
    p.add_argument("--no-compensation", action="store_true", help="turn off width compensation")
    p.add_argument("--max-segment", type=float, help="longest tool-path segment, mm (default 0.2)")
    p.add_argument("--units", choices=["mm", "inch", "m"], help="the unit the mesh and boundary are drawn in (default mm)")
    p.add_argument("--layers", type=int, help="conformal layers, each on the one below (default 1)")
    p.add_argument("--layer-inset", type=float, help="each layer's boundary this far inside the one below's, mm")
    p.add_argument("--folds", choices=["refuse", "trim"],
                   help="where the layers' offset surfaces fold: refuse (default) or trim each layer away from it")
    p.add_argument("--angles", type=_numbers, metavar="A,B,...",
                   help="zig-zag angle per layer, in turn (0,90: crossing layers)")
    p.add_argument("--patterns", type=_words, metavar="P,Q,...", help="pattern per layer, in turn (contour,zigzag)")
    p.add_argument("--seam", choices=["nearest", "aligned", "concave"],
                   help="where a joined contour starts (default nearest)")
    p.add_argument("--no-join", action="store_true", help="print contour rings as separate paths")
    p.add_argument("--tool", help="the machine's tool to print with (default: its conformal tool)")
    p.add_argument("--material", help="one of the machine's materials (default: the tool's)")
    add_placement_arguments(p)


def add_placement_arguments(p) -> None:
    p.add_argument("--placement", metavar="auto|machine|identity|base|FILE.json",
                   help="the part on the platter: auto (on its lowest flat face, centred on the "
                        "B axis), machine (the mesh is in the machine's bed coordinates), identity "
                        "(drawn in the platter frame; the default), base (onto --base's print), "
                        "or a JSON file holding a 4x4 part-to-platter matrix")
    p.add_argument("--base", metavar="BASE.gcode",
                   help="the base part's planar G-code: the placement is checked against what it "
                        "printed (refused over 1 mm off); with it the placement defaults to base")


def _numbers(text: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers separated by commas, got {text!r}") from None


def _words(text: str) -> list[str]:
    return [x.strip() for x in text.split(",")]


def settings_from_args(args) -> dict:
    keys = ("pattern", "angle", "perimeters", "width", "layer_height", "speed", "strategy", "max_segment", "split_angle",
            "units", "layers", "layer_inset", "folds", "angles", "patterns", "seam", "tool", "material")
    out = {k: getattr(args, k) for k in keys if getattr(args, k, None) is not None}
    if args.no_compensation:
        out["compensation"] = False
    if getattr(args, "no_join", False):
        out["join_contours"] = False
    return out


def run(args) -> int:
    from slicing import SliceSettings, slice_files

    if args.gcode and not args.machine:
        raise ValueError("--gcode needs --machine (a bundled machine or a machine config YAML)")
    if args.machine:  # said now, not after slicing
        from c5xd.machine import bundled as machines   # (and YAML) only for a run that has a machine
        args.machine = str(machines.resolve(args.machine, (Path.cwd(),), option="--machine"))
    settings = SliceSettings.parse(settings_from_args(args))
    if args.machine:
        from kinematics import load_machine
        load_machine(args.machine).with_job(settings.tool, settings.material)
    tp = slice_files(args.mesh, args.boundary, settings)
    if args.toolpath:
        tp.write(args.toolpath)
    gcode_report = write_gcode(args, tp, settings.layer_height, verify=True) if args.gcode else None
    r = tp.report
    summary = {k: r[k] for k in ("strategy", "pattern", "paths", "points", "coverage", "double_coverage")}
    summary["spacing_median_mm"] = r["spacing_mm"].get("median")
    summary["width_range_mm"] = [r["widths_mm"].get("min"), r["widths_mm"].get("max")]
    if gcode_report:
        g = gcode_report
        summary["gcode"] = {"time_s": round(g["time_s"], 1), "filament_mm": round(g["filament_mm"], 2),
                            "worst_deviation_mm": g["subdivision"]["worst_deviation_mm"],
                            "clamped_moves": g["feed"]["clamped_moves"], "warnings": g["warnings"],
                            "collision_allowed": g["collision"].get("first") if g["collision"].get("allowed") else None,
                            "placement": g["placement"]["how"]}
    json.dump(summary, sys.stdout)
    sys.stdout.write("\n")
    return 0


def placement_from_args(args, mesh, machine):
    """--placement and --base -> (4x4, report facts); bad files are one-line errors."""
    from kinematics.placement import base_extents, resolve_placement

    how = getattr(args, "placement", None)
    base = getattr(args, "base", None)
    if how not in (None, "auto", "machine", "identity", "base"):
        try:
            how = json.loads(Path(how).read_text())
        except OSError as exc:
            raise ValueError(f"--placement {args.placement}: not auto, machine, identity or base, "
                             f"and not a file that can be read ({exc.strerror})") from None
        except ValueError:
            raise ValueError(f"--placement {args.placement}: not JSON (a 4x4 matrix, or one of "
                             "auto, machine, identity, base)") from None
        if isinstance(how, dict):
            how = how.get("placement", how)
    text = None
    if base:
        try:
            text = Path(base).read_text(encoding="utf-8", errors="replace")
        except OSError as exc:
            raise ValueError(f"--base {base}: cannot read it ({exc.strerror})") from None
        how = "base" if how is None else how
    return resolve_placement(how, mesh.vertices, mesh.faces, machine,
                             base=base_extents(text, machine) if text is not None else None)


def write_gcode(args, tp, layer_height: float | None = None, verify: bool = False) -> dict:
    from kinematics import load_machine
    from kinematics.gcode import toolpath_to_gcode
    from slicing import load_mesh

    from kinematics.verify import require_verified

    machine = load_machine(args.machine).with_job(getattr(args, "tool", None), getattr(args, "material", None))
    mesh = load_mesh(args.mesh, units=getattr(args, "units", None) or "mm")
    toolpath = tp.to_dict()
    placement, placed = placement_from_args(args, mesh, machine)
    result = toolpath_to_gcode(toolpath, machine, job_name=args.mesh, mesh=mesh,
                               allow_collision=getattr(args, "allow_collision", False),
                               placement=placement)
    result.report["placement"] = placed
    if verify:      # slicing's last step: what `c5x slice` writes passes `c5x verify`
        require_verified(mesh, machine, result.text, layer_height=layer_height, toolpath=toolpath)
    with open(args.gcode, "w") as f:
        f.write(result.text)
    return result.report
