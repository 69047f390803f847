"""Per-job tool and material (issue 16 item 3): checked against the machine, temperatures from the
material, and the G-code selects that tool and heats that heater."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]
STL, BOUNDARY = REPO / "examples/buzzer/buzzer.stl", REPO / "examples/buzzer/boundary.json"


def c5x(*args, cwd):
    return subprocess.run([sys.executable, "-m", "clients.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=600, cwd=cwd)


def _machine_with_petg(tmp_path) -> Path:
    raw = yaml.safe_load((REPO / "config/e3d-toolchanger.yaml").read_text())
    raw["materials"]["petg-blue"] = {"filament_diameter": 1.75, "flow": 0.95, "temperature": 240, "bed_temperature": 85}
    path = tmp_path / "e3d-petg.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


@pytest.mark.slow
def test_a_job_prints_with_its_own_tool_and_material(tmp_path):
    machine = _machine_with_petg(tmp_path)
    out = tmp_path / "petg.gcode"
    r = c5x("slice", STL, "--boundary", BOUNDARY, "--machine", machine, "--tool", "T0", "--material", "petg-blue",
            "--gcode", out, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    text = out.read_text()
    start = text.split("; path 0", 1)[0]
    # the machine's conformal tool is T1 with pla-red at 205/60: the job's are T0 with PETG
    assert "M568 P0 S240.0 A2" in start and "\nT0\n" in start and "M140 S85.0" in start
    assert "M568 P1 S" not in start and "\nT1\n" not in start
    assert "; tool: T0 nozzle 0.5 mm, filament 1.75 mm, flow 0.95" in start
    plain = tmp_path / "plain.gcode"
    assert c5x("slice", STL, "--boundary", BOUNDARY, "--machine", machine, "--gcode", plain, cwd=tmp_path).returncode == 0
    assert "M568 P1 S205.0 A2" in plain.read_text() and "\nT1\n" in plain.read_text()


def test_a_tool_or_material_the_machine_lacks_is_one_line_before_slicing(tmp_path):
    for args, said in ((["--tool", "T2"], "setting 'tool': E3D Toolchanger 5-axis (TAMS) has no tool 'T2' to print with "
                                          "(its tools: T0, T1, T3)"),
                       (["--material", "abs"], "setting 'material': E3D Toolchanger 5-axis (TAMS) has no material 'abs'")):
        r = c5x("slice", STL, "--boundary", BOUNDARY, "--machine", "e3d-toolchanger", *args, "--gcode",
                tmp_path / "x.gcode", cwd=tmp_path)
        assert r.returncode == 2 and said in r.stderr and r.stderr.count("\n") == 1, r.stderr
        assert not (tmp_path / "x.gcode").exists()
