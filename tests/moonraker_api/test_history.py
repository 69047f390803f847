"""Moonraker's print history as Mainsail's history panel uses it: a print of an uploaded file
listed with Moonraker's fields, one entry read, the totals, an entry deleted (the file stays)
and the totals reset; against c5xd on its simulator and against the real Moonraker. c5xd's
own: ``notify_history_changed`` as a print starts and as it ends, the entry is the job, a
deleted entry leaves the job, a cancelled print is ``cancelled``."""
from __future__ import annotations

import asyncio
import time

import requests

from tests.daemon.conftest import gcode_bytes
from tests.waiting import wait_until
from .files_helpers import aupload, long_gcode
from .rpc_client import MAINSAIL, RpcClient

FIELDS = {"job_id", "filename", "status", "start_time", "end_time", "print_duration",
          "total_duration", "filament_used", "metadata", "exists"}


def test_a_print_is_in_the_history_and_its_totals(api_url):
    asyncio.run(_history(api_url))


async def _history(url: str) -> None:
    client = await RpcClient.connect(url)
    try:
        await client.call("server.connection.identify", MAINSAIL)
        info = await client.call("server.info")
        assert "history" in info["components"]          # Mainsail's history panel needs it
        await client.call("printer.objects.subscribe", {"objects": {"print_stats": ["state"]}})
        # Klipper here runs a print in seconds, and Moonraker's history misses one at times
        # (it hears of its start too late: the first after Moonraker starts, often): printed
        # again, under another name, until the history has one (c5xd's has the first); the
        # notifications are c5xd's test below
        for attempt in range(1, 4):
            name = f"hist{attempt}.gcode"
            resp = await aupload(url, name, long_gcode())
            assert resp.status_code == 201, resp.text
            since = time.monotonic()
            # Mainsail's "Start Job" on an uploaded file
            assert await client.call("printer.print.start", {"filename": name}) == "ok"
            await client.wait_notification(
                "notify_status_update",
                lambda p: p[0].get("print_stats", {}).get("state") == "complete", 120, since)
            try:
                listed = await client.call_until(
                    "server.history.list", {"limit": 10},
                    lambda r: any(j["filename"] == name and j["status"] == "completed"
                                  for j in r["jobs"]), "the print's history entry", 10)
                break
            except AssertionError:
                if attempt == 3:
                    raise
        entry = next(j for j in listed["jobs"] if j["filename"] == name)
        listed = await client.call("server.history.list", {"limit": 10})
        assert listed["count"] == len(listed["jobs"]) >= 1
        newest = listed["jobs"][0]
        assert FIELDS <= newest.keys(), FIELDS - newest.keys()
        assert newest["job_id"] == entry["job_id"] and newest["filename"] == name
        assert newest["status"] == "completed" and newest["exists"] is True
        assert newest["user"] == "_TRUSTED_USER_"       # a loopback client, no key
        assert newest["end_time"] >= newest["start_time"] > 0
        assert newest["total_duration"] >= newest["print_duration"] >= 0
        assert isinstance(newest["filament_used"], float)
        assert newest["metadata"]["size"] == len(long_gcode())
        since_later = await client.call("server.history.list",
                                        {"since": newest["start_time"] + 1})
        assert entry["job_id"] not in [j["job_id"] for j in since_later["jobs"]]

        one = await client.call("server.history.get_job", {"uid": entry["job_id"]})
        assert one["job"]["job_id"] == entry["job_id"] and one["job"]["status"] == "completed"
        unknown = await client.request("server.history.get_job", {"uid": "ABCDEF"})
        assert unknown["error"]["code"] == -32601          # Moonraker's 404
        bad_order = await client.request("server.history.list", {"order": "sideways"})
        assert bad_order["error"]["code"] == 400

        totals = (await client.call("server.history.totals"))["job_totals"]
        assert totals["total_jobs"] >= 1 and totals["longest_job"] >= newest["total_duration"] - 0.01
        assert totals["total_time"] >= newest["total_duration"] - 0.01

        deleted = await client.call("server.history.delete_job", {"uid": entry["job_id"]})
        assert deleted["deleted_jobs"] == [entry["job_id"]]
        gone = await client.request("server.history.get_job", {"uid": entry["job_id"]})
        assert gone["error"]["code"] == -32601
        after = await client.call("server.history.list")
        assert entry["job_id"] not in [j["job_id"] for j in after["jobs"]]
        # the file stays (a history entry is not the file)
        assert name in {f["path"] for f in await client.call("server.files.list")}

        reset = await client.call("server.history.reset_totals")
        assert reset["last_totals"]["total_jobs"] == totals["total_jobs"]
        assert (await client.call("server.history.totals"))["job_totals"]["total_jobs"] == 0
    finally:
        await client.close()


