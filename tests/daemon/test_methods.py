"""Methods as HTTP says: a 405 names what is allowed in Allow, and HEAD works wherever GET does
(headers only), the endless event stream included."""
from __future__ import annotations

import requests

from .conftest import gcode_bytes


def test_405_carries_allow(daemon):
    for method, path, allowed in [("DELETE", "/api/queue", {"GET", "HEAD"}),
                                  ("POST", "/healthz", {"GET", "HEAD"}),
                                  ("GET", "/api/queue/start", {"POST"}),
                                  ("PUT", "/api/jobs/import", {"POST"})]:
        r = daemon.request(method, path)
        assert r.status_code == 405, (method, path, r.text)
        assert {m.strip() for m in r.headers["Allow"].split(",")} == allowed, (path, r.headers)
        assert r.json()["error"]["code"] == "method_not_allowed"


def test_head_wherever_get(daemon):
    job = daemon.post("/api/jobs", files={"gcode": ("a.gcode", gcode_bytes())}).json()
    for path in ("/healthz", "/api/jobs", f"/api/jobs/{job['id']}", "/api/queue", "/openapi.json",
                 f"/api/jobs/{job['id']}/files/gcode", "/dashboard/", "/api/events"):
        get = requests.get(daemon.url + path, timeout=10, stream=True)
        head = requests.head(daemon.url + path, timeout=10)
        assert head.status_code == get.status_code == 200, (path, head.status_code)
        assert head.content == b"", path
        assert head.headers["Content-Type"].split(";")[0] == get.headers["Content-Type"].split(";")[0], path
        get.close()
    size = len(gcode_bytes())
    head = requests.head(daemon.url + f"/api/jobs/{job['id']}/files/gcode", timeout=10)
    assert int(head.headers["Content-Length"]) == size
    spec = daemon.get("/openapi.json").json()
    assert "head" not in spec["paths"]["/api/jobs"]  # documented once, as GET
