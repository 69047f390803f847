"""Where the window's time goes, from both sides' timestamps: the bench_window set-up (the
simulator behind a 1 ms link with 0.2 ms of work a command, in its own process under SCHED_FIFO;
``c5x stream`` at this script's nice), each process stamping every ``os.read`` and ``os.write``
on the port with ``time.monotonic_ns`` (one clock for both), the simulator also the time each
``ok`` is due by the link's model.

    nice -n 10 python benchmarks/window_trace.py [--lines 8000] [--in-flight 4] [--repo CHECKOUT]
        [--daemon]

With a window of ``w``, line ``n + w`` goes out when the ``ok`` of line ``n`` comes back, so a
line's cycle (the ``ok`` of line ``n`` written, to the ``ok`` of line ``n + w`` written) is the
ideal ``2 × latency + work`` plus what each part adds; the rate is ``w`` over the mean cycle.
Printed, per part (median, mean, p90, p99 in µs): the ``ok``'s way to the host (the pty, the
kernel waking the host, its event loop until the ``os.read`` returns), the host (that read to the
next line's ``os.write``), the line's way back (the pty, the simulator's wake-up until its
``os.read``), and the simulator (that read to the next ``ok`` written: the model's 2,200 µs, the
firmware's queue when lines come closer than its work, and the simulator's own lateness, shown
apart). Stamping costs each side about a microsecond a call, so the rate comes out a little under
bench_window's. With ``--daemon`` the host is a c5xd streaming the file as a job (its link thread
stamped the same way): the ``ok``'s way to the host then includes the link thread's wait for the
GIL while the daemon's loop runs.
"""
from __future__ import annotations

import argparse
import atexit
import importlib
import os
import pickle
import re
import subprocess
import sys
import tempfile
import time
import types
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from bench_window import job, via_daemon  # noqa: E402
from simulator_first import add_arguments as add_sim_arguments, prioritise  # noqa: E402

_OK = re.compile(rb"ok N(\d+)")
_LINE = re.compile(rb"N(\d+) ")


def _stamped(module: str, out: str, argv: list[str]) -> int:
    """Run ``c5x argv`` with ``module``'s os.read / os.write stamped; the stamps to ``out``."""
    events: list = []
    ns = time.monotonic_ns
    read, write = os.read, os.write

    def stamped_read(fd, n):
        data = read(fd, n)
        events.append((ns(), "r", data))
        return data

    def stamped_write(fd, data):
        t = ns()
        k = write(fd, data)
        events.append((t, "w", bytes(data[:k])))
        return k

    proxy = types.SimpleNamespace(**{k: getattr(os, k) for k in dir(os) if not k.startswith("__")})
    proxy.read, proxy.write = stamped_read, stamped_write
    mod = importlib.import_module(module)
    mod.os = proxy
    if module == "c5xd.sim.server":          # the model's due time of every ok
        say = mod.Simulator._say

        def stamped_say(self, text, at=None):
            say(self, text, at)
            if text.startswith("ok N") and self._out:
                events.append((ns(), "due", (int(text[4:].split()[0]), self._out[-1][0])))
        mod.Simulator._say = stamped_say
    atexit.register(lambda: pickle.dump(events, open(out, "wb")))
    if argv[:1] == ["c5xd"]:
        from c5xd.main import main as daemon
        return daemon(argv[1:])
    from clients.cli import main
    return main(argv)


def _first(events, kind: str, pattern) -> dict[int, int]:
    seen: dict[int, int] = {}
    for t, k, data in events:
        if k == kind:
            for m in pattern.finditer(data):
                seen.setdefault(int(m.group(1)), t)
    return seen


