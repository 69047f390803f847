"""How long a firmware takes for a sequence of moves: its motion planner, as arrays.

Every move gets a trapezoidal speed profile (accelerate, cruise, decelerate) whose start and end
speeds are the junction speeds look-ahead allows: no faster than the junction rule of the
firmware (Klipper's junction deviation from ``square_corner_velocity``, Marlin's
``JUNCTION_DEVIATION_MM``, RepRapFirmware's per-axis jerk), and no faster than the machine can
still stop from by the end of what the firmware has planned ahead. Each axis's max speed and
acceleration (``axes.*.max_speed``/``max_accel``, degrees for the rotary axes) hold a move to
the share of its length that axis covers. The firmware's rules come from its flavour
(``Flavour.motion``, a :class:`Rules`); the numbers from the machine YAML (:func:`limits`).

Look-ahead is sequential by nature (a junction's speed depends on every move after it up to a
stop), but its recurrences are min-plus scans: with ``S`` the running sum of each move's
``2·L·a`` (the squared speed it can gain), the forward limit ``x[i] = min(J[i], x[i-1] + D[i-1])``
is ``S[i] + cummin(J - S)[i]``, and the backward pass alike from the end. So a job of 60,000
moves is planned by a few numpy passes, no Python loop over moves.

This follows Klipper's ``toolhead.py`` (LookAheadQueue.flush, Move.calc_junction) step by step,
including ``minimum_cruise_ratio``'s pseudo-acceleration and its peak-speed rule, and its
extra axes (``manual_stepper`` registered with GCODE_AXIS, the extruder): their speed and
acceleration limits scale with their share of the move, their instantaneous corner velocity
bounds every junction where their speed per mm changes, and a move with no X/Y/Z motion is an
"extrude-only" move that starts and ends at rest. ``benchmarks/bench_motion.py`` holds it to the
real klippy's planned time.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

KLIPPER_NO_LIMIT = 99999999.9      # an extrude-only move's acceleration before the axes limit it


@dataclass(frozen=True)
class Rules:
    """A firmware's planner: what its flavour module says (kinematics/flavours/)."""
    # a move with no X/Y/Z motion: its length is its largest axis change ("max", Klipper) or the
    # norm of its rotary (else E) changes ("norm")
    length_without_xyz: str = "norm"
    # X and Y share one speed and acceleration limit (Klipper's cartesian max_velocity and
    # max_accel), not one each (RRF, Marlin)
    xy_vector: bool = False
    # "deviation": Klipper's (junction deviation from square_corner_velocity, and the
    # centripetal cap at mid-move); "marlin": JUNCTION_DEVIATION_MM; "jerk": per-axis jerk
    junction: str = "jerk"
    # each extra axis (E, rotary) bounds a junction by its instantaneous corner velocity over
    # the change of its speed per mm (Klipper's extruder and manual_stepper calc_junction)
    extra_corner: bool = False
    # moves with no X/Y/Z motion start and stop at rest (Klipper's extrude-only moves)
    stops_without_xyz: bool = False
    # moves with E and no X/Y (and retractions) are held to the extrude-only speed and accel
    # (Klipper); otherwise E's limits apply to every move like any axis's
    extrude_only_limits: bool = False
    # moves planned ahead (0: all; Marlin BLOCK_BUFFER_SIZE, RRF's DDA ring)
    lookahead: int = 0
    # the firmware's defaults where the machine YAML is silent
    accel: float = 3000.0
    travel_accel: float | None = None     # None: accel
    minimum_cruise_ratio: float = 0.0
    square_corner_velocity: float = 5.0
    junction_deviation: float = 0.013
    linear_jerk: tuple[float, float, float] = (15.0, 15.0, 0.4)
    rotary_jerk: float = 1.0
    rotary_accel: float | None = None     # None: no limit of its own
    extrude_speed: float | None = None    # None: Klipper's rule (max_velocity × cross-section ratio)
    extrude_accel: float | None = None
    extrude_jerk: float = 1.0
    z_accel: float | None = None          # None: accel


