"""Benchmark: skins of several layers and continuous contours (issue 16's bars), and what they
cost the default single layer.

    nice -n 10 python benchmarks/bench_layers.py [--compare /path/to/other/checkout] [--repeat 5]

Bars (the example buzzer, `layers: 3`): replaying the G-code through forward kinematics, layer k's
tip lies k·h above the part's surface within ±0.01 mm; each layer covers ≥ 99.5 % of its region
on its own surface; a 0°/90° zig-zag skin's lines cross at 90° ± 2° (every crossing more than 1.5
mm inside the boundary, the lines brought down onto the part, and as printed); the contour prints
with one travel per layer.

--compare times the default single-layer slice of the 150k-face buzzer (as bench_slice.py) in
fresh processes, alternately with this checkout and the other one, and prints the ratio.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

STL, BOUNDARY = ROOT / "examples/buzzer/buzzer.stl", ROOT / "examples/buzzer/boundary.json"
H = 0.2

TIMED = """
import json, sys, time
from pathlib import Path
from slicing import SliceSettings, Surface, load_boundary, load_mesh, slice_surface
mesh = load_mesh(sys.argv[1]); loops = load_boundary(sys.argv[2])
t = time.perf_counter()
tp = slice_surface(Surface(mesh), loops, SliceSettings())
print(json.dumps({"s": time.perf_counter() - t, "paths": len(tp.paths), "coverage": tp.report["coverage"]}))
"""


def _timed(tree: Path, mesh: Path, boundary: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run([sys.executable, "-c", TIMED, str(mesh), str(boundary)], capture_output=True,
                         text=True, env=env, cwd=str(tree), check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def compare(other: Path, repeat: int) -> dict:
    from slicing import shapes
    tmp = Path(tempfile.mkdtemp())
    mesh = tmp / "buzzer150k.stl"
    shapes.buzzer(150_000).export(str(mesh))
    boundary = tmp / "b.json"
    boundary.write_text(json.dumps({"boundaries": [shapes.circle(19, shapes.buzzer_height(), 256).tolist()]}))
    here, there = [], []
    for _ in range(repeat):   # alternated, so the machine's load falls on both alike
        here.append(_timed(ROOT, mesh, boundary))
        there.append(_timed(other, mesh, boundary))
    med_here = statistics.median(r["s"] for r in here)
    med_there = statistics.median(r["s"] for r in there)
    return {"faces": 150_000, "this_checkout_median_s": round(med_here, 3), "other_median_s": round(med_there, 3),
            "ratio_this_over_other": round(med_here / med_there, 3),
            "paths": [here[0]["paths"], there[0]["paths"]],
            "coverage": [round(here[0]["coverage"], 5), round(there[0]["coverage"], 5)]}


def skin(tmp: Path, pattern: str, angles: str | None) -> tuple[dict, str | None, float]:
    """The three-layer skin's tool-path, and its G-code (None, with the reason printed, when
    slicing's own check refuses it)."""
    tp, g = tmp / f"{pattern}.json", tmp / f"{pattern}.gcode"
    args = [sys.executable, "-m", "clients.cli", "slice", str(STL), "--boundary", str(BOUNDARY), "--machine",
            "e3d-toolchanger", "--pattern", pattern, "--layers", "3", "--toolpath", str(tp), "--gcode", str(g)]
    if angles:
        args += ["--angles", angles]
    t = time.perf_counter()
    r = subprocess.run(args, capture_output=True, text=True, cwd=str(ROOT), env={**os.environ, "PYTHONPATH": str(ROOT)})
    if r.returncode:
        print(f"{pattern}: {r.stderr.strip()}", file=sys.stderr)
    return json.loads(tp.read_text()), (g.read_text() if g.exists() else None), time.perf_counter() - t


