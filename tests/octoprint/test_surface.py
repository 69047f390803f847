"""OctoPrint's REST surface beyond uploads, as its documentation shapes it: files (reprint,
select/unselect, delete), job commands, printer commands reaching the firmware, connection,
profiles, settings and users, and the refusals a client must be able to read."""
from __future__ import annotations

import requests

from tests.octoprint.conftest import gcode_bytes, hold_a_print, upload, wait_for


def _status(d):
    return d.get("/api/c5xd/printer").json()


def test_printing_a_finished_file_again_makes_a_new_job_and_counts_prints(daemon):
    daemon.wait_connected()
    first = upload(daemon, "again.gcode", path="p", print="true").json()["job"]
    daemon.wait_state(first["id"], "done")
    assert daemon.post("/api/files/local/p/again.gcode",
                       json={"command": "select", "print": True}).status_code == 204
    entry = wait_for(lambda: (lambda e: e if e["c5xd"]["job"] != first["id"] and
                              e["c5xd"]["state"] == "done" else None)(
        daemon.get("/api/files/local/p/again.gcode").json()), "the second print")
    assert entry["prints"]["success"] == 2 and entry["prints"]["failure"] == 0
    assert daemon.get(f"/api/jobs/{first['id']}").json()["state"] == "done"  # history kept
    job = daemon.get("/api/job").json()
    assert job["job"]["file"]["path"] == "p/again.gcode" and job["job"]["lastPrintTime"] is not None


def test_job_progress_and_commands_on_a_print(daemon):
    held = hold_a_print(daemon)
    job = daemon.get("/api/job").json()
    assert job["state"] == "Paused" and job["job"]["file"]["name"].endswith(".gcode")
    p = job["progress"]
    assert 0 < p["completion"] < 100 and p["printTime"] >= 0
    assert 0 < p["filepos"] < job["job"]["file"]["size"]
    assert daemon.post("/api/job", json={"command": "start"}).status_code == 409  # active
    assert daemon.post("/api/job", json={"command": "pause", "action": "resume"}).status_code == 204
    daemon.wait_state(held, "printing")
    assert daemon.post("/api/job", json={"command": "pause", "action": "bogus"}).status_code == 400
    # while it prints: no new selection, no jog, no G-code in between its moves, no overwrite
    assert daemon.post("/api/files/local/c5xd/x.gcode", json={"command": "select"}).status_code == 404
    assert daemon.post("/api/printer/printhead", json={"command": "jog", "x": 1}).status_code == 409
    r = daemon.post("/api/printer/command", json={"command": "M104 S200"})
    assert r.status_code == 409 and "printing" in r.json()["error"]
    assert daemon.post("/api/job", json={"command": "pause", "action": "toggle"}).status_code == 204
    daemon.wait_state(held, "paused")
    assert daemon.post("/api/job", json={"command": "cancel"}).status_code == 204
    daemon.wait_state(held, "cancelled")
    assert daemon.post("/api/job", json={"command": "cancel"}).status_code == 409


def test_copy_and_move_follow_octoprints_rules(daemon):
    def command(path, **body):
        return daemon.post(f"/api/files/local/{path}", json=body)
    first = upload(daemon, "a.gcode", path="box").json()["job"]
    upload(daemon, "b.gcode", path="box")
    upload(daemon, "c.gcode", path="shelf")
    # a copy is a new job with the same G-code; the answer names it, as OctoPrint's does
    r = command("box/a.gcode", command="copy", destination="shelf/a2.gcode")
    assert r.status_code == 201, r.text
    assert r.json()["path"] == "shelf/a2.gcode" and r.headers["Location"] == r.json()["refs"]["resource"]
    copy = daemon.get("/api/files/local/shelf/a2.gcode").json()
    assert copy["c5xd"]["job"] != first["id"]
    assert requests.get(r.json()["refs"]["download"], timeout=30).content == \
        daemon.get(f"/api/jobs/{first['id']}/files/gcode").content
    # onto a folder: into it, under its own name; onto a file or folder there: 409
    assert command("box/b.gcode", command="move", destination="shelf").json()["path"] == "shelf/b.gcode"
    assert command("box/a.gcode", command="copy", destination="shelf").status_code == 201
    for verb, destination in (("copy", "shelf/c.gcode"), ("copy", "shelf"), ("move", "shelf/b.gcode")):
        r = command("box/a.gcode", command=verb, destination=destination)
        assert r.status_code == 409 and "already exist" in r.json()["error"], (destination, r.text)
    # a whole folder moves with its files; their jobs keep their records
    r = command("shelf", command="move", destination="store/shelf")
    assert r.status_code == 201 and "download" not in r.json()["refs"]
    listing = daemon.get("/api/files/local/store/shelf").json()
    assert sorted(c["name"] for c in listing["children"]) == ["a.gcode", "a2.gcode", "b.gcode", "c.gcode"]
    assert daemon.get("/api/files/local/shelf/c.gcode").status_code == 404
    # what cannot be: not G-code, not there, into itself, no destination
    assert command("box/a.gcode", command="copy", destination="notes.txt").status_code == 415
    assert command("box/none.gcode", command="copy", destination="x.gcode").status_code == 404
    assert command("store", command="move", destination="store/inner").status_code == 409
    r = command("box/a.gcode", command="move")
    assert r.status_code == 400 and "destination" in r.json()["error"]
    # a file that prints does not move; the selected one moved is unselected, as in OctoPrint
    held = hold_a_print(daemon)
    printing = next(p for p, j in _paths(daemon).items() if j == held)
    r = command(printing, command="move", destination="elsewhere.gcode")
    assert r.status_code == 409 and "in use" in r.json()["error"]
    assert daemon.post("/api/job", json={"command": "cancel"}).status_code == 204
    daemon.wait_state(held, "cancelled")
    assert command("box/a.gcode", command="select").status_code == 204
    assert command("box/a.gcode", command="move", destination="moved.gcode").status_code == 201
    assert daemon.get("/api/job").json()["job"]["file"]["name"] is None


