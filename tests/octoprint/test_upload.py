"""OctoPrint's upload semantics: store without print, print that file with print=true, the
parts slicers send (path, filename, userdata, noOverwrite), the 201 and its Location."""
from __future__ import annotations

import json
import struct
import zlib

from tests.octoprint.conftest import KEY, gcode_bytes, hold_a_print, holds_for, upload, wait_for


def test_upload_without_print_is_stored_and_never_autostarted(daemon):
    daemon.wait_connected()
    assert daemon.get("/api/queue").json()["autostart"] is True  # the queue would start jobs
    resp = upload(daemon, "plain.gcode")  # no print part at all
    assert resp.status_code == 201, resp.text
    body = resp.json()
    assert body["effectivePrint"] is False and body["done"] is True
    job = body["job"]
    assert job["state"] == "ready" and job["stored"] is True and job["queue_position"] is None
    explicit = upload(daemon, "explicit.gcode", print="false").json()["job"]
    # several queue kicks and status polls later, neither has started
    holds_for(lambda: all(daemon.get(f"/api/jobs/{j['id']}").json()["state"] == "ready"
                          for j in (job, explicit)), "both stored jobs ready", 1.5)
    assert daemon.get("/api/c5xd/printer").json()["state"] == "idle"
    queue = daemon.get("/api/queue").json()
    assert queue["jobs"] == [] and {s["id"] for s in queue["stored"]} == {job["id"], explicit["id"]}


def test_print_true_prints_that_file_not_the_older_waiting_ones(daemon):
    daemon.wait_connected()
    stored = upload(daemon, "older-upload.gcode").json()["job"]
    daemon.post("/api/queue/pause")
    queued = daemon.post("/api/jobs", files={"gcode": ("older-queued.gcode", gcode_bytes())}).json()
    resp = upload(daemon, "newest.gcode", print="true")
    assert resp.status_code == 201 and resp.json()["effectivePrint"] is True
    newest = resp.json()["job"]
    daemon.wait_state(newest["id"], "done")
    # the freed printer takes neither older job by itself, for a while
    holds_for(lambda: all(daemon.get(f"/api/jobs/{j['id']}").json()["state"] == "ready"
                          for j in (stored, queued)), "the older jobs waiting", 0.5)
    assert daemon.get("/api/queue").json()["state"] == "paused"  # print=true did not start it


def test_octoprint_true_spellings_print_and_others_store(daemon):
    daemon.wait_connected()
    for spelling in ("true", "True", "1", "yes", "y", "YES"):
        body = upload(daemon, "p.gcode", path=f"t{spelling}", print=spelling).json()
        assert body["effectivePrint"] is True, spelling
        daemon.wait_state(body["job"]["id"], "done")
    for spelling in ("false", "0", "no", "n", "", "2"):
        body = upload(daemon, "s.gcode", path=f"f{spelling}", print=spelling).json()
        assert body["effectivePrint"] is False and body["job"]["stored"] is True, spelling


def test_print_true_while_busy_goes_next_and_prints_after(daemon):
    held = hold_a_print(daemon)
    later = daemon.post("/api/jobs", files={"gcode": ("was-first.gcode", gcode_bytes())}).json()
    body = upload(daemon, "urgent.gcode", print="true").json()
    assert body["effectivePrint"] is False  # not now: the printer is busy
    job = daemon.get(f"/api/jobs/{body['job']['id']}").json()
    assert job["state"] == "ready" and job["queue_position"] == 0 and job["stored"] is False
    assert daemon.get("/api/queue").json()["jobs"][0]["id"] == job["id"]
    assert daemon.post("/api/printer/resume").status_code == 200
    daemon.wait_state(held, "done", timeout=120)
    urgent = daemon.wait_state(job["id"], "done", timeout=60)
    first = daemon.wait_state(later["id"], "done", timeout=60)
    assert urgent["started"] < first["started"]


def test_select_then_job_start(daemon):
    daemon.wait_connected()
    body = upload(daemon, "chosen.gcode", select="true").json()
    assert body["effectiveSelect"] is True and body["effectivePrint"] is False
    job = daemon.get("/api/job").json()
    assert job["job"]["file"]["name"] == "chosen.gcode" and job["state"] == "Operational"
    assert daemon.get(f"/api/jobs/{body['job']['id']}").json()["state"] == "ready"
    assert daemon.post("/api/job", json={"command": "start"}).status_code == 204
    daemon.wait_state(body["job"]["id"], "done")


def test_path_filename_userdata_and_location(daemon):
    resp = upload(daemon, "ignored.gcode", path="/benchy/v2/", filename="boat.gcode",
                  userdata=json.dumps({"slicer": "PrusaSlicer", "n": 3}))
    assert resp.status_code == 201
    body = resp.json()
    assert body["files"]["local"]["path"] == "benchy/v2/boat.gcode"
    assert body["files"]["local"]["name"] == "boat.gcode"
    location = resp.headers["Location"]
    assert location == f"{daemon.url}/api/files/local/benchy/v2/boat.gcode"
    entry = daemon.get(location[len(daemon.url):]).json()
    assert entry["path"] == "benchy/v2/boat.gcode" and entry["type"] == "machinecode"
    assert entry["userdata"] == {"slicer": "PrusaSlicer", "n": 3}
    assert entry["size"] == len(gcode_bytes())
    downloaded = daemon.get(entry["refs"]["download"][len(daemon.url):])
    assert downloaded.content == gcode_bytes()
    top = daemon.get("/api/files").json()["files"]
    assert [e["name"] for e in top if e["type"] == "folder"] == ["benchy"]
    assert "children" not in top[0]  # not recursive
    deep = daemon.get("/api/files?recursive=true").json()["files"]
    assert deep[0]["children"][0]["children"][0]["path"] == "benchy/v2/boat.gcode"