@dataclass(frozen=True)
class Limits:
    """One machine's numbers, per column: X, Y, Z, the rotary axes, then E."""
    letters: tuple[str, ...]
    rotary: np.ndarray
    max_speed: np.ndarray
    max_accel: np.ndarray
    jerk: np.ndarray
    accel: float
    travel_accel: float
    square_corner_velocity: float
    minimum_cruise_ratio: float
    junction_deviation: float
    rules: Rules = field(default_factory=Rules)

    @property
    def columns(self) -> int:
        return len(self.letters)


def limits(machine) -> Limits:
    """The machine YAML's speeds and accelerations, the flavour's defaults where it is silent."""
    rules: Rules = machine.flavour.motion
    cfg, kin = machine.config, machine.kinematics
    p = cfg.planner
    axes = kin.axis_configs()
    accel = p.accel or axes[0].max_accel or rules.accel
    speed, acc, jerk = [], [], []
    for j, a in enumerate(axes):
        speed.append(a.max_speed)
        if kin.rotary[j]:
            acc.append(a.max_accel or rules.rotary_accel or math.inf)
            jerk.append(a.jerk if a.jerk is not None else rules.rotary_jerk)
        else:
            default = rules.z_accel if j == 2 and rules.z_accel else accel
            acc.append(a.max_accel or default)
            jerk.append(a.jerk if a.jerk is not None else rules.linear_jerk[j])
    # the extruder: Klipper derives its extrude-only limits from the toolhead's and the
    # nozzle's largest cross-section (4·d², its max_extrude_cross_section default)
    ratio = 4.0 * (machine.tool.nozzle_diameter or 0.4) ** 2 / (math.pi * (machine.material.filament_diameter / 2) ** 2)
    speed.append(p.extrude_speed or rules.extrude_speed or axes[0].max_speed * ratio)
    acc.append(p.extrude_accel or rules.extrude_accel or accel * ratio)
    jerk.append(p.extrude_jerk if p.extrude_jerk is not None else rules.extrude_jerk)
    return Limits(letters=(*kin.letters, "E"), rotary=np.r_[kin.rotary, False],
                  max_speed=np.array(speed, float), max_accel=np.array(acc, float),
                  jerk=np.array(jerk, float), accel=float(accel),
                  travel_accel=float(p.travel_accel or rules.travel_accel or accel),
                  square_corner_velocity=float(p.square_corner_velocity if p.square_corner_velocity is not None
                                               else rules.square_corner_velocity),
                  minimum_cruise_ratio=float(p.minimum_cruise_ratio if p.minimum_cruise_ratio is not None
                                             else rules.minimum_cruise_ratio),
                  junction_deviation=float(p.junction_deviation if p.junction_deviation is not None
                                           else rules.junction_deviation),
                  rules=rules)


# -- the scans -------------------------------------------------------------------------------

def _forward(J: np.ndarray, D: np.ndarray) -> np.ndarray:
    """x[i] = min(J[i], x[i-1] + D[i-1]), x[0] = J[0]."""
    S = np.r_[0.0, np.cumsum(D[:-1])]
    return S + np.minimum.accumulate(J - S)


def _backward(x: np.ndarray, D: np.ndarray) -> np.ndarray:
    """y[i] = min(x[i], y[i+1] + D[i]), stopping after the last move (y[n] = 0)."""
    S = np.r_[0.0, np.cumsum(D)]
    vals = np.r_[x + S[:-1], S[-1]]
    return np.minimum.accumulate(vals[::-1])[::-1][:-1] - S[:-1]


def _segmented_cummin(vals: np.ndarray, group: np.ndarray) -> np.ndarray:
    """The running minimum of ``vals`` restarting where ``group`` (non-decreasing) steps."""
    if not len(vals):
        return vals
    lo, hi = float(vals.min()), float(vals.max())
    big = (hi - lo) + 1.0
    off = group * big
    return np.minimum.accumulate(vals - off) + off