def tip_errors(text: str) -> list[float]:
    from kinematics import load_machine
    from kinematics.gcode_parse import parse_gcode
    from slicing import Surface, load_mesh
    kin = load_machine(ROOT / "config/e3d-toolchanger.yaml").kinematics
    marks = [i + 1 for i, line in enumerate(text.splitlines()) if line.startswith("; layer ")]
    mv = parse_gcode(text, kin.letters)
    ext = mv.e > 1e-9
    layer = np.searchsorted(marks, mv.line[ext])
    tips, _ = kin.forward(kin.from_firmware(mv.end[ext]))
    _, dist, _, _ = Surface(load_mesh(STL)).closest(tips)
    return [float(np.abs(dist[layer == k] - k * H).max()) for k in (1, 2, 3)]


def travels(text: str) -> int:
    lines = text.splitlines()
    return sum(1 for a, b in zip(lines, lines[1:]) if a.startswith("G1 E-") and b.startswith("G0")) - 1


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--compare", type=Path, help="another checkout (main) to time the single layer against")
    p.add_argument("--repeat", type=int, default=5)
    args = p.parse_args()
    from tests.slicing.test_layers import crossing_angles
    tmp = Path(tempfile.mkdtemp())
    out = {"load": os.getloadavg()[0]}
    zz, zz_text, zz_s = skin(tmp, "zigzag", "0,90")
    pairs = ((1, 2), (2, 3))
    down = [crossing_angles(zz, a, b, (0.0, 0.0), 17.5) for a, b in pairs]
    ang = np.concatenate(down)
    # the beads' own directions at their heights, not brought down onto the part along the normals
    printed = [crossing_angles(zz, a, b, (0.0, 0.0), 17.5, as_printed=True) for a, b in pairs]
    out["zigzag_0_90"] = {
        "seconds": round(zz_s, 2),
        "tip_error_mm_per_layer": [round(e, 5) for e in tip_errors(zz_text)] if zz_text else None,
        "coverage_per_layer": [round(l["coverage"], 5) for l in zz["report"]["layers"]],
        "crossings": int(len(ang)), "crossing_median_deg": round(float(np.median(ang)), 2),
        "crossing_share_within_2deg": round(float(np.mean(np.abs(ang - 90) <= 2)), 4),
        "crossing_p5_deg": round(float(np.percentile(ang, 5)), 2),
        "crossing_worst_off_90_deg": round(float(np.abs(ang - 90).max()), 2),
        "crossing_worst_off_90_deg_per_pair": [round(float(np.abs(x - 90).max()), 2) for x in down],
        "crossing_worst_off_90_deg_as_printed_per_pair": [round(float(np.abs(x - 90).max()), 2) for x in printed]}
    ct, ct_text, ct_s = skin(tmp, "contour", None)
    out["contour"] = {"seconds": round(ct_s, 2),
                      "tip_error_mm_per_layer": [round(e, 5) for e in tip_errors(ct_text)],
                      "coverage_per_layer": [round(l["coverage"], 5) for l in ct["report"]["layers"]],
                      "paths_per_layer": [sum(1 for p in ct["paths"] if p["layer"] == k) for k in (1, 2, 3)],
                      "travels": travels(ct_text)}
    bars = {"tip_within_0.01": max((out["zigzag_0_90"]["tip_error_mm_per_layer"] or [1.0])
                                   + out["contour"]["tip_error_mm_per_layer"]) <= 0.01,
            "coverage_each_layer>=0.995": min(out["zigzag_0_90"]["coverage_per_layer"] + out["contour"]["coverage_per_layer"]) >= 0.995,
            "crossings_all_within_2deg": out["zigzag_0_90"]["crossing_share_within_2deg"] == 1.0
                                          and max(out["zigzag_0_90"]["crossing_worst_off_90_deg_as_printed_per_pair"]) <= 2.0,
            "contour_one_travel_per_layer": out["contour"]["travels"] <= 2}
    if args.compare:
        out["single_layer"] = compare(args.compare, args.repeat)
    out["bars"] = bars
    print(json.dumps(out, indent=2))
    return 0 if all(bars.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