def test_a_cancelled_print_and_a_deleted_entry_in_c5xd(make_daemon):
    d = make_daemon(**{"simulator.speed": 5.0})
    d.wait_connected()
    asyncio.run(_cancelled(d))


async def _cancelled(d) -> None:
    client = await RpcClient.connect(d.url)
    try:
        since = time.monotonic()
        resp = await aupload(d.url, "long.gcode", gcode_bytes(2000), print="true")
        assert resp.json()["print_started"] is True
        added = await client.wait_notification(
            "notify_history_changed", lambda p: p[0]["action"] == "added", 60, since)
        uid = added[0]["job"]["job_id"]
        assert (await client.call("server.history.get_job", {"uid": uid}))["job"]["status"] \
            == "in_progress"
        busy = await client.request("server.history.reset_totals")
        assert busy["error"]["code"] == 400 and "in progress" in busy["error"]["message"]
        await client.call("printer.print.cancel")
        finished = await client.wait_notification(
            "notify_history_changed", lambda p: p[0]["action"] == "finished", 60, since)
        entry = finished[0]["job"]
        assert entry["status"] == "cancelled" and entry["end_time"] >= entry["start_time"]
        # the entry is c5xd's job
        job = (await asyncio.to_thread(d.get, f"/api/jobs/{uid}")).json()
        assert job["state"] == "cancelled" and job["started"] == entry["start_time"]
        # a part of the moves ran: a share of the file's filament
        meta = await client.call("server.files.metadata", {"filename": "long.gcode"})
        whole = meta.get("filament_total", 0.0)
        assert 0.0 <= entry["filament_used"] < whole or whole == 0.0
        await client.call("server.history.delete_job", {"uid": uid})
        assert (await asyncio.to_thread(d.get, f"/api/jobs/{uid}")).status_code == 200
        every = await client.call("server.history.delete_job", {"all": True})
        assert uid not in every["deleted_jobs"]
        assert (await client.call("server.history.list"))["count"] == 0
    finally:
        await client.close()


def test_the_history_names_who_started_a_print(make_daemon):
    key = "moon-history-key-1"
    d = make_daemon(**{"auth.api_keys": [key], "auth.trusted_networks": [],
                       "queue.autostart": False})
    headers = {"X-Api-Key": key}
    wait_until(lambda: requests.get(f"{d.url}/server/info", headers=headers, timeout=30)
               .json()["result"]["klippy_state"] == "ready", "the printer ready", 30)
    assert requests.post(f"{d.url}/server/files/upload", headers=headers, timeout=60,
                         files={"file": ("who.gcode", gcode_bytes())}).status_code == 201
    started = requests.post(f"{d.url}/printer/print/start", params={"filename": "who.gcode"},
                            headers=headers, timeout=60)
    assert started.status_code == 200, started.text

    def users() -> dict[str, str]:
        jobs = requests.get(f"{d.url}/server/history/list", headers=headers,
                            timeout=30).json()["result"]["jobs"]
        return {j["filename"]: j["user"] for j in jobs if j["status"] == "completed"}
    wait_until(lambda: "who.gcode" in users(), "the print done", 60)
    # started from c5xd's own API: not through Moonraker's, so no user, as Moonraker says of a
    # print Klipper started by itself
    own = d.post("/api/jobs", headers=headers, files={"gcode": ("own.gcode", gcode_bytes())})
    own.raise_for_status()
    d.post(f"/api/jobs/{own.json()['id']}/start", headers=headers).raise_for_status()
    wait_until(lambda: any(f.startswith("c5xd/own") for f in users()), "the own print done", 60)
    found = users()
    assert found["who.gcode"] == "_API_KEY_USER_"
    assert next(u for f, u in found.items() if f.startswith("c5xd/own")) == "No User"
