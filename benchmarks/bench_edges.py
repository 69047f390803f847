"""Zig-zag to the edge (issue 26, item 3): per corpus mesh and pattern, coverage, double coverage
and spill (slicing.evaluate), and where the misses are (slicing.evaluate.misses: how much of the
bare area lies within 1 mm of the boundary and of a crease, the bare strands' median and largest
width), for this tree and, with --compare, for other revisions sliced in the same run.

Run: python benchmarks/bench_edges.py [--sets base,hard,public] [--only NAME,...]
     [--patterns contour,zigzag] [--compare REV[,REV...]] [--markdown]
The meshes are bench_real_meshes's (benchmarks/corpus.py: issue 11's corpus, issue 26's hard cases,
the public meshes in ../shared/meshes when present). Each revision slices in a process of its own
(the other one's tree exported with `git archive`, never checked out); every tool-path is judged
here, by this tree's evaluator, on the same surface (the mended, refined patch, whole), so the two
columns differ only by the slicer.
"""
from __future__ import annotations

import argparse
import json
import os
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
# a worker slices with the tree named by --root (this one unless told): imported before anything
_root = sys.argv[sys.argv.index("--root") + 1] if "--root" in sys.argv else str(HERE)
sys.path.insert(0, _root)

import numpy as np  # noqa: E402

W = 0.5
SETS = ("base", "hard", "public")


def _meshes(sets: str, only: str | None):
    # this tree's corpus, whichever tree slices: the same meshes, and ../shared/meshes found
    # from here (an exported tree lies elsewhere)
    import importlib.util
    spec = importlib.util.spec_from_file_location("bench_edges_corpus", HERE / "benchmarks" / "corpus.py")
    corpus = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(corpus)
    makers = {"base": corpus.meshes, "hard": corpus.hard, "public": corpus.public}
    for k in sets.split(","):
        for name, mesh, loops in makers[k]():
            if not only or any(o in name for o in only.split(",")):
                yield name, mesh, loops


def worker(args) -> int:
    """Slice every mesh with both patterns in this process's tree; pickle the tool-paths."""
    from slicing import SliceSettings, slice_surface
    out = []
    for name, mesh, loops in _meshes(args.sets, args.only):
        for pattern in args.patterns.split(","):
            row = {"mesh": name, "pattern": pattern}
            t = time.process_time()
            try:
                tp = slice_surface(mesh.copy(), loops, SliceSettings(pattern=pattern))
                row["paths"] = [(p.kind, p.points, p.normals, p.widths) for p in tp.paths]
                row["cpu_s"] = time.process_time() - t
            except Exception as exc:   # noqa: BLE001 - the table says which mesh broke and how
                row["error"] = f"{type(exc).__name__}: {exc}"
            out.append(row)
            print(f"  sliced {name} / {pattern} ({row.get('cpu_s', 0):.1f} s CPU)", file=sys.stderr, flush=True)
    Path(args.slice_to).write_bytes(pickle.dumps(out))
    return 0


def _slice_with(root: Path, args, tag: str) -> list[dict]:
    out = Path(tempfile.mkdtemp()) / f"{tag}.pickle"
    cmd = [sys.executable, str(Path(__file__).resolve()), "--root", str(root), "--slice-to", str(out),
           "--sets", args.sets, "--patterns", args.patterns] + (["--only", args.only] if args.only else [])
    print(f"slicing with {tag} ({root})", file=sys.stderr, flush=True)
    env = {**os.environ, "PYTHONPATH": str(root)}
    subprocess.run(cmd, check=True, env=env)
    return pickle.loads(out.read_bytes())


