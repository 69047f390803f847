"""Pause and resume moves for a 5-axis rotary-bed machine, as plain G-code lines (no I/O).

On a rotary-bed machine the tool never tilts: whatever A and B are, the tool axis is machine +Z,
and while printing the nozzle sits above the surface with the surface normal pointing at it. So
"lift along the tool axis" is a pure +Z move — it leaves the part — and it goes up to ``safe_z``,
the height above which nothing on the platter can reach at any tilt, so that parking and rotary
moves afterwards cannot touch the print. The lift is clamped to ``z_max``; a lift that cannot reach
``safe_z`` still lifts as far as it may, and then parks nowhere and turns no rotary axis.

Resume runs in the safe order: rotary axes while lifted, then X Y, then lower, then unretract,
then set E, feed and the modes back, so the firmware is in exactly the saved state.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from decimal import Decimal

from c5xd.printer.gcode import ModalState


@dataclass
class PauseGeometry:
    """The few machine numbers pausing needs (the daemon fills them from the machine config)."""
    z_max: float = math.inf        # top of Z travel
    safe_z: float = -math.inf      # above this, no A/B pose brings the platter or part to the tip
    lift: float = 5.0              # lift at least this much above the pause point
    retract: float = 1.0           # mm of filament
    park_xy: tuple | None = None   # optional parking spot, reached only at or above safe_z
    retract_feed: float = 1800.0
    z_feed: float = 600.0
    travel_feed: float = 3000.0
    rotary_feed: float = 1800.0

    def __post_init__(self):
        for name in ("lift", "retract"):
            if getattr(self, name) < 0:
                raise ValueError(f"pause {name} must not be negative, got {getattr(self, name)}")

    @classmethod
    def for_machine(cls, *, z_max: float, c_a, c_b, platter_radius: float, part_height: float,
                    margin: float = 5.0, **options) -> "PauseGeometry":
        """``safe_z`` from the machine's geometry: no point of the platter or of a part up to
        ``part_height`` tall is farther from the A axis point ``c_a`` than
        ``|c_b - c_a| + sqrt(r² + h²)``, whatever A and B are, so above that (plus ``margin``)
        rotary moves and parking cannot touch anything."""
        reach = math.dist(c_a, c_b) + math.hypot(platter_radius, part_height)
        return cls(z_max=z_max, safe_z=float(c_a[2]) + reach + margin, **options)

    def lift_height(self, z: float) -> float:
        return max(z, min(max(z + self.lift, self.safe_z), self.z_max))


def num(v: float) -> str:
    """Shortest text that reads back as exactly ``v``, never with an exponent: a firmware reads
    ``E1.2e-05`` as E1.2, then E-05 (kinematics/README.md, "Reading G-code")."""
    text = repr(float(v))
    if "e" in text:
        text = format(Decimal(text), "f")
    return text[:-2] if text.endswith(".0") else text


def _letters(state: ModalState) -> tuple[str, str, str, str]:
    """X, Y, Z and the rotary letters of the machine the state is kept for (E is last)."""
    axes = state.axes
    return axes[0], axes[1], axes[2], axes[3:-1]


def pause_moves(saved: ModalState, geom: PauseGeometry) -> list[str]:
    pos = saved.position
    x, y, z, _ = _letters(saved)
    lift_z = geom.lift_height(pos[z])
    lines = ["G90", "M83"]
    if geom.retract:
        lines.append(f"G1 E-{num(geom.retract)} F{num(geom.retract_feed)}")
    lines.append(f"G0 {z}{num(lift_z)} F{num(geom.z_feed)}")
    if geom.park_xy is not None and lift_z >= geom.safe_z:
        lines.append(f"G0 {x}{num(geom.park_xy[0])} {y}{num(geom.park_xy[1])} "
                     f"F{num(geom.travel_feed)}")
    return lines


def resume_moves(saved: ModalState, geom: PauseGeometry, *, current: ModalState | None = None,
                 heater_targets: dict | None = None) -> list[str]:
    """Lines that bring the machine from its paused pose back to ``saved`` exactly.

    ``current`` is the state while paused (where the pause moves, and anything the user did,
    left it); ``heater_targets`` the targets now, so heaters switched off meanwhile are waited for.
    """
    pos = saved.position
    lines = ["G90", "M83"]
    if current is not None and current.tool != saved.tool:
        lines.append(f"T{saved.tool}")
    for name, target in sorted(saved.targets.items()):
        if heater_targets is None or heater_targets.get(name) == target or not target:
            continue
        lines.append(f"M190 S{num(target)}" if name == "B" else f"M109 T{name[1:]} S{num(target)}")
    x, y, z, rotary = _letters(saved)
    lift_z = geom.lift_height(pos[z])
    now_z = current.position.get(z) if current is not None else None
    if now_z is not None and now_z > lift_z:
        lift_z = now_z
    lines.append(f"G0 {z}{num(lift_z)} F{num(geom.z_feed)}")
    if rotary:
        turn = " ".join(f"{a}{num(pos[a])}" for a in rotary)
        lines.append(f"G0 {turn} F{num(geom.rotary_feed)}")
    lines.append(f"G0 {x}{num(pos[x])} {y}{num(pos[y])} F{num(geom.travel_feed)}")
    lines.append(f"G0 {z}{num(pos[z])} F{num(geom.z_feed)}")
    if geom.retract:
        lines.append(f"G1 E{num(geom.retract)} F{num(geom.retract_feed)}")
    if not saved.relative_e:        # absolute E: the file's E values must go on from where they were
        lines.append(f"G92 E{num(pos['E'])}")
    lines.append("G91" if saved.relative_axes else "G90")
    lines.append("M83" if saved.relative_e else "M82")
    if saved.feed is not None:
        lines.append(f"G1 F{num(saved.feed)}")
    return lines
