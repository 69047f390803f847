"""A job's placement setting through HTTP: used for the G-code, in the report, bad ones 400."""
from __future__ import annotations

import json

import numpy as np
import pytest

from .conftest import FAST_SETTINGS, conformal_files


@pytest.mark.slow
def test_a_job_placed_auto_and_one_placed_by_matrix(daemon):
    turned = [[0.0, -1.0, 0.0, 3.0], [1.0, 0.0, 0.0, -2.0], [0.0, 0.0, 1.0, 0.0], [0, 0, 0, 1]]
    jobs = {}
    for how in ("auto", turned):
        resp = daemon.post("/api/jobs", files=conformal_files(settings={**FAST_SETTINGS,
                                                                         "placement": how}))
        assert resp.status_code == 201, resp.text
        jobs[json.dumps(how)] = resp.json()["id"]
    for how, job_id in jobs.items():
        job = daemon.wait_state(job_id, ("ready", "printing", "done", "failed"), timeout=180)
        assert job["state"] != "failed", job["reason"]
        placed = job["report"]["gcode"]["placement"]
        header = next(line for line in daemon.get(job["files"]["gcode"]).text.splitlines()
                      if line.startswith("; placement:"))
        matrix = np.array(json.loads(header.split(":", 1)[1]))
        assert np.allclose(matrix, placed["matrix"])
        if how == '"auto"':  # the buzzer already stands on its base, centred
            assert placed["how"] == "auto" and np.allclose(matrix, np.eye(4), atol=1e-9)
        else:
            assert placed["how"] == "matrix" and np.allclose(matrix, json.loads(how))


def test_bad_placements_are_refused_at_submission(daemon):
    for how, words in (("sideways", "placement"), ([[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0],
                                                   [0, 0, 0, 1]], "rigid transform"),
                       ("base", "base part's G-code")):
        resp = daemon.post("/api/jobs", files=conformal_files(settings={**FAST_SETTINGS,
                                                                         "placement": how}))
        assert resp.status_code == 400, (how, resp.text)
        assert words in resp.json()["error"]["message"], resp.json()
    assert daemon.get("/api/jobs").json()["jobs"] == []
