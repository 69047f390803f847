"""The machine component: the loaded model (with calibration) and what the printer side needs of it.

The kinematics library reads any machine (axis letters, kinds, tools); this part turns it into
the few facts the printer side works with, once, so nothing past it assumes one machine's
``X Y Z A B`` and ``T0``:

* ``axes``: the G-code letters, linear first, then rotary, each with its role and range;
* ``heaters``: one per heated tool, named as the config names the tool, and the bed;
* ``pause_geometry()``: lift and clearance from the *calibrated* geometry;
* ``stop_lines()``: what a cancel sends — every heater off, lift along the tool axis, the
  machine's end script;
* ``position()`` / ``heater_status()``: a firmware report keyed by the configured letters and
  heater names (a continuous rotary axis as its angle in [0, 360) plus whole turns).

It is re-derived when calibration changes (``set_calibration``) and says so on the bus
(``machine:changed``).
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from c5xd.link.pause import PauseGeometry, num
from kinematics import gcode_words

if TYPE_CHECKING:
    from c5xd.daemon import Daemon

log = logging.getLogger("c5xd.machine.model")

# a pause lifts to where no part up to this tall, at any tilt, can reach the nozzle
PAUSE_PART_HEIGHT = 50.0
BED = "bed"


@dataclass(frozen=True)
class Axis:
    letter: str
    role: str                  # x, y, z, tilt, rotate
    rotary: bool
    min: float | None
    max: float | None

    @property
    def continuous(self) -> bool:
        """A rotary axis without travel limits (a platter that turns for ever)."""
        return self.rotary and self.min is None and self.max is None

    def describe(self) -> dict:
        return {"letter": self.letter, "role": self.role,
                "kind": "rotary" if self.rotary else "linear", "min": self.min, "max": self.max,
                "continuous": self.continuous}


@dataclass(frozen=True)
class Heater:
    name: str                  # as the config names it: the tool's name, or "bed"
    firmware: str              # what the firmware calls it in M105 reports: T<n>, B
    tool: int | None           # the tool number (None for the bed)
    limit: float = 350.0       # °C a target may be at most (the machine config's max_temperature)

    def off(self) -> str:
        return "M140 S0" if self.tool is None else f"M104 T{self.tool} S0"


DEFAULT_AXES = (Axis("X", "x", False, None, None), Axis("Y", "y", False, None, None),
                Axis("Z", "z", False, None, None), Axis("A", "tilt", True, None, None),
                Axis("B", "rotate", True, None, None))


def _axes(config) -> tuple[Axis, ...]:
    out = []
    for role in ("x", "y", "z", "tilt", "rotate"):
        a = getattr(config.axes, role, None)
        if a is not None:
            out.append(Axis(a.letter.upper(), role, role in ("tilt", "rotate"), a.min, a.max))
    return tuple(out)


def _heaters(config) -> tuple[Heater, ...]:
    out = []
    for tool in sorted(config.tools, key=lambda t: t.number):
        material = config.materials.get(tool.material) if tool.material else None
        temperature = tool.temperature if tool.temperature is not None else (
            material.temperature if material is not None else 0.0)
        # an extruder always has a heater; a syringe only if its material is printed warm
        if tool.kind == "extruder" or (tool.kind == "syringe" and temperature > 0):
            out.append(Heater(tool.name, f"T{tool.number}", tool.number, tool.max_temperature))
    return tuple(out) + (Heater(BED, "B", None, config.platter.max_temperature),)


class Machine:
    """What the printer side knows of the machine; ``model`` is the calibrated kinematics one."""

    def __init__(self, server: "Daemon | None" = None, *, path: str | None = None):
        self.server = server
        self.path = path if path is not None else str(server.config.machine_path())
        self.nominal = self._load()
        self.model = self.nominal
        self.calibration: dict | None = None
        self._derive()

    def _load(self):
        try:
            from kinematics import load_machine
            return load_machine(self.path)
        except (ImportError, OSError, ValueError) as exc:
            log.warning("machine model unavailable (%s); X Y Z A B and one tool assumed", exc)
            return None

    def _derive(self) -> None:
        config = self.model.config if self.model is not None else None
        self.axes = _axes(config) if config is not None else DEFAULT_AXES
        self.heaters = _heaters(config) if config is not None else (
            Heater("T0", "T0", 0), Heater(BED, "B", None, 150.0))

    @property
    def flavour(self):
        """The firmware flavour (its planner's size, whether it times its own queue)."""
        from kinematics.flavours import Flavour
        return self.model.flavour if self.model is not None else Flavour

    def shared(self):
        """The nominal model for a worker process (sent pickled: a few kB, about a millisecond,
        where loading the YAML again takes tens); calibration goes with it as offsets."""
        if self.nominal is None:
            from c5xd.http.errors import ApiError
            raise ApiError(503, "no_machine", f"the machine model {self.path} could not be "
                                              f"loaded (see the daemon's log)")
        return self.nominal

    async def start(self) -> None:
        if self.server is not None:
            current = self.server.calibration.current()
            if current:
                self.set_calibration(current.get("offsets") or {})

    # -- calibration ----------------------------------------------------------------------
    def set_calibration(self, offsets: dict | None) -> None:
        """Re-derive the model from the nominal one with these offsets; ``machine:changed``."""
        if self.nominal is None:
            return
        try:
            self.model = self.nominal.with_calibration(offsets or {})
        except (ValueError, TypeError) as exc:
            log.warning("calibration not applied to the machine model: %s", exc)
            return
        self.calibration = dict(offsets or {})
        self._derive()
        if self.server is not None:
            self.server.bus.emit("machine:changed")

    # -- letters --------------------------------------------------------------------------
    @property
    def letters(self) -> str:
        """Every axis letter, linear first, then rotary: 'XYZAB', 'XYZUV', 'XYZBC', 'XYZ'."""
        return "".join(a.letter for a in self.axes)

    @property
    def linear(self) -> str:
        return "".join(a.letter for a in self.axes if not a.rotary)

    @property
    def rotary(self) -> str:
        return "".join(a.letter for a in self.axes if a.rotary)

    @property
    def kind(self) -> str:
        return self.model.config.kind if self.model is not None else "rotary_bed"

    def describe(self) -> dict:
        return {"name": self.model.name if self.model is not None else None, "kind": self.kind,
                "axes": [a.describe() for a in self.axes],
                "heaters": [{"name": h.name, "tool": h.tool} for h in self.heaters]}

    # -- reports --------------------------------------------------------------------------
    def position(self, reported: dict) -> dict:
        """A firmware position report keyed by the configured letters (None: not reported)."""
        return {a.letter: reported.get(a.letter) for a in self.axes}

    def rotary_status(self, reported: dict) -> dict:
        """Each continuous rotary axis as its angle in [0, 360) and whole turns from zero."""
        out = {}
        for a in self.axes:
            value = reported.get(a.letter)
            if a.continuous and value is not None:
                turns = math.floor(value / 360.0)
                out[a.letter] = {"angle": round(value - 360.0 * turns, 6) % 360.0, "turns": turns}
        return out

    def heater_status(self, temperatures: dict) -> dict:
        """The link's temperatures (firmware names) as the configured heaters, every one of them;
        a heater the firmware has not reported yet has None for both values."""
        out = {}
        for h in self.heaters:
            actual, target = temperatures.get(h.firmware, (None, None))
            out[h.name] = {"actual": actual, "target": target, "tool": h.tool}
        return out

    # -- pausing and stopping ---------------------------------------------------------------
    def pause_geometry(self) -> PauseGeometry | None:
        """Pause lift and rotary clearance from the calibrated model (limits, axis geometry,
        platter), so a paused 5-axis job never rotates the part into the nozzle."""
        if self.model is None:
            return None
        c = self.model.config
        z_max = float(c.axes.z.max)
        if c.geometry is None:      # no rotary axes: lifting is all it takes
            return PauseGeometry(z_max=z_max)
        return PauseGeometry.for_machine(z_max=z_max, c_a=tuple(c.geometry.c_A),
                                         c_b=tuple(c.geometry.c_B),
                                         platter_radius=0.5 * float(c.platter.diameter),
                                         part_height=PAUSE_PART_HEIGHT)

    def heaters_off(self) -> list[str]:
        return [h.off() for h in self.heaters]

    def over_limit(self, line: str, tool: int | None) -> str | None:
        """Why a line sets a heater above its limit (None: it does not); ``tool`` is the one in
        use, which an ``M104`` without ``T`` heats. One check for every door a person or an
        app sets a temperature by, so the limit is the same on all of them."""
        head, words = gcode_words.read(line)
        if head in ("M104", "M109"):
            number = int(words.get("T", tool or 0))
            heater = next((h for h in self.heaters if h.tool == number), None)
        elif head in ("M140", "M190"):
            heater = next((h for h in self.heaters if h.tool is None), None)
        else:
            return None
        target = max(words.get("S", 0.0), words.get("R", 0.0))
        if heater is None or target <= heater.limit:
            return None
        where = "platter.max_temperature" if heater.tool is None else "tools[].max_temperature"
        return (f"{line.strip()!r} sets heater {heater.name!r} to {target:g} °C, over its limit "
                f"of {heater.limit:g} °C ({where} in the machine config)")

    def end_script(self, job_name: str = "job") -> list[str]:
        """The machine's end script with its placeholders filled in for the conformal tool."""
        if self.model is None or not self.model.config.gcode.end.strip():
            return []
        from kinematics.gcode import template_values
        text = self.model.config.gcode.end.format_map(template_values(self.model, job_name))
        from kinematics.gcode_words import clean
        return [line for line in map(clean, text.splitlines()) if line]

    def stop_lines(self, z: float | None, job_name: str = "job") -> list[str]:
        """A cancel: every heater off first, then :meth:`lift_and_end`."""
        return self.heaters_off() + self.lift_and_end(z, job_name)

    def lift_and_end(self, z: float | None, job_name: str = "job") -> list[str]:
        """The nozzle lifted along the tool axis (machine +Z on a rotary-bed machine) to the pause
        clearance, then the machine's end script — whose rotary moves are safe only that high."""
        geom = self.pause_geometry() or PauseGeometry()
        zl = self.linear[2:3] or "Z"
        if z is not None:
            lines = ["G90", f"G0 {zl}{num(geom.lift_height(z))} F{num(geom.z_feed)}"]
        else:   # where Z is not known, lift by the pause lift, relative
            lines = ["G91", f"G0 {zl}{num(geom.lift)} F{num(geom.z_feed)}", "G90"]
        return lines + self.end_script(job_name)

    def sim_limits(self):
        """The simulator's travel (the machine config's axis ranges) and motion planner (None:
        the simulator's own)."""
        if self.nominal is None:
            return None
        from c5xd.sim import MachineLimits
        ax = self.nominal.config.axes
        tilt = ax.tilt
        a = (tilt.min if tilt.min is not None else -math.inf,
             tilt.max if tilt.max is not None else math.inf) if tilt is not None else (-math.inf, math.inf)
        from kinematics.gcode_moves import home_position
        from kinematics.motion import limits
        # its clock: the machine firmware's planner, so a simulated print lasts a real one's;
        # and it homes where that planner takes G28 to leave the head
        home = home_position(self.nominal)
        return MachineLimits(x=(ax.x.min, ax.x.max), y=(ax.y.min, ax.y.max),
                             z=(ax.z.min, ax.z.max), a=a, motion=limits(self.nominal),
                             home=(home["X"], home["Y"], home["Z"]))

    def rotary_signs(self) -> tuple[int, int]:
        """The firmware's sense of the tilt and rotation axes (G-code value = sign × the model's
        right-hand angle about u_A, u_B); (1, 1) where the machine has none."""
        if self.nominal is None:
            return 1, 1
        ax = self.nominal.config.axes
        return tuple(int(getattr(getattr(ax, role, None), "sign", 1) or 1)
                     for role in ("tilt", "rotate"))

    def bed_centre(self) -> tuple[float, float, float] | None:
        """A machine without rotary geometry: the middle of its X/Y travel on the bed's top (Z 0)."""
        if self.nominal is None:
            return None
        ax = self.nominal.config.axes
        return (0.5 * (ax.x.min + ax.x.max), 0.5 * (ax.y.min + ax.y.max), 0.0)

    def truth(self, shift: dict[str, Any]):
        """The simulator's machine, "as built": the nominal geometry shifted a little, so probing
        finds something to correct, as on a real machine. The simulator turns its axes by the
        G-code value, so an axis whose firmware turns the other way (``sign: -1``) is the model's
        direction reversed there. A machine without rotary geometry gets a flat bed (no axis
        ever turns it) the size of its platter, its top ``shift["c_B"]`` off Z 0."""
        if self.nominal is None:
            return None
        from c5xd.sim import MachineTruth
        c = self.nominal.config
        tool_error = {int(k): float(v) for k, v in (shift.get("tool_z_error") or {}).items()}
        g = c.geometry
        if g is None:
            bed = tuple(float(v + d) for v, d in zip(self.bed_centre(), shift["c_B"]))
            return MachineTruth(c_a=(bed[0], bed[1], bed[2] - 50.0), c_b=bed,
                                platter_radius=0.5 * float(c.platter.diameter),
                                platter_thickness=float(c.platter.thickness), block=None,
                                tool_z_error=tool_error)
        s_a, s_b = self.rotary_signs()
        return MachineTruth(
            c_a=tuple(float(v + d) for v, d in zip(g.c_A, shift["c_A"])),
            u_a=tuple(s_a * float(v) for v in g.u_A),
            c_b=tuple(float(v + d) for v, d in zip(g.c_B, shift["c_B"])),
            u_b=tuple(s_b * float(v) for v in g.u_B), tool_z_error=tool_error)
