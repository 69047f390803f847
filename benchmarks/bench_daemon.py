"""Daemon responsiveness: GET status latency under load while a large job slices and another
streams, and the longest gap between lines streamed to the printer meanwhile.

    python benchmarks/bench_daemon.py [--clients 50] [--sim-speed 1] [--moves 12000]

Runs a real ``c5xd`` in a subprocess, its printer the simulator in another (``c5x simulate``;
``--in-process-sim`` runs it inside the daemon instead, as ``c5xd --simulate`` does). First an idle baseline (the same clients, the
printer idle, nothing slicing), then the loaded run: a plain G-code job of short moves streams
(the simulator executes them in real time, ``--sim-speed 1``) while a large conformal job
slices in a worker; ``--clients`` concurrent clients GET ``/api/c5xd/printer`` for as long as both
are going on, each every ``--interval`` seconds (default 50 ms, a dashboard polling at 20 Hz:
1000 requests/s in all; ``--interval 0`` sends back to back and measures saturation, where the
latency is mostly queueing behind the other clients). Bars: p99 <= 20 ms, longest line gap <= 50 ms. Note the clients run
on the same machine as the daemon and its slicing worker (2 cores here), so they compete.

    nice -n 10 python benchmarks/bench_daemon.py --stream-first [--flood 1000] [--phase 6]

The bars of "the stream comes first" (issue 17, item 8): a job of short moves streams the whole
time (the firmware wants a line every 2 ms: about 500 lines/s), and its rate is measured
(lines acknowledged per second, from the daemon's own count) in phases of ``--phase`` seconds:
no clients (the idle rate), 50 clients polling status at 20 Hz (status p99 <= 20 ms), 200
clients likewise, then ``--flood`` G-code submissions as fast as the daemon takes them (16 at a
time; a 429 is waited out and sent again). Bars: every loaded phase keeps >= 95 % of the idle
rate, and no gap between two lines sent exceeds 50 ms over the whole print. The clients run in
this process, which lowers its own CPU priority (``--client-nice``, default 10 more) once the
daemon and the simulator have started, so the figures measure the daemon, not the clients. The
status p99 is timed by one more client at the daemon's priority (``status_probe.py``, polling
at the same rate), since a client starved of CPU counts its own wait as latency; the load
clients' own figure is printed beside it. The simulated printer runs first (SCHED_FIFO where
allowed, ``--sim-sched``; see ``simulator_first.py``): a real board does not share the host's
CPU. ``--daemon-repo DIR`` runs c5xd from another checkout (the daemon as it was: before and
after with the same script in the same session).
"""
from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import aiohttp
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))
from simulator_first import add_arguments as add_sim_arguments, prioritise, priority  # noqa: E402
EXAMPLE = REPO / "examples" / "buzzer"
BIG_SETTINGS = {"pattern": "contour", "width": 0.3, "layer_height": 0.15, "speed": 20,
                "max_segment": 0.05}


def start_daemon(state_dir: str, sim_speed: float, in_process: bool, repo: Path = REPO,
                 sim_first: tuple[str, int] | None = None, extra: tuple[str, ...] = ()):
    """The daemon, and the simulated printer in its own process (as a real printer is its own
    machine; ``sim_first``: its priority, see simulator_first.py) unless ``in_process`` (the
    ``--simulate`` mode, simulator on the daemon's link thread). ``repo``: the c5xd tree both
    run from (another checkout measures the daemon as it was, with this same script); ``extra``:
    more of the daemon's options."""
    procs = []
    env = {**os.environ, "PYTHONPATH": str(repo)}
    args = [sys.executable, "-m", "c5xd.main", "--port", "0", "--state-dir", state_dir,
            "--log-level", "WARNING", *extra]
    if in_process:
        args += ["--simulate", "--sim-speed", str(sim_speed)]
    else:
        sim = subprocess.Popen([sys.executable, "-m", "clients.cli", "simulate", "--sim-speed",
                                str(sim_speed)], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                               text=True, cwd=repo, env=env,
                               preexec_fn=(lambda: prioritise(*sim_first)) if sim_first else None)
        procs.append(sim)
        config = Path(state_dir) / "c5xd.yaml"
        config.write_text(f"printer:\n  port: {sim.stdout.readline().strip()}\n")
        args += ["--config", str(config)]
    daemon = subprocess.Popen(args, stdout=subprocess.PIPE, text=True, cwd=repo, env=env)
    procs.insert(0, daemon)
    m = re.search(r"listening on (http://\S+)", daemon.stdout.readline())
    if not m:
        for p in procs:
            p.kill()
        sys.exit("c5xd did not start")
    return procs, m.group(1)


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


