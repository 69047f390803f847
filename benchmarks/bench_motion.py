"""Our planned time against mainline Klipper's, for the buzzer example's jobs on the Klipper
machine (issue 24's bar: within 5 % after homing), and what the planner costs.

    python benchmarks/bench_motion.py [--gcode-dir DIR] [--repeat 3]

Slices contour, zig-zag and the 3-layer 0/90 skin for ``config/klipper-5axis.yaml`` as a user
does (``c5x slice``; or takes ``DIR/<job>.gcode`` from an earlier run), runs each through klippy
in batch mode with the shipped ``config/klipper/printer.cfg`` (``../shared/klipper`` copied to
a temporary folder, as the tests do), and reads klippy's own clock: a macro prints the
toolhead's ``print_time`` after ``M400`` right after G28 and at the end of the file, and the
difference is the time Klipper planned for the job after homing (homing itself, which batch
mode runs at full length, left out). Ours is ``kinematics.gcode_moves.gcode_seconds`` over the
same file, after its G28 (also what the file's header says). Exits 1 when a job is off by more
than 5 %. The planner's own time on the skin job (reading the file, planning its moves) is the
best of ``--repeat``.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from kinematics import gcode_words, load_machine  # noqa: E402
from kinematics.gcode_moves import command_seconds, home_position, read_moves  # noqa: E402
from kinematics.motion import limits  # noqa: E402
from tests.klipper.conftest import EXAMPLE, JOBS  # noqa: E402
from tests.klipper.klippy import SOURCE, Klippy, planned_after_homing  # noqa: E402

MACHINE = ROOT / "config" / "klipper-5axis.yaml"
BAR = 0.05
def slice_jobs(out: Path) -> dict[str, Path]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    procs = {name: subprocess.Popen(
        [sys.executable, "-m", "clients.cli", "slice", str(EXAMPLE / "buzzer.stl"),
         "--boundary", str(EXAMPLE / "boundary.json"), "--machine", "klipper-5axis", *extra,
         "--gcode", str(out / f"{name}.gcode")], cwd=ROOT, env=env,
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True) for name, extra in JOBS.items()}
    for name, p in procs.items():
        _, err = p.communicate(timeout=1200)
        if p.returncode:
            sys.exit(f"c5x slice {name} failed: {err[-2000:]}")
    return {name: out / f"{name}.gcode" for name in JOBS}


def commands(path: Path) -> list[str]:
    return [c for _, raw in gcode_words.lines(path.read_text()) if (c := gcode_words.clean(raw))]


def ours(path: Path, machine) -> float:
    cmds = commands(path)
    lim = limits(machine)
    per, _ = command_seconds(read_moves(cmds, lim.letters, home_position(machine)), lim)
    return float(per[cmds.index("G28") + 1:].sum())


def header_seconds(path: Path) -> int:
    with open(path) as fh:
        for line in fh:
            if line.startswith(";TIME:"):
                return int(line[6:])
    return -1


def planner_cost(path: Path, machine, repeat: int) -> tuple[float, float, int]:
    """(seconds to read the file's moves, seconds to plan them, moves): best of ``repeat``."""
    cmds = commands(path)
    lim = limits(machine)
    read = plan = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        moves = read_moves(cmds, lim.letters, home_position(machine))
        t1 = time.perf_counter()
        command_seconds(moves, lim)
        t2 = time.perf_counter()
        read, plan = min(read, t1 - t0), min(plan, t2 - t1)
    return read, plan, len(moves.command)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--gcode-dir", type=Path, help="take DIR/<job>.gcode instead of slicing")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    if not (SOURCE / "klippy" / "klippy.py").is_file():
        sys.exit(f"no Klipper extract at {SOURCE} (set KLIPPER_DIR)")
    machine = load_machine(MACHINE)
    with tempfile.TemporaryDirectory(prefix="bench-motion-") as tmp:
        work = Path(tmp)
        if args.gcode_dir:
            files = {name: args.gcode_dir / f"{name}.gcode" for name in JOBS}
        else:
            print("slicing the three jobs ...", flush=True)
            files = slice_jobs(work)
        klippy = Klippy.copy_to(work)
        home = work / "home.gcode"
        home.write_text("G28\n")
        klippy.batch(home)                      # builds klippy's C helper once
        with ThreadPoolExecutor(2) as pool:     # two cores
            theirs = dict(zip(files, pool.map(lambda p: planned_after_homing(klippy, p, work),
                                              files.values())))
        print(f"{'job':<8} {'klippy s':>10} {'ours s':>10} {'header s':>9} {'off':>8}")
        worst = 0.0
        for name, path in files.items():
            mine = ours(path, machine)
            off = mine / theirs[name] - 1.0
            worst = max(worst, abs(off))
            print(f"{name:<8} {theirs[name]:>10.2f} {mine:>10.2f} {header_seconds(path):>9d} {off:>+8.2%}")
        read, plan, n = planner_cost(files["skin"], machine, args.repeat)
        print(f"planner on the skin job ({n:,} moves): reading {read:.3f} s, planning {plan:.3f} s")
    print(f"worst {worst:.2%} (bar {BAR:.0%})")
    return 0 if worst <= BAR else 1


if __name__ == "__main__":
    sys.exit(main())