def _tie(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a > b beyond rounding: the scans add up in another order than Klipper's loop, and
    Klipper's own ties (a move of an accelerating chain: start + delta == next start) must
    stay ties."""
    return a > b + 1e-9 * np.maximum(np.abs(b), 1.0)


# -- one pass over a job ---------------------------------------------------------------------

def move_lengths(delta: np.ndarray, lim: Limits) -> tuple[np.ndarray, np.ndarray]:
    """(length, has X/Y/Z motion) per move: X/Y/Z distance, else the flavour's rule."""
    xyz = np.sqrt(np.einsum("ij,ij->i", delta[:, :3], delta[:, :3]))
    kin = xyz >= 1e-9
    extra = np.abs(delta[:, 3:])
    if lim.rules.length_without_xyz == "max":
        other = extra.max(axis=1) if extra.shape[1] else np.zeros(len(delta))
    else:
        rot = delta[:, 3:-1]
        other = np.sqrt(np.einsum("ij,ij->i", rot, rot))
        other = np.where(other > 0, other, extra[:, -1])
    return np.where(kin, xyz, other), kin


def plan(delta: np.ndarray, speed: np.ndarray, stop_before: np.ndarray, lim: Limits,
         inverse_seconds: np.ndarray | None = None) -> np.ndarray:
    """Seconds each move takes. ``delta``: (n, columns) axis changes in ``lim.letters`` order;
    ``speed``: (n,) the F asked for (mm/s, or deg/s where the move's length is in degrees);
    ``stop_before``: (n,) the firmware empties its queue before this move (a dwell, M400, G28,
    an axis registration); ``inverse_seconds``: G93 moves' asked-for duration (NaN elsewhere)."""
    n = len(delta)
    out = np.zeros(n)
    L_all, kin_all = move_lengths(delta, lim)
    moving = L_all > 0
    if not moving.any():
        return out
    idx = np.flatnonzero(moving)
    # a stop before a move of no length is a stop before the next one that moves
    group = np.cumsum(stop_before)
    first = np.r_[True, group[idx[1:]] != group[idx[:-1]]]
    d, L, kin = delta[idx], L_all[idx], kin_all[idx]
    v = np.asarray(speed, float)[idx]
    if inverse_seconds is not None:
        inv = np.asarray(inverse_seconds, float)[idx]
        v = np.where(np.isnan(inv), v, L / np.where(np.isnan(inv), 1.0, inv))
    out[idx] = _plan(d, L, kin, v, first, lim)
    return out


def _plan(d, L, kin, v, first, lim: Limits) -> np.ndarray:
    rules = lim.rules
    n = len(L)
    rot = lim.rotary
    r = d / L[:, None]
    absr = np.abs(r)
    E = d[:, -1]
    stops = rules.stops_without_xyz & ~kin
    if rules.stops_without_xyz:
        r[~kin, :3] = 0.0
    accel = np.where(E > 0, lim.accel, lim.travel_accel)
    if rules.xy_vector:
        vmax = np.where(stops, v, np.minimum(v, lim.max_speed[0]))
        accel = np.where(stops, KLIPPER_NO_LIMIT, lim.accel)
        applies = np.zeros_like(absr, bool)
        applies[:, 2] = kin                 # Z: max_z_velocity / max_z_accel
        applies[:, 3:-1] = True             # the extra axes, on every move
        if rules.extrude_only_limits:
            applies[:, -1] = ((d[:, 0] == 0) & (d[:, 1] == 0)) | (E < 0)
        else:
            applies[:, -1] = True
    else:
        vmax = v
        applies = np.ones_like(absr, bool)
    applies &= absr > 0
    with np.errstate(divide="ignore"):
        share = np.where(applies, 1.0 / np.where(applies, absr, 1.0), np.inf)   # L per unit of axis
    vmax = np.minimum(vmax, (lim.max_speed * share).min(axis=1))
    accel = np.minimum(accel, (lim.max_accel * share).min(axis=1))
    cruise2 = vmax * vmax
    D = 2.0 * L * accel
    pseudo = lim.accel * (1.0 - lim.minimum_cruise_ratio)
    Dm = 2.0 * L * np.minimum(pseudo, accel)

    # junction limits at the start of each move (0: starts at rest)
    J = np.zeros(n)
    pair = ~first.copy()
    pair[0] = False
    if rules.stops_without_xyz:
        pair &= kin & np.r_[False, kin[:-1]]
    i = np.flatnonzero(pair)
    p = i - 1
    j = np.minimum(cruise2[i], cruise2[p])
    if rules.junction in ("deviation", "marlin"):
        u, up = r[i, :3], r[p, :3]
        if rules.junction == "marlin":     # a rotation-only move: its rotary direction
            u, up = _direction(r[i], rot), _direction(r[p], rot)
        cos = -np.einsum("ij,ij->i", u, up)
        sin_h = np.sqrt(np.maximum(0.5 * (1.0 - cos), 0.0))
        cos_h = np.sqrt(np.maximum(0.5 * (1.0 + cos), 0.0))
        ok = (1.0 - sin_h > 0) & (cos_h > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            R = sin_h / (1.0 - sin_h)
            if rules.junction == "deviation":
                jd = lim.square_corner_velocity ** 2 * (math.sqrt(2.0) - 1.0) / lim.accel
                q = 0.25 * sin_h / cos_h
                lim_v2 = np.minimum.reduce([R * jd * accel[i], R * jd * accel[p], D[i] * q, D[p] * q])
            else:
                lim_v2 = R * lim.junction_deviation * accel[i]
                lim_v2 = np.where(cos_h <= 0, 0.0025, lim_v2)     # reversal: MINIMUM_PLANNER_SPEED
        j = np.where(ok, np.minimum(j, lim_v2), j)
        if rules.junction == "marlin":
            j = np.where(cos_h <= 0, 0.0025, j)
    if rules.junction == "jerk" or rules.extra_corner:
        cols = slice(3, None) if rules.junction != "jerk" else slice(None)
        diff = np.abs(r[i, cols] - r[p, cols])
        with np.errstate(divide="ignore"):
            per = np.where(diff > 0, lim.jerk[cols] / np.where(diff > 0, diff, 1.0), np.inf)
        j = np.minimum(j, per.min(axis=1) ** 2)
    J[i] = j

    # look-ahead: forward (what the moves before allow), backward (stopping at the end)
    x = _forward(J, D)
    xm = _forward(x, Dm)
    y = _backward(x, D)
    ym = _backward(xm, Dm)
    if rules.lookahead:
        S = np.r_[0.0, np.cumsum(D)]
        far = np.minimum(np.arange(n) + rules.lookahead, n)
        y = _forward(np.minimum(y, S[far] - S[:-1]), D)
        ym = np.minimum(ym, y)
    y_next, ym_next = np.r_[y[1:], 0.0], np.r_[ym[1:], 0.0]
    y_next = np.where(np.r_[first[1:], True], 0.0, y_next)
    ym_next = np.where(np.r_[first[1:], True], 0.0, ym_next)
    reach, reach_m = y_next + D, ym_next + Dm
    # Klipper's minimum_cruise_ratio: a run of moves may cruise no faster than the peak its
    # pseudo-acceleration reaches half-way through (the peak set where a move can both
    # accelerate and decelerate, carried back over the moves before it)
    can = _tie(reach_m, ym)
    can_next = np.r_[can[1:], True]
    last = np.r_[first[1:], True]
    peak_set = can & (_tie(ym + Dm, ym_next) | (~can_next & ~last))
    at = np.where(peak_set, np.arange(n), n)
    nearest = np.minimum.accumulate(at[::-1])[::-1]
    peak_val = np.r_[0.5 * (ym + reach_m), 0.0]
    peak = peak_val[nearest]
    cruise_can = np.minimum.reduce([0.5 * (y + reach), cruise2, peak])
    cruise = _segmented_cummin(np.where(can, cruise_can, y), np.cumsum(can))
    cruise = np.maximum(cruise, 1e-30)
    s2, e2 = np.minimum(y, cruise), np.minimum(y_next, cruise)
    vc, vs, ve = np.sqrt(cruise), np.sqrt(s2), np.sqrt(e2)
    accel_d = (cruise - s2) / (2.0 * accel)
    decel_d = (cruise - e2) / (2.0 * accel)
    cruise_d = np.maximum(L - accel_d - decel_d, 0.0)
    return (vc - vs) / accel + (vc - ve) / accel + cruise_d / vc


def _direction(r: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """Unit direction over X/Y/Z, or over the rotary axes where X/Y/Z stay."""
    xyz = r[:, :3]
    n = np.linalg.norm(xyz, axis=1)
    rr = r[:, rot]
    nr = np.linalg.norm(rr, axis=1)
    out = np.zeros((len(r), 3))
    out[n > 0] = xyz[n > 0] / n[n > 0, None]
    k = min(3, rr.shape[1])
    sel = (n == 0) & (nr > 0)
    out[sel, :k] = rr[sel, :k] / nr[sel, None]
    return out