PACE = 500     # lines/s the firmware takes short_moves at: one 2 ms move a line


def short_moves(n: int) -> bytes:
    # 0.2 mm moves at 100 mm/s: 2 ms each, so the firmware wants a line every 2 ms.
    t = np.arange(n) * 0.2 / 15.0
    x = 100 + 15 * np.cos(t)
    y = 100 + 15 * np.sin(t)
    body = "\n".join(f"G1 X{a:.3f} Y{b:.3f} F6000" for a, b in zip(x, y))
    # No G28 and no travel to the start (G92 says we are there): homing and a long first move
    # are the firmware's own multi-second waits, which would hide the host's gaps.
    return f"G21\nG90\nG92 X{x[0]:.3f} Y{y[0]:.3f} Z5\n{body}\n".encode()


async def hammer(url: str, clients: int, keep_going, interval: float) -> list[float]:
    """``clients`` concurrent clients, each polling every ``interval`` s (0: back to back)."""
    latencies: list[float] = []
    connector = aiohttp.TCPConnector(limit=clients)
    async with aiohttp.ClientSession(connector=connector) as session:
        async def client(k: int):
            await asyncio.sleep(interval * k / clients)  # spread the clients over the period
            while await keep_going():
                t0 = time.perf_counter()
                async with session.get(url + "/api/c5xd/printer") as resp:
                    await resp.read()
                    assert resp.status == 200
                dt = time.perf_counter() - t0
                latencies.append(dt)
                if interval:
                    await asyncio.sleep(max(0.0, interval - dt))
        await asyncio.gather(*(client(k) for k in range(clients)))
    return latencies


def json_getter(session, url: str):
    async def get(path):
        async with session.get(url + path) as r:
            return await r.json()
    return get


def summary(lat: list[float]) -> str:
    a = np.asarray(lat) * 1000
    return (f"n={len(a)}  p50={np.percentile(a, 50):.2f} ms  p99={np.percentile(a, 99):.2f} ms  "
            f"max={a.max():.2f} ms")


