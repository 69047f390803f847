"""The request sequences of PrusaSlicer and Cura's OctoPrint plugin, replayed from their sources
(PrusaSlicer ``src/slic3r/Utils/OctoPrint.cpp``; fieldOfView/Cura-OctoPrintPlugin
``OctoPrintOutputDevice.py`` and ``DiscoverOctoPrintAction.py``), with what each checks in the
answers, so a change that would break them breaks here."""
from __future__ import annotations

import requests

from tests.octoprint.conftest import KEY, gcode_bytes, wait_for

CURA_AGENT = "Cura/5.7.0 OctoPrintPlugin/3.7.3"


def _prusaslicer_test(url: str, key: str) -> tuple[bool, str]:
    """OctoPrint::test: GET api/version; needs "api", and a "text" starting with OctoPrint."""
    r = requests.get(f"{url}/api/version", headers={"X-Api-Key": key}, timeout=30)
    if r.status_code >= 400:
        return False, f"HTTP {r.status_code}"
    body = r.json()
    if "api" not in body:
        return False, "no api"
    ok = body.get("text", "OctoPrint").startswith("OctoPrint")
    return ok, "" if ok else f"Mismatched type of print host: {body.get('text')}"


def _prusaslicer_upload(url: str, key: str, upload_path: str, start: bool) -> requests.Response:
    """OctoPrint::upload_inner_with_host: the test first, then the form in its order: print,
    path (the upload path's parent), file (named by the upload path's file name)."""
    ok, msg = _prusaslicer_test(url, key)
    assert ok, msg
    parent, _, name = upload_path.rpartition("/")
    form = [("print", (None, "true" if start else "false")), ("path", (None, parent)),
            ("file", (name, gcode_bytes(), "application/octet-stream"))]
    return requests.post(f"{url}/api/files/local", headers={"X-Api-Key": key}, files=form,
                         timeout=60)


def test_prusaslicer_upload_and_upload_and_print(keyed):
    d, auth = keyed, {"X-Api-Key": KEY}
    assert _prusaslicer_test(d.url, "wrong-key-456") == (False, "HTTP 403")
    wait_for(lambda: d.get("/api/c5xd/printer", headers=auth).json()["connection"] == "connected",
             "the printer to connect")
    # "Upload": stored, not printed
    r = _prusaslicer_upload(d.url, KEY, "prints/bracket.gcode", start=False)
    assert r.status_code == 201, r.text
    stored = r.json()["job"]["id"]
    # "Upload and Print": that file prints, the stored one still waits
    r = _prusaslicer_upload(d.url, KEY, "prints/hinge.gcode", start=True)
    assert r.status_code == 201
    printed = r.json()["job"]["id"]
    wait_for(lambda: d.get(f"/api/jobs/{printed}", headers=auth).json()["state"] == "done", "done")
    assert d.get(f"/api/jobs/{stored}", headers=auth).json()["state"] == "ready"
    names = {c["name"] for c in d.get("/api/files/local/prints", headers=auth).json()["children"]}
    assert names == {"bracket.gcode", "hinge.gcode"}
    # a top-level upload sends an empty path
    r = _prusaslicer_upload(d.url, KEY, "top.gcode", start=False)
    assert r.status_code == 201 and r.json()["files"]["local"]["path"] == "top.gcode"


