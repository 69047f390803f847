"""Calibration probing on Klipper, through Moonraker: what a calibration routine's ``link`` is.

The routines (c5xd/probing/calibration.py) speak the serial firmwares' probing: ``G30 S-1`` for
a Z probe, whose reply they read in Marlin's words (``Bed X: Y: Z:``), and ``G38.2`` for a
touch. Klipper has neither: its Z probe is ``PROBE`` (a ``[probe]`` section), its result the
``probe`` object's ``last_z_result``. So here a Z probe runs ``PROBE`` and answers with that
result where the nozzle stopped (``gcode_move``), in the words the routines read; a touch is
refused in words the routines stop on (Klipper has no touch probing); every other line goes as
it is. The rotary axes are G-code axes only once registered (MANUAL_STEPPER ... GCODE_AXIS, as
every job does), so a routine runs between the flavour's registration and its release.
"""
from __future__ import annotations

from typing import Any

from kinematics import gcode_words

Z_PROBES = frozenset({"G30", "PROBE"})
TOUCHES = frozenset({"G38.2", "G38.3", "G38.4", "G38.5"})


class KlipperProbing:
    def __init__(self, conn):
        # conn: the MoonrakerConnection (not imported, even for typing: it imports this module)
        self.conn = conn
        self.probes = 0

    async def command(self, line: str) -> list[str]:
        word = gcode_words.command(gcode_words.clean(line).upper())
        if word in TOUCHES:
            return [f"Error: Klipper has no {word} (touch probing): this routine needs a "
                    "firmware that has it"]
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