async def main(args) -> int:
    with tempfile.TemporaryDirectory() as state:
        procs, url = start_daemon(state, args.sim_speed, args.in_process_sim)
        try:
            async with aiohttp.ClientSession() as s:
                get = json_getter(s, url)
                while (await get("/api/c5xd/printer"))["connection"] != "connected":
                    await asyncio.sleep(0.1)
                await asyncio.sleep(args.settle)  # the slicing workers' forkserver warms up

                end = time.monotonic() + args.baseline

                async def baseline_going():
                    return time.monotonic() < end
                base = await hammer(url, args.clients, baseline_going, args.interval)
                print(f"idle baseline, {args.clients} clients every {args.interval * 1000:.0f} ms:   "
                      f"{summary(base)}")

                form = aiohttp.FormData()
                form.add_field("gcode", short_moves(args.moves), filename="moves.gcode")
                async with s.post(url + "/api/jobs", data=form) as r:
                    stream_job = (await r.json())["id"]
                while (await get(f"/api/jobs/{stream_job}"))["state"] != "printing":
                    await asyncio.sleep(0.05)
                form = aiohttp.FormData()
                form.add_field("mesh", (EXAMPLE / "buzzer.stl").read_bytes(), filename="buzzer.stl")
                form.add_field("boundary", (EXAMPLE / "boundary.json").read_bytes(),
                               filename="boundary.json")
                form.add_field("settings", json.dumps(BIG_SETTINGS))
                t_submit, wall_submit = time.monotonic(), time.time()
                async with s.post(url + "/api/jobs", data=form) as r:
                    big = await r.json()
                    assert r.status == 201, big
                while (await get(f"/api/jobs/{big['id']}"))["state"] == "queued":
                    await asyncio.sleep(0.02)

                state = {"checked": 0.0, "going": True}

                async def loaded_going():
                    # both conditions re-checked every 0.2 s, by one client at a time
                    now = time.monotonic()
                    if now - state["checked"] > 0.2:
                        state["checked"] = now
                        a = (await get(f"/api/jobs/{big['id']}"))["state"]
                        b = (await get(f"/api/jobs/{stream_job}"))["state"]
                        state["going"] = a == "slicing" and b == "printing"
                    return state["going"]
                t0, cpu0 = time.monotonic(), cpu_seconds(procs[0].pid)
                loaded = await hammer(url, args.clients, loaded_going, args.interval)
                window = time.monotonic() - t0
                cpu = cpu_seconds(procs[0].pid) - cpu0
                print(f"slicing + streaming, {args.clients} clients: {summary(loaded)}  "
                      f"({len(loaded) / window:.0f} req/s over {window:.1f} s)")
                print(f"daemon process CPU meanwhile: {100 * cpu / window:.0f}% of one core "
                      f"({1e6 * cpu / max(1, len(loaded)):.0f} us per request, streaming included;"
                      f" machine load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")

                while (await get(f"/api/jobs/{big['id']}"))["state"] == "slicing":
                    await asyncio.sleep(0.1)
                big_job = await get(f"/api/jobs/{big['id']}")
                print(f"large job: {big_job['state']} after {time.monotonic() - t_submit:.1f} s"
                      f" ({(big_job.get('report') or {}).get('slicing', {}).get('points', '?')} points)"
                      + (f": {big_job['reason']}" if big_job["state"] == "failed" else ""))
                status = await get("/api/c5xd/printer")
                if status["job"]:
                    print(f"streaming job: line {status['job']['line']} of "
                          f"{status['job']['total_lines']} when the slicing ended")
                    async with s.post(url + f"/api/jobs/{stream_job}/cancel") as r:
                        await r.read()
                job = await get(f"/api/jobs/{stream_job}")
                stats = (job.get("report") or {}).get("print", {})
                print(f"streaming job {job['state']}: longest gap between lines sent "
                      f"{stats.get('max_line_gap_ms', float('nan')):.1f} ms, longest delay from "
                      f"an ok to the next line {stats.get('max_send_delay_ms', float('nan')):.1f} ms"
                      f", over {stats.get('acked')} lines in {stats.get('seconds')} s; the longest gap"
                      f" after line {(stats.get('max_line_gap_at') or ['?'])[0]}, "
                      f"{(stats.get('max_line_gap_at') or [0, 0])[1] - wall_submit:+.1f} s from the "
                      f"large job's submission")
                lag = (await get("/healthz"))["loop_lag_ms"]["max"]
                print(f"event loop: longest lag since start-up {lag:.1f} ms")
                p99 = np.percentile(np.asarray(loaded) * 1000, 99)
                # The host's part of a gap is the wait from an "ok" (room in the firmware's
                # buffer) to the next line; the rest of a raw gap is the firmware busy moving.
                gap = stats.get("max_line_gap_ms", 1e9)
                host = stats.get("max_send_delay_ms", 1e9)
                print(f"bars: p99 {p99:.2f} ms <= 20 ms: {'yes' if p99 <= 20 else 'NO'};  "
                      f"line gap {gap:.1f} ms <= 50 ms: {'yes' if gap <= 50 else 'NO'} "
                      f"(host's part {host:.1f} ms);  "
                      f"loaded/idle p99 ratio {p99 / np.percentile(np.asarray(base) * 1000, 99):.2f}")
        finally:
            for proc in procs:
                proc.terminate()
                proc.wait(30)
    return 0


def status_probe(url: str, seconds: float, interval: float) -> dict:
    """benchmarks/status_probe.py's latencies (run from a thread at the daemon's priority)."""
    out = subprocess.run([sys.executable, str(REPO / "benchmarks" / "status_probe.py"), url,
                          "--seconds", str(seconds), "--interval", str(interval)],
                         capture_output=True, text=True, timeout=seconds + 120)
    if out.returncode != 0:
        raise SystemExit(f"the status probe failed: {out.stderr.strip()}")
    return json.loads(out.stdout)


