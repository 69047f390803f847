"""The OctoPrint client libraries we did not write, against a running c5xd: pyoctoprintapi
(what Home Assistant uses, every call it has), octorest, and the ``octoprint client`` command
of the OctoPrint package itself."""
from __future__ import annotations

import asyncio
import io
import json
import os
import shutil
import subprocess
from urllib.parse import urlparse

import aiohttp
import pytest

from tests.octoprint.conftest import KEY, gcode_bytes, upload, wait_for


def _heater(d, name):
    return (d.get("/api/c5xd/printer", headers={"X-Api-Key": KEY}).json()["temperatures"]
            .get(name) or {})


def test_pyoctoprintapi_every_call(keyed):
    from pyoctoprintapi import ApiError, OctoprintClient, PrinterOffline
    from pyoctoprintapi.exceptions import UnauthorizedException
    d, auth = keyed, {"X-Api-Key": KEY}
    url = urlparse(d.url)
    wait_for(lambda: _heater(d, "T0"), "the first temperature report")

    async def run():
        async with aiohttp.ClientSession() as session:
            client = OctoprintClient(url.hostname, session, url.port, False, "/")
            client.set_api_key(KEY)
            printer = await client.get_printer_info()
            assert {t.name for t in printer.temperatures} >= {"tool0", "bed"}
            assert printer.has_heated_bed
            assert printer.state.text == "Operational" and printer.state.flags.operational
            assert printer.state.flags.ready and not printer.state.flags.printing
            job = await client.get_job_info()
            assert job.state == "Operational" and job.job.file.name is None
            assert (await client.get_server_info()).version
            tracking = await client.get_tracking_info()
            assert tracking is not None and tracking.enabled is False
            webcam = await client.get_webcam_info()
            assert webcam is not None and webcam.enabled is False
            discovery = await client.get_discovery_info()
            assert discovery.upnp_uuid and discovery.upnp_uuid == (
                await client.get_discovery_info()).upnp_uuid

            await client.set_tool_temperature("tool0", 190)
            await client.set_bed_temperature(55)
            await asyncio.to_thread(wait_for, lambda: _heater(d, "T0").get("target") == 190,
                                    "tool0's target")
            await asyncio.to_thread(wait_for, lambda: _heater(d, "B").get("target") == 55,
                                    "the bed's target")
            await client.turn_tool_off("tool0")
            await client.turn_bed_off()
            await asyncio.to_thread(wait_for, lambda: _heater(d, "T0").get("target") == 0 and
                                    _heater(d, "B").get("target") == 0, "heaters off")

            with pytest.raises(ApiError):
                await client.pause_job()  # nothing printing: 409
            body = upload(d, "ha.gcode", data=gcode_bytes(4000), print="true", headers=auth).json()
            job_id = body["job"]["id"]
            state = lambda: d.get(f"/api/jobs/{job_id}", headers=auth).json()["state"]
            await asyncio.to_thread(wait_for, lambda: state() == "printing", "printing")
            info = await client.get_job_info()
            assert info.job.file.name == "ha.gcode" and info.state in ("Printing", "Starting")
            await client.pause_job()     # answered at once, as OctoPrint's: "Pausing" first
            await asyncio.to_thread(wait_for, lambda: state() == "paused", "paused")
            assert (await client.get_printer_info()).state.flags.paused
            await client.resume_job()
            assert state() == "printing"
            progress = (await client.get_job_info()).progress
            assert 0 <= progress.completion < 100 and progress.print_time is not None
            await client.cancel_job()
            await asyncio.to_thread(wait_for, lambda: state() == "cancelled", "cancelled")

            await client.disconnect()
            with pytest.raises(PrinterOffline):
                await client.get_printer_info()
            assert (await client.get_job_info()).state.startswith("Offline")
            await client.connect()
            assert (await client.get_printer_info()).state.flags.operational

            for call in (client.shutdown, client.reboot_system, client.restart):
                with pytest.raises(ApiError):  # c5xd defines no system commands: 404
                    await call()

            intruder = OctoprintClient(url.hostname, session, url.port, False, "/")
            intruder.set_api_key("not-the-key")
            with pytest.raises(UnauthorizedException):
                await intruder.get_job_info()
            with pytest.raises(UnauthorizedException):
                await intruder.get_printer_info()
    asyncio.run(run())


