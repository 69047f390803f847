"""Two servers of Moonraker's API for the same tests: c5xd on its simulator, and the real
Moonraker + klippy stack (tests/moonraker/'s fixtures build it; skipped, saying why, where
../shared has no Klipper or Moonraker)."""
from __future__ import annotations

import contextlib
import subprocess
import sys
from pathlib import Path

import pytest
import requests

from tests.daemon.conftest import Daemon, make_daemon  # noqa: F401  (fixtures, shared)
from tests.moonraker.conftest import moonraker_stack_env  # noqa: F401
from tests.moonraker.stack import Stack
from tests.waiting import wait_until


@contextlib.contextmanager
def moonraker_stack(env, folder: Path, cors_origin: str | None = None, extra_cfg: str = ""):
    """The real klippy + Moonraker in ``folder``, klippy ready: the Stack. ``cors_origin``: a
    page's origin let in by Moonraker's own setting for it (``cors_domains``); ``extra_cfg``:
    more of a Klipper user's printer.cfg."""
    klipper, moonraker, pythons = env
    stack = Stack(folder, klipper, moonraker, pythons, extra_cfg=extra_cfg)
    if cors_origin is not None:
        conf = stack.data / "config" / "moonraker.conf"
        conf.write_text(conf.read_text().replace(
            "[authorization]\n", f"[authorization]\ncors_domains:\n    {cors_origin}\n"))
    stack.start_klippy()
    stack.start_moonraker()
    try:
        wait_until(lambda: (i := stack.info()) and i.get("klippy_state") == "ready",
                   "Moonraker up with klippy ready", 90)
        yield stack
    finally:
        stack.close()


@contextlib.contextmanager
def static_site(folder: Path, port: int):
    """``folder`` served on ``port`` of loopback (another origin than the API's): its URL."""
    proc = subprocess.Popen([sys.executable, "-m", "http.server", str(port), "--bind",
                             "127.0.0.1"], cwd=folder, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}/"
    try:
        wait_until(lambda: _answers(url), f"{folder.name} served", 30)
        yield url
    finally:
        proc.terminate()
        proc.wait(10)


def _answers(url: str) -> bool:
    try:
        return requests.get(url, timeout=5).ok
    except requests.ConnectionError:
        return False


@pytest.fixture
def c5xd_url(make_daemon):
    d = make_daemon()
    d.wait_connected()
    return d.url


@pytest.fixture
def moonraker_url(moonraker_stack_env, tmp_path):
    with moonraker_stack(moonraker_stack_env, tmp_path / "stack") as stack:
        yield stack.url


@pytest.fixture(params=["c5xd", pytest.param("moonraker", marks=pytest.mark.firmware)])
def api_url(request):
    """The base URL of a server of Moonraker's API: c5xd's, then the real one."""
    return request.getfixturevalue(f"{request.param}_url")
