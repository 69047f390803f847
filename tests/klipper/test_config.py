"""The Klipper machine's files agree: the printer.cfg we ship with the machine YAML, every
command of its jobs with what Klipper's G-Codes.md names, the job's registration of B and C."""
from __future__ import annotations

import configparser

import pytest

from kinematics import MachineConfigError, load_machine
from kinematics.gcode import toolpath_to_gcode
from tests.kinematics.conftest import raw_config
from tests.kinematics.synthetic import rings

from .klippy import PRINTER_CFG, REPO, SOURCE, documented_commands

YAML = REPO / "config" / "klipper-5axis.yaml"


def _cfg() -> configparser.ConfigParser:
    parser = configparser.ConfigParser(inline_comment_prefixes=("#", ";"))
    parser.read(PRINTER_CFG)
    return parser


def test_the_shipped_printer_cfg_agrees_with_the_machine_yaml():
    axes, cfg = load_machine(YAML).config.axes, _cfg()
    for role in ("tilt", "rotate"):
        axis = getattr(axes, role)
        section = cfg[f"manual_stepper {axis.stepper}"]
        assert float(section["velocity"]) == axis.max_speed, role
        assert float(section["accel"]) == axis.max_accel, role
        for key, value in (("position_min", axis.min), ("position_max", axis.max)):
            assert (float(section[key]) if key in section else None) == value, (role, key)
    for letter in "xyz":
        axis, section = getattr(axes, letter), cfg[f"stepper_{letter}"]
        assert (float(section["position_min"]), float(section["position_max"])) == (axis.min, axis.max)
    assert float(cfg["printer"]["max_velocity"]) == axes.x.max_speed == axes.y.max_speed
    assert float(cfg["printer"]["max_z_velocity"]) == axes.z.max_speed
    # what the time estimate plans with (kinematics/motion.py) is what klippy plans with
    printer, planner = cfg["printer"], load_machine(YAML).config.planner
    assert float(printer["max_accel"]) == axes.x.max_accel == axes.y.max_accel
    assert float(printer["max_z_accel"]) == axes.z.max_accel
    assert float(printer.get("square_corner_velocity", "5")) == planner.square_corner_velocity
    assert float(printer.get("minimum_cruise_ratio", "0.5")) == planner.minimum_cruise_ratio
    assert float(cfg["extruder"].get("instantaneous_corner_velocity", "1")) == 1.0   # the flavour's
    # M73 P needs [display_status]; Mainsail's pause button [pause_resume]
    assert cfg.has_section("display_status") and cfg.has_section("pause_resume")


def test_a_bad_stepper_name_is_an_error_naming_the_option():
    raw = raw_config("klipper-5axis.yaml")
    raw["axes"]["tilt"]["stepper"] = "manual_stepper b"
    with pytest.raises(MachineConfigError) as err:
        load_machine(raw)
    assert "axes.tilt.stepper: a Klipper manual_stepper name is lower-case letters" in str(err.value)
    assert "'manual_stepper b'" in str(err.value)


def _lines(text: str) -> list[str]:
    return [l for l in (raw.split(";", 1)[0].strip() for raw in text.splitlines()) if l]


def test_b_and_c_are_registered_after_homing_and_released_at_the_end():
    lines = _lines(toolpath_to_gcode(rings(r_max=4.0), load_machine(YAML)).text)
    register = ["MANUAL_STEPPER STEPPER=b GCODE_AXIS=",
                "MANUAL_STEPPER STEPPER=b GCODE_AXIS=B LIMIT_VELOCITY=180 LIMIT_ACCEL=1000",
                "MANUAL_STEPPER STEPPER=c GCODE_AXIS=",
                "MANUAL_STEPPER STEPPER=c GCODE_AXIS=C LIMIT_VELOCITY=720 LIMIT_ACCEL=3000"]
    at = lines.index(register[0])
    assert lines[at:at + 4] == register and lines.index("G28") < at
    assert at < min(i for i, l in enumerate(lines) if " B" in l or " C" in l)
    release = register[0::2]
    assert lines[-3:] == release + ["M84"] and lines[-4] == "G0 B0"
    assert "G94" not in lines


def test_a_klipper_start_script_of_ones_own_still_registers_the_axes():
    """A user's template without {register_axes}: the lines go after it, so after its G28."""
    raw = raw_config("klipper-5axis.yaml")
    raw["gcode"] = {"start": "G28\nM109 S{temperature}\n", "end": "M84\n"}
    lines = _lines(toolpath_to_gcode(rings(r_max=4.0), load_machine(raw)).text)
    assert lines[:3] == ["G28", "M109 S215.0", "MANUAL_STEPPER STEPPER=b GCODE_AXIS="]
    assert lines[-3:] == ["M84", "MANUAL_STEPPER STEPPER=b GCODE_AXIS=",
                          "MANUAL_STEPPER STEPPER=c GCODE_AXIS="]


@pytest.mark.firmware
def test_every_command_we_send_klipper_is_one_its_g_codes_doc_names(sliced):
    """The sliced jobs' commands and a cancel's stop lines, against docs/G-Codes.md."""
    doc = SOURCE / "docs" / "G-Codes.md"
    if not doc.is_file():
        pytest.skip(f"no Klipper extract at {SOURCE} (set KLIPPER_DIR)")
    known = documented_commands(doc)
    from c5xd.machine.model import Machine
    sent = {line.split()[0].upper() for line in Machine(path=str(YAML)).stop_lines(60.0)}
    for path in sliced.values():
        sent |= {line.split()[0].upper() for line in _lines(path.read_text())}
    assert {"G28", "G1", "M73", "MANUAL_STEPPER", "TURN_OFF_HEATERS", "M104"} <= sent
    assert sorted(sent - known) == []
