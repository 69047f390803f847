"""Inverse kinematics, subdivision and G-code text for ~100k tool-path points.

    python benchmarks/bench_kinematics.py [--points 100000] [--repeat 5]

Prints the figures (best of --repeat): the bar is IK + subdivision + G-code text ≤ 0.5 s for
100k points on the reference machine. The collision check and the whole toolpath_to_gcode call
are timed too, for the record. Also prints a plain per-line f-string formatter on the same
moves, measured in the same run, as the ratio the vectorised text builder is judged by.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from kinematics import load_machine  # noqa: E402
from kinematics.collision import check_collisions  # noqa: E402
from kinematics.gcode import _Writer, toolpath_to_gcode  # noqa: E402
from kinematics.plan import plan_job  # noqa: E402
from tests.kinematics.synthetic import zigzag  # noqa: E402


def job(points: int) -> dict:
    """Zig-zag lines over the buzzer's dome, 0.2 mm apart along each line (the slicer's
    default longest segment), close enough across to give about `points` points."""
    width = np.pi * 17.0**2 / (points * 0.2)
    for _ in range(20):
        tp = zigzag(r_max=17.0, width=width, spacing=0.2)
        n = sum(len(p["points"]) for p in tp["paths"])
        if abs(n - points) <= 0.01 * points:
            break
        width *= n / points
    return tp, n


CPU = []  # (label, best process CPU seconds): others' jobs on the same cores inflate wall time


def best(fn, repeat, label=""):
    times, cpu, out = [], [], None
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        out = fn()
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    CPU.append((label, min(cpu)))
    return min(times), out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=100_000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--machine", default=str(ROOT / "config" / "e3d-toolchanger.yaml"))
    args = ap.parse_args()
    machine = load_machine(args.machine)
    tp, n = job(args.points)
    print(f"machine: {machine.name}; job: {len(tp['paths'])} paths, {n} points")

    t_plan, plan = best(lambda: plan_job(tp, machine), args.repeat, "plan")
    writer = _Writer(machine, plan, "bench", None)
    t_text, text = best(writer.text, args.repeat, "text")
    t_coll, _ = best(lambda: check_collisions(plan, machine), max(1, args.repeat // 2))
    t_all, result = best(lambda: toolpath_to_gcode(tp, machine, job_name="bench"), max(1, args.repeat // 2))

    poses = np.vstack([pp.poses[1:] for pp in plan.paths])
    e = np.concatenate([pp.e for pp in plan.paths])
    f = np.concatenate([pp.feed for pp in plan.paths])

    def naive():
        return "".join(f"G1 X{p[0]:.3f} Y{p[1]:.3f} Z{p[2]:.3f} A{p[3]:.3f} B{p[4]:.3f} E{ee:.6f} F{ff:.3f}\n"
                       for p, ee, ff in zip(poses, e, f))
    t_naive, _ = best(naive, max(1, args.repeat // 2))

    r = result.report
    print(f"points in / out:        {r['points_in']} / {r['points_out']} "
          f"({r['subdivision']['inserted_points']} inserted)")
    print(f"worst mid-segment dev:  {r['subdivision']['worst_deviation_mm']:.5f} mm "
          f"(tolerance {r['subdivision']['tolerance_mm']} mm)")
    print(f"G-code:                 {len(text.splitlines())} lines, {len(text) / 1e6:.1f} MB")
    print(f"IK + subdivision + feed: {t_plan:.3f} s")
    print(f"G-code text:             {t_text:.3f} s   (per-line f-strings, same moves: {t_naive:.3f} s, "
          f"ratio {t_naive / t_text:.1f}x)")
    total = t_plan + t_text
    cpu = dict(CPU)
    print(f"IK + subdivision + text: {total:.3f} s wall, {cpu['plan'] + cpu['text']:.3f} s CPU   "
          f"bar 0.5 s: {'PASS' if total <= 0.5 else 'FAIL'}")
    print(f"load average while measuring: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    print(f"collision check (platter only, {r['collision']['checked_poses']} poses): {t_coll:.3f} s")
    print(f"toolpath_to_gcode total: {t_all:.3f} s")
    return 0 if total <= 0.5 else 1


if __name__ == "__main__":
    sys.exit(main())
