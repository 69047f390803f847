"""Does the link keep the firmware's command window full? `c5x stream` against a simulated board
behind a slow link: every line takes ``--latency-ms`` to arrive and its ``ok`` as long to come
back, the firmware spends ``--work-ms`` on each command, and ``--in-flight`` commands may be
unanswered at once (Marlin's ADVANCED_OK dialect).

    nice -n 10 python benchmarks/bench_window.py [--lines 8000] [--repeat 3] [--latency-ms 1]
        [--work-ms 0.2] [--in-flight 4] [--daemon] [--repo CHECKOUT] [--instructions]

A host that answers every ``ok`` at once keeps ``in_flight`` lines on the way all the time:
``in_flight`` lines per round trip (``2 × latency + work``), 4 per 2.2 ms = 1,818 lines/s with
the defaults. The figure is the share of that ideal the host reaches (bar: 94 %); the slack is
the host's reaction time (from an ``ok`` arriving to the next line leaving) plus the
simulator's own lateness, which it measures and which is printed too (it counts against the
host). ``--daemon`` streams the same file as a job through a running c5xd instead (its link on
its own thread), the printer being the same simulator process.

The simulator and the streamer each run in their own process; the load average is printed with
the result, since on a shared machine other work weighs on both. So is the host's CPU per line:
the ``c5x stream`` process's CPU time (user and system, from the kernel's accounting of the
finished child) less that of streaming 10 lines (start-up, imports, the handshake), over the
lines; and the streamer's own CPU per line in-process (``benchmarks/streamer_cpu.py``: no I/O, no
waiting). CPU time too moves with the load (a shared core, cold caches after every wait); with
``--instructions`` (two minutes more) the streamer's machine instructions per line are counted
under callgrind, the one figure the load cannot move. ``--repo`` runs another checkout's
``c5x stream`` and streamer (a before/after with the same simulator and bench).
``benchmarks/window_trace.py`` splits a line's cycle into its parts (the ``ok``'s way to the host,
the host, the line's way back, the simulator), from both processes' timestamps.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from simulator_first import add_arguments as add_sim_arguments, prioritise, priority  # noqa: E402


def job(n: int) -> str:
    # short moves with all five axes: ~40 bytes a line, far under what the latency allows
    return "\n".join(f"G1 X{100 + (i % 400) * 0.125:.3f} Y{100 + (i % 331) * 0.1:.3f} "
                     f"A{(i % 60) * 0.5:.1f} B{(i * 3) % 360:.1f} F6000" for i in range(n)) + "\n"


def start_sim(args) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen([sys.executable, "-m", "clients.cli", "simulate", "--dialect", "marlin",
                             "--latency-ms", str(args.latency_ms), "--work-ms", str(args.work_ms)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: prioritise(args.sim_sched, args.sim_nice))
    port = proc.stdout.readline().strip()
    if not port:
        raise SystemExit(f"the simulator did not start: {proc.stderr.read()}")
    args.sim_priority = priority(proc.pid)
    return proc, port


def stop_sim(proc: subprocess.Popen) -> dict:
    proc.terminate()
    _, err = proc.communicate(timeout=30)
    for line in reversed(err.splitlines()):
        if line.startswith("{"):
            return json.loads(line)
    return {}


def c5x_stream(repo: Path, path: str, port: str, in_flight: int) -> tuple[dict, float]:
    """`c5x stream` of ``repo``: its summary and the CPU seconds it used (user, system)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    out = subprocess.run([sys.executable, "-m", "clients.cli", "stream", path, "--port", port,
                          "--in-flight", str(in_flight), "--quiet"], cwd=repo,
                         env={**os.environ, "PYTHONPATH": str(repo)},
                         capture_output=True, text=True, timeout=900)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if out.returncode != 0:
        raise SystemExit(f"c5x stream failed: {out.stdout} {out.stderr}")
    cpu = (after.ru_utime - before.ru_utime, after.ru_stime - before.ru_stime)
    return json.loads(out.stdout), cpu


def via_stream(path: str, port: str, in_flight: int, repo: Path) -> tuple[float, tuple]:
    summary, cpu = c5x_stream(repo, path, port, in_flight)
    return summary["lines"] / summary["seconds"], cpu


def via_daemon(path: str, port: str, in_flight: int, repo: Path,
               launcher: tuple[str, ...] = (sys.executable, "-m", "c5xd.main")) -> tuple[float, None]:
    """The file as a job through ``repo``'s c5xd (started by ``launcher``, given its flags)."""
    import requests
    with tempfile.TemporaryDirectory() as state:
        config = Path(state) / "c5xd.yaml"
        config.write_text(f"printer:\n  port: {port}\n  in_flight: {in_flight}\n"
                          "queue:\n  autostart: true\n")
        daemon = subprocess.Popen([*launcher, "--config", str(config),
                                   "--port", "0", "--state-dir", state, "--log-level", "WARNING"],
                                  cwd=repo, stdout=subprocess.PIPE, text=True,
                                  env={**os.environ, "PYTHONPATH": str(repo)})
        try:
            url = re.search(r"listening on (http://\S+)", daemon.stdout.readline()).group(1)
            while requests.get(url + "/api/c5xd/printer").json()["state"] != "idle":
                time.sleep(0.1)
            with open(path, "rb") as f:
                job_id = requests.post(url + "/api/jobs", files={"gcode": ("w.gcode", f)},
                                       data={"print": "true"}).json()["id"]
            while (j := requests.get(f"{url}/api/jobs/{job_id}").json())["state"] not in (
                    "done", "failed", "cancelled"):
                time.sleep(0.2)
            if j["state"] != "done":
                raise SystemExit(f"the job ended {j['state']}: {j['reason']}")
            stats = j["report"]["print"]
            return stats["lines"] / stats["link_seconds"], None
        finally:
            daemon.terminate()
            daemon.wait(30)


