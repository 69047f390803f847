"""What only c5xd's Moonraker API has to show: the rotary axes in ``toolhead``, a print of our
own jobs followed through ``print_stats``/``virtual_sdcard`` pushes, the console's checks on
``printer.gcode.script``, and the same key and Origin checks as every other door."""
from __future__ import annotations

import asyncio
import time

import aiohttp
import pytest
import requests

from tests.daemon.conftest import gcode_bytes
from .rpc_client import MAINSAIL, RpcClient

KEY = "moon-test-key-1"


def test_toolhead_shows_the_rotary_axes(make_daemon):
    d = make_daemon()
    d.wait_connected()
    axes = d.server.machine.axes
    status = requests.get(f"{d.url}/printer/objects/query?toolhead", timeout=30).json()
    toolhead = status["result"]["status"]["toolhead"]
    rotary = [a.letter.lower() for a in axes if a.rotary]
    assert rotary, "the example machine has rotary axes"
    # Klipper's [x, y, z, e], then the rotary axes, by the machine's letters
    assert toolhead["axes"] == ["x", "y", "z", "e", *rotary]
    assert len(toolhead["position"]) == len(toolhead["axis_maximum"]) == 4 + len(rotary)
    by_letter = {a.letter.lower(): a for a in axes}
    for i, name in enumerate(toolhead["axes"]):
        if name != "e" and by_letter[name].max is not None:
            assert toolhead["axis_maximum"][i] == float(by_letter[name].max)


def test_a_print_is_followed_over_the_socket(make_daemon):
    # slow enough that the socket sees it printing (400 moves at 20: ~3 s)
    d = make_daemon(**{"simulator.speed": 20.0})
    d.wait_connected()
    asyncio.run(_follow_a_print(d))


async def _follow_a_print(d) -> None:
    client = await RpcClient.connect(d.url)
    try:
        await client.call("server.connection.identify", MAINSAIL)
        await client.call("printer.objects.subscribe", {"objects": {
            "print_stats": None, "virtual_sdcard": ["progress", "is_active", "file_path"]}})
        since = time.monotonic()
        job = d.post("/api/jobs", files={"gcode": ("followed.gcode", gcode_bytes(400))}).json()
        printing = await client.wait_notification(
            "notify_status_update",
            lambda p: p[0].get("print_stats", {}).get("state") == "printing", 60, since)
        filename = printing[0]["print_stats"]["filename"]
        assert filename.endswith(".gcode") and "followed" in filename
        await client.wait_notification(
            "notify_status_update",
            lambda p: p[0].get("print_stats", {}).get("state") == "complete", 120, since)
        done = (await client.call("printer.objects.query", {"objects": {
            "print_stats": None, "virtual_sdcard": None}}))["status"]
        assert done["virtual_sdcard"]["progress"] == 1.0
        assert done["virtual_sdcard"]["is_active"] is False
        assert done["print_stats"]["filename"] == filename
        assert done["print_stats"]["print_duration"] > 0
        assert d.get(f"/api/jobs/{job['id']}").json()["state"] == "done"
        # the job is a file of the gcodes root, under the same name
        files = await client.call("server.files.list")
        assert filename in [f["path"] for f in files]
    finally:
        await client.close()


def test_gcode_script_has_the_consoles_checks(make_daemon):
    d = make_daemon()
    d.wait_connected()
    asyncio.run(_console_checks(d))


async def _console_checks(d) -> None:
    client = await RpcClient.connect(d.url)
    try:
        over = await client.request("printer.gcode.script", {"script": "M104 S999"})
        assert over["error"]["code"] == 400 and "limit" in over["error"]["message"]
        empty = await client.request("printer.gcode.script", {"script": "  "})
        assert empty["error"]["code"] == -32602
        sub = await client.call("printer.objects.subscribe", {"objects": {"extruder": ["target"]}})
        assert sub["status"]["extruder"]["target"] == 0.0
        assert await client.call("printer.gcode.script", {"script": "M104 S60"}) == "ok"
        # pushed once the printer's temperature poll has read it back
        await client.wait_notification(
            "notify_status_update", lambda p: p[0].get("extruder", {}).get("target") == 60.0,
            timeout=15)
    finally:
        await client.close()


def test_websocket_and_routes_need_a_key(make_daemon):
    d = make_daemon(**{"auth.api_keys": [KEY], "auth.trusted_networks": []})
    refused = requests.get(f"{d.url}/server/info", timeout=30)
    assert refused.status_code == 401
    assert refused.json()["error"]["code"] == 401   # Moonraker's shape
    assert requests.get(f"{d.url}/server/info", headers={"X-Api-Key": KEY},
                        timeout=30).status_code == 200
    asyncio.run(_socket_keys(d))


