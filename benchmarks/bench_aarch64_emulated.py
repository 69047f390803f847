"""Benchmark: `c5x slice` of the example job on an emulated Raspberry Pi OS (Debian 12 arm64,
Python 3.11), with the aarch64 wheels of every dependency and no embreex, against the same
command on this machine: the same tool-path is the check; the times say little about a Pi
(qemu's user-mode emulation translates every instruction).

Run (root, network; Debian's qemu-user-static and debootstrap):
    apt-get install qemu-user-static debootstrap
    python benchmarks/bench_aarch64_emulated.py [--rootfs DIR]
The root file system (debootstrap's first stage, Python's packages unpacked with dpkg-deb, no
second stage: nothing runs inside it but Python under qemu-aarch64-static -L) and the wheels
(pip's --platform --only-binary=:all: --target) are kept in DIR and reused.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "buzzer"
GLIBC = 36  # bookworm's glibc 2.36: manylinux_2_17 ... manylinux_2_36 wheels run there


def prepare(rootfs: Path) -> Path:
    python = rootfs / "usr" / "bin" / "python3.11"
    if not python.exists():
        subprocess.run(["debootstrap", "--foreign", "--arch=arm64", "--variant=minbase",
                        "--include=python3,libstdc++6,libgomp1", "bookworm", str(rootfs),
                        "http://deb.debian.org/debian"], check=True, stdout=subprocess.DEVNULL)
        for deb in sorted((rootfs / "var" / "cache" / "apt" / "archives").glob("*.deb")):
            subprocess.run(["dpkg-deb", "-x", str(deb), str(rootfs)], check=True)
    site = rootfs / "opt" / "site"
    if not (site / "igl").is_dir():
        deps = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]
        platforms = [a for v in range(17, GLIBC + 1) for a in ("--platform", f"manylinux_2_{v}_aarch64")]
        subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--disable-pip-version-check",
                        "--only-binary=:all:", *platforms, "--platform", "manylinux2014_aarch64",
                        "--python-version", "3.11", "--implementation", "cp", "--target", str(site), *deps],
                       check=True)
    return python


def slice_example(prefix: list[str], env: dict, out: Path) -> dict:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    proc = subprocess.run([*prefix, "-m", "clients.cli", "slice", str(EXAMPLE / "buzzer.stl"), "--boundary",
                           str(EXAMPLE / "boundary.json"), "--toolpath", str(out)],
                          capture_output=True, text=True, cwd=REPO, env=env, timeout=3600)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode:
        raise SystemExit(f"bench_aarch64_emulated: {prefix[0]} failed: {proc.stderr[-2000:]}")
    summary = json.loads(proc.stdout)
    return {"wall_s": round(wall, 1), "cpu_s": round(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime, 1),
            **{k: summary[k] for k in ("strategy", "paths", "points", "coverage")}}


def run(args) -> int:
    for tool in ("qemu-aarch64-static", "debootstrap", "dpkg-deb"):
        if not shutil.which(tool):
            raise SystemExit(f"bench_aarch64_emulated: needs {tool} (apt-get install qemu-user-static debootstrap)")
    rootfs = Path(args.rootfs).resolve()
    python = prepare(rootfs)
    base = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    arm = {**base, "PYTHONPATH": f"{rootfs / 'opt' / 'site'}:{REPO}", "PYTHONDONTWRITEBYTECODE": "1"}
    machine = subprocess.run(["qemu-aarch64-static", "-L", str(rootfs), str(python), "-c",
                              "import platform; print(platform.machine(), platform.python_version())"],
                             capture_output=True, text=True, env=arm, check=True).stdout.split()
    emulated = slice_example(["qemu-aarch64-static", "-L", str(rootfs), str(python)], arm, rootfs / "toolpath.json")
    host = slice_example([sys.executable], {**base, "PYTHONPATH": str(REPO)}, rootfs / "toolpath-host.json")
    a, b = (json.loads((rootfs / n).read_text())["paths"] for n in ("toolpath.json", "toolpath-host.json"))
    same_shape = [len(p["points"]) for p in a] == [len(p["points"]) for p in b]
    diff = {k: (float(max(np.abs(np.asarray(p[k]) - np.asarray(q[k])).max() for p, q in zip(a, b)))
                if same_shape else None) for k in ("points", "normals", "widths")}
    embreex = subprocess.run(["qemu-aarch64-static", "-L", str(rootfs), str(python), "-c", "import embreex"],
                             capture_output=True, text=True, env=arm).returncode != 0
    result = {"emulated": {"machine": machine[0], "python": machine[1], "embreex_absent": embreex, **emulated},
              "host": {"machine": os.uname().machine, "python": sys.version.split()[0], **host},
              "same_paths_and_points": same_shape, "max_abs_difference": diff}
    print(json.dumps(result, indent=2))
    return 0 if same_shape and embreex and machine[0] == "aarch64" else 1


if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("--rootfs", default=str(REPO / "benchmarks" / "results" / "arm64-bookworm"))
    sys.exit(run(p.parse_args()))
