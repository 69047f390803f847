"""Calibration and registration probing on Klipper, through Moonraker: what a routine's ``link``
is there.

The routines (c5xd/probing/calibration.py, c5xd/probing/registration.py) speak the serial
firmwares' probing: ``G30 S-1`` for a Z probe, whose reply they read in Marlin's words
(``Bed X: Y: Z:``), and ``G38.2``/``G38.3`` for a touch, after which they read where the probe
stopped (``M114``). Klipper has neither: its probe is ``PROBE`` (a ``[probe]`` section), which
comes down along Z from where the nozzle is until the probe triggers or Z reaches its
``position_min``, and its result is the ``probe`` object's ``last_z_result`` (the toolhead's Z
at the trigger). So here:

- a Z probe runs ``PROBE`` and answers with that result where the nozzle stopped
  (``gcode_move``), in the words the routines read;
- a touch straight down along Z (``G38.2 Z<end>``: every touch of a part's registration) runs
  ``PROBE`` at the touch's feed and leaves the nozzle where the probe triggered, in G-code
  coordinates (``last_z_result`` less the toolhead's offset from ``gcode_move``), so the
  ``M114`` after it reads the touch; a trigger below ``<end>`` (``PROBE`` knows no end but Z's
  minimum) is no touch within the touch's reach, as ``G38.2`` would say, and so is a probe
  that never triggers;
- a touch along X or Y, or upwards (``platter_centre``'s sideways touches of its block), has
  no Klipper command: it is answered as refused (:data:`SIDEWAYS`), and the calibration part
  refuses such a routine before anything moves (c5xd/probing/offsets.py);
- every other line goes as it is.

The rotary axes are G-code axes only once registered (MANUAL_STEPPER ... GCODE_AXIS, as every
job does), so a routine runs between the flavour's registration and its release.
"""
from __future__ import annotations

from typing import Any

from kinematics import gcode_words

Z_PROBES = frozenset({"G30", "PROBE"})
TOUCHES = frozenset({"G38.2", "G38.3", "G38.4", "G38.5"})
DOWN_TOUCHES = frozenset({"G38.2", "G38.3"})     # towards the work: what PROBE does on Z
SIDEWAYS = ("Klipper's probe ([probe], PROBE) only comes down along Z: there is no Klipper "
            "command for a touch along {axes}")


class KlipperProbing:
    def __init__(self, conn):
        # conn: the MoonrakerConnection (not imported, even for typing: it imports this module)
        self.conn = conn
        self.probes = 0

    async def command(self, line: str) -> list[str]:
        clean = gcode_words.clean(line).upper()
        word = gcode_words.command(clean)
        if word in TOUCHES:
            return await self._touch(word, gcode_words.words(clean))
        if word not in Z_PROBES:
            return await self.conn.command(line)
        replies = await self.conn.command("PROBE")
        if any(r.startswith("!!") for r in replies):
            return replies      # no [probe], or it did not trigger: the routine says so
        found = await self.conn.call("printer.objects.query", {"objects": {
            "probe": ["last_z_result"], "gcode_move": ["gcode_position"]}})
        status = found.get("status") or {}
        z = (status.get("probe") or {}).get("last_z_result")
        pos = (status.get("gcode_move") or {}).get("gcode_position") or [0.0, 0.0]
        if z is None:
            return replies + ["Error: Klipper's probe object has no result"]
        self.probes += 1
        return replies + [f"Bed X: {pos[0]:.3f} Y: {pos[1]:.3f} Z: {float(z):.4f}"]

    async def _touch(self, word: str, words: dict[str, float]) -> list[str]:
        """A touch as Klipper can make it: straight down along Z, with ``PROBE``."""
        z_letter = self.conn.machine.linear[2:3] or "Z"
        moving = {a: v for a, v in words.items() if a != "F"}
        if word not in DOWN_TOUCHES or set(moving) != {z_letter}:
            axes = "".join(sorted(moving)) or "no axis"
            return [f"Error: {word} {axes}: " + SIDEWAYS.format(axes=axes)]
        end = moving[z_letter]
        found = await self._where()
        if found is None:
            return ["Error: Klipper's gcode_move has no position"]
        _, z_now, _ = found
        if end >= z_now:
            return [f"Error: {word} {z_letter}{end:.4f} from {z_letter}{z_now:.4f} goes up: "
                    + SIDEWAYS.format(axes=f"+{z_letter}")]
        speed = f" PROBE_SPEED={words['F'] / 60.0:.3f}" if words.get("F") else ""
        replies = await self.conn.command("PROBE" + speed)
        failed = [r for r in replies if r.startswith("!!")]
        if failed:      # it never triggered (or Klipper refused: not homed, no [probe])
            return replies if word == "G38.3" else replies + [f"Error: {word}: {failed[0][3:]}"]
        found = await self._where(probe=True)
        if found is None:
            return replies + ["Error: Klipper's probe object has no result"]
        touched = found[2]
        self.probes += 1
        if touched < end - 1e-4:
            # PROBE went on past the touch's end (it stops only at Z's position_min): no
            # contact within the reach the touch asked for, as G38.2 would say
            return replies + [f"{'Error: ' if word == 'G38.2' else ''}{word}: no contact down to "
                              f"{z_letter}{end:.4f} (Klipper's PROBE triggered at "
                              f"{z_letter}{touched:.4f})"]
        # the nozzle back to the trigger (PROBE halts a little past it): M114 reads the touch
        await self.conn.script(["SAVE_GCODE_STATE NAME=c5xd_touch", "G90",
                                f"G1 {z_letter}{touched:.4f}",
                                "RESTORE_GCODE_STATE NAME=c5xd_touch"])
        return replies

    async def _where(self, probe: bool = False) -> tuple[int, float, float | None] | None:
        """(Z's index in gcode_position, the nozzle's G-code Z, and with ``probe`` the last
        trigger's G-code Z: last_z_result is the toolhead's, the G-code offsets apart)."""
        objects = {"gcode_move": ["gcode_position", "axis_map"], "toolhead": ["position"]}
        if probe:
            objects["probe"] = ["last_z_result"]
        from c5xd.link import LinkError
        from c5xd.printer.moonraker.client import MoonrakerError
        try:
            found = await self.conn.call("printer.objects.query", {"objects": objects})
        except MoonrakerError as exc:   # as a console line's failure says it (conn.command)
            raise LinkError(f"asking Klipper where the probe is: {exc}") from None
        status = found.get("status") or {}
        gm = status.get("gcode_move") or {}
        pos, axes = gm.get("gcode_position"), gm.get("axis_map") or {"Z": 2}
        zi = axes.get(self.conn.machine.linear[2:3] or "Z", 2)
        if not pos or zi >= len(pos):
            return None
        z = float(pos[zi])
        if not probe:
            return zi, z, None
        last = (status.get("probe") or {}).get("last_z_result")
        head = (status.get("toolhead") or {}).get("position") or []
        if last is None or len(head) < 3:
            return None
        return zi, z, float(last) - (float(head[2]) - z)


async def run_routine(conn, routine, **params) -> Any:
    """``routine(link, **params)`` with the rotary axes registered around it."""
    model = conn.machine.model
    axes = model.config.axes if model is not None else None
    flavour = getattr(model, "flavour", None)
    register = flavour.register_axes(axes) if flavour is not None and axes is not None else []
    if register:
        await conn.script(register)
    try:
        return await routine(KlipperProbing(conn), **params)
    finally:
        if register:
            await conn.script(flavour.release_axes(axes))
