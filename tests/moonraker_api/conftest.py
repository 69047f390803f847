"""Two servers of Moonraker's API for the same tests: c5xd on its simulator, and the real
Moonraker + klippy stack (tests/moonraker/'s fixtures build it; skipped, saying why, where
../shared has no Klipper or Moonraker)."""
from __future__ import annotations

import pytest

from tests.daemon.conftest import Daemon, make_daemon  # noqa: F401  (fixtures, shared)
from tests.moonraker.conftest import moonraker_stack_env  # noqa: F401
from tests.moonraker.stack import Stack
from tests.waiting import wait_until


@pytest.fixture
def c5xd_url(make_daemon):
    d = make_daemon()
    d.wait_connected()
    return d.url


@pytest.fixture
def moonraker_url(moonraker_stack_env, tmp_path):
    klipper, moonraker, pythons = moonraker_stack_env
    stack = Stack(tmp_path / "stack", klipper, moonraker, pythons)
    stack.start_klippy()
    stack.start_moonraker()
    try:
        wait_until(lambda: (i := stack.info()) and i.get("klippy_state") == "ready",
                   "Moonraker up with klippy ready", 90)
        yield stack.url
    finally:
        stack.close()


@pytest.fixture(params=["c5xd", pytest.param("moonraker", marks=pytest.mark.firmware)])
def api_url(request):
    """The base URL of a server of Moonraker's API: c5xd's, then the real one."""
    return request.getfixturevalue(f"{request.param}_url")
