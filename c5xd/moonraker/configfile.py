"""Klipper's ``configfile`` object, made from the machine YAML: what a printer.cfg for this
machine would say, so a front end reads the limits, the heaters and the speeds it expects, and
finds the sections it insists on.

Mainsail warns "Missing configuration" unless ``config`` has ``virtual_sdcard``,
``pause_resume``, ``display_status`` and the ``PAUSE``, ``RESUME`` and ``CANCEL_PRINT``
macros (its ``printer/checkNecessaryConfig``). c5xd has each of them for real (it prints
from its own files, pauses, resumes and cancels, keeps the display message: commands.py), so
they are listed as configured, each macro's ``gcode`` saying what c5xd does instead of a
Klipper macro. The rotary axes are the ``[manual_stepper]`` sections c5xd's Klipper flavour
drives them through (kinematics/flavours/klipper.py).

Klipper's ``config`` holds the options as written (strings), ``settings`` the parsed values
(numbers), both from here; nothing else writes it. It changes only with the machine model.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

from .names import heater_object

if TYPE_CHECKING:
    from c5xd.daemon import Daemon

MIN_EXTRUDE_TEMP = 170.0     # Klipper's default min_extrude_temp (objects' can_extrude)
MACROS = {
    "PAUSE": "c5xd's own pause: the lines in flight run, then the nozzle lifts clear of the part",
    "RESUME": "c5xd's own resume: back to where the print stopped, at its feed and temperatures",
    "CANCEL_PRINT": "c5xd's own cancel: heaters off, the nozzle lifted along the tool axis, "
                    "the machine's end script",
}


def configfile(server: "Daemon", motion: dict) -> dict:
    """``motion``: Klipper's [printer] speeds (objects.PrinterObjects.motion)."""
    settings = _settings(server, motion)
    config = {name: {k: _text(v) for k, v in options.items()} for name, options in settings.items()}
    # Klipper keeps a macro's name as written in config and lower-cases settings' keys
    for name in MACROS:
        config[f"gcode_macro {name}"] = config.pop(f"gcode_macro {name.lower()}")
    return {"config": config, "settings": settings, "warnings": [],
            "save_config_pending": False, "save_config_pending_items": {}}


def _text(value: Any) -> str:
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def _settings(server: "Daemon", motion: dict) -> dict[str, dict[str, Any]]:
    machine = server.machine
    out: dict[str, dict[str, Any]] = {
        "printer": {"kinematics": "cartesian", **motion}}
    model = machine.model
    speeds = {}
    if model is not None:
        ax = model.config.axes
        for role in ("x", "y", "z", "tilt", "rotate"):
            a = getattr(ax, role, None)
            if a is not None:
                speeds[a.letter.upper()] = (a.max_speed, getattr(a, "home", None),
                                            getattr(a, "stepper", None))
    for a in machine.axes:
        speed, home, stepper = speeds.get(a.letter, (None, None, None))
        if not a.rotary:
            section = {"position_min": a.min, "position_max": a.max,
                       "position_endstop": home if home is not None else a.min}
            if speed is not None:
                section["max_velocity"] = speed
            out[f"stepper_{a.letter.lower()}"] = {k: v for k, v in section.items() if v is not None}
            if a.role == "z" and speed is not None:
                out["printer"]["max_z_velocity"] = speed
        else:
            section = {"position_min": a.min, "position_max": a.max, "velocity": speed}
            out[f"manual_stepper {stepper or a.letter.lower()}"] = {
                k: v for k, v in section.items() if v is not None}
    tools = {t.number: t for t in model.config.tools} if model is not None else {}
    for h in machine.heaters:
        section: dict[str, Any] = {"min_temp": 0.0, "max_temp": h.limit}
        if h.tool is not None:
            tool = tools.get(h.tool)
            section["min_extrude_temp"] = MIN_EXTRUDE_TEMP
            if tool is not None and tool.nozzle_diameter is not None:
                section["nozzle_diameter"] = tool.nozzle_diameter
            material = model.config.materials.get(tool.material) \
                if tool is not None and tool.material else None
            if material is not None:
                section["filament_diameter"] = material.filament_diameter
        out[heater_object(h.tool)] = section
    out["fan"] = {"max_power": 1.0, "off_below": 0.0}
    out["virtual_sdcard"] = {"path": str(server.storage.jobs_dir)}
    out["pause_resume"] = {}
    out["display_status"] = {}
    for name, what in MACROS.items():
        out[f"gcode_macro {name.lower()}"] = {"description": what, "gcode": f"; {what}"}
    return out
