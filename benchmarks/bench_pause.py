"""How long a pause takes to answer and to stop the nozzle (issue 27's bars: the answer under
1 s, the nozzle stopped within ``printer.motion_ahead`` + the longest move).

    python benchmarks/bench_pause.py [--move-s 6] [--motion-ahead 2] [--compare]

A daemon (``python -m c5xd.main``, the simulator at speed 1, so a move takes its real time)
prints moves of ``--move-s`` seconds each; once two of them have run the bench posts
``/api/printer/pause`` and times its answer, then polls the status until it says ``paused``
(the moves already planned ran out, then the lift: its time at the pause's Z feed is taken off
for ``stopped_after_s``). ``--compare`` runs it again with
``printer.motion_ahead`` at its maximum (600 s: the lines in flight bounded by count alone, as
before the motion clock) in the same run, for a before/after on the same machine.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import requests

REPO = Path(__file__).resolve().parents[1]


def moves(n: int, move_s: float) -> bytes:
    feed = 40 / move_s * 60        # 40 mm a move
    lines = ["G21", "G90", "M83", "G28", "G1 X0 Y0 Z53 F3000", "M400"]
    lines += [f"G1 X{40 if i % 2 == 0 else 0} Y0 F{feed:g}" for i in range(n)]
    return ("\n".join(lines) + "\n").encode()


def run(move_s: float, motion_ahead: float) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        config = Path(tmp) / "c5xd.yaml"
        config.write_text(f"printer:\n  motion_ahead: {motion_ahead}\n")
        env = {**os.environ, "PYTHONPATH": str(REPO)}
        proc = subprocess.Popen(
            [sys.executable, "-m", "c5xd.main", "--simulate", "--sim-speed", "1", "--port", "0",
             "--config", str(config), "--state-dir", str(Path(tmp) / "state"),
             "--log-level", "WARNING"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
            text=True, env=env, cwd=REPO)
        try:
            url = re.search(r"listening on (http://\S+)", proc.stdout.readline()).group(1)

            def status():
                return requests.get(url + "/api/c5xd/printer", timeout=30).json()
            while status()["connection"] != "connected":
                time.sleep(0.1)
            job = requests.post(url + "/api/jobs", files={"gcode": ("m.gcode", moves(30, move_s))},
                                timeout=30).json()
            requests.post(url + f"/api/jobs/{job['id']}/start", timeout=30)
            while not ((s := status())["job"] and s["job"]["line"] >= 8):
                time.sleep(0.1)
            t0 = time.monotonic()
            resp = requests.post(url + "/api/printer/pause", timeout=600)
            answered = time.monotonic() - t0
            # paused, or the job's end came first (every move of it was already planned)
            while (s := status())["state"] != "paused" and s["job"] is not None:
                time.sleep(0.05)
            paused = time.monotonic() - t0
            # "paused" comes once the lift is done: its time (Z at the pause's z_feed, 600
            # mm/min) is not the moves' the pause waited for
            lift = 0.0
            if s["state"] == "paused" and s["job"]["paused_at"]:
                lift = (s["position"]["Z"] - s["job"]["paused_at"]["Z"]) / (600 / 60)
            return {"stopped_after_s": round(paused - lift, 2), "lift_s": round(lift, 2),"motion_ahead_s": motion_ahead, "move_s": move_s,
                    "status": resp.status_code, "answered_ms": round(answered * 1000, 1),
                    "paused_after_s": round(paused, 2),
                    "job_ended_first": s["state"] != "paused",
                    "bound_s": round(motion_ahead + move_s, 1),
                    "load": round(os.getloadavg()[0], 1)}
        finally:
            proc.terminate()
            proc.wait(30)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--move-s", type=float, default=6.0)
    p.add_argument("--motion-ahead", type=float, default=2.0)
    p.add_argument("--compare", action="store_true",
                   help="also with the motion clock out of the way (motion_ahead 600 s)")
    args = p.parse_args()
    results = [run(args.move_s, args.motion_ahead)]
    if args.compare:
        results.append(run(args.move_s, 600.0))
    for r in results:
        print(json.dumps(r))
    first = results[0]
    ok = (first["answered_ms"] < 1000 and not first["job_ended_first"]
          and first["stopped_after_s"] <= first["bound_s"] + 1)
    print("bar (answer < 1 s, paused within motion_ahead + a move):", "met" if ok else "NOT met")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
