"""Session fixtures for the tests against mainline Klipper: one private copy of klippy (its C
helper compiled by the first run), the steps a bare G28 makes, and the example jobs sliced for
the Klipper machine once, as a user slices them (``c5x slice ... --machine klipper-5axis``)."""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

from tests.once import once

from .klippy import REPO, SOURCE, Klippy, build_once, stepper_travel

EXAMPLE = REPO / "examples" / "buzzer"
# the three jobs issue 24 was measured on: contour, zig-zag, a 3-layer 0/90 skin
JOBS = {"contour": [], "zigzag": ["--pattern", "zigzag"],
        "skin": ["--pattern", "zigzag", "--layers", "3", "--angles", "0,90"]}


def pytest_configure(config):
    # pyproject registers it too once the markers are there; --strict-markers takes either
    config.addinivalue_line("markers", "firmware: runs against firmware we did not write "
                            "(mainline Klipper here)")


@pytest.fixture(scope="session")
def klippy(tmp_path_factory):
    if not (SOURCE / "klippy" / "klippy.py").is_file():
        pytest.skip(f"no Klipper extract at {SOURCE} (set KLIPPER_DIR): the tests against "
                    "mainline Klipper need it")
    k = Klippy(build_once(tmp_path_factory))
    home = tmp_path_factory.mktemp("klipper") / "home.gcode"
    home.write_text("G28\n")
    run = k.batch(home)
    assert run.returncode == 0, run.log[-2000:]
    k.homing = stepper_travel(k.decode(run.serial))
    return k


@pytest.fixture(scope="session")
def sliced(tmp_path_factory):
    """name -> the G-code file, all three sliced side by side, once for the whole run (the
    tests only read the files; tests/moonraker's share them)."""
    def slice_all(out):
        env = {**os.environ, "PYTHONPATH": str(REPO)}
        procs = {name: subprocess.Popen(
            [sys.executable, "-m", "clients.cli", "slice", str(EXAMPLE / "buzzer.stl"),
             "--boundary", str(EXAMPLE / "boundary.json"), "--machine", "klipper-5axis", *extra,
             "--gcode", str(out / f"{name}.gcode"), "--toolpath", str(out / f"{name}.json")],
            cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            for name, extra in JOBS.items()}
        for name, p in procs.items():
            stdout, stderr = p.communicate(timeout=600)
            assert p.returncode == 0, f"c5x slice {name}: {stderr[-2000:]}"
    out = once(tmp_path_factory, "klipper-jobs", slice_all)
    return {name: out / f"{name}.gcode" for name in JOBS}
