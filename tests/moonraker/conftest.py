"""Session fixtures for the tests through Moonraker: the two virtualenvs (built once, cached by
their requirements: tests/moonraker/stack.py), Klipper with its C helper built once for the run
(tests/klipper/klippy.py's ``build_once``), a private copy of Moonraker, and
the example jobs sliced for the Klipper machine (tests/klipper/conftest.py's ``sliced``)."""
from __future__ import annotations

import shutil
import time

import pytest

from tests.klipper.conftest import sliced  # noqa: F401  (a fixture, shared)
from tests.klipper.klippy import build_once

from tests.waiting import wait_until

from . import stack as st


def pytest_configure(config):
    config.addinivalue_line("markers", "firmware: runs against firmware we did not write "
                            "(mainline Klipper and Moonraker here)")


@pytest.fixture(scope="session")
def moonraker_stack_env(tmp_path_factory):
    """(klipper copy, moonraker copy, (klippy python, moonraker python)); how long each took is
    printed (pytest -s shows it)."""
    if (why := st.missing()) is not None:
        pytest.skip(why)
    started = time.monotonic()
    pythons = st.venvs()
    took = time.monotonic() - started
    klipper = build_once(tmp_path_factory)      # its C helper compiled once for the run
    root = tmp_path_factory.mktemp("moonraker-stack")
    shutil.copytree(st.MOONRAKER, root / "moonraker")
    print(f"\nmoonraker stack: virtualenvs ready in {took:.1f} s, Klipper built and Moonraker "
          f"copied in {time.monotonic() - started - took:.1f} s")
    return klipper, root / "moonraker", pythons


@pytest.fixture
def ready_stack(moonraker_stack_env, tmp_path):
    """``make(extra_cfg)``: a stack of its own (printer.cfg with ``extra_cfg`` added), klippy and
    Moonraker up and Klipper ready; stopped after the test."""
    made: list[st.Stack] = []

    def make(extra_cfg: str = "") -> st.Stack:
        klipper, moonraker, pythons = moonraker_stack_env
        s = st.Stack(tmp_path / f"stack{len(made) or ''}", klipper, moonraker, pythons,
                     extra_cfg=extra_cfg)
        made.append(s)
        s.start_klippy()
        s.start_moonraker()
        wait_until(lambda: (i := s.info()) and i.get("klippy_state") == "ready" and i,
                   "Moonraker up with klippy ready", 90)
        return s
    yield make
    for s in made:
        s.close()
