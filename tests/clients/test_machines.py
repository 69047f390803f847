"""Bundled machines: `c5x machines` lists them; `--machine` and the daemon's `machine:` take one
by name or a path, from any folder; a name that is neither says so, naming the option."""
from __future__ import annotations

import subprocess
import sys

import pytest
import yaml

from c5xd.machine import bundled as machines
from c5xd.config import ConfigError, check_machine, load_config

from .conftest import EXAMPLE, REPO

CONFIG = REPO / "config"
MACHINE_FILES = sorted(p for p in CONFIG.glob("*.yaml") if "name" in (yaml.safe_load(p.read_text()) or {}))


def run(*args, cwd):
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=cwd, timeout=300)


def test_c5x_machines_lists_every_bundled_machine_with_a_line_each(tmp_path):
    proc = run("-m", "clients.cli", "machines", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert len(lines) == len(MACHINE_FILES) >= 4
    for path in MACHINE_FILES:
        title = yaml.safe_load(path.read_text())["name"]
        line = next(l for l in lines if l.split()[0] == path.stem)
        assert title in line
    assert [l for l in lines if "[default]" in l] == [next(l for l in lines if l.startswith("e3d-toolchanger "))]
    assert not any(l.startswith("c5xd ") for l in lines), "the daemon's example config is no machine"


@pytest.mark.parametrize("value", ["klipper-5axis", "klipper-5axis.yaml", "config/klipper-5axis.yaml"])
def test_a_bundled_name_resolves_from_anywhere(tmp_path, value):
    assert machines.resolve(value, (tmp_path,)).resolve() == (CONFIG / "klipper-5axis.yaml").resolve()


def test_a_file_of_that_name_where_it_is_looked_for_wins(tmp_path):
    own = tmp_path / "e3d-toolchanger.yaml"
    own.write_text((CONFIG / "e3d-toolchanger.yaml").read_text())
    assert machines.resolve("e3d-toolchanger.yaml", (tmp_path,)) == own
    assert machines.resolve("e3d-toolchanger", (tmp_path,)).parent == machines.bundled_dir()
    assert machines.resolve(str(own), ()) == own


def test_neither_a_file_nor_a_bundled_name_is_one_error_naming_the_option(tmp_path):
    for value in ("nowhere", str(tmp_path / "absent.yaml"), "sub/e3d-toolchanger.yaml"):
        with pytest.raises(ValueError) as err:
            machines.resolve(value, (tmp_path,), option="--machine")
        msg = str(err.value)
        assert msg.startswith("option '--machine': ") and repr(value) in msg
        assert "e3d-toolchanger, e3d-toolchanger-urdf, klipper-5axis, open5x-prusa" in msg


def test_daemon_config_takes_a_bundled_name(tmp_path):
    path = tmp_path / "c5xd.yaml"
    path.write_text("machine: open5x-prusa\n")
    config = load_config(path)
    check_machine(config)
    assert config.machine_path().resolve() == (CONFIG / "open5x-prusa.yaml").resolve()
    # with no config file at all the default is the bundled reference machine
    assert load_config(None).machine_path().resolve() == (CONFIG / "e3d-toolchanger.yaml").resolve()
    path.write_text("machine: no-such-machine\n")
    with pytest.raises(ConfigError, match="option 'machine': 'no-such-machine' is neither"):
        check_machine(load_config(path))


def test_c5xd_with_an_unknown_machine_exits_2_naming_it(tmp_path):
    proc = run("-m", "c5xd.main", "--simulate", "--machine", "no-such-machine", "--state-dir",
               str(tmp_path / "state"), cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "c5xd: option 'machine': 'no-such-machine' is neither a machine config file in "
        f"{tmp_path} nor a bundled machine (e3d-toolchanger, e3d-toolchanger-urdf, klipper-5axis, "
        "open5x-prusa; `c5x machines` lists them)"]


def test_slice_to_gcode_for_a_bundled_machine_by_name_from_another_folder(tmp_path):
    proc = run("-m", "clients.cli", "slice", str(EXAMPLE / "buzzer.stl"), "--boundary",
               str(EXAMPLE / "boundary.json"), "--strategy", "projection", "--machine", "open5x-prusa",
               "--gcode", "out.gcode", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    moves = [l for l in (tmp_path / "out.gcode").read_text().splitlines() if l.startswith("G1 ")]
    assert len(moves) > 1000 and any(" U" in l and " V" in l for l in moves)  # Open5x's axis letters
    proc = run("-m", "clients.cli", "slice", str(EXAMPLE / "buzzer.stl"), "--boundary",
               str(EXAMPLE / "boundary.json"), "--machine", "prusa", "--gcode", "x.gcode", cwd=tmp_path)
    assert proc.returncode == 2 and proc.stderr.startswith("c5x slice: option '--machine': 'prusa'")
    assert not (tmp_path / "x.gcode").exists()


def test_machines_piped_into_head_is_no_error(tmp_path):
    proc = subprocess.run(f"{sys.executable} -m clients.cli machines --paths | head -n 1", shell=True,
                          capture_output=True, text=True, cwd=tmp_path, timeout=120,
                          executable="/bin/bash")
    assert proc.stdout.startswith("e3d-toolchanger ") and proc.stderr == ""
