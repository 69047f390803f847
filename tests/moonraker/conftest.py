"""Session fixtures for the tests through Moonraker: the two virtualenvs (built once, cached by
their requirements: tests/moonraker/stack.py), one private copy of Klipper and Moonraker, and
the example jobs sliced for the Klipper machine (tests/klipper/conftest.py's ``sliced``)."""
from __future__ import annotations

import shutil
import time

import pytest

from tests.klipper.conftest import sliced  # noqa: F401  (a fixture, shared)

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
    root = tmp_path_factory.mktemp("moonraker-stack")
    shutil.copytree(st.KLIPPER, root / "klipper")
    shutil.copytree(st.MOONRAKER, root / "moonraker")
    print(f"\nmoonraker stack: virtualenvs ready in {took:.1f} s, sources copied in "
          f"{time.monotonic() - started - took:.1f} s")
    return root / "klipper", root / "moonraker", pythons
