"""Daemon fixtures: the real aiohttp server on a loopback port, in a thread or a subprocess.

The in-thread daemon is the real ``Server`` and ``run_server`` (its own event loop, real sockets,
real worker processes, real simulator pty); tests talk to it over HTTP like any client.
"""
from __future__ import annotations

import asyncio
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import requests

from c5xd.config import load_config
from tests.waiting import holds_for, wait_until  # noqa: F401 (the daemon tests import them here)

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "buzzer"
SIM_SPEED = 200.0
# Coarse beads slice in a third of the example's time: for tests where the tool-path's detail
# is not the point (re-slicing, export, calibration, events).
FAST_SETTINGS = {"pattern": "contour", "width": 1.0, "layer_height": 0.3, "speed": 20}


class Daemon:
    def __init__(self, state_dir: Path, **overrides):
        self.state_dir = state_dir
        # These tests are about printing: their queue starts each job as it is ready. The
        # default (review, then print: nothing prints unasked) is tested with autostart False.
        opts = {"state_dir": str(state_dir), "server.port": 0, "simulator.speed": SIM_SPEED,
                "queue.autostart": True}
        opts.update(overrides)
        self.config = load_config(None, opts)
        self.url = None
        self.server = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        from c5xd.http.server import Server, run_server

        async def main():
            self.loop = asyncio.get_running_loop()
            self.stop_event = asyncio.Event()
            self.server = Server(self.config)

            def ready(url):
                self.url = url
                self._ready.set()
            await run_server(self.server, self.stop_event, ready)
        try:
            asyncio.run(main())
        except BaseException as exc:  # surfaced by start()
            self._error = exc
            self._ready.set()

    def start(self) -> "Daemon":
        self._thread.start()
        if not self._ready.wait(30) or self._error:
            raise RuntimeError(f"daemon did not start: {self._error!r}")
        return self

    def stop(self) -> None:
        if self._thread.is_alive():
            self.loop.call_soon_threadsafe(self.stop_event.set)
            self._thread.join(30)

    # -- HTTP helpers ---------------------------------------------------------------------
    def get(self, path, **kw):
        return requests.get(self.url + path, timeout=30, **kw)

    def post(self, path, **kw):
        return requests.post(self.url + path, timeout=60, **kw)

    def request(self, method, path, **kw):
        return requests.request(method, self.url + path, timeout=60, **kw)

    def wait_state(self, job_id, states, timeout=60.0) -> dict:
        """The job once it is in one of ``states``."""
        states = (states,) if isinstance(states, str) else tuple(states)
        return wait_until(lambda: self.get(f"/api/jobs/{job_id}").json(),
                          f"job {job_id} to reach {states}", timeout,
                          until=lambda job: job["state"] in states)

    def wait_connected(self, timeout=30.0) -> dict:
        """The printer's status once its link is connected."""
        return wait_status(self, lambda s: s["connection"] == "connected", "connected", timeout)

    def wait_line(self, line: int, timeout=30.0) -> dict:
        """The printer's status once its job's acknowledged line is at least ``line``."""
        return wait_status(self, lambda s: s["job"] is not None and s["job"]["line"] >= line,
                           f"the job at line {line}", timeout)


@pytest.fixture
def daemon(tmp_path):
    d = Daemon(tmp_path / "state").start()
    yield d
    d.stop()


@pytest.fixture(scope="module")
def module_daemon(tmp_path_factory):
    """One daemon for a whole module, for tests that leave nothing behind in it (every request
    refused): a module overrides ``daemon`` with it. A fresh one costs ~0.3 s a test (load 15)."""
    d = Daemon(tmp_path_factory.mktemp("module") / "state").start()
    yield d
    d.stop()


@pytest.fixture
def make_daemon(tmp_path):
    started = []

    def make(**overrides) -> Daemon:
        d = Daemon(tmp_path / "state", **overrides).start()
        started.append(d)
        return d
    yield make
    for d in started:
        d.stop()