def breakdown(sim_events, host_events, window: int) -> dict[str, np.ndarray]:
    """µs per line for each part of a cycle, lines matched by number (the first and last 200 left
    out: start and end of the stream)."""
    ok_out, ok_in = _first(sim_events, "w", _OK), _first(host_events, "r", _OK)
    line_out, line_in = _first(host_events, "w", _LINE), _first(sim_events, "r", _LINE)
    due = {n: d * 1e9 for t, k, (n, d) in ((t, k, x) for t, k, x in sim_events if k == "due")}
    ns = sorted(n for n in ok_out if n in ok_in and n + window in line_out
                and n + window in line_in and n + window in ok_out and n + window in due)[200:-200]
    a = np.array([(ok_in[n] - ok_out[n], line_out[n + window] - ok_in[n],
                   line_in[n + window] - line_out[n + window],
                   ok_out[n + window] - line_in[n + window],
                   due[n + window] - line_in[n + window],
                   ok_out[n + window] - due[n + window]) for n in ns]) / 1e3
    names = ["ok to the host (pty, wake-up, loop)", "host: ok read to next line written",
             "line to the simulator (pty, wake-up)", "simulator: line read to its ok written",
             "  of which the model (2,200) + queue", "  of which the simulator's lateness"]
    return dict(zip(names, a.T))


def main(args) -> int:
    repo = Path(args.repo).resolve()
    with tempfile.TemporaryDirectory() as tmp:
        gcode, sim_out, host_out = (os.path.join(tmp, f) for f in ("w.gcode", "sim.pkl", "host.pkl"))
        Path(gcode).write_text(job(args.lines))
        sim = subprocess.Popen(
            [sys.executable, __file__, "--stamp", "c5xd.sim.server", sim_out, "--", "simulate",
             "--dialect", "marlin", "--latency-ms", str(args.latency_ms),
             "--work-ms", str(args.work_ms)], cwd=ROOT, stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL, text=True,
            env={**os.environ, "PYTHONPATH": str(ROOT)},
            preexec_fn=lambda: prioritise(args.sim_sched, args.sim_nice))
        port = sim.stdout.readline().strip()
        stamp = [sys.executable, __file__, "--stamp", "c5xd.link.transport", host_out, "--"]
        try:
            if args.daemon:
                via_daemon(gcode, port, args.in_flight, repo, launcher=(*stamp, "c5xd"))
            else:
                out = subprocess.run(
                    [*stamp, "stream", gcode, "--port", port, "--in-flight", str(args.in_flight),
                     "--quiet"], cwd=repo, env={**os.environ, "PYTHONPATH": str(repo)},
                    capture_output=True, text=True, timeout=900)
                if out.returncode != 0:
                    raise SystemExit(f"c5x stream failed: {out.stdout} {out.stderr}")
        finally:
            sim.terminate()
            sim.wait(30)
        parts = breakdown(pickle.load(open(sim_out, "rb")), pickle.load(open(host_out, "rb")),
                          args.in_flight)
    ideal = 2 * args.latency_ms * 1000 + args.work_ms * 1000
    who = "c5xd (a job, the link on its own thread)" if args.daemon else "c5x stream"
    print(f"{who} of {repo}, {args.lines} lines, {args.in_flight} in flight; µs a line "
          f"(median / mean / p90 / p99); load average {os.getloadavg()[0]:.1f}")
    cycle = sum(v for k, v in parts.items() if not k.startswith("  "))
    for name, v in [*parts.items(), ("cycle (ideal %.0f)" % ideal, cycle)]:
        print(f"  {name:40s} {np.median(v):8.1f} {v.mean():8.1f} {np.percentile(v, 90):8.1f} "
              f"{np.percentile(v, 99):8.1f}")
    print(f"window kept full (stamped): {100 * ideal / cycle.mean():.1f} % of the ideal")
    return 0


if __name__ == "__main__":
    if sys.argv[1:2] == ["--stamp"]:          # inside one of the two processes
        sys.exit(_stamped(sys.argv[2], sys.argv[3], sys.argv[sys.argv.index("--") + 1:]))
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--lines", type=int, default=8000)
    p.add_argument("--latency-ms", type=float, default=1.0)
    p.add_argument("--work-ms", type=float, default=0.2)
    p.add_argument("--in-flight", type=int, default=4)
    p.add_argument("--repo", default=str(ROOT), help="the checkout whose `c5x stream` runs")
    p.add_argument("--daemon", action="store_true",
                   help="the host is a c5xd printing the file as a job, not c5x stream")
    add_sim_arguments(p)
    sys.exit(main(p.parse_args()))
