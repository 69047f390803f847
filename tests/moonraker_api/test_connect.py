"""Mainsail's connect sequence over Moonraker's websocket (identify, server.info, printer.info,
objects.list, subscribe, files list), the answers' shapes, a status update when a heater target
changes, and the JSON-RPC errors, against c5xd and against the real Moonraker: the same test
passing on both keeps it honest about what Moonraker says."""
from __future__ import annotations

import asyncio
import time

import requests

from .rpc_client import MAINSAIL, RpcClient

# What Mainsail subscribes to first (and Fluidd too): the objects c5xd must have
OBJECTS = ("webhooks", "print_stats", "virtual_sdcard", "toolhead", "extruder", "heater_bed")


def _number_list(value, at_least: int) -> bool:
    return (isinstance(value, list) and len(value) >= at_least
            and all(isinstance(v, (int, float)) for v in value))


def test_mainsail_connect_sequence(api_url):
    asyncio.run(_connect_sequence(api_url))


async def _connect_sequence(url: str) -> None:
    client = await RpcClient.connect(url)
    try:
        ident = await client.call("server.connection.identify", MAINSAIL)
        assert isinstance(ident["connection_id"], int)
        again = await client.request("server.connection.identify", MAINSAIL)
        assert again["error"]["code"] == 400   # once only

        info = await client.call("server.info")
        assert info["klippy_connected"] is True and info["klippy_state"] == "ready"
        assert info["api_version"][0] == 1 and isinstance(info["moonraker_version"], str)
        assert "gcodes" in info["registered_directories"] and info["websocket_count"] >= 1

        printer = await client.call("printer.info")
        assert printer["state"] == "ready" and isinstance(printer["state_message"], str)
        assert isinstance(printer["software_version"], str)

        config = await client.call("server.config")
        assert isinstance(config["config"]["server"], dict)

        objects = (await client.call("printer.objects.list"))["objects"]
        assert set(OBJECTS) <= set(objects), set(OBJECTS) - set(objects)

        sub = await client.call("printer.objects.subscribe",
                                {"objects": {name: None for name in OBJECTS}})
        status = sub["status"]
        assert isinstance(sub["eventtime"], float)
        assert status["webhooks"]["state"] == "ready"
        assert status["print_stats"]["state"] == "standby"
        assert isinstance(status["print_stats"]["filename"], str)
        assert _number_list(status["toolhead"]["position"], 4)
        assert _number_list(status["toolhead"]["axis_maximum"], 4)
        assert isinstance(status["toolhead"]["homed_axes"], str)
        for heater in ("extruder", "heater_bed"):
            assert isinstance(status[heater]["temperature"], float), status[heater]
            assert isinstance(status[heater]["target"], float)
        assert status["virtual_sdcard"]["progress"] == 0.0
        assert status["virtual_sdcard"]["is_active"] is False

        files = await client.call("server.files.list", {"root": "gcodes"})
        assert isinstance(files, list)
        assert all({"path", "modified", "size", "permissions"} <= f.keys() for f in files)

        # a fields list gives those fields only; an unknown object is empty and an unknown
        # field null, no error (what Klipper answers; Moonraker's docs say "omitted")
        query = await client.call("printer.objects.query",
                                  {"objects": {"extruder": ["target", "no_such_field"],
                                               "no_such_object": None}})
        assert query["status"] == {"extruder": {"target": status["extruder"]["target"],
                                                "no_such_field": None},
                                   "no_such_object": {}}

        # the keepalive Mainsail counts on (it drops a socket silent for 10 s)
        await client.wait_notification("notify_proc_stat_update", timeout=5)

        # a heater target set on the console: pushed, and only what changed of heater_bed
        since = time.monotonic()
        assert await client.call("printer.gcode.script", {"script": "M140 S47"}) == "ok"
        pushed = await client.wait_notification(
            "notify_status_update", lambda p: p[0].get("heater_bed", {}).get("target") == 47.0,
            timeout=15, since=since)
        assert isinstance(pushed[1], float)   # eventtime
        assert "heater_bed" in pushed[0] and "print_stats" not in pushed[0]
        assert await client.call("printer.gcode.script", {"script": "M140 S0"}) == "ok"
    finally:
        await client.close()


def test_json_rpc_errors_and_batches(api_url):
    asyncio.run(_errors(api_url))


async def _errors(url: str) -> None:
    client = await RpcClient.connect(url)
    try:
        missing = await client.request("no.such.method")
        assert missing["error"]["code"] == -32601 and "id" in missing

        not_object = await client.request("printer.objects.query", ["webhooks"])
        assert not_object["error"]["code"] == -32602

        parse = await client.raw("{not json")
        assert parse["error"]["code"] == -32700 and parse["id"] is None

        # a batch: one answer per request, by id, in order, an error among them
        answers = await client.batch([("server.info", None), ("no.such.method", None),
                                      ("printer.objects.list", None)])
        assert len(answers) == 3
        assert answers[0]["result"]["klippy_state"] == "ready"
        assert answers[1]["error"]["code"] == -32601
        assert "webhooks" in answers[2]["result"]["objects"]
        assert [a["id"] for a in answers] == sorted(a["id"] for a in answers)

        bad_root = await client.request("server.files.list", {"root": "no_such_root"})
        assert bad_root["error"]["code"] == 400
    finally:
        await client.close()