class DaemonProcess:
    """A real ``c5xd`` command in a subprocess, for restart and kill tests."""

    def __init__(self, state_dir: Path, *extra: str, autostart: bool = False,
                 nofile: int | None = None, log_level: str = "WARNING"):
        self.state_dir = state_dir
        if autostart and "--config" not in extra:  # a test about printing, not about review
            state_dir.parent.mkdir(parents=True, exist_ok=True)
            config = state_dir.parent / f"{state_dir.name}-autostart.yaml"
            config.write_text("queue:\n  autostart: true\n")
            extra = ("--config", str(config), *extra)
        self.args = [sys.executable, "-m", "c5xd.main", "--simulate", "--port", "0",
                     "--state-dir", str(state_dir), "--sim-speed", str(SIM_SPEED),
                     "--log-level", log_level, *extra]

        def limits():    # in the child: the descriptor limit a service gets by default
            if nofile is not None:
                import resource
                resource.setrlimit(resource.RLIMIT_NOFILE, (nofile, nofile))
        # its log to a file: a pipe nobody reads fills at 64 kB and then blocks the daemon
        state_dir.parent.mkdir(parents=True, exist_ok=True)
        self.log_path = state_dir.parent / f"{state_dir.name}-{len(list(state_dir.parent.glob('*.log')))}.log"
        self._log = open(self.log_path, "w")
        self.proc = subprocess.Popen(self.args, stdout=subprocess.PIPE, stderr=self._log,
                                     text=True, cwd=REPO, start_new_session=True,
                                     preexec_fn=limits if nofile is not None else None)
        line = self.proc.stdout.readline()
        m = re.search(r"listening on (http://\S+)", line)
        if not m:
            self.proc.kill()
            raise RuntimeError(f"c5xd did not start: {line!r} {self.log_path.read_text()}")
        self.url = m.group(1)

    def kill(self) -> None:
        os.kill(self.proc.pid, signal.SIGKILL)
        self.proc.wait(10)
        # its forkserver and simulator children die with their pipes closed
        time.sleep(0.2)

    def terminate(self) -> int:
        self.proc.send_signal(signal.SIGTERM)
        return self.proc.wait(30)

    get = Daemon.get
    post = Daemon.post
    wait_state = Daemon.wait_state
    wait_connected = Daemon.wait_connected
    wait_line = Daemon.wait_line


@pytest.fixture
def daemon_process(tmp_path):
    procs = []

    def start(*extra, autostart: bool = True, **options) -> DaemonProcess:
        p = DaemonProcess(tmp_path / "state", *extra, autostart=autostart, **options)
        procs.append(p)
        return p
    yield start
    for p in procs:
        if p.proc.poll() is None:
            p.proc.kill()
            p.proc.wait(10)


def wait_status(d, predicate, what, timeout=60.0):
    """The printer status once ``predicate(status)`` holds (AssertionError after ``timeout``)."""
    return wait_until(lambda: d.get("/api/c5xd/printer").json(), what, timeout, interval=0.02,
                      until=predicate)


def pause_print(d, timeout: float = 30.0) -> dict:
    """Pause the print as a client does: the request answers 202 "pausing" at once; the
    printer's status once it is paused."""
    resp = d.post("/api/printer/pause")
    assert resp.status_code == 202 and resp.json()["state"] in ("pausing", "paused"), resp.text
    return wait_status(d, lambda s: s["state"] == "paused", "the print paused", timeout)


def gcode_bytes(n_moves: int = 50) -> bytes:
    # on the platter top of every shipped machine (E3D: machine Z 52), as an upload must be:
    # the first move travels there from the homed Z 0, the others extrude
    lines = ["; a plain test job", "G21", "G90", "M83", "G28"]
    lines += [f"G1 X{i % 40:.1f} Y{(i * 7) % 40:.1f} Z53.0{' E0.05' if i else ''} F3000"
              for i in range(n_moves)]
    lines += ["M400"]
    return ("\n".join(lines) + "\n").encode()


def conformal_files(boundary: str = "boundary.json", settings: dict | None = None) -> dict:
    import json
    s = settings if settings is not None else json.loads((EXAMPLE / "settings.json").read_text())
    return {"mesh": ("buzzer.stl", (EXAMPLE / "buzzer.stl").read_bytes()),
            "boundary": (boundary, (EXAMPLE / boundary).read_bytes()),
            "settings": (None, json.dumps(s))}