async def _socket_keys(d) -> None:
    async def handshake(headers) -> int:
        async with aiohttp.ClientSession() as session:
            try:
                async with session.ws_connect(d.url.replace("http", "ws") + "/websocket",
                                              headers=headers) as ws:
                    await ws.close()
                    return 101
            except aiohttp.WSServerHandshakeError as exc:
                return exc.status

    assert await handshake({"X-Api-Key": KEY}) == 101
    # a page on another site may not open it (the Origin check), key or not
    assert await handshake({"X-Api-Key": KEY, "Origin": "http://evil.example"}) == 403
    # without a key it opens (a browser cannot put one on the upgrade), but answers nothing
    # and tells nothing until identify names a key, as Moonraker's does
    client = await RpcClient.connect(d.url)
    try:
        refused = await client.request("server.info")
        assert refused["error"] == {"code": -32602, "message": "Unauthorized"}
        since = time.monotonic()
        bad = await client.request("server.connection.identify", {**MAINSAIL, "api_key": "wrong"})
        assert bad["error"]["code"] == -32602 and "api_key" in bad["error"]["message"]
        assert (await client.request("printer.gcode.script", {"script": "M115"}))["error"][
            "message"] == "Unauthorized"
        await asyncio.sleep(1.5)   # a keepalive's period: an authenticated socket has one by now
        assert not [n for _, n, _ in client.notifications], client.notifications
        ident = await client.call("server.connection.identify", {**MAINSAIL, "api_key": KEY})
        assert isinstance(ident["connection_id"], int)
        assert (await client.call("server.info"))["klippy_state"] == "ready"
        await client.wait_notification("notify_proc_stat_update", timeout=5, since=since)
    finally:
        await client.close()
    # access_token: the same key, as Authorization: Bearer takes it
    client = await RpcClient.connect(d.url)
    try:
        await client.call("server.connection.identify", {**MAINSAIL, "access_token": KEY})
        assert (await client.call("printer.info"))["state"] == "ready"
    finally:
        await client.close()


@pytest.mark.parametrize("method,path", [("GET", "/printer/objects/query?webhooks"),
                                         ("POST", "/printer/gcode/script?script=M115")])
def test_foreign_origin_is_refused(make_daemon, method, path):
    d = make_daemon()
    resp = requests.request(method, d.url + path, headers={"Origin": "http://evil.example"},
                            timeout=30)
    assert resp.status_code == 403


def test_a_file_is_printed_with_print_start(make_daemon):
    """Mainsail's "Start Job": a file of the gcodes root (here a job waiting for review) is
    printed, and a second start while it prints is refused."""
    d = make_daemon(**{"queue.autostart": False})
    d.wait_connected()
    job = d.post("/api/jobs", files={"gcode": ("started.gcode", gcode_bytes(200))}).json()
    d.wait_state(job["id"], "ready")
    asyncio.run(_print_start(d, job["id"]))


async def _print_start(d, job_id: str) -> None:
    client = await RpcClient.connect(d.url)
    try:
        files = await client.call("server.files.list")
        path = next(f["path"] for f in files if "started" in f["path"])
        # what Mainsail asks of each file, in one batch
        meta = await client.batch([("server.files.metadata", {"filename": path}),
                                   ("server.files.metadata", {"filename": "no/such.gcode"})])
        assert meta[0]["result"]["filename"] == path
        assert meta[0]["result"]["size"] == next(f["size"] for f in files if f["path"] == path)
        assert meta[0]["result"]["print_start_time"] is None   # not printed yet
        assert meta[1]["error"]["code"] == -32601              # Moonraker's 404
        missing = await client.request("printer.print.start", {"filename": "no/such.gcode"})
        assert missing["error"]["code"] == 400 and "no/such.gcode" in missing["error"]["message"]
        await client.call("printer.objects.subscribe", {"objects": {"print_stats": ["state"]}})
        since = time.monotonic()
        assert await client.call("printer.print.start", {"filename": path}) == "ok"
        busy = await client.request("printer.print.start", {"filename": path})
        assert busy["error"]["code"] == 400 and "busy" in busy["error"]["message"]
        await client.wait_notification(
            "notify_status_update",
            lambda p: p[0].get("print_stats", {}).get("state") == "complete", 120, since)
        assert d.get(f"/api/jobs/{job_id}").json()["state"] == "done"
        again = await client.call("server.files.metadata", {"filename": path})
        assert again["job_id"] == job_id and again["print_start_time"] > 0
    finally:
        await client.close()


def test_the_socket_is_told_of_a_shutdown_and_of_ready(make_daemon):
    """An emergency stop is Klipper's shutdown (notify_klippy_shutdown, webhooks and
    server.info say so); the printer connected again is ready (notify_klippy_ready)."""
    d = make_daemon()
    d.wait_connected()
    asyncio.run(_shutdown_and_ready(d))


async def _shutdown_and_ready(d) -> None:
    client = await RpcClient.connect(d.url)
    try:
        await client.call("printer.objects.subscribe", {"objects": {"webhooks": None}})
        since = time.monotonic()
        assert await client.call("printer.emergency_stop") == "ok"
        await client.wait_notification("notify_klippy_shutdown", timeout=30, since=since)
        await client.wait_notification(
            "notify_status_update",
            lambda p: p[0].get("webhooks", {}).get("state") == "shutdown", 30, since)
        assert (await client.call("server.info"))["klippy_state"] == "shutdown"
        # the way back as Mainsail's user can take it: its Firmware Restart, not a c5xd route
        message = (await client.call("printer.info"))["state_message"]
        assert "FIRMWARE_RESTART" in message and "/api/" not in message, message
        since = time.monotonic()
        assert d.post("/api/printer/connect").status_code == 200
        await client.wait_notification("notify_klippy_ready", timeout=30, since=since)
        assert (await client.call("printer.info"))["state"] == "ready"
    finally:
        await client.close()


def test_a_slow_script_holds_no_other_request(make_daemon):
    """Heating with M109 takes a while; Mainsail meanwhile asks for objects and expects them
    (Moonraker answers each message on its own)."""
    d = make_daemon(**{"simulator.speed": 1.0})
    d.wait_connected()
    asyncio.run(_slow_script(d))


async def _slow_script(d) -> None:
    client = await RpcClient.connect(d.url)
    try:
        heating = asyncio.ensure_future(
            client.request("printer.gcode.script", {"script": "M109 S120"}, timeout=120))
        started = time.monotonic()
        info = await client.call("server.info", timeout=10)
        assert info["klippy_state"] == "ready" and not heating.done()
        assert time.monotonic() - started < 5
        heating.cancel()
    finally:
        await client.close()
