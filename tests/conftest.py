"""What every test runs with, and which tests a plain ``python3 -m pytest`` leaves out.

Markers (registered in pyproject.toml; ``--strict-markers`` refuses a misspelt one):

- ``browser``: drives the dashboard in headless Chromium (every test that uses the ``browser``
  fixture, marked here; skipped where Chromium is not installed).
- ``firmware``: runs against firmware we did not write (OctoPrint's VirtualPrinter, marked by
  its module).
- ``network``: needs PyPI (the install script's real install, the aarch64 wheel resolution;
  marked by their modules).
- ``slow``: takes more than ~10 s on a loaded 2-core machine (marked at the test), or starts a
  ``c5xd`` process of its own (the ``start_daemon``/``daemon_process`` fixtures, marked here), or
  uses tests/klipper's compiled Klipper or its sliced jobs (``klippy``, ``sliced``, marked here).

A plain ``python3 -m pytest`` (no path, no ``-m``, no ``-k``) is the quick loop for development:
it leaves out ``slow``, ``browser`` and ``network`` tests and says so at the end. Naming any
path, as the README's ``python3 -m pytest -q tests`` does, or choosing with ``-m``/``-k``, runs
exactly what was asked: ``-m firmware`` the firmware tests, ``tests/clients`` all of them.

Parallel runs (pytest-xdist, ``-n 4 --dist loadgroup`` in pyproject.toml; ``-n 0`` runs in this
process): a test's own fixtures are per test, so tests go to whichever worker is free; tests that
share a fixture set up once for many of them (a module's daemon, a session's compiled Klipper) go
to one worker together, so it is set up once, not once per worker (``_group``); the browser tests
all go to one worker, one Chromium at a time.
"""
import sys

import pytest

# c5xd does not use embreex (it has no aarch64 wheel; slicing/rays.py casts rays with libigl's
# Embree): the tests run as if it were not installed, also on machines where it is
sys.modules["embreex"] = None

QUICK_LEAVES_OUT = ("slow", "browser", "network")
# a real `c5xd` process per test (its interpreter, its forkserver importing the geometry stack:
# 3-8 s before the test begins on a loaded machine): slow, whatever the test then does; and
# tests/klipper's session fixtures (klippy builds and runs mainline Klipper's C helper, sliced
# runs three `c5x slice` processes: 190 s of setup at load 15, charged to whichever test is first)
PROCESS_DAEMONS = {"start_daemon", "daemon_process", "klippy", "sliced"}


@pytest.hookimpl(tryfirst=True)   # before ``-m`` selects by them
def pytest_collection_modifyitems(config, items):
    for item in items:
        if "browser" in item.fixturenames:
            item.add_marker(pytest.mark.browser)
        if PROCESS_DAEMONS & set(item.fixturenames):
            item.add_marker(pytest.mark.slow)
    for item in items:
        # one Chromium at a time: side by side, their software-rendered pages starve each other
        # (page clicks and screenshots past 30 s at load 25); a module's own daemon and browser
        # are still set up once, the group's tests running one after another
        group = "browser" if item.get_closest_marker("browser") else _group(item)
        if group:
            item.add_marker(pytest.mark.xdist_group(group))
    if hasattr(config, "workerinput"):
        _slow_first(items)
    if not _quick(config):
        return
    kept, left = [], []
    for item in items:
        (left if any(item.get_closest_marker(m) for m in QUICK_LEAVES_OUT) else kept).append(item)
    if left:
        config.hook.pytest_deselected(items=left)
        items[:] = kept
    config.stash[_QUICK] = len(left)
    if hasattr(config, "workeroutput"):    # an xdist worker: its controller writes the summary
        config.workeroutput["quick_left_out"] = len(left)


_QUICK = pytest.StashKey[int]()
# set up once per process (pytest's and plugins' own, e.g. tmp_path_factory, are not shared state)
_SHARED_SCOPES = ("session", "package", "module", "class")


def _group(item) -> str | None:
    """The worker group of a test: the widest-scoped fixture of this suite it uses, named by where
    it is defined (a conftest's folder for a session fixture, the module for a module's), or
    None when all its fixtures are its own (any worker will do)."""
    widest = None
    for defs in item._fixtureinfo.name2fixturedefs.values():
        fixturedef = defs[-1]
        if fixturedef.scope not in _SHARED_SCOPES or not fixturedef.baseid:
            continue
        rank = _SHARED_SCOPES.index(fixturedef.scope)
        if widest is None or rank < widest[0]:
            widest = (rank, fixturedef.baseid if rank < 2 else item.nodeid.split("::")[0])
    return widest and widest[1]


def _slow_first(items) -> None:
    """xdist hands out work in this order (``--no-loadscope-reorder``): the units (a group, or a
    test of its own) with the most slow tests first, so that no long one starts last and keeps
    the run going on one worker after the others are done. Stable: a file's tests keep their
    order."""
    def unit(item):
        mark = item.get_closest_marker("xdist_group")
        return mark.args[0] if mark else item.nodeid
    weight: dict[str, int] = {}
    for item in items:
        slow = any(item.get_closest_marker(m) for m in ("slow", "browser"))
        weight[unit(item)] = weight.get(unit(item), 0) + slow
    items.sort(key=lambda item: -weight[unit(item)])


@pytest.hookimpl(optionalhook=True)
def pytest_testnodedown(node, error):
    """xdist's controller: the quick selection's count, from a worker (each left out the same)."""
    left = getattr(node, "workeroutput", {}).get("quick_left_out")
    if left is not None:
        node.config.stash[_QUICK] = left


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