class Cura:
    """OctoPrintOutputDevice's requests: X-Api-Key and User-Agent on each; api/ prefix."""

    def __init__(self, url: str, key: str):
        self.api = f"{url}/api/"
        self.headers = {"X-Api-Key": key, "User-Agent": CURA_AGENT}

    def get(self, end_point: str) -> requests.Response:
        return requests.get(self.api + end_point, headers=self.headers, timeout=30)

    def post_json(self, end_point: str, data: dict) -> requests.Response:
        return requests.post(self.api + end_point, headers=self.headers, json=data, timeout=60)

    def connect(self) -> dict:
        """connect(): _update (printer, job), settings, then getAdditionalData: version, login
        (passive), printerprofiles; what _onRequestFinished reads of each."""
        printer = self.get("printer")
        assert printer.status_code == 200, printer.text
        data = printer.json()
        extruders = 0
        while f"tool{extruders}" in data["temperature"]:
            extruders += 1
        flags = data["state"]["flags"]
        state = ("error" if flags["error"] or flags["closedOrError"] else "paused" if
                 flags["paused"] or flags["pausing"] else "printing" if flags["printing"] else
                 "aborted" if flags["cancelling"] else "idle" if flags["ready"] or
                 flags["operational"] else "offline")
        job = self.get("job").json()
        assert isinstance(job["state"], str) and "printTime" in job["progress"]
        assert job["job"]["file"].keys() >= {"name"}
        settings = self.get("settings")
        assert settings.status_code == 200  # Cura: "API key accepted by OctoPrint."
        s = settings.json()
        sd = s["feature"]["sdSupport"]
        wait_for_analysis = s["gcodeAnalysis"]["runAt"] == "idle"
        version = self.get("version").json()["server"]
        user = self.post_json("login", {"passive": True})
        assert user.status_code == 200 and user.json()["name"]
        profiles = self.get("printerprofiles").json()["profiles"]
        current = [p for p in profiles.values() if p.get("current", False)]
        assert len(current) == 1
        axes = {a: (current[0]["axes"][a]["speed"], current[0]["axes"][a]["inverted"])
                for a in "xyze"}
        return {"extruders": extruders, "state": state, "sd": sd, "version": version,
                "wait_for_analysis": wait_for_analysis, "printer": current[0]["name"],
                "axes": axes, "bed": "bed" in data["temperature"]}

    def send_print_job(self, job_name: str, path: str, auto_print: bool, auto_select: bool,
                       forced_queue: bool) -> tuple[requests.Response, str | None]:
        """_sendPrintJob + _onUploadFinished: parts path, file, then select/print unless the
        job is queued; the Location header names the file; "Saved to OctoPrint as ..." when
        not printing; a select command to the Location's end point if asked."""
        parts = [("path", (None, path, "text/plain")),
                 ("file", (f"{job_name}.gcode", gcode_bytes(), "application/octet-stream"))]
        if not forced_queue:
            if auto_select or auto_print:
                parts.append(("select", (None, "true", "text/plain")))
            if auto_print:
                parts.append(("print", (None, "true", "text/plain")))
        reply = requests.post(self.api + "files/local", headers=self.headers, files=parts,
                              timeout=60)
        if reply.status_code >= 400:
            return reply, None
        location_url = reply.headers["Location"]  # Cura: reply.header(LocationHeader)
        end_point = location_url.split("api/", 1)[1]
        saved = None
        if forced_queue or not auto_print:
            location_path = "/".join(end_point.split("/")[2:])  # remove files/[local or sdcard]
            file_name = location_path + location_url.rsplit("/", 1)[1]  # (sic: Cura's own)
            saved = f"Saved to OctoPrint as {file_name}"
            if auto_print or auto_select:
                command = {"command": "select"}
                if auto_print and not forced_queue:
                    command["print"] = True
                self.post_json(end_point, command)
        return reply, saved


