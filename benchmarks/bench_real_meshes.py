"""The real-mesh table (issue 11): the default strategy on the corpus of meshes people actually
have (benchmarks/corpus.py: a scan, CAD exports, a steep heightfield, a torus, a faceted part),
both patterns, judged by the strategy-independent evaluator (slicing.evaluate) on the surface the
plan was made on (the mended, refined patch), and the speed bars.

Run: python benchmarks/bench_real_meshes.py [--markdown] [--sets base,hard,public] [--only NAME,...]
     [--speed] [--repeat 5]
The meshes: issue 11's corpus (base), issue 26's hard cases made in code (hard: a scan of many
bodies with three-face edges, a skin over an inner body, a cap cut 30 µm inside its rim, 60-90°
creases, a sculpted bust, a low-poly solid) and the public meshes in ../shared/meshes (public:
skipped, saying so, when that folder is absent).
Bars per mesh and pattern: coverage >= 99.5 %, double <= 3 %, spill <= 0.5 %, widths in
[0.75 w, 1.5 w], jump <= 0.15 w, a contour layer in at most 3 paths (gap-fill beads aside), and
never an internal error. With --speed: the 150k-face buzzer, default strategy, from its
STL file through intake and refinement, <= 2 s median (the load apart, as bench_slice does), and a
1M-face heightfield block (200 x 200 mm) with a 30 mm region, load included, <= 5 s median.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks import corpus  # noqa: E402
from slicing import SliceSettings, load_boundary, load_mesh, shapes, slice_files, slice_surface  # noqa: E402
from slicing.evaluate import evaluate  # noqa: E402
from slicing.pipeline import prepare, snap_loops  # noqa: E402

W = 0.5
MAX_PATHS = {"contour": 3, "zigzag": 10 ** 9}   # a contour layer on a disc region: one path, a few at most
SETS = {"base": corpus.meshes, "hard": corpus.hard, "public": corpus.public}


def measure(mesh, loops, pattern: str) -> dict:
    s = SliceSettings(pattern=pattern)
    t = time.perf_counter()
    try:
        tp = slice_surface(mesh.copy(), loops, s)
    except ValueError as exc:
        return {"error": str(exc)}
    except Exception as exc:   # noqa: BLE001 - the table says which mesh broke and how, then goes on
        return {"error": f"internal error: {type(exc).__name__}: {exc}"}
    dt = time.perf_counter() - t
    surface, _ = prepare(mesh.copy(), loops, s, np.inf)   # the same surface, whole: nothing cut off
    m = evaluate(surface, snap_loops(surface, loops, s.snap_tolerance), tp, W)
    m["seconds"] = dt
    m["faces"] = tp.report["mesh_intake"]["faces_planned_on"]
    m["mended"] = tp.report["mesh_intake"]["mended"]
    m["paths"] = sum(1 for p in tp.paths if p.kind != "gapfill")
    m["gapfill_paths"] = len(tp.paths) - m["paths"]
    return m


def meets(m, pattern: str) -> bool:
    return ("error" not in m and m["coverage"] >= 0.995 and m["double_coverage"] <= 0.03 and m["spill"] <= 0.005
            and m["width_min_over_w"] >= 0.75 - 1e-9 and m["width_max_over_w"] <= 1.5 + 1e-9
            and m["width_jump_over_w"] <= 0.15 + 1e-9 and m["paths"] <= MAX_PATHS[pattern])


def cells(m) -> list[str]:
    if "error" in m:
        return ["error: " + m["error"][:60]] + [""] * 5
    return [str(m["paths"]), f"{100 * m['coverage']:.2f}", f"{100 * m['double_coverage']:.2f}", f"{100 * m['spill']:.2f}",
            f"{m['width_min_over_w']:.2f}–{m['width_max_over_w']:.2f}", f"{m['width_jump_over_w']:.2f}"]


def table(rows) -> str:
    head = "| mesh | faces in / planned on | " + " | ".join(
        f"{p} {k}" for p in ("contour", "zig-zag") for k in ("paths", "cov %", "double %", "spill %", "width/w", "jump/w")) + " |"
    lines = [head, "|" + "---|" * 14]
    for r in rows:
        lines.append(f"| {r['mesh']} | {r['faces_in']} / {r['contour'].get('faces', '-')} | "
                     + " | ".join(cells(r["contour"]) + cells(r["zigzag"])) + " |")
    return "\n".join(lines)


def speed(repeat: int) -> dict:
    tmp = Path(tempfile.mkdtemp())
    out = {"load_avg_1_5_15_before": [round(x, 2) for x in os.getloadavg()]}
    buzzer = tmp / "buzzer.stl"
    shapes.buzzer(150_000).export(str(buzzer))
    (tmp / "b.json").write_text(json.dumps({"boundaries": [shapes.circle(19, shapes.buzzer_height(), 256).tolist()]}))
    times = []
    for _ in range(repeat):
        mesh = load_mesh(buzzer, process=False)
        loops = load_boundary(tmp / "b.json")
        t = time.perf_counter()
        tp = slice_surface(mesh, loops, SliceSettings())
        times.append(time.perf_counter() - t)
    out["buzzer_150k_default_median_s"] = round(statistics.median(times), 3)
    out["buzzer_150k_stages_s"] = tp.report["timing_s"]
    out["buzzer_150k_coverage"] = round(tp.report["coverage"], 4)
    big = shapes.height_field(lambda x, y: 4.0 * np.sin(x / 15.0) * np.cos(y / 20.0), 100.0, 707)
    block = tmp / "block.stl"
    big.export(str(block))
    xy = 15.0 * np.c_[np.cos(np.linspace(0, 2 * np.pi, 256, endpoint=False)), np.sin(np.linspace(0, 2 * np.pi, 256, endpoint=False))]
    loop = corpus.lift(big, xy + [20.0, -10.0])
    (tmp / "big.json").write_text(json.dumps({"boundaries": [loop.tolist()]}))
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        tp = slice_files(block, tmp / "big.json")
        times.append(time.perf_counter() - t)
    out["million_faces"] = len(big.faces)
    out["million_30mm_region_median_s"] = round(statistics.median(times), 3)
    out["million_stages_s"] = {"load": tp.report["timing_s"]["load"], **tp.report["timing_s"]}
    out["million_faces_planned_on"] = tp.report["mesh_intake"]["faces_planned_on"]
    out["million_coverage"] = round(tp.report["coverage"], 4)
    out["load_avg_1_5_15_after"] = [round(x, 2) for x in os.getloadavg()]   # the machine is shared
    out["bar"] = {"buzzer_150k_default_median_s<=2.0": out["buzzer_150k_default_median_s"] <= 2.0,
                  "million_30mm_region_median_s<=5.0": out["million_30mm_region_median_s"] <= 5.0}
    return out


def run(args) -> int:
    rows = []
    public = list(corpus.public()) if "public" in args.sets else []
    if "public" in args.sets and not public:
        print(f"skipped the public meshes: none in {corpus.SHARED_MESHES}", file=sys.stderr)
    made = [m for k in args.sets.split(",") if k != "public" for m in SETS[k]()]
    for name, mesh, loops in made + public:
        if args.only and not any(o in name for o in args.only.split(",")):
            continue
        row = {"mesh": name, "faces_in": len(mesh.faces)}
        for pattern in ("contour", "zigzag"):
            row[pattern] = measure(mesh, loops, pattern)
        rows.append(row)
        print(json.dumps(row), file=sys.stderr)
    ok = all(meets(r[p], p) for r in rows for p in ("contour", "zigzag"))
    print(table(rows) if args.markdown else json.dumps(rows, indent=1))
    print(f"\nevery mesh meets every bar with both patterns: {ok}")
    if args.speed:
        sp = speed(args.repeat)
        print(json.dumps(sp, indent=1))
        ok = ok and all(sp["bar"].values())
    return 0 if ok else 1


if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("--markdown", action="store_true")
    p.add_argument("--only")
    p.add_argument("--sets", default="base,hard,public", help="which meshes: base (issue 11's), hard (issue 26's, "
                   "made here), public (../shared/meshes, skipped when absent)")
    p.add_argument("--speed", action="store_true")
    p.add_argument("--repeat", type=int, default=5)
    sys.exit(run(p.parse_args()))
