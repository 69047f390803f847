"""Shared pieces of the link tests: jobs, and reading the simulator's log."""
from __future__ import annotations

import numpy as np


def plain_job(n: int) -> list[str]:
    """n distinct motion lines (distinct so a line lost or run twice shows)."""
    return [f"G1 X{i % 97}.{i % 10} Y{(i * 7) % 89} E{i * 0.01:.2f} F3000" for i in range(n)]


def executed(sim, exclude=("M105",)) -> list[str]:
    """The numbered commands the firmware ran, in order, without the link's own tickles."""
    return [e.cmd for e in sim.log if e.n is not None and e.cmd.split()[0] not in exclude]


def segments_inside(truth, log, samples: int = 60) -> list[int]:
    """Indices of logged commands whose motion takes the true tip into a solid.

    The firmware interpolates all axes linearly, so the segment is sampled in joint space.
    """
    bad = []
    t = np.linspace(0.0, 1.0, samples)[:, None]
    for i, e in enumerate(log):
        if e.before[:5] == e.after[:5]:
            continue
        joints = np.asarray(e.before[:5]) + t * (np.asarray(e.after[:5]) - np.asarray(e.before[:5]))
        p = truth.to_platter(joints[:, :3], joints[:, 3], joints[:, 4])
        if truth.solid_at(p).any():
            bad.append(i)
    return bad
