"""Work a client sets off is bounded: a slicing past slicing.time_limit_s fails (its worker
killed), and submission checks run at most slicing.max_checks at once, with a bounded line
waiting behind them (the rest are told to come back, 429) instead of a process each."""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import pytest

from .conftest import conformal_files


def test_slicing_time_limit(make_daemon):
    d = make_daemon(**{"slicing.time_limit_s": 0.5})
    job = d.post("/api/jobs", files=conformal_files()).json()
    job = d.wait_state(job["id"], "failed", timeout=60)
    assert "slicing.time_limit_s" in job["reason"] and "0.5 s" in job["reason"], job["reason"]
    assert d.get("/healthz").json()["ok"]


@pytest.mark.slow
def test_submission_checks_are_capped(make_daemon):
    d = make_daemon(**{"slicing.max_checks": 1, "slicing.max_waiting_checks": 2,
                       "queue.autostart": False})
    files = conformal_files(settings={"width": 1.0, "layer_height": 0.3})
    with ThreadPoolExecutor(10) as pool:
        answers = list(pool.map(lambda _: d.post("/api/jobs", files=files), range(10)))
    codes = sorted(a.status_code for a in answers)
    assert set(codes) <= {201, 429}, codes
    assert codes.count(201) >= 3 and codes.count(429) >= 1, codes   # 1 checking + 2 waiting at least
    busy = next(a for a in answers if a.status_code == 429).json()["error"]
    assert busy["code"] == "busy" and "try again" in busy["message"]