def test_http_twins(api_url):
    """The same methods over HTTP: ``{"result": ...}``, and errors as ``{"error": {code,
    message}}`` with that HTTP status."""
    info = requests.get(f"{api_url}/server/info", timeout=30)
    assert info.status_code == 200 and info.json()["result"]["klippy_state"] == "ready"
    query = requests.get(f"{api_url}/printer/objects/query?webhooks&extruder=target,temperature",
                         timeout=30).json()["result"]
    assert query["status"]["webhooks"]["state"] == "ready"
    assert set(query["status"]["extruder"]) == {"target", "temperature"}
    posted = requests.post(f"{api_url}/printer/objects/query",
                           json={"objects": {"toolhead": ["position"]}}, timeout=30)
    assert len(posted.json()["result"]["status"]["toolhead"]["position"]) >= 4
    listed = requests.get(f"{api_url}/printer/objects/list", timeout=30).json()["result"]
    assert set(OBJECTS) <= set(listed["objects"])
    files = requests.get(f"{api_url}/server/files/list?root=gcodes", timeout=30)
    assert files.status_code == 200 and isinstance(files.json()["result"], list)
    bad = requests.get(f"{api_url}/server/files/list?root=no_such_root", timeout=30)
    assert bad.status_code == 400
    assert bad.json()["error"]["code"] == 400 and "no_such_root" in bad.json()["error"]["message"]
    script = requests.post(f"{api_url}/printer/gcode/script", json={"script": "M115"}, timeout=60)
    assert script.status_code == 200 and script.json()["result"] == "ok"


def test_what_mainsail_reads_at_start(api_url):
    """The rest of what Mainsail asks before it shows its dashboard: the host, the database
    (its settings), the gcodes folder, the webcams, the temperature and console stores."""
    asyncio.run(_start_reads(api_url))


async def _start_reads(url: str) -> None:
    client = await RpcClient.connect(url)
    try:
        system = (await client.call("machine.system_info"))["system_info"]
        assert isinstance(system["cpu_info"]["cpu_count"], int)
        assert isinstance(system["python"]["version_string"], str)
        stats = await client.call("machine.proc_stats")
        assert isinstance(stats["moonraker_stats"], list) and stats["websocket_connections"] >= 1

        # the database: a key set, read whole and by path, deleted; missing ones refused
        ns = "c5xd_test"
        posted = await client.call("server.database.post_item",
                                   {"namespace": ns, "key": "general.name", "value": "five"})
        assert posted["value"] == "five"
        assert ns in (await client.call("server.database.list"))["namespaces"]
        whole = await client.call("server.database.get_item", {"namespace": ns})
        assert whole["value"] == {"general": {"name": "five"}}
        one = await client.call("server.database.get_item",
                                {"namespace": ns, "key": "general.name"})
        assert one["value"] == "five"
        missing = await client.request("server.database.get_item",
                                       {"namespace": ns, "key": "general.nothing"})
        assert missing["error"]["code"] == -32601   # Moonraker's 404, over JSON-RPC
        deleted = await client.call("server.database.delete_item",
                                    {"namespace": ns, "key": "general.name"})
        assert deleted["value"] == "five"

        folder = await client.call("server.files.get_directory", {"path": "gcodes"})
        assert isinstance(folder["dirs"], list) and isinstance(folder["files"], list)
        assert folder["disk_usage"]["total"] > 0 and folder["root_info"]["name"] == "gcodes"

        assert isinstance((await client.call("server.webcams.list"))["webcams"], list)

        # (Moonraker fills its store in once klippy is ready, after it answers)
        temps = await client.call_until(
            "server.temperature_store", {"include_monitors": True},
            lambda t: {"extruder", "heater_bed"} <= set(t), "the heaters in the store")
        for heater in ("extruder", "heater_bed"):
            assert {"temperatures", "targets"} <= set(temps[heater])
            assert all(isinstance(t, float) for t in temps[heater]["temperatures"])

        # a console command and its answer, in the store and pushed as they come
        since = time.monotonic()
        assert await client.call("printer.gcode.script", {"script": "M115"}) == "ok"
        await client.wait_notification("notify_gcode_response",
                                       lambda p: "FIRMWARE_NAME" in p[0], 15, since)
        store = (await client.call("server.gcode_store", {"count": 50}))["gcode_store"]
        assert any(e["message"] == "M115" and e["type"] == "command" for e in store)
        assert any("FIRMWARE_NAME" in e["message"] and e["type"] == "response" for e in store)
    finally:
        await client.close()
