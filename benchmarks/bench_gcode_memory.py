"""Memory while printing a big G-code job: the daemon's resident set (VmRSS of the c5xd process)
while a ~150 MB job uploads, is checked, starts and streams. Bar: under 250 MB, flat in the
file's size (the job is read from disk as it streams, not held in memory).

    nice python3 benchmarks/bench_gcode_memory.py [--mb 150] [--seconds 20]

Runs a real ``c5xd --simulate`` in a subprocess (the simulator at --sim-speed 1e9: moves take
no time, so the stream runs as fast as the link allows); samples RSS every 50 ms from the upload
to --seconds after the print started, then cancels it.
"""
from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import requests

REPO = Path(__file__).resolve().parents[1]


def rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as fh:
        return int(re.search(r"VmRSS:\s+(\d+)", fh.read()).group(1)) / 1024


def write_job(path: Path, mb: float) -> int:
    line = "G1 X{:.3f} Y{:.3f} Z0.300 E0.04210 F3000 ; perimeter\n"
    block = "".join(line.format(i % 97 * 1.1, i % 89 * 1.3) for i in range(20_000)).encode()
    n = 0
    with open(path, "wb") as fh:
        fh.write(b"; a big job\nG21\nG90\nM83\nG28\n")
        while fh.tell() < mb * 1e6:
            fh.write(block)
            n += 20_000
    return n


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--mb", type=float, default=150.0)
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="c5xd-mem-"))
    job = tmp / "big.gcode"
    moves = write_job(job, args.mb)
    proc = subprocess.Popen([sys.executable, "-m", "c5xd.main", "--simulate", "--port", "0",
                             "--state-dir", str(tmp / "state"), "--sim-speed", "1e9",
                             "--log-level", "WARNING"], stdout=subprocess.PIPE, text=True, cwd=REPO)
    url = re.search(r"(http://\S+)", proc.stdout.readline()).group(1)
    samples: list[tuple[float, float]] = []
    done = threading.Event()

    def sample():
        while not done.is_set():
            samples.append((time.monotonic(), rss_mb(proc.pid)))
            time.sleep(0.05)
    try:
        time.sleep(3)
        idle = rss_mb(proc.pid)
        threading.Thread(target=sample, daemon=True).start()
        requests.post(url + "/api/queue/pause", timeout=10)
        t0 = time.monotonic()
        with open(job, "rb") as fh:
            r = requests.post(url + "/api/jobs", files={"gcode": ("big.gcode", fh)}, timeout=600)
        r.raise_for_status()
        jid = r.json()["id"]
        uploaded = time.monotonic()
        requests.post(url + "/api/queue/start", timeout=10)
        while requests.get(url + f"/api/jobs/{jid}", timeout=10).json()["state"] != "printing":
            time.sleep(0.05)
        printing = time.monotonic()
        time.sleep(args.seconds)
        status = requests.get(url + f"/api/jobs/{jid}", timeout=10).json()["progress"]
        requests.post(url + f"/api/jobs/{jid}/cancel", timeout=30)
    finally:
        done.set()
        proc.terminate()
        proc.wait(30)
    peak = max(m for _, m in samples)
    during = [m for t, m in samples if t >= printing]
    print(f"job: {job.stat().st_size / 1e6:.0f} MB, {moves + 5} lines; upload and check "
          f"{uploaded - t0:.1f} s; start {printing - uploaded:.1f} s")
    print(f"RSS idle {idle:.0f} MB; peak {peak:.0f} MB (while printing {max(during):.0f} MB, "
          f"last {during[-1]:.0f} MB); printed {status['line']} of {status['total_lines']} "
          f"lines in {args.seconds:.0f} s; bar < 250 MB: {'met' if peak < 250 else 'NOT met'}")
    for p in tmp.glob("**/*.gcode"):
        p.unlink()


if __name__ == "__main__":
    main()
