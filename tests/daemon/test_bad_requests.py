"""Bad requests get a 4xx JSON error a person understands; the daemon stays up, loses nothing."""
from __future__ import annotations

import json

import pytest

from .conftest import EXAMPLE, conformal_files, gcode_bytes


def error_of(resp, status):
    assert resp.status_code == status, resp.text
    body = resp.json()
    assert set(body) == {"error"} and set(body["error"]) == {"code", "message"}
    return body["error"]


@pytest.fixture
def with_job(daemon):
    resp = daemon.post("/api/jobs", files={"gcode": ("base.gcode", gcode_bytes())})
    assert resp.status_code == 201
    return daemon, resp.json()


@pytest.mark.slow
def test_garbage_mesh_is_refused(daemon):
    files = conformal_files()
    files["mesh"] = ("part.stl", b"solid nonsense\nthis is not an stl at all\x00\x01" * 50)
    err = error_of(daemon.post("/api/jobs", files=files), 400)
    assert "part.stl" in err["message"] and "mesh" in err["message"]


def test_boundary_off_the_surface_names_the_point(daemon):
    loops = json.loads((EXAMPLE / "boundary.json").read_text())
    loops["boundaries"][0][3] = [0.0, 0.0, 90.0]
    files = conformal_files()
    files["boundary"] = ("b.json", json.dumps(loops).encode())
    err = error_of(daemon.post("/api/jobs", files=files), 400)
    assert err["code"] == "invalid_boundary"
    assert "loop 0" in err["message"] and "point 3" in err["message"]


def test_malformed_boundary_json(daemon):
    files = conformal_files()
    files["boundary"] = ("b.json", b'{"boundaries": [[[1, 2]]]}')
    err = error_of(daemon.post("/api/jobs", files=files), 400)
    assert "'b.json'" in err["message"] and "point 0" in err["message"]


def test_missing_parts(daemon):
    files = conformal_files()
    del files["boundary"]
    err = error_of(daemon.post("/api/jobs", files=files), 400)
    assert err["code"] == "missing_parts" and "boundary" in err["message"]
    err = error_of(daemon.post("/api/jobs", files={"name": (None, "x")}), 400)
    assert "mesh" in err["message"]


def test_not_multipart(daemon):
    err = error_of(daemon.post("/api/jobs", json={"mesh": "x"}), 415)
    assert "multipart/form-data" in err["message"]


@pytest.mark.parametrize("settings, words", [
    ({"width": "wide"}, ["width"]),
    ({"pattern": "spiral"}, ["pattern"]),
    ({"layer_height": 0.6, "width": 0.5}, ["layer_height", "width"]),
    ({"colour": "red"}, ["colour", "unknown"]),
    ([1, 2], ["JSON object"]),
])
def test_wrong_setting_types(daemon, settings, words):
    files = conformal_files(settings=settings)
    err = error_of(daemon.post("/api/jobs", files=files), 400)
    assert err["code"] == "invalid_settings"
    for word in words:
        assert word in err["message"]


def test_settings_not_json(daemon):
    files = conformal_files()
    files["settings"] = (None, "{width: 0.5")
    err = error_of(daemon.post("/api/jobs", files=files), 400)
    assert "not valid JSON" in err["message"]


def test_huge_upload_refused(make_daemon):
    d = make_daemon(**{"limits.max_upload_mb": 1})
    err = error_of(d.post("/api/jobs", files={"gcode": ("big.gcode", b"G1 X1\n" * 400_000)}), 413)
    assert "limits.max_upload_mb" in err["message"]
    assert d.get("/api/jobs").json()["jobs"] == []
    assert d.get("/healthz").status_code == 200


@pytest.mark.parametrize("name", ["../../etc/passwd.gcode", "/abs/x.gcode", "..\\..\\x.gcode",
                                  "a/../../b.gcode", "C:\\windows\\x.gcode"])