def _export(rev: str) -> Path:
    """The tree at `rev`, written out of git into a temporary folder (no worktree, no checkout)."""
    dest = Path(tempfile.mkdtemp(prefix="bench-edges-"))
    archive = subprocess.run(["git", "-C", str(HERE), "archive", rev], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    return dest


def judge(sliced: dict[str, list[dict]], args) -> list[dict]:
    """Each tool-path judged on the surface it was planned on, by this tree's evaluator."""
    from slicing import SliceSettings
    from slicing.evaluate import evaluate, misses
    from slicing.pipeline import prepare, snap_loops
    from slicing.surface_region import build
    from slicing.toolpath import Path as ToolPath, Toolpath
    rows = []
    for name, mesh, loops in _meshes(args.sets, args.only):
        s = SliceSettings()
        surface, _ = prepare(mesh.copy(), loops, s, np.inf)
        snapped = snap_loops(surface, loops, s.snap_tolerance)
        region = build(surface, snapped)
        for pattern in args.patterns.split(","):
            row = {"mesh": name, "pattern": pattern}
            for tag, results in sliced.items():
                r = next(x for x in results if x["mesh"] == name and x["pattern"] == pattern)
                if "error" in r:
                    row[tag] = {"error": r["error"]}
                    continue
                paths = [ToolPath(k, p, n, w, np.full(len(p), 0.2), np.full(len(p), 20.0)) for k, p, n, w in r["paths"]]
                tp = Toolpath(paths, {})
                m = evaluate(surface, snapped, tp, W, region=region)
                m.update({f"dense_{k}" if k == "coverage" else k: v for k, v in misses(surface, snapped, tp, region=region).items()})
                m["paths"] = sum(1 for p in paths if p.kind != "gapfill")
                m["gapfill_paths"] = len(paths) - m["paths"]
                m["cpu_s"] = r["cpu_s"]
                row[tag] = m
            rows.append(row)
            print(json.dumps(row), file=sys.stderr, flush=True)
    return rows


def _cells(m) -> list[str]:
    if "error" in m:
        return ["error: " + m["error"][:50]] + [""] * 7
    share = m["miss_near_edge_mm2"] / max(m["miss_mm2"], 1e-12)
    crease = m["miss_near_crease_mm2"] / max(m["miss_mm2"], 1e-12)
    return [f"{100 * m['coverage']:.2f}", f"{100 * m['double_coverage']:.2f}", f"{100 * m['spill']:.2f}",
            f"{100 * m['miss_near_edge']:.3f}", f"{100 * share:.0f}", f"{100 * crease:.0f}",
            f"{m['strands']}", f"{1000 * m['strand_width_median_mm']:.0f} / {1000 * m['strand_width_max_mm']:.0f}"]


HEAD = ["cov %", "double %", "spill %", "miss ≤1 mm, % of region", "of the misses ≤1 mm %",
        "≤1 mm of a crease %", "strands", "width median / max µm"]


def table(rows, tags) -> str:
    head = "| mesh | pattern | " + " | ".join(f"{t}: {h}" if len(tags) > 1 else h for t in tags for h in HEAD) + " |"
    lines = [head, "|" + "---|" * (2 + len(HEAD) * len(tags))]
    for r in rows:
        lines.append(f"| {r['mesh']} | {r['pattern']} | " + " | ".join(c for t in tags for c in _cells(r[t])) + " |")
    return "\n".join(lines)


def meets(m) -> bool:
    return "error" not in m and m["coverage"] >= 0.995 and m["double_coverage"] <= 0.03 and m["spill"] <= 0.005


def main(args) -> int:
    if args.slice_to:
        return worker(args)
    sliced = {}
    for rev in (args.compare or "").split(","):
        if rev:
            sliced[rev] = _slice_with(_export(rev), args, rev)
    sliced["this tree"] = _slice_with(HERE, args, "this tree")
    print(f"load average {os.getloadavg()}", file=sys.stderr)
    rows = judge(sliced, args)
    tags = list(sliced)
    print(table(rows, tags) if args.markdown else json.dumps(rows, indent=1))
    for t in tags:
        print(f"{t}: every mesh meets every bar with every pattern: {all(meets(r[t]) for r in rows)}")
    return 0 if all(meets(r['this tree']) for r in rows) else 1


if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("--sets", default=",".join(SETS))
    p.add_argument("--only")
    p.add_argument("--patterns", default="contour,zigzag")
    p.add_argument("--compare", help="revisions to slice beside this tree, e.g. main or main,zigzag")
    p.add_argument("--markdown", action="store_true")
    p.add_argument("--root", help=argparse.SUPPRESS)
    p.add_argument("--slice-to", help=argparse.SUPPRESS)
    sys.exit(main(p.parse_args()))
