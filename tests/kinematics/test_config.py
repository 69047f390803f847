"""Machine configs: the shipped ones load; bad ones fail with a message naming the option."""
from __future__ import annotations

import pytest

from kinematics import KinematicsError, MachineConfigError, load_machine
from kinematics.gcode import toolpath_to_gcode
from tests.kinematics.conftest import MACHINES, machine_path, raw_config
from tests.kinematics.synthetic import pole_line


@pytest.mark.parametrize("name", MACHINES)
def test_shipped_configs_load(name):
    m = load_machine(machine_path(name))
    assert m.tool.nozzle_diameter > 0 and m.material.filament_diameter > 0
    assert len(m.kinematics.letters) == 5


def test_reference_machine_is_the_thesis_printer():
    m = load_machine(machine_path("e3d-toolchanger.yaml"))
    c = m.config
    assert (m.flavour.name, m.kinematics.letters[3:]) == ("rrf", ("A", "B"))
    assert c.platter.diameter == 45.0
    extruders = [t for t in c.tools if t.kind == "extruder"]
    assert len(extruders) >= 2 and all(t.nozzle_diameter == 0.5 for t in extruders)
    assert {t.kind for t in c.tools} >= {"extruder", "probe", "syringe"}


def test_probed_values_are_marked():
    text = machine_path("e3d-toolchanger.yaml").read_text()
    for key in ("c_A:", "c_B:"):
        line = next(l for l in text.splitlines() if l.strip().startswith(key))
        assert "probed" in line


def _error(raw) -> str:
    with pytest.raises(MachineConfigError) as exc:
        load_machine(raw)
    return str(exc.value)


def test_negative_nozzle_names_the_option():
    raw = raw_config()
    raw["tools"][1]["nozzle_diameter"] = -0.5
    msg = _error(raw)
    assert "tools.1.nozzle_diameter" in msg and "greater than 0" in msg


def test_reversed_tilt_range_names_the_axis():
    raw = raw_config()
    raw["axes"]["tilt"].update(min=90, max=-90)
    msg = _error(raw)
    assert "axes.tilt" in msg and "min (90) must be below max (-90)" in msg


def test_missing_value_names_the_option():
    raw = raw_config()
    del raw["geometry"]["c_A"]
    assert "geometry.c_A: missing" in _error(raw)


def test_unknown_option_and_flavour_and_kind():
    raw = raw_config()
    raw["motion"]["tolerence"] = 0.01
    assert "motion.tolerence: unknown option" in _error(raw)
    raw = raw_config()
    raw["flavour"] = "smoothieware"
    msg = _error(raw)
    assert "flavour" in msg and "'smoothieware'" in msg and "rrf" in msg
    raw = raw_config()
    raw["kind"] = "delta"
    assert "unknown machine kind 'delta'" in _error(raw)


def test_unknown_flavour_at_write_time():
    m = load_machine(machine_path("e3d-toolchanger.yaml"))
    with pytest.raises(MachineConfigError, match="unknown G-code flavour 'grbl'"):
        toolpath_to_gcode(pole_line(), m, flavour="grbl")


def test_template_placeholder_and_conformal_tool_checked():
    raw = raw_config()
    raw["gcode"]["start"] = "M104 S{hotend}"
    assert "gcode.start: unknown placeholder {hotend}" in _error(raw)
    raw = raw_config()
    raw["conformal_tool"] = "T2"
    assert "conformal_tool: T2 must be an extruder" in _error(raw)


def test_inverse_time_needs_a_firmware_with_g93():
    raw = raw_config("klipper-5axis.yaml")
    raw["feed"]["model"] = "inverse_time"
    assert "feed.model: Klipper has no G93" in _error(raw)


def test_bad_yaml_file(tmp_path):
    p = tmp_path / "m.yaml"
    p.write_text("name: [unclosed\n")
    with pytest.raises(MachineConfigError, match="m.yaml: not valid YAML"):
        load_machine(p)


def test_calibration_overrides_config():
    m = load_machine(machine_path("e3d-toolchanger.yaml"))
    cal = m.with_calibration({"c_A": [151.0, 99.5, 40.2], "c_B": [151.0, 99.5, 52.3],
                              "tool_offsets": {"T1": [0.1, -0.2, 0.05]}})
    assert cal.config.geometry.c_A == (151.0, 99.5, 40.2)
    assert cal.config.tool("T1").offset == (0.1, -0.2, 0.05)
    assert m.config.geometry.c_A == (150.0, 100.0, 40.0)  # the original is untouched
    p = pole_line()
    z_nominal = toolpath_to_gcode(p, m).plan.poses[0, 2]
    z_probed = toolpath_to_gcode(p, cal).plan.poses[0, 2]
    assert z_probed == pytest.approx(z_nominal + 0.3, abs=1e-3)  # the platter sits 0.3 mm higher
    with pytest.raises(MachineConfigError, match="calibration: unknown entries"):
        m.with_calibration({"c_C": [0, 0, 0]})
    with pytest.raises(MachineConfigError, match="no tool 'T9'"):
        m.with_calibration({"tool_offsets": {"T9": [0, 0, 0]}})


def test_unreachable_pose_names_the_point():
    m = load_machine(machine_path("open5x-prusa.yaml"))  # tilt limited to ±90
    tp = pole_line()
    tp["paths"][0]["normals"][7] = [0.0, 0.0, -1.0]  # facing the platter
    with pytest.raises(KinematicsError, match="path 0 point 7: unreachable"):
        toolpath_to_gcode(tp, m)
