"""A boundary that is no region is refused at submission (400 naming loop and point), before the
job is accepted: nothing reaches the queue or a slicing worker's time."""
from __future__ import annotations

import json
import time

import numpy as np
import pytest

from .conftest import EXAMPLE, conformal_files

CIRCLE = np.array(json.loads((EXAMPLE / "boundary.json").read_text())["boundaries"][0])


def on_buzzer(xy):
    """Points on the example's top: z = 10 + 8·sqrt(1 - (r/20)²)."""
    r = np.hypot(xy[:, 0], xy[:, 1])
    return np.c_[xy, 10 + 8 * np.sqrt(np.clip(1 - (r / 20) ** 2, 0, None))]


def submit(daemon, loops):
    files = conformal_files()
    files["boundary"] = ("b.json", json.dumps({"boundaries": [np.asarray(l).tolist() for l in loops]}).encode())
    return daemon.post("/api/jobs", files=files)


def refused(daemon, loops) -> str:
    resp = submit(daemon, loops)
    assert resp.status_code == 400, resp.text
    err = resp.json()["error"]
    assert err["code"] == "invalid_boundary", err
    return err["message"]


@pytest.mark.slow
def test_bad_boundaries_are_400_at_submission(daemon):
    n = len(CIRCLE)
    bow_tie = CIRCLE[[0, n // 2, n // 4, 3 * n // 4]]
    msg = refused(daemon, [bow_tie])
    assert "'b.json'" in msg and "loop 0 (outer) crosses itself" in msg and "point 0" in msg
    msg = refused(daemon, [CIRCLE, CIRCLE[::-1]])
    assert "loop 1 (hole 1) repeats loop 0 (outer)" in msg
    hole_across = on_buzzer(CIRCLE[::6, :2] * 0.25 + [17.0, 0.0])
    msg = refused(daemon, [CIRCLE, hole_across])
    assert "loop 1 (hole 1)" in msg and "point" in msg
    assert daemon.get("/api/jobs").json()["jobs"] == []


def test_a_huge_boundary_is_refused_by_its_point_count_at_once(daemon):
    t = np.linspace(0, len(CIRCLE), 100_000, endpoint=False)
    k = np.floor(t).astype(int)
    f = (t - k)[:, None]
    dense = CIRCLE[k] * (1 - f) + CIRCLE[(k + 1) % len(CIRCLE)] * f
    started = time.monotonic()
    msg = refused(daemon, [dense])
    assert "100000 points" in msg and "more than the 20000" in msg
    assert time.monotonic() - started < 30  # it held the only worker for 5 minutes once
