"""The strategy table (issue 7): the thesis's `projection` method against the default, on the
same cases, measured by the same strategy-independent evaluator (slicing.evaluate).

Run: python benchmarks/bench_strategies.py [--faces 60000] [--markdown] [--split]
Prints a table (markdown with --markdown, kept in the README) and checks the default's bars:
coverage >= 99.5 %, double coverage <= 3 %, spill <= 0.5 %, widths in range, width jump <= 0.15 w.
The projection column is the thesis's method itself, one direction (split_angle 0). With --split,
a second table: that beside projection split into sub-regions (the default split_angle), with
how many it made.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from slicing import SliceSettings, Surface, shapes, slice_surface  # noqa: E402
from slicing.evaluate import evaluate  # noqa: E402
from slicing.pipeline import snap_loops  # noqa: E402
from slicing.surface_region import build  # noqa: E402

R = 20.0


def cases(n_faces: int):
    plane = shapes.plane(20, 200)
    phi = np.linspace(0, 2 * np.pi, 256, endpoint=False)
    yield "plane disc (slope 0°)", plane, [np.c_[15 * np.cos(phi), 15 * np.sin(phi), 0 * phi]]
    for slope in (30, 45, 60, 75, 85):
        mesh = shapes.sphere_cap(R, slope, n_faces)
        yield f"sphere cap, slope {slope}°", mesh, [shapes.circle(R * np.sin(np.radians(slope)), shapes.sphere_height(R), 256)]
    h = shapes.buzzer_height()
    buzzer = shapes.buzzer(n_faces)
    yield "buzzer (thesis)", buzzer, [shapes.circle(19, h, 256)]
    saddle = shapes.saddle(40.0, 20.0, 200)
    loop = np.c_[15 * np.cos(phi), 15 * np.sin(phi)]
    yield "saddle", saddle, [np.c_[loop, (loop[:, 0] ** 2 - loop[:, 1] ** 2) / 80.0]]
    yield "buzzer, two holes", buzzer, [shapes.circle(19, h, 256), shapes.circle(4, h, 128, centre=(7.0, 0.0)),
                                        shapes.circle(3, h, 128, centre=(-6.0, 5.0))]
    t = np.linspace(-np.pi / 2, np.pi / 2, 64)
    stadium = np.vstack([np.c_[12 + 1.6 * np.cos(t), 1.6 * np.sin(t)], np.c_[-12 - 1.6 * np.cos(t), -1.6 * np.sin(t)]])
    yield "long thin (27 × 3.2 mm)", buzzer, [np.c_[stadium, h(np.hypot(stadium[:, 0], stadium[:, 1]))]]


def run(args):
    w = 0.5
    rows = []
    default = SliceSettings().strategy
    for name, mesh, loops in cases(args.faces):
        if args.only and not any(o in name for o in args.only.split(",")):
            continue
        surface = Surface(mesh)
        snapped = snap_loops(surface, loops, 0.5)
        region = build(surface, snapped)
        row = {"case": name}
        # the thesis's method as it stands: one projection direction
        runs = [("projection", {"strategy": "projection", "split_angle": 0}), ("default", {"strategy": default})]
        if args.split:
            runs.append(("split", {"strategy": "projection"}))
        for label, options in runs:
            t = time.perf_counter()
            try:
                tp = slice_surface(surface, loops, SliceSettings(pattern=args.pattern, **options))
            except ValueError as exc:
                row[label] = {"error": str(exc)}
                continue
            dt = time.perf_counter() - t
            m = evaluate(surface, snapped, tp, w, region)
            m["seconds"] = dt
            m["sub_regions"] = tp.report.get("projection_split", {}).get("sub_regions", 1)
            row[label] = m
        rows.append(row)
        print(json.dumps(row), file=sys.stderr)
    print(table(rows, default) if args.markdown else json.dumps(rows, indent=1))
    if args.split and args.markdown:
        print("\n" + split_table(rows))
    ok = all(_meets(r["default"]) for r in rows)
    print(f"\ndefault ({default}) meets every bar: {ok}")
    return 0 if ok else 1


def _meets(m) -> bool:
    return ("error" not in m and m["coverage"] >= 0.995 and m["double_coverage"] <= 0.03 and m["spill"] <= 0.005
            and m["width_min_over_w"] >= 0.75 - 1e-9 and m["width_max_over_w"] <= 1.5 + 1e-9
            and m["width_jump_over_w"] <= 0.15)


def _cell(m) -> list[str]:
    if "error" in m:
        return ["error"] * 5
    return [f"{100 * m['coverage']:.2f}", f"{100 * m['double_coverage']:.2f}", f"{100 * m['spill']:.2f}",
            f"{m['width_min_over_w']:.2f}–{m['width_max_over_w']:.2f}", f"{m['width_jump_over_w']:.2f}"]


def table(rows, default) -> str:
    head = ("| case | coverage % | double % | spill % | width/w | jump/w | coverage % | double % | spill % | "
            "width/w | jump/w |")
    lines = [f"| | **projection** (thesis) | | | | | **{default}** (default) | | | | |", head.replace("| case", "| case")[0:0] or head,
             "|" + "---|" * 11]
    lines = [head, "|" + "---|" * 11]
    lines.insert(0, f"Left: `projection` (the thesis's method, greedy compensation). Right: `{default}` (the default).\n")
    for r in rows:
        lines.append("| " + " | ".join([r["case"], *_cell(r["projection"]), *_cell(r["default"])]) + " |")
    return "\n".join(lines)


def split_table(rows) -> str:
    head = ("| case | coverage % | double % | spill % | width/w | jump/w | s | sub-regions | coverage % | double % | "
            "spill % | width/w | jump/w | s |")
    lines = ["Left: `projection` with one direction (split_angle 0). Right: `projection` split (default split_angle).\n",
             head, "|" + "---|" * 14]
    for r in rows:
        left, right = r["projection"], r["split"]
        lines.append("| " + " | ".join([r["case"], *_cell(left), f"{left.get('seconds', 0):.2f}",
                                        str(right.get("sub_regions", "")), *_cell(right),
                                        f"{right.get('seconds', 0):.2f}"]) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("--faces", type=int, default=60_000)
    p.add_argument("--pattern", default="contour")
    p.add_argument("--markdown", action="store_true")
    p.add_argument("--only", help="comma-separated parts of case names to run")
    p.add_argument("--split", action="store_true", help="also projection without its split, in a second table")
    sys.exit(run(p.parse_args()))
