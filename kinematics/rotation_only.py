"""Extrusion moves that rotate with no X/Y/Z motion: how many, what a firmware that stops at
each makes of them, and merging them into a neighbour where the tip path allows.

Where the platter turns the bead under a still nozzle (a ring round the C axis), or where the
carriage's few-micron motion rounds away in the G-code's decimals, a move changes only B/C (and
E). Klipper plans such a move as an extrude-only move: it starts and stops at zero speed, held to
the manual steppers' acceleration (``[manual_stepper] accel``, ``LIMIT_ACCEL``), and joins no
neighbour at speed, so the nozzle lingers there while extruding: material pools. The flavour
says whether its firmware does that (``Flavour.rotation_only_stops``, its planner's
rule), and how long the firmware takes for them is its planner's (kinematics/motion.py).
"""
from __future__ import annotations

import numpy as np

from kinematics.motion import limits, plan


def rotation_only_mask(delta: np.ndarray, rotary: np.ndarray) -> np.ndarray:
    """Moves (rows of the quantised pose changes) with rotary motion and none of X/Y/Z."""
    if not rotary.any():
        return np.zeros(len(delta), bool)
    return (np.abs(delta[:, ~rotary]).max(axis=1) == 0) & (np.abs(delta[:, rotary]).max(axis=1) > 0)


def rotation_only_report(delta: np.ndarray, e: np.ndarray, feed: np.ndarray,
                         seconds: np.ndarray, machine) -> dict:
    """The job's rotation-only extrusion moves: count, the time the plan gives them, and where
    the flavour stops at each, the time the firmware takes and the dwell (the difference).

    The firmware's time is its motion planner's (kinematics/motion.py, the one model of it):
    each such move from rest to rest, at the F written for it, held to the axes' limits and,
    on Klipper, to ``minimum_cruise_ratio``'s pseudo-acceleration."""
    mask = rotation_only_mask(delta, machine.kinematics.rotary)
    planned = float(seconds[mask].sum())
    stops = machine.flavour.rotation_only_stops
    fw = planned
    if stops and mask.any():
        lim = limits(machine)
        n = int(mask.sum())
        fw = float(plan(np.c_[delta[mask], e[mask]], feed[mask] / 60.0, np.ones(n, bool), lim).sum())
    return {"moves": int(mask.sum()), "stops_at_each": stops, "planned_s": round(planned, 3),
            "firmware_s": round(fw, 3), "dwell_s": round(max(fw - planned, 0.0), 3)}


# how far a removed point's width, height and speed may be off the straight line between its
# neighbours (relative): the joined move gets their mean, and verify holds a move's E to the
# width asked for at its middle within 0.5 %, its F to the speed within 1 %
LINEAR = {"w": 0.002, "h": 0.002, "v": 0.004}
STRAIGHT = np.cos(np.radians(20.0))   # the most the tip path may turn at a removed point


def mergeable(poses: np.ndarray, tips: np.ndarray, pts, kin, tolerance: float,
              step: float) -> np.ndarray:
    """Poses whose removal joins a rotation-only move to the move after it (or the one before),
    keeping the tip within ``tolerance`` of the tool-path (the removed point's tip near the
    joined move's chord, the joined move's mid-segment deviation in tolerance), no rotary step
    above ``step``, and the bead's width, height and speed what the point asked for. No two
    neighbours are chosen at once (the caller repeats)."""
    path = pts.path
    n = len(poses)
    if n < 3 or not kin.rotary.any():
        return np.zeros(n, bool)
    delta = poses[1:] - poses[:-1]
    rot_only = rotation_only_mask(delta, kin.rotary) & (path[1:] == path[:-1])
    drop = np.zeros(n, bool)
    for shift in (1, 0):            # the pose after the move, then the one before it
        cand = np.flatnonzero(rot_only) + shift
        cand = cand[(cand > 0) & (cand < n - 1)]
        cand = cand[(path[cand - 1] == path[cand]) & (path[cand] == path[cand + 1])]
        cand = cand[~drop[cand] & ~drop[cand - 1] & ~drop[cand + 1]]
        if not len(cand):
            continue
        P0, P1, q0, q1, qm = poses[cand - 1], poses[cand + 1], tips[cand - 1], tips[cand + 1], tips[cand]
        turn = np.abs(P1 - P0)[:, kin.rotary].max(axis=1)
        chord = q1 - q0
        along = np.clip(np.einsum("ij,ij->i", qm - q0, chord) / np.maximum(np.einsum("ij,ij->i", chord, chord), 1e-300), 0, 1)
        off = np.linalg.norm(q0 + along[:, None] * chord - qm, axis=1)
        dev = kin.mid_deviation(P0, P1, q0, q1, tolerance)
        ok = (turn <= step + 1e-9) & (off <= tolerance) & (dev <= tolerance)
        # not at a corner: a joined move cutting a turn (a zig-zag's end) lies along neither side
        a, b = qm - q0, q1 - qm
        ok &= np.einsum("ij,ij->i", a, b) >= STRAIGHT * np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1)
        # the joined move's mean of its ends against what the file asks for half-way along
        # the two moves it replaces (each bead value is linear along each of them)
        l0, l1 = np.linalg.norm(a, axis=1), np.linalg.norm(b, axis=1)
        half = 0.5 * (l0 + l1)
        first = half <= l0
        u0 = np.where(first, half / np.maximum(l0, 1e-300), 0.0)
        u1 = np.where(first, 0.0, (half - l0) / np.maximum(l1, 1e-300))
        for name, rel in LINEAR.items():
            v = getattr(pts, name)
            v0, vm, v1 = v[cand - 1], v[cand], v[cand + 1]
            asked = np.where(first, v0 + u0 * (vm - v0), vm + u1 * (v1 - vm))
            ok &= np.abs(0.5 * (v0 + v1) - asked) <= rel * np.abs(asked)
        ok_idx = cand[ok]
        # not two neighbours in one go: the second's check assumed the first still there
        keep = np.r_[True, np.diff(ok_idx) > 1] if len(ok_idx) else np.zeros(0, bool)
        drop[ok_idx[keep]] = True
    return drop