def test_overwrite_replaces_a_waiting_file_and_no_overwrite_refuses(daemon):
    first = upload(daemon, "same.gcode", path="box").json()["job"]
    again = upload(daemon, "same.gcode", path="box", data=gcode_bytes(20))
    assert again.status_code == 201
    assert daemon.get(f"/api/jobs/{first['id']}").status_code == 404  # replaced
    assert daemon.get("/api/files/local/box/same.gcode").json()["size"] == len(gcode_bytes(20))
    refused = upload(daemon, "same.gcode", path="box", noOverwrite="true")
    assert refused.status_code == 409
    assert "noOverwrite" in refused.json()["error"]


def test_overwrite_of_the_printing_file_is_refused(daemon):
    daemon.wait_connected()
    body = upload(daemon, "busy.gcode", data=gcode_bytes(4000), print="true").json()
    daemon.wait_state(body["job"]["id"], "printing")
    wait_for(lambda: daemon.post("/api/printer/pause").status_code == 202, "the pause")
    resp = upload(daemon, "busy.gcode")
    assert resp.status_code == 409 and "currently being printed" in resp.json()["error"]
    daemon.post("/api/printer/cancel")


def test_bad_parts_are_clear_octoprint_errors(daemon):
    resp = upload(daemon, "u.gcode", userdata="{not json")
    assert resp.status_code == 400 and "userdata contains invalid JSON" in resp.json()["error"]
    resp = upload(daemon, "part.stl", data=b"solid x\nendsolid x\n")
    assert resp.status_code == 415 and "not a G-code file" in resp.json()["error"]
    resp = upload(daemon, "u.gcode", path="../../etc")
    assert resp.status_code == 400 and isinstance(resp.json()["error"], str)
    resp = daemon.post("/api/files/sdcard", files={"file": ("x.gcode", gcode_bytes())})
    assert resp.status_code == 404 and "SD" in resp.json()["error"]
    assert daemon.get("/api/jobs").json()["jobs"] == []  # nothing was kept


# -- binary G-code --------------------------------------------------------------------------
def _bgcode_deflate(text: str) -> bytes:
    """A .bgcode written from the format's specification (libbgcode's doc), not by the decoder's
    library: file header, one G-code block, Deflate-compressed, CRC32 checksums."""
    header = b"GCDE" + struct.pack("<IH", 1, 1)  # magic, version 1, checksum CRC32
    raw = text.encode()
    packed = zlib.compress(raw)
    block = struct.pack("<HHII", 1, 1, len(raw), len(packed))  # G-code, Deflate
    params = struct.pack("<H", 0)                                # encoding: none
    crc = zlib.crc32(packed, zlib.crc32(params, zlib.crc32(block)))
    return header + block + params + packed + struct.pack("<I", crc & 0xFFFFFFFF)


def _commands(text: str) -> list[str]:
    return [ln.split(";", 1)[0].strip() for ln in text.splitlines() if ln.split(";", 1)[0].strip()]


def test_binary_gcode_is_decoded_and_prints(daemon):
    from gcode_lib import write_bgcode
    text = gcode_bytes(30).decode()
    daemon.wait_connected()
    for name, data in (("lib.bgcode", write_bgcode(text)), ("spec.bgcode", _bgcode_deflate(text))):
        resp = upload(daemon, name, data=data, print="true")
        assert resp.status_code == 201, resp.text
        job = daemon.wait_state(resp.json()["job"]["id"], "done")
        stored = daemon.get(f"/api/jobs/{job['id']}/files/gcode").text
        assert _commands(stored) == _commands(text)
        assert job["progress"]["total_lines"] == len(_commands(text))
        assert resp.json()["files"]["local"]["name"] == name


def test_corrupt_binary_gcode_is_refused(daemon):
    good = _bgcode_deflate(gcode_bytes(5).decode())
    broken = good[:-4] + b"\0\0\0\0"  # wrong checksum
    resp = upload(daemon, "broken.bgcode", data=broken)
    assert resp.status_code == 400 and "not valid binary G-code" in resp.json()["error"]
    assert daemon.get("/api/jobs").json()["jobs"] == []


# -- keys -----------------------------------------------------------------------------------
def test_bad_key_is_403_on_octoprint_paths_401_on_c5xd_paths(keyed):
    for path in ("/api/version", "/api/job", "/api/printer", "/api/files"):
        resp = keyed.get(path, headers={"X-Api-Key": "wrong-key-123"})
        assert resp.status_code == 403, path
        assert isinstance(resp.json()["error"], str)
        assert keyed.get(path).status_code == 403
        assert keyed.get(path, headers={"X-Api-Key": KEY}).status_code in (200, 409)
    assert upload(keyed, headers={"X-Api-Key": "wrong-key-123"}).status_code == 403
    assert keyed.get("/api/jobs", headers={"X-Api-Key": "wrong-key-123"}).status_code == 401
    assert keyed.get("/plugin/appkeys/probe").status_code == 204  # asking needs no key
    assert keyed.get(f"/api/version?apikey={KEY}").status_code == 200  # OctoPrint's query key


def test_a_name_with_spaces_and_accents_round_trips_through_its_location(daemon):
    resp = upload(daemon, "Pièce finale v2.gcode", path="mes pièces")
    assert resp.status_code == 201
    location = resp.headers["Location"]
    assert " " not in location and location.endswith("/Pi%C3%A8ce%20finale%20v2.gcode")
    entry = daemon.get(location[len(daemon.url):]).json()
    assert entry["path"] == "mes pièces/Pièce finale v2.gcode"
    assert daemon.request("DELETE", location[len(daemon.url):]).status_code == 204
