"""Benchmark: `c5x slice` of the example end to end, a fresh process per run as a user runs it.

Issue 26's bar: at most 1.5 s median (wall), imports included. Also timed apart: the imports
alone (`import slicing` and the command's modules, in a fresh process) and the interpreter's
own start. Wall and CPU (user + system of the child) are both given: on a busy machine the wall
time says mostly how busy it is, the CPU time what the run costs.

With --against DIR (another checkout, e.g. `git worktree add --detach /tmp/base main`) the two
trees are run alternately, ABBA, so both see the same load; the ratios are base / this.

Run: python benchmarks/bench_cli_slice.py [--repeat 7] [--against /tmp/base] [--pattern zigzag]
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
BAR_S = 1.5
IMPORTS = "import clients.cli, clients.commands.slice, slicing"


def timed(cmd: list[str], tree: Path) -> tuple[float, float]:
    """(wall, cpu) seconds of one run of cmd in a fresh process importing `tree`."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    done = subprocess.run(cmd, cwd=tree, env={**os.environ, "PYTHONPATH": str(tree)},
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode:
        sys.exit(f"{' '.join(cmd)} in {tree}: exit {done.returncode}\n{done.stderr}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def commands(pattern: str) -> dict[str, list[str]]:
    py = sys.executable
    return {"python": [py, "-c", "pass"],
            "imports": [py, "-c", IMPORTS],
            "slice": [py, "-m", "clients.cli", "slice", "examples/buzzer/buzzer.stl",
                      "--boundary", "examples/buzzer/boundary.json", "--pattern", pattern]}


def run(args) -> int:
    trees = {"this": HERE}
    if args.against:
        trees["base"] = Path(args.against).resolve()
    times = {t: {k: [] for k in commands(args.pattern)} for t in trees}
    loads = []
    for r in range(args.repeat):
        order = list(trees) if r % 4 in (0, 3) else list(trees)[::-1]   # ABBA
        for tree in order:
            loads.append(os.getloadavg()[0])
            for what, cmd in commands(args.pattern).items():
                times[tree][what].append(timed(cmd, trees[tree]))
    out = {"pattern": args.pattern, "repeat": args.repeat,
           "load_1min": [round(min(loads), 1), round(max(loads), 1)]}
    for tree, by in times.items():
        out[tree] = {f"{what}_{kind}_median_s": round(statistics.median(x[i] for x in runs), 3)
                     for what, runs in by.items() for i, kind in enumerate(("wall", "cpu"))}
        out[tree]["slice_wall_all_s"] = [round(w, 3) for w, _ in by["slice"]]
    if "base" in out:
        out["ratio_base_over_this"] = {k: round(out["base"][k] / out["this"][k], 2)
                                       for k in out["this"] if k.endswith("median_s") and out["this"][k] > 0}
    out["bar"] = {f"slice_wall_median_s<={BAR_S}": out["this"]["slice_wall_median_s"] <= BAR_S}
    print(json.dumps(out, indent=2))
    return 0 if all(out["bar"].values()) else 1


if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("--repeat", type=int, default=7)
    p.add_argument("--against", help="another checkout to time alternately with this one")
    p.add_argument("--pattern", default="contour")
    sys.exit(run(p.parse_args()))