def small_gcode(k: int) -> bytes:
    return ("; flood job %d\nG21\nG90\n" % k + "".join(
        f"G1 X{i % 40} Y{(i * 7) % 40} F3000\n" for i in range(20))).encode()


async def flood(url: str, n: int, concurrency: int = 16) -> tuple[int, int, float]:
    """``n`` G-code submissions, ``concurrency`` at a time; (accepted, 429s waited out, s)."""
    accepted, busy, t0 = 0, 0, time.monotonic()
    todo = iter(range(n))
    async with aiohttp.ClientSession(connector=aiohttp.TCPConnector(limit=concurrency)) as session:
        async def worker():
            nonlocal accepted, busy
            for k in todo:
                while True:
                    form = aiohttp.FormData()
                    form.add_field("gcode", small_gcode(k), filename=f"flood{k}.gcode")
                    async with session.post(url + "/api/jobs", data=form) as r:
                        await r.read()
                        if r.status == 429:
                            busy += 1
                            await asyncio.sleep(0.05)
                            continue
                        assert r.status == 201, r.status
                        accepted += 1
                        break
        await asyncio.gather(*(worker() for _ in range(concurrency)))
    return accepted, busy, time.monotonic() - t0


async def stream_first(args) -> int:
    with tempfile.TemporaryDirectory() as state:
        procs, url = start_daemon(state, args.sim_speed, args.in_process_sim,
                                  Path(args.daemon_repo), (args.sim_sched, args.sim_nice))
        if not args.in_process_sim:
            print(f"c5xd from {args.daemon_repo}; its simulated printer at "
                  f"{priority(procs[1].pid)}, the daemon at nice {os.nice(0)}")
        # Linux keeps a nice value per thread: a thread made now keeps the daemon's priority
        # after this one lowers its own, and the status probe is started from it
        launcher = ThreadPoolExecutor(1)
        launcher.submit(int).result()
        os.nice(args.client_nice)   # the clients below the daemon and the simulator
        try:
            async with aiohttp.ClientSession() as s:
                get = json_getter(s, url)
                while (await get("/api/c5xd/printer"))["state"] != "idle":
                    await asyncio.sleep(0.1)
                await asyncio.sleep(args.settle)
                form = aiohttp.FormData()
                form.add_field("gcode", short_moves(args.moves), filename="moves.gcode")
                form.add_field("print", "true")
                async with s.post(url + "/api/jobs", data=form) as r:
                    stream_job = (await r.json())["id"]
                while (await get(f"/api/jobs/{stream_job}"))["state"] != "printing":
                    await asyncio.sleep(0.05)
                await asyncio.sleep(2.0)        # past the start: the firmware's buffer is full

                async def line():
                    return (await get("/api/c5xd/printer"))["job"]["line"]

                phases = []      # (name, wall-clock start)

                async def phase(name, load):
                    """The stream's rate while ``load`` runs (for at least --phase seconds)."""
                    phases.append((name, time.time()))
                    l0, t0 = await line(), time.monotonic()
                    out = await load()
                    l1, t1 = await line(), time.monotonic()
                    return (l1 - l0) / (t1 - t0), out, t1 - t0

                def clients(n):
                    async def load():
                        end = time.monotonic() + args.phase

                        async def going():
                            return time.monotonic() < end
                        probe = asyncio.get_running_loop().run_in_executor(
                            launcher, status_probe, url, args.phase, args.interval)
                        lat = await hammer(url, n, going, args.interval)
                        return lat, await probe
                    return load

                async def quiet():
                    await asyncio.sleep(args.phase)
                idle, _, _ = await phase("idle", quiet)
                print(f"stream, no clients: {idle:.0f} lines/s (the idle rate; the firmware's own "
                      f"pace is {PACE} lines/s: on a loaded machine the idle phase falls short too)")
                results = {}
                for n in (50, 200):
                    rate, (lat, probe), took = await phase(f"{n} clients", clients(n))
                    results[n] = (rate, lat, probe)
                    print(f"stream, {n} clients polling every {args.interval * 1000:.0f} ms: "
                          f"{rate:.0f} lines/s ({100 * rate / idle:.1f} % of idle); status "
                          f"{summary(lat)} ({len(lat) / took:.0f} req/s) at the clients' nice "
                          f"{os.nice(0)}; the probe at nice {probe['nice']}: "
                          f"{summary(np.asarray(probe['ms']) / 1000)}")

                async def submissions():
                    return await flood(url, args.flood)
                rate_f, (accepted, busy, took), _ = await phase("flood", submissions)
                print(f"stream, {args.flood} submissions: {rate_f:.0f} lines/s ({100 * rate_f / idle:.1f}"
                      f" % of idle); {accepted} accepted in {took:.1f} s "
                      f"({accepted / took:.0f}/s, {busy} answered 429 and sent again)")
                async with s.post(url + f"/api/jobs/{stream_job}/cancel") as r:
                    await r.read()
                while (job := await get(f"/api/jobs/{stream_job}"))["state"] not in (
                        "cancelled", "failed", "done"):
                    await asyncio.sleep(0.1)
                stats = (job.get("report") or {}).get("print", {})
                gap = stats.get("max_line_gap_ms", float("nan"))
                at = (stats.get("max_line_gap_at") or [None, 0])[1]
                during = [n for n, t in phases if t <= at]
                print(f"the longest gap came {'during ' + during[-1] if during else 'before the phases'}")
                print(f"longest gap between two lines sent over the whole print: {gap:.1f} ms "
                      f"(host's part, ok to next line: {stats.get('max_send_delay_ms', float('nan')):.1f}"
                      f" ms), {stats.get('acked')} lines")
                p99 = np.percentile(np.asarray(results[50][2]["ms"]), 99)
                p99_load = np.percentile(np.asarray(results[50][1]) * 1000, 99)
                worst = min(results[50][0], results[200][0], rate_f) / idle
                least = min(results[50][0], results[200][0], rate_f) / PACE
                print(f"the slowest loaded phase: {100 * least:.1f} % of the firmware's pace")
                print(f"bars: stream >= 95 % of idle under load: {100 * worst:.1f} % "
                      f"{'yes' if worst >= 0.95 else 'NO'};  gap <= 50 ms: "
                      f"{'yes' if gap <= 50 else 'NO'};  status p99 at 50 clients {p99:.2f} ms <= 20 ms:"
                      f" {'yes' if p99 <= 20 else 'NO'} (the probe; the load clients' own "
                      f"{p99_load:.2f} ms);  load average {os.getloadavg()[0]:.1f} "
                      f"on {os.cpu_count()} cores")
        finally:
            for proc in procs:
                proc.terminate()
                proc.wait(30)
    return 0


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--clients", type=int, default=50)
    p.add_argument("--sim-speed", type=float, default=1.0)
    p.add_argument("--moves", type=int, default=24000)
    p.add_argument("--baseline", type=float, default=3.0, help="seconds of idle baseline")
    p.add_argument("--settle", type=float, default=5.0, help="seconds to wait after start-up")
    p.add_argument("--in-process-sim", action="store_true",
                   help="run the simulator inside the daemon (c5xd --simulate) instead of in its "
                        "own process")
    p.add_argument("--interval", type=float, default=0.05,
                   help="each client polls every this many seconds (a dashboard at 20 Hz); "
                        "0 = back to back, which measures saturation instead")
    p.add_argument("--stream-first", action="store_true",
                   help="the stream-first bars: the stream's rate idle, at 50 and 200 clients and "
                        "during a submission flood, and the longest line gap")
    p.add_argument("--flood", type=int, default=1000, help="submissions in the flood phase")
    p.add_argument("--phase", type=float, default=6.0, help="seconds per client phase")
    p.add_argument("--daemon-repo", default=str(REPO),
                   help="run c5xd (and the simulator) from this checkout (default: this one)")
    add_sim_arguments(p)
    p.add_argument("--client-nice", type=int, default=10,
                   help="how much lower the clients' CPU priority is than the daemon's")
    args = p.parse_args()
    if args.stream_first:
        args.moves = max(args.moves, 200000)
    sys.exit(asyncio.run(stream_first(args) if args.stream_first else main(args)))