def test_cura_connect_upload_print_and_queue(keyed):
    d, auth = keyed, {"X-Api-Key": KEY}
    wait_for(lambda: (d.get("/api/c5xd/printer", headers=auth).json()["temperatures"]
                      or {}).get("T0"), "the first temperature report")
    cura = Cura(d.url, KEY)
    seen = cura.connect()
    # the reference machine has two heated extruders (T0, T1); T2 is a probe, T3 a cold syringe
    assert seen["state"] == "idle" and seen["extruders"] == 2 and seen["bed"]
    assert seen["sd"] is False and seen["wait_for_analysis"] is False
    assert seen["printer"] == "E3D Toolchanger 5-axis (TAMS)"
    assert seen["axes"]["x"] == (12000, False) and seen["axes"]["z"] == (1200, False)

    # "Print with OctoPrint": auto print, idle printer -> it prints
    reply, saved = cura.send_print_job("cube", "cura", auto_print=True, auto_select=False,
                                       forced_queue=False)
    assert reply.status_code == 201 and saved is None
    job_id = reply.json()["job"]["id"]
    wait_for(lambda: cura.connect()["state"] in ("printing", "idle") and
             d.get(f"/api/jobs/{job_id}", headers=auth).json()["state"] == "done", "done")

    # auto print off: stored, "Saved to OctoPrint as cura/cube2.gcode", nothing starts
    reply, saved = cura.send_print_job("cube2", "cura", auto_print=False, auto_select=False,
                                       forced_queue=False)
    assert reply.status_code == 201 and saved.startswith("Saved to OctoPrint as cura/cube2.gcode")
    assert d.get(f"/api/jobs/{reply.json()['job']['id']}", headers=auth).json()["state"] == "ready"

    # the monitor's controls: pause/resume/cancel on a print, G-code commands
    big = requests.post(f"{d.url}/api/files/local", headers=auth, timeout=60,
                        files={"file": ("long.gcode", gcode_bytes(4000))},
                        data={"print": "true"}).json()["job"]["id"]
    wait_for(lambda: cura.connect()["state"] == "printing", "Cura to see it printing")
    assert cura.post_json("job", {"command": "pause"}).status_code == 204
    wait_for(lambda: cura.connect()["state"] == "paused", "Cura to see it paused")
    _r = cura.post_json("printer/command", {"commands": ["M105"]}); assert _r.status_code == 204, _r.text
    assert cura.post_json("job", {"command": "pause"}).status_code == 204  # Cura's resume
    wait_for(lambda: cura.connect()["state"] == "printing", "printing again")
    # upload while busy, queued by the user ("Queue job"): stored, not printed (Cura's select
    # that follows is refused while printing, as OctoPrint refuses it)
    reply, saved = cura.send_print_job("later", "", auto_print=True, auto_select=False,
                                       forced_queue=True)
    assert reply.status_code == 201 and saved.startswith("Saved to OctoPrint as later.gcode")
    assert cura.post_json("job", {"command": "cancel"}).status_code == 204
    wait_for(lambda: d.get(f"/api/jobs/{big}", headers=auth).json()["state"] == "cancelled",
             "the cancel")
    later = reply.json()["job"]["id"]
    assert d.get(f"/api/jobs/{later}", headers=auth).json()["state"] == "ready"


def test_cura_appkeys_discovery(make_daemon):
    """DiscoverOctoPrintAction: probe (204), request (201 + Location, opens auth_dialog), poll
    the Location (202 until decided, then 200 with api_key), then settings with the key."""
    d = make_daemon(**{"auth.api_keys": [KEY]})
    headers = {"User-Agent": CURA_AGENT}
    assert requests.get(f"{d.url}/plugin/appkeys/probe", headers=headers).status_code == 204
    r = requests.post(f"{d.url}/plugin/appkeys/request", json={"app": "Cura"}, headers=headers)
    assert r.status_code == 201 and r.json()["app_token"] and r.json()["auth_dialog"]
    poll = r.headers["Location"]
    assert requests.get(poll, headers=headers).status_code == 202
    pending = d.get("/api/c5xd/appkeys", headers={"X-Api-Key": KEY}).json()["requests"]
    assert [p["app"] for p in pending] == ["Cura"]
    allowed = d.post(f"/api/c5xd/appkeys/requests/{pending[0]['id']}", json={"decision": True},
                     headers={"X-Api-Key": KEY})
    assert allowed.status_code == 200
    granted = requests.get(poll, headers=headers)
    assert granted.status_code == 200
    key = granted.json()["api_key"]
    settings = requests.get(f"{d.url}/api/settings", headers={**headers, "X-Api-Key": key})
    assert settings.status_code == 200  # "API key accepted by OctoPrint."
    assert requests.get(poll, headers=headers).status_code == 404  # fetched once
