"""Client fixtures: a real ``c5xd`` subprocess on the simulator, and the example job's files."""
from __future__ import annotations

import json
import os
import signal
import subprocess
from pathlib import Path

import pytest
import requests

from tests.daemon.conftest import DaemonProcess, wait_until

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "buzzer"
ARTIFACTS = REPO / "tests" / "artifacts"


class Daemon(DaemonProcess):
    """``c5xd --simulate`` in its own session (the daemon tests' launcher), with extra env."""

    def __init__(self, state_dir: Path, *extra: str, env: dict | None = None,
                 sim_speed: float = 2000.0, autostart: bool = True):
        saved = dict(os.environ)
        os.environ.update(env or {})
        try:  # a later --sim-speed wins over the launcher's own
            super().__init__(state_dir, "--sim-speed", str(sim_speed), *extra, autostart=autostart)
        finally:
            os.environ.clear()
            os.environ.update(saved)

    def get(self, path: str, **kw):
        return requests.get(self.url + path, timeout=30, **kw)

    def post(self, path: str, **kw):
        return requests.post(self.url + path, timeout=60, **kw)

    def wait(self, predicate, what: str, timeout: float = 60.0):
        return wait_until(predicate, what, timeout)

    def wait_state(self, job_id: str, states, timeout: float = 60.0) -> dict:
        states = (states,) if isinstance(states, str) else tuple(states)
        return wait_until(lambda: self.get(f"/api/jobs/{job_id}").json(),
                          f"job {job_id} to reach {states}", timeout,
                          until=lambda job: job["state"] in states)

    def wait_connected(self) -> dict:
        return wait_until(lambda: self.get("/api/c5xd/printer").json(), "the printer to connect",
                          30, until=lambda status: status["connection"] == "connected")

    def terminate(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                return self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        return self.proc.wait(10)


@pytest.fixture
def start_daemon(tmp_path):
    started: list[Daemon] = []

    def start(*extra: str, **kw) -> Daemon:
        d = Daemon(tmp_path / f"state{len(started)}", *extra, **kw)
        started.append(d)
        return d
    yield start
    for d in started:
        d.terminate()


def gcode_text(n_moves: int = 300) -> str:
    # on the platter top of every shipped machine (E3D: machine Z 52), as an upload must be:
    # the first move travels there from the homed Z 0, the others extrude
    lines = ["; a plain test job", "G21", "G90", "M83", "G28"]
    lines += [f"G1 X{i % 40:.1f} Y{(i * 7) % 40:.1f} Z53.0{' E0.05' if i else ''} F3000"
              for i in range(n_moves)]
    return "\n".join(lines + ["M400"]) + "\n"


def submit_conformal(daemon: Daemon, boundary: str = "boundary.json") -> dict:
    settings = (EXAMPLE / "settings.json").read_text()
    r = daemon.post("/api/jobs", files={
        "mesh": ("buzzer.stl", (EXAMPLE / "buzzer.stl").read_bytes()),
        "boundary": (boundary, (EXAMPLE / boundary).read_bytes()),
        "settings": (None, settings)})
    assert r.status_code == 201, r.text
    return r.json()


def load_json(path: Path):
    return json.loads(path.read_text())
