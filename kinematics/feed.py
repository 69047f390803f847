"""F words: how long a move must take, and the F that makes the firmware take that long.

The requested speed is the tool tip's speed relative to the part. A move may not be faster
than any axis allows (``axes.*.max_speed``); when that makes it slower than requested the move
is clamped, and the job's report counts it. How F is read is the feed model (spec, "Feed rate").
"""
from __future__ import annotations

import numpy as np

MODELS = ("xyz", "all", "inverse_time")


def move_times(delta: np.ndarray, requested: np.ndarray, max_speeds: np.ndarray):
    """(seconds each move takes, clamped mask). delta: (n, k) axis changes; requested: (n,) s."""
    fastest = (np.abs(delta) / max_speeds).max(axis=1)
    t = np.maximum(requested, fastest)
    return t, fastest > requested * (1 + 1e-9)


def feed_distance(delta: np.ndarray, model: str, rotary: np.ndarray, e=None,
                  without_xyz: str = "norm") -> np.ndarray:
    """The distance F is a speed over, per move (xyz and all models). A move with no X/Y/Z
    motion is read by the firmware's rule (``Rules.length_without_xyz``, kinematics/motion.py):
    "norm", the norm of its rotary changes in degrees; "max", its largest single change of a
    rotary axis or of E (``e``, mm), as Klipper's extrude-only moves are."""
    if model == "all":
        return np.linalg.norm(delta, axis=1)
    dist = np.linalg.norm(delta[:, ~rotary], axis=1)
    rot = np.abs(delta[:, rotary])
    if without_xyz == "max":
        other = rot.max(axis=1) if rot.shape[1] else np.zeros(len(delta))
        if e is not None:
            other = np.maximum(other, np.abs(e))
    else:
        other = np.linalg.norm(rot, axis=1)
    return np.where(dist > 1e-9, dist, other)


def feed_words(delta: np.ndarray, seconds: np.ndarray, model: str, rotary: np.ndarray, e=None,
               without_xyz: str = "norm"):
    """F per move for the feed model: mm/min (or deg/min) for xyz/all, 1/min for G93."""
    if model == "inverse_time":
        return 60.0 / seconds
    with np.errstate(divide="ignore", invalid="ignore"):
        d = feed_distance(delta, model, rotary, e, without_xyz)
        return np.where(seconds > 0, d / seconds * 60.0, 0.0)


def move_seconds(delta: np.ndarray, feed: np.ndarray, model: str, rotary: np.ndarray, e=None,
                 without_xyz: str = "norm"):
    """What the firmware makes of an F word: the inverse of feed_words (verify uses it)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        if model == "inverse_time":
            return 60.0 / feed
        return feed_distance(delta, model, rotary, e, without_xyz) / feed * 60.0
