"""What every test runs with, and which tests a plain ``python3 -m pytest`` leaves out.

Markers (registered in pyproject.toml; ``--strict-markers`` refuses a misspelt one):

- ``browser``: drives the dashboard in headless Chromium (every test that uses the ``browser``
  fixture, marked here; skipped where Chromium is not installed).
- ``firmware``: runs against firmware we did not write (OctoPrint's VirtualPrinter, marked by
  its module).
- ``network``: needs PyPI (the install script's real install, the aarch64 wheel resolution;
  marked by their modules).
- ``slow``: takes more than ~10 s on a loaded 2-core machine (marked at the test), or starts a
  ``c5xd`` process of its own (the ``start_daemon``/``daemon_process`` fixtures, marked here).

A plain ``python3 -m pytest`` (no path, no ``-m``, no ``-k``) is the quick loop for development:
it leaves out ``slow``, ``browser`` and ``network`` tests and says so at the end. Naming any
path, as the README's ``python3 -m pytest -q tests`` does, or choosing with ``-m``/``-k``, runs
exactly what was asked: ``-m firmware`` the firmware tests, ``tests/clients`` all of them.
"""
import sys

import pytest

# c5xd does not use embreex (it has no aarch64 wheel; slicing/rays.py casts rays with libigl's
# Embree): the tests run as if it were not installed, also on machines where it is
sys.modules["embreex"] = None

QUICK_LEAVES_OUT = ("slow", "browser", "network")
# a real `c5xd` process per test (its interpreter, its forkserver importing the geometry stack:
# 3-8 s before the test begins on a loaded machine): slow, whatever the test then does
PROCESS_DAEMONS = {"start_daemon", "daemon_process"}


@pytest.hookimpl(tryfirst=True)   # before ``-m`` selects by them
def pytest_collection_modifyitems(config, items):
    for item in items:
        if "browser" in item.fixturenames:
            item.add_marker(pytest.mark.browser)
        if PROCESS_DAEMONS & set(item.fixturenames):
            item.add_marker(pytest.mark.slow)
    if not _quick(config):
        return
    kept, left = [], []
    for item in items:
        (left if any(item.get_closest_marker(m) for m in QUICK_LEAVES_OUT) else kept).append(item)
    if left:
        config.hook.pytest_deselected(items=left)
        items[:] = kept
    config.stash[_QUICK] = len(left)


_QUICK = pytest.StashKey[int]()


def _quick(config) -> bool:
    """No path, no marker or keyword choice on the command line: the quick loop."""
    return (config.args_source == pytest.Config.ArgsSource.TESTPATHS
            and not config.option.markexpr and not config.option.keyword)


def pytest_terminal_summary(terminalreporter, config):
    left = config.stash.get(_QUICK, None)
    if left is not None:
        terminalreporter.write_line(
            f"quick selection: {left} {'/'.join(QUICK_LEAVES_OUT)} tests left out; "
            "`python3 -m pytest -q tests` runs everything")