def _paths(d) -> dict:
    out = {}

    def walk(entries):
        for e in entries:
            if e["type"] == "folder":
                walk(e.get("children", []))
            else:
                out[e["path"]] = e["c5xd"]["job"]
    walk(d.get("/api/files?recursive=true").json()["files"])
    return out


def test_printer_commands_reach_the_firmware(daemon):
    daemon.wait_connected()
    assert daemon.post("/api/printer/printhead", json={"command": "home", "axes": ["x", "y", "z"]}
                       ).status_code == 204
    (x0,) = wait_for(lambda: (lambda x: (x,) if x is not None else None)(
        _status(daemon)["position"]["X"]), "a position", 10)
    assert daemon.post("/api/printer/printhead",
                       json={"command": "jog", "x": 12.5, "speed": 3000}).status_code == 204
    wait_for(lambda: abs(_status(daemon)["position"]["X"] - (x0 + 12.5)) < 0.01, "the jog")
    assert daemon.post("/api/printer/tool", json={"command": "target",
                                                  "targets": {"tool1": 150}}).status_code == 204
    wait_for(lambda: (_status(daemon)["temperatures"].get("T1") or {}).get("target") == 150, "T1")
    temps = daemon.get("/api/printer").json()["temperature"]
    assert set(temps) == {"tool0", "tool1", "bed"} and temps["tool1"]["target"] == 150
    assert daemon.post("/api/printer/tool", json={"command": "target",
                                                  "targets": {"tool1": 0}}).status_code == 204
    bad = daemon.post("/api/printer/tool", json={"command": "target", "targets": {"hotend": 200}})
    assert bad.status_code == 400 and "tool0" in bad.json()["error"]
    assert daemon.post("/api/printer/tool", json={"command": "target",
                                                  "targets": {"tool0": 900}}).status_code == 400
    assert daemon.post("/api/printer/command", json={"script": "beforePrintStarted"}).status_code == 404
    assert daemon.post("/api/printer/command", json={}).status_code == 400
    assert daemon.get("/api/printer?exclude=temperature").json().keys() == {"state"}


def test_files_select_unselect_and_delete(daemon):
    daemon.wait_connected()
    a = upload(daemon, "a.gcode", path="keep").json()["job"]
    b = upload(daemon, "b.gcode", path="keep/deeper").json()["job"]
    assert daemon.post("/api/files/local/keep/a.gcode", json={"command": "select"}).status_code == 204
    assert daemon.get("/api/job").json()["job"]["file"]["path"] == "keep/a.gcode"
    assert daemon.post("/api/files/local/keep/a.gcode", json={"command": "unselect"}).status_code == 204
    assert daemon.get("/api/job").json()["job"]["file"]["name"] is None
    assert daemon.post("/api/job", json={"command": "start"}).status_code == 409  # none selected
    assert daemon.post("/api/files/local/keep/a.gcode", json={"command": "slice"}).status_code == 415
    assert daemon.post("/api/files/local/keep/a.gcode", json={"command": "nope"}).status_code == 400
    folder = daemon.get("/api/files/local/keep").json()
    assert folder["type"] == "folder" and {c["name"] for c in folder["children"]} == {"a.gcode", "deeper"}
    assert daemon.request("DELETE", "/api/files/local/keep").status_code == 204
    for j in (a, b):
        assert daemon.get(f"/api/jobs/{j['id']}").status_code == 404
    assert daemon.request("DELETE", "/api/files/local/keep").status_code == 404
    assert daemon.get("/api/files").json()["files"] == []