def test_path_escaping_names_refused(daemon, name):
    err = error_of(daemon.post("/api/jobs", files={"gcode": (name, gcode_bytes())}), 400)
    assert "plain name" in err["message"]
    assert not list(daemon.state_dir.parent.glob("**/passwd*"))


def test_odd_names_are_sanitised(daemon):
    resp = daemon.post("/api/jobs", files={"gcode": ("bäse part<1>|x.gcode", gcode_bytes())})
    assert resp.status_code == 201
    job = resp.json()
    assert job["sources"]["gcode"] == "bäse part_1_x.gcode"
    download = daemon.get(job["files"]["gcode"])
    assert download.content == gcode_bytes()
    assert "filename*=UTF-8''b%C3%A4se%20part_1_x.gcode" in download.headers["Content-Disposition"]


def test_binary_or_empty_gcode_refused(daemon):
    err = error_of(daemon.post("/api/jobs", files={"gcode": ("x.gcode", b"\x00\x01\x02" * 10)}), 400)
    assert "binary" in err["message"]
    err = error_of(daemon.post("/api/jobs", files={"gcode": ("x.gcode", b"")}), 400)
    assert "empty" in err["message"]


def test_unknown_job_id(daemon):
    for method, path in [("GET", "/api/jobs/nope"), ("DELETE", "/api/jobs/nope"),
                         ("POST", "/api/jobs/nope/cancel"), ("GET", "/api/jobs/nope/export")]:
        err = error_of(daemon.request(method, path), 404)
        assert "no job with id 'nope'" == err["message"]


def test_unknown_endpoint_is_json(daemon):
    err = error_of(daemon.get("/api/nothing-here"), 404)
    assert "GET /api/nothing-here" in err["message"]
    err = error_of(daemon.request("PUT", "/api/jobs"), 405)
    assert "PUT" in err["message"]


def test_actions_invalid_in_state(with_job):
    daemon, job = with_job
    # nothing prints on a queue that was paused before the job arrived? it may print: cancel it
    daemon.post("/api/queue/pause")
    resp = daemon.post(f"/api/jobs/{job['id']}/cancel")
    # 200: it was waiting; 202: it had started, and the cancel lands once its moves have run
    if resp.status_code in (200, 202):
        job = daemon.wait_state(job["id"], "cancelled")
    err = error_of(daemon.post(f"/api/jobs/{job['id']}/cancel"), 409)
    assert "already cancelled" in err["message"]
    err = error_of(daemon.request("PATCH", f"/api/jobs/{job['id']}", json={"settings": {"width": 1}}), 409)
    assert "G-code job" in err["message"]
    err = error_of(daemon.post("/api/printer/resume"), 409)
    assert "nothing is printing" == err["message"]


def test_bad_queue_order(with_job):
    daemon, job = with_job
    daemon.post("/api/queue/pause")
    err = error_of(daemon.request("PUT", "/api/queue/order", json={"jobs": "abc"}), 400)
    assert "list of job ids" in err["message"]
    err = error_of(daemon.request("PUT", "/api/queue/order", json={"jobs": ["zzz"]}), 409)
    assert "zzz" in err["message"]


def test_nothing_lost_after_bad_requests(with_job):
    daemon, job = with_job
    daemon.post("/api/jobs", files={"gcode": ("../x.gcode", gcode_bytes())})
    daemon.post("/api/jobs", files={"mesh": ("x.stl", b"junk"), "boundary": ("b.json", b"{}")})
    daemon.post("/api/jobs", data=b"\x00garbage", headers={"Content-Type": "multipart/form-data; boundary=zz"})
    jobs = daemon.get("/api/jobs").json()["jobs"]
    assert [j["id"] for j in jobs] == [job["id"]]
    # no staging folders left behind by the refused uploads
    assert sorted(p.name for p in (daemon.state_dir / "jobs").iterdir()) == [job["id"]]
    assert daemon.get("/healthz").json()["ok"] is True
