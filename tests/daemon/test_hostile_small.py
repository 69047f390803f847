"""The small holes of the second hardening round, each tried as the report tried it: a long
file name, a Host with text after an IPv6 literal, parallel uploads to one path with
noOverwrite, and one client filling the app-key requests for all."""
from __future__ import annotations

import http.client
import json
import threading
from urllib.parse import urlsplit

import pytest

from .conftest import gcode_bytes


def test_a_long_file_name_keeps_its_extension(daemon):
    name = "a" * 5000 + ".gcode"
    resp = daemon.post("/api/files/local", files={"file": (name, gcode_bytes())})
    assert resp.status_code == 201, resp.text[:300]
    stored = resp.json()["files"]["local"]["name"]
    assert stored.endswith(".gcode") and len(stored) <= 120, stored
    resp = daemon.post("/api/jobs", files={"gcode": (name, gcode_bytes())})
    assert resp.status_code == 201, resp.text[:300]
    assert resp.json()["sources"]["gcode"].endswith(".gcode")


@pytest.mark.parametrize("host", ["[::1]evil.example", "[::1]:80evil", "[::1", "127.0.0.1:x"])
def test_a_malformed_host_is_refused(daemon, host):
    resp = daemon.get("/api/version", headers={"Host": host})
    assert resp.status_code == 403, (host, resp.status_code)
    assert resp.json()["error"]["code"] == "forbidden_host"
    assert daemon.get("/api/version", headers={"Host": "[::1]:7125"}).status_code == 200


def test_parallel_no_overwrite_uploads_to_one_path(daemon):
    data = gcode_bytes(3000)  # a check long enough for all four to be in it at once
    answers: list = []
    start = threading.Barrier(4)

    def send():
        start.wait()
        answers.append(daemon.post("/api/files/local", files={"file": ("same.gcode", data)},
                                   data={"noOverwrite": "true"}))
    threads = [threading.Thread(target=send) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    codes = sorted(a.status_code for a in answers)
    assert codes == [201, 409, 409, 409], [(a.status_code, a.text[:200]) for a in answers]
    listing = daemon.get("/api/files").json()["files"]
    assert [f["name"] for f in listing].count("same.gcode") == 1
    assert len(daemon.get("/api/jobs").json()["jobs"]) == 1


def _request_key(url: str, source: str, app: str) -> int:
    u = urlsplit(url)
    conn = http.client.HTTPConnection(u.hostname, u.port, timeout=30, source_address=(source, 0))
    try:
        conn.request("POST", "/plugin/appkeys/request", body=json.dumps({"app": app}),
                     headers={"Content-Type": "application/json"})
        return conn.getresponse().status
    finally:
        conn.close()


def test_the_app_key_request_cap_is_per_client(daemon):
    noisy = [_request_key(daemon.url, "127.0.0.2", "Home Assistant") for _ in range(12)]
    assert noisy.count(201) >= 1 and noisy[-1] == 429, noisy
    assert _request_key(daemon.url, "127.0.0.1", "Home Assistant") == 201