def streamer_cpu(repo: Path, *how: str) -> str:
    """The in-process figure (benchmarks/streamer_cpu.py) for ``repo``'s streamer."""
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "streamer_cpu.py"),
                          "--repeat", "3", "--repo", str(repo), *how], capture_output=True,
                         text=True, timeout=1800)
    if out.returncode != 0:
        return f"(not measured: {out.stderr.strip().splitlines()[-1:]})"
    return out.stdout.strip().split(": ", 1)[-1]


def main(args) -> int:
    ideal = args.in_flight / ((2 * args.latency_ms + args.work_ms) / 1000.0)
    with tempfile.NamedTemporaryFile("w", suffix=".gcode", delete=False) as f:
        f.write(job(args.lines))
    with tempfile.NamedTemporaryFile("w", suffix=".gcode", delete=False) as short:
        short.write(job(10))
    repo = Path(args.repo).resolve()
    rates, lateness, cpus, start_cpus = [], [], [], []
    try:
        for _ in range(args.repeat):
            for name, into in ((f.name, cpus), (short.name, start_cpus)):
                if args.daemon and into is start_cpus:
                    continue
                sim, port = start_sim(args)
                try:
                    rate, cpu = (via_daemon if args.daemon else via_stream)(
                        name, port, args.in_flight, repo)
                    if into is cpus:
                        rates.append(rate)
                    into.append(cpu)
                finally:
                    late = stop_sim(sim).get("output_lateness") or {}
                    if into is cpus:
                        lateness.append(late)
    finally:
        os.unlink(f.name)
        os.unlink(short.name)
    rate = statistics.median(rates)
    late = [x["mean_ms"] for x in lateness if x.get("mean_ms") is not None]
    early = [x["woken_early_us"] for x in lateness if x.get("woken_early_us") is not None]
    who = "c5xd (the link on its own thread)" if args.daemon else "c5x stream"
    print(f"{who}, {args.lines} lines, {args.in_flight} in flight, latency {args.latency_ms} ms "
          f"each way, firmware work {args.work_ms} ms per command")
    print(f"ideal {ideal:.0f} lines/s; measured {rate:.0f} lines/s (median of {args.repeat}: "
          f"{', '.join(f'{r:.0f}' for r in rates)})")
    print(f"simulator's own lateness sending: mean {statistics.mean(late) if late else float('nan'):.3f}"
          f" ms per line (counts against the host)"
          + (f"; it woke {', '.join(f'{e:.0f}' for e in early)} µs early and spun" if early else ""))
    print(f"simulator at {args.sim_priority}, the host streaming at nice {os.nice(0)}")
    if not args.daemon:
        def per_line(k: int) -> list[float]:
            start = statistics.median(c[k] for c in start_cpus)
            return [1e6 * (c[k] - start) / (args.lines - 10) for c in cpus]
        user, system = per_line(0), per_line(1)
        total = [u + s for u, s in zip(user, system)]
        print(f"host CPU per line, c5x stream: {statistics.median(total):.1f} µs = user "
              f"{statistics.median(user):.1f} + system {statistics.median(system):.1f} (median; "
              f"runs {', '.join(f'{x:.1f}' for x in total)}; its start-up, "
              f"{statistics.median(sum(c) for c in start_cpus):.2f} s, taken off)")
        print(f"the streamer alone, in-process: {streamer_cpu(repo)}")
        if args.instructions:
            print(f"the streamer alone, instructions: {streamer_cpu(repo, '--instructions')}")
    share = rate / ideal
    print(f"window kept full: {100 * share:.1f} % of the ideal (bar 94 %): "
          f"{'yes' if share >= 0.94 else 'NO'};  load average {os.getloadavg()[0]:.1f} on "
          f"{os.cpu_count()} cores")
    return 0


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--lines", type=int, default=8000)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--latency-ms", type=float, default=1.0)
    p.add_argument("--work-ms", type=float, default=0.2)
    p.add_argument("--in-flight", type=int, default=4)
    p.add_argument("--repo", default=str(ROOT),
                   help="the c5xd checkout whose `c5x stream` (or daemon) runs (default: this one)")
    p.add_argument("--instructions", action="store_true",
                   help="also count the streamer's instructions per line under callgrind")
    add_sim_arguments(p)
    p.add_argument("--daemon", action="store_true",
                   help="stream as a job through a c5xd daemon instead of c5x stream")
    sys.exit(main(p.parse_args()))
