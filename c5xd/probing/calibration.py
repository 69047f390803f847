"""Probe calibration of the rotary-bed geometry (``shared/spec/kinematics.md``): the A axis line,
the platter centre (B axis), the B axis direction, and a tool's Z offset.

Each routine is a coroutine ``run_<name>(link, **params)`` over a :class:`c5xd.link.PrinterLink`
(the daemon's ``offsets`` component finds them by that name) and returns a
:class:`CalibrationResult` whose ``offsets`` are in the form ``Machine.with_calibration`` takes
(``c_A``, ``u_A``, ``c_B``, ``tool_offsets``), with the residual of every probe. When the residuals say the
model does not fit (a dirty platter, a probe hitting the wrong thing, a loose cradle) the routine
refuses with :class:`CalibrationError` instead of returning numbers that look precise.

The fits are plain linear least squares:

* **A axis** (tilt about +X through ``c_A``; platter top ``h`` above the axis): the platter top at
  tilt A is the plane ``n(A)·(p − c_A) = h`` with ``n(A) = (0, −sin A, cos A)``, so a vertical
  probe at ``y`` that triggers at height ``z`` gives one equation linear in ``(c_Az, c_Ay, h)``::

      z cos A − y sin A = c_Az cos A − c_Ay sin A + h

  Three tilts determine it; more (and several points per tilt) leave residuals to judge it by.
  Probed at two X positions, the same equation with ``c_Ay``, ``c_Az`` and ``h`` linear in X
  gives the axis's direction as well (``fit_a_axis_line``).
* **Platter centre**: a cylindrical reference block on the platter is touched from four sides at
  each B angle (A = 0); the midpoints of opposite touches are its centre, exactly, whatever the
  touch height. Its centre circles the B axis, so a circle fit (Kåsa: ``x² + y² = 2ax + 2by + c``,
  linear) through three or more centres gives ``c_B``'s x and y.
* **B axis direction**: the platter top probed on a ring at A = 0 at several B angles; a plane
  per angle (linear least squares), their upward normals averaged (a face's wobble turns with
  B and cancels): ``u_B``.
* **Tool Z offset**: the same platter points probed with the reference tool and with the tool;
  the offset is the mean difference (``+`` = the tool's tip sits higher than the reference's).

``axes`` names the machine's tilt and rotation letters (``AB``; ``UV`` on Open5x, ``BC`` on the
Klipper build; empty on a cartesian printer, where only ``tool_z_offset`` applies), ``u_A`` the
tilt axis's nominal direction (+X on the E3D, +Y on the Klipper build) and ``signs`` the
firmware's sense of each rotary axis (``sign`` in the machine config: G-code value = sign × the
model's right-hand angle): the daemon passes them from the machine model. The A-axis fit is
written about +X; for another direction it runs in the frame (``u``, ``w = ẑ × u``, ``ẑ``),
where a tilt about ``u`` is a tilt about +X, and the result is turned back.

Each routine says what the machine must have for it (``requires``: ``"rotary"`` for the axis
geometry); the daemon refuses the others on a machine without them.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from c5xd.link.protocol import parse_position, parse_probe


class CalibrationError(ValueError):
    """The probing does not support a result (too few probes, residuals too large, no contact)."""


@dataclass
class CalibrationResult:
    method: str
    offsets: dict
    residuals: list            # mm, one per probe (or per fitted point)
    rms: float
    max_abs: float
    details: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)


# ---- fits (pure) -----------------------------------------------------------------------------
def fit_a_axis(y, z, a_deg):
    """Least-squares ``(c_Ay, c_Az, h)`` from vertical probes at ``y`` hitting ``z`` at tilts A."""
    y, z, a = (np.asarray(v, float) for v in (y, z, a_deg))
    _need_tilts(a)
    c, s = np.cos(np.radians(a)), np.sin(np.radians(a))
    m = np.column_stack([c, -s, np.ones_like(c)])
    rhs = z * c - y * s
    (cz, cy, h), *_ = np.linalg.lstsq(m, rhs, rcond=None)
    # residual in mm along the probe (vertical): divide the plane-equation error by cos A
    residuals = (m @ [cz, cy, h] - rhs) / c
    return float(cy), float(cz), float(h), residuals


def fit_a_axis_line(x, y, z, a_deg, x0: float):
    """The A axis as a line, from probes at two or more X positions: least squares
    ``(c_Ay, c_Az, h)`` at ``x0`` and their slopes along X, to first order in the axis's tilt
    (its direction is ``(1, dy/dx, dz/dx)``; the platter top may lean along X too)::

        z cos A − y sin A = (c_Az + k_z dx) cos A − (c_Ay + k_y dx) sin A + h + k_h dx

    Returns (c_Ay, c_Az, h, unit direction, residuals)."""
    x, y, z, a = (np.asarray(v, float) for v in (x, y, z, a_deg))
    _need_tilts(a)
    if len(np.unique(np.round(x, 6))) < 2:
        raise CalibrationError("the A axis direction needs probes at two or more X positions")
    c, s, dx = np.cos(np.radians(a)), np.sin(np.radians(a)), x - x0
    m = np.column_stack([c, dx * c, -s, -dx * s, np.ones_like(c), dx])
    rhs = z * c - y * s
    sol, *_ = np.linalg.lstsq(m, rhs, rcond=None)
    cz, kz, cy, ky, h, _ = sol
    residuals = (m @ sol - rhs) / c
    u = np.array([1.0, ky, kz])
    return float(cy), float(cz), float(h), u / np.linalg.norm(u), residuals


def axis_frame(u_a) -> tuple[np.ndarray, np.ndarray]:
    """The fit's frame for a tilt axis of nominal direction ``u_a``: its horizontal unit ``u``
    and ``w = ẑ × u``; for ``u_a`` = +X that is (+X, +Y), the frame the fits are written in."""
    u = np.array(u_a, float)
    u[2] = 0.0
    if np.linalg.norm(u) < 1e-6:
        raise CalibrationError(f"the tilt axis direction {list(u_a)} is not horizontal enough "
                               "to probe its platter from above")
    u /= np.linalg.norm(u)
    return u, np.cross([0.0, 0.0, 1.0], u)


def _need_tilts(a: np.ndarray) -> None:
    if len(np.unique(np.round(a, 6))) < 3:
        raise CalibrationError("the A axis fit needs probes at three or more different tilts")


def fit_circle(xy):
    """Kåsa circle fit: centre (x, y), radius, radial residuals."""
    xy = np.asarray(xy, float)
    if len(xy) < 3:
        raise CalibrationError("the circle fit needs three or more points")
    m = np.column_stack([2 * xy, np.ones(len(xy))])
    rhs = (xy ** 2).sum(axis=1)
    (cx, cy, c), *_ = np.linalg.lstsq(m, rhs, rcond=None)
    r = math.sqrt(max(c + cx * cx + cy * cy, 0.0))
    residuals = np.hypot(xy[:, 0] - cx, xy[:, 1] - cy) - r
    return float(cx), float(cy), r, residuals


def fit_b_direction(xs, ys, zs, groups):
    """The B axis direction from platter-top probes at A = 0, grouped by B angle: a plane
    ``z = a x + b y + c`` per group (one linear least squares each), its upward normal, and their
    mean: the platter face is square to its axis only to a tolerance, and its wobble turns with
    B, so over B angles spread round the circle it averages out. (u_B, residuals in mm)."""
    xs, ys, zs, groups = (np.asarray(v, float) for v in (xs, ys, zs, groups))
    normals, residuals = [], np.empty_like(zs)
    for g in np.unique(groups):
        k = groups == g
        if k.sum() < 3:
            raise CalibrationError("the B axis fit needs three or more probes at each B angle")
        m = np.column_stack([xs[k], ys[k], np.ones(k.sum())])
        (a, b, c), *_ = np.linalg.lstsq(m, zs[k], rcond=None)
        residuals[k] = zs[k] - m @ (a, b, c)
        n = np.array([-a, -b, 1.0])
        normals.append(n / np.linalg.norm(n))
    u = np.mean(normals, axis=0)
    return u / np.linalg.norm(u), residuals


def _judge(method: str, residuals, max_residual: float) -> tuple[float, float]:
    residuals = np.asarray(residuals, float)
    rms = float(np.sqrt(np.mean(residuals ** 2)))
    worst = float(np.max(np.abs(residuals)))
    if rms > max_residual:
        raise CalibrationError(f"{method}: probe residuals too large (rms {rms:.4f} mm, worst "
                               f"{worst:.4f} mm, allowed rms {max_residual} mm); check the platter "
                               "and the probe and run it again")
    return rms, worst


# ---- probing over the link -------------------------------------------------------------------
def _f(v: float) -> str:
    return f"{v:.4f}"


async def _move(link, **axes) -> None:
    words = " ".join(f"{k}{_f(v)}" for k, v in axes.items() if k != "F")
    await link.command(f"G0 {words} F{axes.get('F', 3000)}")


async def _turning_flat(link, z: float, angles, axes: str, signs=(1, 1)):
    """Up to ``z``, the tilt level, then each B angle (the model's, right-hand about u_B) in
    turn, yielded once the platter is there."""
    await link.command("G90")
    await _move(link, Z=z)
    await _move(link, **{axes[0]: 0.0})
    for b in angles:
        await _move(link, **{axes[1]: signs[1] * b})
        yield b


def requires(*needs: str):
    """What a routine needs of the machine (``"rotary"``: tilt and rotation axes) and of its
    firmware (``"sideways_touch"``: a touch along X and Y, ``G38.2``, which Klipper has not)."""
    def mark(fn):
        fn.requires = frozenset(needs)
        return fn
    return mark


def _turned(xy, b: float) -> tuple[float, float]:
    """A platter-frame point (x, y) as it lies after B turned by ``b`` degrees."""
    t = math.radians(b)
    return (xy[0] * math.cos(t) - xy[1] * math.sin(t), xy[0] * math.sin(t) + xy[1] * math.cos(t))


async def _probe_down(link, x: float, y: float, probe_command: str) -> float:
    await _move(link, X=x, Y=y)
    lines = await link.command(probe_command)
    for line in lines:
        z = parse_probe(line)
        if z is not None:
            return z
    raise CalibrationError(f"probe at X{x:.3f} Y{y:.3f} found no surface ({' | '.join(lines)})")


async def _touch(link, axis: str, target: float) -> float:
    """G38.2 towards ``target`` along ``axis``; the ``axis`` coordinate where it touched."""
    lines = await link.command(f"G38.2 {axis}{_f(target)} F300")
    if any(line.lower().startswith("error") for line in lines):
        raise CalibrationError(f"touch towards {axis}{target:.3f} found nothing ({' | '.join(lines)})")
    for line in await link.command("M114"):
        pos = parse_position(line)
        if pos:
            return pos[axis]
    raise CalibrationError("no position report after a touch")


@requires("rotary")
async def run_a_axis(link, *, c_A=(0.0, 0.0, 30.0), c_B=(0.0, 0.0, 35.0), u_A=(1.0, 0.0, 0.0),
                     signs=(1, 1), tilts=(-60.0, -45.0, -30.0, 0.0, 30.0, 45.0, 60.0),
                     probe_offsets=((-10.0, -4.0), (-10.0, 0.0), (-10.0, 4.0),
                                    (4.0, -4.0), (4.0, 0.0), (4.0, 4.0)),
                     safe_z: float | None = None, probe_command: str = "G30 S-1",
                     max_residual: float = 0.02, axes: str = "AB") -> CalibrationResult:
    """The tilt (A) axis line and the platter top, from Z probes of the platter at several tilts.

    ``c_A``/``c_B``/``u_A`` are the nominal values (machine model); ``probe_offsets`` are
    offsets from the nominal platter centre along the tilt axis and across it (``w = ẑ × u``),
    chosen clear of the reference block (at +X on the platter). Probes at two or more offsets
    along the axis give its direction ``u_A`` too (14 mm apart by default, so a probe's 2 µm of
    noise is 0.01° of it); at one, it is assumed the nominal one.
    """
    tilts = [float(a) for a in tilts]
    safe_z = float(safe_z if safe_z is not None else c_B[2] + 30.0)
    h_nominal = float(c_B[2]) - float(c_A[2])
    u, w = axis_frame(u_A)
    s0 = float(np.dot(c_B, u))     # c_A is any point of the axis line: the one by the platter centre
    t_axis = float(np.dot(c_A, w))
    ss, ts, zs, angles = [], [], [], []
    await link.command("G90")
    await _move(link, Z=safe_z)
    for a in tilts:
        await _move(link, **{axes[0]: signs[0] * a, axes[1]: 0.0})
        # aim at the tilted platter, not where it lies flat: tilting swings its centre by
        # h·sin A sideways (10 mm at 60° on a platter 12 mm above the axis, enough to probe
        # past a 45 mm platter's edge), and its offsets shrink by cos A seen from above
        sa, ca = np.sin(np.radians(a)), np.cos(np.radians(a))
        for ds, dt in probe_offsets:
            s_, t_ = s0 + ds, t_axis - h_nominal * sa + dt * ca
            x, y = s_ * u[:2] + t_ * w[:2]
            zs.append(await _probe_down(link, float(x), float(y), probe_command))
            ss.append(s_)
            ts.append(t_)
            angles.append(a)
            await _move(link, Z=safe_z)
    await _move(link, **{axes[0]: 0.0, axes[1]: 0.0})
    z_hat = np.array([0.0, 0.0, 1.0])
    if len(set(ss)) >= 2:
        ct, cz, h, d, residuals = fit_a_axis_line(ss, ts, zs, angles, s0)
        direction_m = d[0] * u + d[1] * w + d[2] * z_hat      # back from the fit's frame
        offsets = {"u_A": direction_m.tolist()}
        direction = {"direction_fitted": direction_m.tolist(),
                     "direction_off_nominal_deg": float(np.degrees(np.arccos(np.clip(d[0], -1, 1))))}
    else:
        ct, cz, h, residuals = fit_a_axis(ts, zs, angles)
        direction = {"direction_assumed": u.tolist()}
        offsets = {}
    rms, worst = _judge("A axis", residuals, max_residual)
    offsets["c_A"] = (s0 * u + ct * w + cz * z_hat).tolist()
    offsets["c_B"] = (s0 * u + float(np.dot(c_B, w)) * w + (cz + h) * z_hat).tolist()
    return CalibrationResult("a_axis", {"c_A": offsets.pop("c_A"), **offsets}, residuals.tolist(),
                             rms, worst, {"probes": len(zs), "tilts": tilts,
                                          "platter_above_axis": h, "axis_frame": [u.tolist(), w.tolist()],
                                          **direction})


@requires("rotary", "sideways_touch")
async def run_platter_centre(link, *, c_B=(0.0, 0.0, 35.0), block_xy=(12.0, 0.0),
                             block_radius: float = 4.0, block_height: float = 8.0,
                             b_angles=(0.0, 60.0, 120.0, 180.0, 240.0, 300.0), clearance: float = 3.0,
                             max_residual: float = 0.02, axes: str = "AB",
                             signs=(1, 1)) -> CalibrationResult:
    """The B axis centre (``c_B`` x, y), touching the reference block from four sides at several B.

    ``block_xy`` is the block's nominal centre on the platter (platter frame); it only has to be
    right to within ``clearance``: the touches measure where it really is.
    """
    angles = [float(b) for b in b_angles]
    top = float(c_B[2]) + block_height + clearance
    touch_z = float(c_B[2]) + block_height / 2
    reach = block_radius + clearance
    centres = []
    async for b in _turning_flat(link, top, angles, axes, signs):
        bx, by = _turned(block_xy, b)
        gx, gy = c_B[0] + bx, c_B[1] + by
        touches = {}
        for axis, sign in (("X", -1), ("X", 1)):
            await _move(link, Z=top)
            await _move(link, X=gx + sign * reach, Y=gy)
            await _move(link, Z=touch_z)
            touches[(axis, sign)] = await _touch(link, "X", gx)
        cx = 0.5 * (touches[("X", -1)] + touches[("X", 1)])
        for sign in (-1, 1):
            await _move(link, Z=top)
            await _move(link, X=cx, Y=gy + sign * reach)
            await _move(link, Z=touch_z)
            touches[("Y", sign)] = await _touch(link, "Y", gy)
        cy = 0.5 * (touches[("Y", -1)] + touches[("Y", 1)])
        centres.append((cx, cy))
        await _move(link, Z=top)
    await _move(link, **{axes[1]: 0.0})
    x, y, radius, residuals = fit_circle(centres)
    rms, worst = _judge("platter centre", residuals, max_residual)
    return CalibrationResult(
        "platter_centre", {"c_B": [x, y, float(c_B[2])]}, residuals.tolist(), rms, worst,
        {"b_angles": angles, "block_centres": [list(c) for c in centres],
         "block_orbit_radius": radius})


@requires("rotary")
async def run_b_axis(link, *, c_B=(0.0, 0.0, 35.0), radius: float = 18.0, points: int = 8,
                     b_angles=(0.0, 90.0, 180.0, 270.0), block_xy=(12.0, 0.0),
                     block_radius: float = 4.0, clearance: float = 3.0,
                     safe_z: float | None = None, probe_command: str = "G30 S-1",
                     max_residual: float = 0.02, axes: str = "AB",
                     signs=(1, 1)) -> CalibrationResult:
    """The B axis direction (``u_B``), from the platter top probed on a ring at A = 0, at several B.

    A B axis a few hundredths of a degree off square to the A axis leaves normals near the pole
    unreachable exactly; measured, kinematics allows for it. ``radius`` is the probe ring's
    (mm from the platter centre), kept off the reference block (``block_xy``, which turns with B).
    """
    angles = [float(b) for b in b_angles]
    safe_z = float(safe_z if safe_z is not None else c_B[2] + 30.0)
    xs, ys, zs, groups = [], [], [], []
    async for b in _turning_flat(link, safe_z, angles, axes, signs):
        bx, by = _turned(block_xy, b)
        for k in range(points):
            phi = 2 * math.pi * (k + 0.5) / points
            dx, dy = radius * math.cos(phi), radius * math.sin(phi)
            if math.hypot(dx - bx, dy - by) < block_radius + clearance:
                continue            # the reference block stands there at this B
            zs.append(await _probe_down(link, c_B[0] + dx, c_B[1] + dy, probe_command))
            xs.append(c_B[0] + dx)
            ys.append(c_B[1] + dy)
            groups.append(b)
            await _move(link, Z=safe_z)
    await _move(link, **{axes[1]: 0.0})
    u, residuals = fit_b_direction(xs, ys, zs, groups)
    rms, worst = _judge("B axis direction", residuals, max_residual)
    return CalibrationResult(
        "b_axis", {"u_B": u.tolist()}, residuals.tolist(), rms, worst,
        {"probes": len(zs), "b_angles": angles,
         "direction_off_z_deg": float(np.degrees(np.arccos(np.clip(u[2], -1.0, 1.0))))})


@requires()
async def run_tool_z_offset(link, *, tool: int = 1, reference_tool: int = 0,
                            c_B=(0.0, 0.0, 35.0), tool_offset=(0.0, 0.0, 0.0),
                            points=((-8.0, -4.0), (-8.0, 4.0), (-4.0, 0.0), (0.0, -8.0), (0.0, 8.0)),
                            safe_z: float | None = None, probe_command: str = "G30 S-1",
                            max_residual: float = 0.02, axes: str = "AB",
                            tool_name: str | None = None) -> CalibrationResult:
    """A tool's Z offset against the reference tool, from the same platter (or bed) points
    probed by both (A = B = 0 where the machine has them; ``axes`` empty on a cartesian printer,
    ``c_B`` then the bed's centre on its top). ``tool_offset`` is the offset configured now (and
    active in the firmware while probing): its X and Y are kept, and the measured difference is
    added to its Z; ``tool_name`` is how the machine config names the tool (``T<tool>``)."""
    safe_z = float(safe_z if safe_z is not None else c_B[2] + 30.0)
    heights = {}
    await link.command("G90")
    await _move(link, Z=safe_z)
    if axes:
        await _move(link, **{a: 0.0 for a in axes})
    for t in (reference_tool, tool):
        await link.command(f"T{int(t)}")
        zs = []
        for dx, dy in points:
            zs.append(await _probe_down(link, c_B[0] + dx, c_B[1] + dy, probe_command))
            await _move(link, Z=safe_z)
        heights[t] = np.asarray(zs)
    await link.command(f"T{int(reference_tool)}")
    diff = heights[reference_tool] - heights[tool]     # + : the tool's tip is higher
    dz = float(diff.mean())
    residuals = diff - dz
    rms, worst = _judge("tool Z offset", residuals, max_residual)
    return CalibrationResult(
        "tool_z_offset",
        {"tool_offsets": {tool_name or f"T{int(tool)}": [float(tool_offset[0]), float(tool_offset[1]),
                                                         float(tool_offset[2]) + dz]}},
        residuals.tolist(), rms, worst, {"tool": int(tool), "reference_tool": int(reference_tool),
                                         "points": len(points)})