def test_octorest(keyed):
    from octorest import OctoRest
    d, auth = keyed, {"X-Api-Key": KEY}
    with pytest.raises(RuntimeError):
        OctoRest(url=d.url, apikey="wrong-key-here")  # its own key check, on /api/version
    client = OctoRest(url=d.url, apikey=KEY)
    assert client.version["api"] == "0.1"
    wait_for(lambda: client.connection_info()["current"]["state"] == "Operational",
             "the printer to connect")
    # octorest sends select/print as a JSON body beside the file, which requests drops:
    # the upload arrives as a plain one, so it is stored, as OctoPrint would store it
    result = client.upload(("octorest.gcode", io.BytesIO(gcode_bytes())))
    assert result["files"]["local"]["path"] == "octorest.gcode" and result["effectivePrint"] is False
    assert [f["name"] for f in client.files()["files"]] == ["octorest.gcode"]
    assert client.files("octorest.gcode")["size"] == len(gcode_bytes())
    client.select("octorest.gcode", print=True)
    job_id = result["job"]["id"]
    wait_for(lambda: d.get(f"/api/jobs/{job_id}", headers=auth).json()["state"] == "done", "done")
    assert client.job_info()["job"]["file"]["name"] == "octorest.gcode"
    assert client.printer()["state"]["flags"]["operational"]
    assert "tool0" in client.tool() and "bed" in client.bed()
    client.tool_target(180)
    client.bed_target(40)
    wait_for(lambda: _heater(d, "T0").get("target") == 180 and _heater(d, "B").get("target") == 40,
             "the targets")
    client.home(["x", "y", "z"])
    client.jog(x=5, y=5)
    client.gcode("M114")
    client.tool_target(0)
    client.bed_target(0)
    profiles = client.printer_profiles()["profiles"]
    assert profiles["_default"]["current"] and profiles["_default"]["volume"]["height"] == 250
    assert client.settings()["feature"]["sdSupport"] is False
    # copy and move, as OctoPrint's UI and apps rename and file things
    client.copy("octorest.gcode", "parts/copy.gcode")
    copy = client.files("parts/copy.gcode")
    assert copy["size"] == len(gcode_bytes()) and copy["c5xd"]["job"] != job_id
    client.move("parts/copy.gcode", "renamed.gcode")
    assert client.files("renamed.gcode")["c5xd"]["job"] == copy["c5xd"]["job"]
    assert d.get("/api/files/local/parts/copy.gcode", headers=auth).status_code == 404
    assert client.files("octorest.gcode")["prints"]["success"] == 1   # the original untouched
    client.delete("renamed.gcode")
    client.delete("octorest.gcode")
    assert client.files()["files"] == []
    assert d.get(f"/api/jobs/{job_id}", headers=auth).status_code == 404


def _octoprint_cli(d, tmp_path, *args) -> tuple[int, str]:
    exe = shutil.which("octoprint")
    assert exe, "the OctoPrint package (test extra) installs the octoprint command"
    url = urlparse(d.url)
    env = {**os.environ, "HOME": str(tmp_path)}  # its own settings folder stays out of ~
    proc = subprocess.run([exe, "client", "--apikey", KEY, "--host", url.hostname, "--port",
                           str(url.port), *args], capture_output=True, text=True, timeout=120,
                          env=env, cwd=tmp_path)
    return proc.returncode, proc.stdout + proc.stderr


def _status_and_body(out: str) -> tuple[int, str]:
    first, _, rest = out.partition("\n")
    assert first.startswith("Status Code: "), out
    return int(first.split(": ")[1]), rest.strip()


def test_octoprint_client_command(keyed, tmp_path):
    d, auth = keyed, {"X-Api-Key": KEY}
    wait_for(lambda: d.get("/api/c5xd/printer", headers=auth).json()["connection"] == "connected",
             "the printer to connect")
    rc, out = _octoprint_cli(d, tmp_path, "get", "/api/version")
    status, body = _status_and_body(out)
    assert rc == 0 and status == 200 and json.loads(body)["text"].startswith("OctoPrint")
    part = tmp_path / "from-cli.gcode"
    part.write_bytes(gcode_bytes())
    rc, out = _octoprint_cli(d, tmp_path, "upload", "/api/files/local", str(part),
                             "-P", "path", "cli", "-P", "print", "true")
    status, body = _status_and_body(out)
    assert status == 201, out
    job_id = json.loads(body)["job"]["id"]
    wait_for(lambda: d.get(f"/api/jobs/{job_id}", headers=auth).json()["state"] == "done", "done")
    rc, out = _octoprint_cli(d, tmp_path, "get", "/api/files/local/cli/from-cli.gcode")
    status, body = _status_and_body(out)
    assert status == 200 and json.loads(body)["prints"]["success"] == 1
    rc, out = _octoprint_cli(d, tmp_path, "command", "/api/printer/tool", "target",
                             "-s", "x", "y")  # a wrong body: OctoPrint's 400
    assert _status_and_body(out)[0] == 400
    rc, out = _octoprint_cli(d, tmp_path, "delete", "/api/files/local/cli/from-cli.gcode")
    assert _status_and_body(out)[0] == 204
    assert d.get("/api/files", headers=auth).json()["files"] == []
