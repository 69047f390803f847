"""Streaming throughput: `c5x stream` against Printrun's printcore, on the same simulator.

    python benchmarks/bench_stream.py [--lines 20000] [--repeat 3] [--in-flight 4] [--dialect rrf]

Runs, in one go:
1. the simulator (`c5x simulate`, its own process, no motion time) on a pty;
2. `c5x stream FILE --port PTY` (its own process) — lines per second from its JSON summary;
3. printcore (Printrun's host core, one line in flight) on the same file and the same simulator;
4. both again against a simulator throttled to 250000 baud (8N1: 25000 bytes/s each way), and
   the fraction of the link's byte capacity each kept busy.

Each figure is the median of ``--repeat`` runs, interleaved, so that other work on a shared
machine weighs on both sides alike; the load average is printed with the result.

printcore is not a dependency of c5xd: this script installs it with
``pip install --no-deps printrun`` when it is missing (and says so), or skips it with --no-printcore.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BAUD = 250000


def job(n: int) -> list[str]:
    """A plausible 5-axis print: ~30-byte moves with all five axes and extrusion."""
    return [f"G1 X{100 + (i % 400) * 0.125:.3f} Y{100 + (i % 331) * 0.1:.3f} Z{40 + (i % 50) * 0.01:.2f} "
            f"A{(i % 60) * 0.5:.1f} B{(i * 3) % 360:.1f} E0.0123" for i in range(n)]


def start_sim(*extra) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen([sys.executable, "-m", "clients.cli", "simulate", *extra], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    port = proc.stdout.readline().strip()
    if not port:
        raise SystemExit("the simulator did not start")
    return proc, port


def c5x_stream(path: str, port: str, in_flight: int) -> dict:
    out = subprocess.run([sys.executable, "-m", "clients.cli", "stream", path, "--port", port,
                          "--in-flight", str(in_flight), "--quiet"], cwd=ROOT,
                         capture_output=True, text=True, timeout=900)
    if out.returncode != 0:
        raise SystemExit(f"c5x stream failed: {out.stdout} {out.stderr}")
    return json.loads(out.stdout)


def ensure_printcore():
    try:
        from printrun.printcore import printcore  # noqa: F401
        return True
    except ImportError:
        print("printrun is not installed: running `pip install --no-deps printrun` for the "
              "comparison (it is not a c5xd dependency)", flush=True)
        done = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                               "printrun"], capture_output=True, text=True)
        if done.returncode != 0:
            print(f"could not install printrun: {done.stderr.strip()[-300:]}")
            return False
        return True


def printcore_stream(lines: list[str], port: str) -> dict:
    import logging
    logging.disable(logging.WARNING)
    from printrun import gcoder
    from printrun.printcore import printcore

    core = printcore()
    sent_bytes = [0]
    core.sendcb = lambda command, gline: sent_bytes.__setitem__(0, sent_bytes[0] + len(command) + 1)
    core.connect(port, BAUD)
    end = time.monotonic() + 10
    while not core.online and time.monotonic() < end:
        time.sleep(0.01)
    if not core.online:
        raise SystemExit("printcore did not come online")
    finished = threading.Event()
    core.endcb = finished.set
    gcode = gcoder.LightGCode(lines)
    start = time.monotonic()
    core.startprint(gcode)
    finished.wait(timeout=1800)
    seconds = time.monotonic() - start
    for _ in range(50):     # printcore's disconnect races its own sender thread's start
        try:
            core.disconnect()
            break
        except RuntimeError:
            time.sleep(0.1)
    return {"lines": len(lines), "seconds": round(seconds, 3),
            "lines_per_second": round(len(lines) / seconds, 1), "bytes_sent": sent_bytes[0]}


def utilisation(result: dict) -> float:
    return result["bytes_sent"] * 10.0 / (result["seconds"] * BAUD)


def median_run(runs: list[dict]) -> dict:
    """The run with the median lines per second (others' load on a shared machine is noise)."""
    ranked = sorted(runs, key=lambda r: r["lines_per_second"])
    best = dict(ranked[len(ranked) // 2])
    best["runs_lines_per_second"] = [r["lines_per_second"] for r in runs]
    return best


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--lines", type=int, default=20000, help="lines per c5x stream run")
    ap.add_argument("--printcore-lines", type=int, default=5000, help="lines per printcore run")
    ap.add_argument("--baud-lines", type=int, default=5000, help="lines for the 250000-baud runs")
    ap.add_argument("--repeat", type=int, default=3, help="runs of each; the median is reported")
    ap.add_argument("--in-flight", type=int, default=4)
    ap.add_argument("--dialect", default="rrf", choices=["rrf", "marlin"])
    ap.add_argument("--no-printcore", action="store_true")
    args = ap.parse_args()
    have_printcore = not args.no_printcore and ensure_printcore()
    lines = job(max(args.lines, args.printcore_lines, args.baud_lines))
    report = {"machine": f"{os.cpu_count()} cpus", "load_average_before": os.getloadavg()[0],
              "in_flight": args.in_flight, "dialect": args.dialect, "repeat": args.repeat}
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "job.gcode")
        with open(path, "w") as f:
            f.write("\n".join(lines[:args.lines]) + "\n")
        baud_path = os.path.join(tmp, "baud.gcode")
        with open(baud_path, "w") as f:
            f.write("\n".join(lines[:args.baud_lines]) + "\n")

        proc, port = start_sim("--dialect", args.dialect)
        try:        # interleaved, so both see the same load on a shared machine
            ours, theirs = [], []
            for _ in range(args.repeat):
                ours.append(c5x_stream(path, port, args.in_flight))
                if have_printcore:
                    theirs.append(printcore_stream(lines[:args.printcore_lines], port))
            report["c5x_stream"] = median_run(ours)
            if have_printcore:
                report["printcore"] = median_run(theirs)
                report["speedup"] = round(report["c5x_stream"]["lines_per_second"]
                                          / report["printcore"]["lines_per_second"], 1)
        finally:
            proc.terminate()
            proc.wait()

        proc, port = start_sim("--dialect", args.dialect, "--baud", str(BAUD))
        try:
            runs = [c5x_stream(baud_path, port, args.in_flight) for _ in range(args.repeat)]
            for r in runs:
                r["link_utilisation"] = round(utilisation(r), 3)
            report["c5x_stream_250000_baud"] = median_run(runs)
            if have_printcore:
                theirs = printcore_stream(lines[:args.baud_lines], port)
                theirs["link_utilisation"] = round(utilisation(theirs), 3)
                report["printcore_250000_baud"] = theirs
        finally:
            proc.terminate()
            proc.wait()
    report["load_average_after"] = os.getloadavg()[0]

    print(json.dumps(report, indent=2))
    use = report["c5x_stream_250000_baud"]["link_utilisation"]
    ok = use >= 0.9 and ("speedup" not in report or report["speedup"] >= 10)
    print(f"speed-up over printcore: {report.get('speedup', 'n/a')}x (bar 10x); "
          f"250000-baud link use: {use:.1%} (bar 90%) -> {'PASS' if ok else 'FAIL'}"
          f" (load average {report['load_average_before']:.1f} -> {report['load_average_after']:.1f}"
          f" on {os.cpu_count()} cpus)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