def test_own_jobs_appear_under_c5xd_and_the_folder_is_not_deleted_whole(daemon):
    daemon.wait_connected()
    daemon.post("/api/queue/pause")
    job = daemon.post("/api/jobs", files={"gcode": ("own.gcode", gcode_bytes())}).json()
    listing = daemon.get("/api/files?recursive=true").json()["files"]
    assert [e["name"] for e in listing] == ["c5xd"]
    assert listing[0]["children"][0]["path"] == f"c5xd/own-{job['id']}.gcode"
    assert daemon.request("DELETE", "/api/files/local/c5xd").status_code == 409
    assert daemon.request("DELETE", f"/api/files/local/c5xd/own-{job['id']}.gcode").status_code == 204
    assert daemon.get(f"/api/jobs/{job['id']}").status_code == 404


def test_connection_profiles_settings_and_user(daemon):
    daemon.wait_connected()
    conn = daemon.get("/api/connection").json()
    assert conn["current"]["state"] == "Operational" and conn["current"]["printerProfile"] == "_default"
    port = conn["current"]["port"]
    assert conn["options"]["ports"] == [port]
    bad = daemon.post("/api/connection", json={"command": "connect", "port": "/dev/ttyNOPE"})
    assert bad.status_code == 400 and "printer.port" in bad.json()["error"]
    assert daemon.post("/api/connection", json={"command": "disconnect"}).status_code == 204
    assert daemon.get("/api/connection").json()["current"]["state"] == "Closed"
    assert daemon.get("/api/printer").status_code == 409
    assert daemon.get("/api/job").json()["state"].startswith("Offline")
    assert daemon.post("/api/connection", json={"command": "connect", "port": "AUTO"}).status_code == 204
    assert daemon.get("/api/printer").status_code == 200
    profile = daemon.get("/api/printerprofiles/_default").json()
    assert profile["extruder"]["count"] == 2 and profile["heatedBed"] is True
    assert profile["volume"]["width"] == 320 and profile["axes"]["z"]["speed"] == 1200
    assert daemon.get("/api/printerprofiles/other").status_code == 404
    settings = daemon.get("/api/settings").json()
    assert settings["webcam"]["webcamEnabled"] is False and settings["feature"]["sdSupport"] is False
    assert [p["name"] for p in settings["temperature"]["profiles"]][:2] == ["pla-white", "pla-red"]
    assert daemon.post("/api/login", json={"passive": True}).json()["name"] == "c5xd"
    assert daemon.post("/api/login", json={"user": "u", "pass": "p"}).status_code == 403
    assert daemon.get("/api/currentuser").json()["name"] == "c5xd"
    assert daemon.get("/api/server").json()["version"]
    assert daemon.get("/api/system/commands").json() == {"core": [], "custom": []}
    assert daemon.post("/api/system/commands/core/shutdown").status_code == 404


def test_malformed_commands_are_400_not_500(daemon):
    for path in ("/api/job", "/api/connection", "/api/printer/tool", "/api/printer/bed",
                 "/api/printer/printhead", "/api/files/local/x.gcode"):
        for body in ({"command": {}}, {"command": ["start"]}, {"command": None}, {}):
            r = daemon.post(path, json=body)
            assert r.status_code in (400, 404, 409), (path, body, r.status_code, r.text)
            assert isinstance(r.json()["error"], str)


def test_openapi_describes_the_octoprint_routes_and_their_path_parameters(daemon):
    doc = daemon.get("/openapi.json").json()
    op = doc["paths"]["/api/files/{location}/{path}"]["get"]
    assert [p["name"] for p in op["parameters"]] == ["location", "path"]
    assert doc["paths"]["/api/c5xd/printer"]["get"]["tags"] == ["printer"]
    assert doc["paths"]["/api/printer"]["get"]["tags"] == ["octoprint"]
    upload = doc["paths"]["/api/files/{location}"]["post"]["requestBody"]["content"]
    assert {"file", "print", "select", "path", "userdata", "noOverwrite"} <= set(
        upload["multipart/form-data"]["schema"]["properties"])
