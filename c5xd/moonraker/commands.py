"""Klipper's text commands, as Mainsail and Fluidd send them in ``printer.gcode.script``, for
the firmware c5xd drives (Marlin, RepRapFirmware, the simulator).

Each line of a script is read by the one G-code reader (kinematics/gcode_words.py) and becomes
one of three things:

- **firmware lines**, sent through the printer's console (c5xd/printer/printer.py
  ``console``) with the same checks as every other door: refused mid-print, a heater target
  over the machine's limit refused before any line of the script is sent. G, M and T codes go
  as typed; ``SET_HEATER_TEMPERATURE`` becomes ``M104 T<n>`` / ``M140``, ``SET_FAN_SPEED`` an
  ``M106``, ``SET_GCODE_OFFSET`` a babystep (``M290``), ``RESTORE_GCODE_STATE`` the modes
  ``SAVE_GCODE_STATE`` saw (``G90``/``G91``, ``M82``/``M83``, the feed), ``TURN_OFF_HEATERS`` every
  heater off, ``SET_DISPLAY_TEXT`` an ``M117``;
- **c5xd's own action**, which works mid-print too: ``PAUSE``, ``RESUME``, ``CANCEL_PRINT``
  (c5xd's pause, resume and cancel, as Mainsail's buttons call them), ``M112`` (the emergency
  stop), ``FIRMWARE_RESTART``/``RESTART`` (the printer reconnected), ``SDCARD_RESET_FILE``
  (print_stats back to standby), ``HELP`` (the commands, on the console as Klipper lists them),
  ``STATUS``, ``RESPOND``, ``SET_VELOCITY_LIMIT`` without parameters (the limits c5xd plans
  with, in Klipper's words), ``CLEAR_PAUSE`` (nothing to clear unless a print is paused);
- **refused**, before any line of the script is sent, with a console line ``!! why``
  (``notify_gcode_response``, as Klipper says its errors) and the request's error: a heater,
  fan or state name the machine has not, a value out of range, what c5xd cannot do
  (``RESTORE_GCODE_STATE MOVE=1``, ``SET_VELOCITY_LIMIT`` with values), a Klipper command this
  firmware has no equivalent for, in Klipper's words (``Unknown command:"BED_MESH_CALIBRATE"``)
  and why (c5xd's own probing instead of a bed mesh, no such pin or LED ...).

A machine whose flavour is Klipper's own takes the Klipper commands as typed; only c5xd's own
actions are taken from it.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Awaitable, Callable

from c5xd.http.errors import ApiError
from kinematics import gcode_words
from .names import heater_object

if TYPE_CHECKING:
    from c5xd.daemon import Daemon

FLAVOUR_TITLES = {"rrf": "RepRapFirmware", "marlin": "Marlin", "klipper": "Klipper"}

# Klipper commands c5xd takes, and what each becomes (the gcode object's help texts)
KLIPPER_HELP = {
    "SET_HEATER_TEMPERATURE": "Sets a heater's target: HEATER=<extruder|extruder1...|heater_bed> "
                              "TARGET=<°C> (sent as M104 T<n> / M140)",
    "TURN_OFF_HEATERS": "Turns every heater off",
    "SET_FAN_SPEED": "Sets the part fan: FAN=fan SPEED=<0..1> (sent as M106/M107)",
    "SAVE_GCODE_STATE": "Saves the absolute/relative modes (G90/G91, M82/M83) and the feed: "
                        "[NAME=<name>]",
    "RESTORE_GCODE_STATE": "Restores the modes and the feed SAVE_GCODE_STATE saved: "
                           "[NAME=<name>] (MOVE=1 is not supported)",
    "SET_GCODE_OFFSET": "Babysteps the nozzle: [X|Y|Z=<mm>] [X_ADJUST|Y_ADJUST|Z_ADJUST=<mm>] "
                        "(sent as M290; it moves at once, MOVE or not)",
    "SET_DISPLAY_TEXT": "Sets the display message: MSG=<text> (sent as M117)",
    "PAUSE": "Pauses the print (c5xd's pause: the nozzle lifts clear of the part)",
    "RESUME": "Resumes the paused print",
    "CANCEL_PRINT": "Cancels the print (heaters off, nozzle lifted, the machine's end script)",
    "SDCARD_RESET_FILE": "Clears the last print's status (print_stats back to standby)",
    "FIRMWARE_RESTART": "Reconnects to the printer (after an emergency stop)",
    "RESTART": "Reconnects to the printer (after an emergency stop)",
    "M112": "Emergency stop: halts the firmware at once",
    "HELP": "Lists the commands a script may hold",
    "STATUS": "Reports the printer's state (Klipper state: Ready)",
    "RESPOND": "Says a line on the console: [TYPE=echo|echo_no_space|command|error] "
               "[PREFIX=<text>] MSG=<text>",
    "GET_POSITION": "Reports the position (sent as M114)",
    "SET_VELOCITY_LIMIT": "Reports the speed and acceleration limits c5xd plans with (the "
                          "machine config's; changing them is refused)",
    "CLEAR_PAUSE": "Clears a pause without resuming: nothing to do when no print is paused "
                   "(a paused c5xd print ends with RESUME or CANCEL_PRINT)",
}
# Klipper commands Mainsail and Fluidd show for what a Klipper config has and this printer has
# not: refused in Klipper's words (Unknown command:"..."), with what c5xd does instead
NOT_HERE = {
    **dict.fromkeys(("BED_MESH_CALIBRATE", "BED_MESH_PROFILE", "BED_MESH_CLEAR",
                     "BED_MESH_MAP", "Z_TILT_ADJUST", "QUAD_GANTRY_LEVEL",
                     "SCREWS_TILT_CALCULATE", "BED_SCREWS_ADJUST", "PROBE", "PROBE_CALIBRATE",
                     "PROBE_ACCURACY", "Z_ENDSTOP_CALIBRATE", "ACCEPT", "ABORT", "TESTZ"),
                    "c5xd measures the part itself, not a bed mesh: a job with "
                    "\"registration\": \"probe\" (POST /api/jobs/{id}/register)"),
    "SAVE_CONFIG": "c5xd's machine config is its YAML file (the config root), which c5xd "
                   "does not rewrite: there is nothing to save",
    "EXCLUDE_OBJECT": "a c5xd job prints one part, so there is no object to leave out",
    **dict.fromkeys(("SET_PIN", "SET_LED", "SET_SERVO", "SET_TEMPERATURE_FAN_TARGET"),
                    "this printer has no such output configured"),
    **dict.fromkeys(("SET_PRESSURE_ADVANCE", "SET_RETRACTION", "SET_INPUT_SHAPER",
                     "SET_STEPPER_ENABLE", "FORCE_MOVE", "SET_KINEMATIC_POSITION",
                     "SET_IDLE_TIMEOUT"),
                    "c5xd sets this from the machine config, not at run time"),
}
GCODE_HELP = {
    "G0": "Move", "G1": "Move", "G4": "Dwell", "G28": "Home axes", "G90": "Absolute positioning",
    "G91": "Relative positioning", "G92": "Set position", "M82": "Absolute extrusion",
    "M83": "Relative extrusion", "M84": "Motors off", "M104": "Set a tool's temperature",
    "M109": "Set a tool's temperature and wait", "M140": "Set the bed's temperature",
    "M190": "Set the bed's temperature and wait", "M106": "Set the part fan (S0-255)",
    "M107": "Part fan off", "M114": "Report the position", "M115": "Report the firmware",
    "M117": "Display a message", "M220": "Speed factor (S percent)",
    "M221": "Extrude factor (S percent)", "M400": "Wait for the moves to finish",
}
ACTIONS = frozenset({"PAUSE", "RESUME", "CANCEL_PRINT", "M112", "FIRMWARE_RESTART", "RESTART",
                     "SDCARD_RESET_FILE", "HELP", "STATUS", "CLEAR_PAUSE"})


def help_texts(server: "Daemon") -> dict[str, str]:
    """Every command c5xd takes in a script, with its help: the gcode object's ``commands``
    and ``printer.gcode.help``. The tools are T<n> (Mainsail shows a button for each)."""
    out = dict(GCODE_HELP)
    tools = server.machine.model.config.tools if server.machine.model is not None else []
    for t in tools:
        out[f"T{t.number}"] = f"Select tool {t.name} ({t.kind})"
    out.update(KLIPPER_HELP)
    return dict(sorted(out.items()))


class Refused(Exception):
    """A script line c5xd will not run: the message is its console line, without ``!! ``."""


@dataclass
class Action:
    """One of c5xd's own actions in a script (``run`` is called in the script's order)."""
    line: str
    run: Callable[[], Awaitable[None]]


class Commands:
    def __init__(self, server: "Daemon", objects: Any):
        """``objects``: the PrinterObjects (objects.py, which reads this module's help)."""
        self.server = server
        self.objects = objects
        # SAVE_GCODE_STATE NAME -> (relative, relative E, feed)
        self.states: dict[str, tuple[bool, bool, float]] = {}

    @property
    def flavour(self) -> str:
        return self.server.machine.flavour.name

    async def run(self, lines: list[str]) -> None:
        """Translate every line first (a refusal sends nothing), then run them in order: the
        firmware lines between two actions as one console request."""
        plan = [self.translate(line) for line in lines]
        printer = self.server.printer
        for step in plan:
            for line in step if isinstance(step, list) else ():
                if (why := self.server.machine.over_limit(line, printer.feed.tool)) is not None:
                    raise ApiError(400, "over_limit", why)
        pending: list[str] = []
        for step in plan:
            if isinstance(step, list):
                pending += step
                continue
            if pending:
                await printer.console(pending)
                pending = []
            await step.run()
        if pending:
            await printer.console(pending)

    # -- one line ---------------------------------------------------------------------------
    def translate(self, line: str) -> "list[str] | Action":
        head = gcode_words.command(line)
        if head in ACTIONS:
            return Action(line, getattr(self, "_" + head.lower()))
        if gcode_words.is_command(line):     # G, M and T codes: as typed
            return [line]
        if self.flavour == "klipper":
            return [line]     # Klipper itself: its own commands as typed
        params = gcode_words.params(line)
        translate = getattr(self, "_" + head.lower(), None) if head in KLIPPER_HELP else None
        if translate is None:
            title = FLAVOUR_TITLES.get(self.flavour, self.flavour)
            why = NOT_HERE.get(head, f"a Klipper command this printer's firmware ({title}) "
                                     f"has no equivalent of")
            # Klipper's words for a command it does not know, then why, then where to look
            raise Refused(f'Unknown command:"{head or line}": {why} (a {title} printer; '
                          f'HELP lists the commands c5xd takes)')
        return translate(line, params)

    def _number(self, line: str, params: dict, name: str, default: float | None = None,
                low: float | None = None, high: float | None = None) -> float:
        raw = params.get(name)
        if raw is None:
            if default is None:
                raise Refused(f"Error on '{line}': missing {name}")
            return default
        try:
            value = float(raw)
        except ValueError:
            raise Refused(f"Error on '{line}': unable to parse {name}={raw!r}") from None
        if value != value or (low is not None and value < low) or (high is not None and value > high):
            span = (f"{low:g} to {high:g}" if low is not None and high is not None
                    else f"at least {low:g}" if low is not None else "a number")
            raise Refused(f"Error on '{line}': {name} must be {span} (got {raw})")
        return value

    def _set_heater_temperature(self, line: str, params: dict) -> list[str]:
        name = params.get("HEATER")
        heaters = {heater_object(h.tool): h for h in self.server.machine.heaters}
        if name is None or name.lower() not in heaters:
            known = ", ".join(heaters)
            raise Refused(f"Error on '{line}': " + (f"unknown heater {name!r}" if name else
                          "missing HEATER") + f" (this printer's heaters: {known})")
        heater = heaters[name.lower()]
        target = self._number(line, params, "TARGET", 0.0, low=0.0)
        if heater.tool is None:
            return [f"M140 S{target:g}"]
        return [f"M104 T{heater.tool} S{target:g}"]

    def _turn_off_heaters(self, line: str, params: dict) -> list[str]:
        return self.server.machine.heaters_off()

    def _set_fan_speed(self, line: str, params: dict) -> list[str]:
        name = params.get("FAN")
        if name is None or name.lower() != "fan":
            raise Refused(f"Error on '{line}': " + (f"unknown fan {name!r}" if name else
                          "missing FAN") + " (this printer's fans: fan, the part fan)")
        speed = self._number(line, params, "SPEED", low=0.0, high=1.0)
        if speed == 0.0:
            return ["M107"]
        if self.flavour == "rrf":    # RRF reads S of 1 or less as a fraction
            return [f"M106 P0 S{speed:.4g}"]
        return [f"M106 S{max(1, round(speed * 255))}"]

    def _set_display_text(self, line: str, params: dict) -> list[str]:
        msg = params.get("MSG", "")
        return [f"M117 {msg}".rstrip()]

    def _save_gcode_state(self, line: str, params: dict) -> Action:
        name = params.get("NAME", "default")

        async def save() -> None:
            done = self.server.printer.feed.commanded
            self.states[name] = (done.relative, done.relative_e, done.feed)
        return Action(line, save)

    def _restore_gcode_state(self, line: str, params: dict) -> Action:
        name = params.get("NAME", "default")
        if params.get("MOVE", "0") not in ("0", ""):
            raise Refused(f"Error on '{line}': MOVE=1 is not supported (c5xd restores the "
                          f"modes, not the position)")

        async def restore() -> None:
            if name not in self.states:
                raise Refused(f"Unknown g-code state: {name}")
            relative, relative_e, feed = self.states[name]
            # a G1 with F alone moves nothing: it sets the feed back, as Klipper restores it
            await self.server.printer.console(["G91" if relative else "G90",
                                               "M83" if relative_e else "M82", f"G1 F{feed:g}"])
        return Action(line, restore)

    def _set_gcode_offset(self, line: str, params: dict) -> list[str]:
        if "E" in params or "E_ADJUST" in params:
            raise Refused(f"Error on '{line}': an E offset is not supported (babysteps move "
                          f"X, Y and Z)")
        now = self.server.printer.feed.commanded.babystep
        words = []
        for axis in "XYZ":
            if axis in params:
                delta = self._number(line, params, axis) - now.get(axis, 0.0)
            elif f"{axis}_ADJUST" in params:
                delta = self._number(line, params, f"{axis}_ADJUST")
            else:
                continue
            if abs(delta) > 5.0:    # a babystep, not a move: more is a typing slip
                raise Refused(f"Error on '{line}': an offset of {delta:+g} mm on {axis} is "
                              f"more than a babystep (at most 5 mm at a time)")
            if round(delta, 6):
                words.append(f"{axis}{round(delta, 6):g}")
        return [f"M290 {' '.join(words)}"] if words else []

    def _get_position(self, line: str, params: dict) -> list[str]:
        return ["M114"]

    def _respond(self, line: str, params: dict) -> Action:
        """Klipper's [respond]: the message on the console, as its TYPE prefixes it."""
        kind = params.get("TYPE", "echo").lower()
        prefixes = {"echo": "echo:", "echo_no_space": "echo:", "command": "//", "error": "!!"}
        if kind not in prefixes:
            raise Refused(f"Error on '{line}': RESPOND TYPE '{params.get('TYPE')}' is invalid. "
                          f"Must be one of 'echo', 'echo_no_space', 'command' or 'error'")
        prefix = params.get("PREFIX", prefixes[kind])
        space = "" if kind == "echo_no_space" else " "
        message = f"{prefix}{space}{params.get('MSG', '')}"

        async def say() -> None:
            self.server.printer.feed.said(message)
        return Action(line, say)

    def _set_velocity_limit(self, line: str, params: dict) -> Action:
        if params:
            raise Refused(f"Error on '{line}': c5xd plans every move with the machine config's "
                          f"limits (its time estimates and the print's progress follow them): "
                          f"change them there, not at run time")
        limits = self.objects.motion()

        async def report() -> None:
            self.server.printer.feed.said("// " + "\n// ".join(
                f"{k}: {limits[k]:.6f}" for k in ("max_velocity", "max_accel",
                                                  "minimum_cruise_ratio",
                                                  "square_corner_velocity")))
        return Action(line, report)

    # -- c5xd's own actions -----------------------------------------------------------------
    async def _status(self) -> None:
        printer = self.server.printer
        if printer.connection != "connected":
            raise Refused(f"{printer.connection_error or printer.connection}\n"
                          f"Klipper state: Not ready")
        printer.feed.said("// Klipper state: Ready")

    async def _clear_pause(self) -> None:
        run = self.server.printer.run
        if run is not None and self.server.printer.status().get("state") in ("paused",
                                                                            "pausing"):
            raise Refused("c5xd's pause ends with RESUME or CANCEL_PRINT: a paused print "
                          "cannot be left paused and forgotten")

    async def _pause(self) -> None:
        await self._act(self.server.printer.pause_job(), "Print is not printing: nothing to pause")

    async def _resume(self) -> None:
        await self._act(self.server.printer.resume_job(), "Print is not paused, resume aborted")

    async def _cancel_print(self) -> None:
        await self._act(self.server.printer.cancel_job(), "No print to cancel")

    async def _act(self, pending, idle: str) -> None:
        if self.server.printer.run is None:
            pending.close()
            raise Refused(idle)
        try:
            await pending
        except ApiError as exc:
            raise Refused(exc.message) from None

    async def _m112(self) -> None:
        printer = self.server.printer
        if printer.link is None:
            raise Refused("the printer is not connected")
        await printer.prints.emergency_stop()

    async def _firmware_restart(self) -> None:
        printer = self.server.printer
        if printer.run is not None:
            raise Refused("a job is printing: cancel it before restarting the firmware")
        await printer.connect()
        if printer.connection != "connected":
            raise Refused(f"cannot reconnect to the printer: "
                          f"{printer.connection_error or printer.connection}")

    _restart = _firmware_restart

    async def _help(self) -> None:
        """Klipper's HELP: the commands and their help, one console answer (Mainsail's console
        tells its user to type it)."""
        lines = ["Available extended commands:"]
        lines += [f"{name:<10}: {text}" for name, text in help_texts(self.server).items()]
        self.server.printer.feed.said("// " + "\n// ".join(lines))

    async def _sdcard_reset_file(self) -> None:
        if self.server.printer.run is not None:
            raise Refused("SD busy: a job is printing")
        self.objects.reset_print_stats()
