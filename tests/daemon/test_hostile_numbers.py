"""Numbers a hostile or careless client sends, and numbers the daemon must never send back:
NaN and Infinity are not JSON, an integer past Python's 4,300 digits is not a 500, and every
answer parses with a strict JSON reader (as a browser's ``JSON.parse`` does)."""
from __future__ import annotations

import json
import sqlite3

import requests

from .conftest import conformal_files, gcode_bytes


def strict(resp: requests.Response):
    """The answer as ``JSON.parse`` reads it: NaN and Infinity are errors."""
    def refuse(token):
        raise AssertionError(f"{resp.request.method} {resp.url} answered bare {token}: "
                             f"{resp.text[:300]}")
    return json.loads(resp.text, parse_constant=refuse)


def test_calibration_refuses_non_finite_offsets(daemon):
    for raw in ('{"offsets": {"c_A": [Infinity, 0, 0]}}', '{"offsets": {"c_A": [0, NaN, 0]}}',
                '{"offsets": {"c_B": [150, 100, 1e999]}}'):
        resp = daemon.post("/api/calibration", data=raw,
                           headers={"Content-Type": "application/json"})
        assert resp.status_code == 400, (raw, resp.text)
        assert "offsets.c_" in strict(resp)["error"]["message"], resp.text
    listing = strict(daemon.get("/api/calibration"))
    assert listing["current"] is None and listing["history"] == []


def test_an_old_non_finite_calibration_row_is_flagged_not_sent(make_daemon):
    d = make_daemon()
    good = d.post("/api/calibration", json={"offsets": {"c_B": [150.1, 100.0, 52.0]}})
    assert good.status_code == 201, good.text
    d.stop()
    # what an older daemon stored: its json.dumps wrote the words Infinity and NaN
    db = sqlite3.connect(d.state_dir / "c5xd.sqlite3")
    with db:
        db.execute("INSERT INTO calibration (time, method, routine, offsets, residuals, details) "
                   "VALUES (1, 'manual', NULL, ?, ?, NULL)",
                   (json.dumps({"c_A": [float("inf"), 0, 0]}), json.dumps([float("nan")])))
        bad_id = db.execute("SELECT max(id) FROM calibration").fetchone()[0]
        db.execute("INSERT OR REPLACE INTO settings (key, value) VALUES "
                   "('calibration.current', ?)", (json.dumps(bad_id),))
    db.close()
    d = make_daemon()
    listing = strict(d.get("/api/calibration"))
    assert listing["current"]["id"] == good.json()["id"]  # the newest usable one
    bad = next(c for c in listing["history"] if c["id"] == bad_id)
    assert "offsets.c_A[0]" in bad["invalid"]
    assert bad["residuals"] == [None]
    resp = d.post(f"/api/calibration/{bad_id}/activate")
    assert resp.status_code == 400 and "offsets.c_A[0]" in resp.text, resp.text


LONG = "1" * 5000


def test_an_integer_past_4300_digits_is_a_400(daemon):
    for path in ("/api/calibration", "/plugin/appkeys/request", "/api/printer/tool",
                 "/api/printer/command", "/api/printer/gcode"):
        resp = daemon.post(path, data='{"app": "x", "offsets": %s, "commands": %s}' % (LONG, LONG),
                           headers={"Content-Type": "application/json"})
        assert resp.status_code == 400, (path, resp.status_code, resp.text[:300])
        assert "too long" in resp.text, resp.text
    resp = daemon.post("/api/files/local", files={"file": ("u.gcode", gcode_bytes())},
                       data={"userdata": '{"n": %s}' % LONG})
    assert resp.status_code == 400, resp.text[:300]
    assert "userdata" in resp.json()["error"] and "too long" in resp.json()["error"]
    files = {**conformal_files(), "settings": ("settings.json", '{"speed": %s}' % LONG)}
    resp = daemon.post("/api/jobs", files=files)
    assert resp.status_code == 400 and "too long" in resp.text, resp.text[:300]


def test_an_endless_time_estimate_is_no_estimate(daemon):
    from tests.octoprint.conftest import upload
    daemon.wait_connected()
    text = b";TIME:" + b"9" * 400 + b"\nG28\nG1 X1 Y1 F3000\n"
    body = upload(daemon, "endless.gcode", data=text, select="true")
    assert body.status_code == 201, body.text
    listing = strict(daemon.get("/api/files"))
    entry = next(f for f in listing["files"] if f["name"] == "endless.gcode")
    assert entry.get("gcodeAnalysis", {}).get("estimatedPrintTime") is None
    job = strict(daemon.get("/api/job"))["job"]
    assert job["file"]["name"] == "endless.gcode" and job["estimatedPrintTime"] is None
    strict(daemon.get("/api/files/local/endless.gcode"))
