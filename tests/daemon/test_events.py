"""Live events: a client subscribed over SSE or websocket sees job and queue changes as they happen."""
from __future__ import annotations

import asyncio
import json
import threading
import time

import aiohttp
import pytest
import requests

from tests.waiting import await_until

from .conftest import gcode_bytes, wait_until


def sse_events(resp):
    event = {}
    for raw in resp.iter_lines(decode_unicode=True):
        if raw.startswith("event:"):
            event["event"] = raw[6:].strip()
        elif raw.startswith("data:"):
            event["data"] = json.loads(raw[5:])
        elif raw == "" and event:
            yield event
            event = {}


def test_sse_sees_the_new_job(daemon):
    daemon.post("/api/queue/pause")
    with requests.get(daemon.url + "/api/events?events=job_changed,queue_changed",
                      stream=True, timeout=10) as resp:
        assert resp.headers["Content-Type"].startswith("text/event-stream")
        job = daemon.post("/api/jobs", files={"gcode": ("a.gcode", gcode_bytes())}).json()
        seen = []
        for ev in sse_events(resp):
            seen.append(ev["event"])
            if ev["event"] == "queue_changed" and job["id"] in [j["id"] for j in ev["data"]["data"]["jobs"]]:
                break
        assert "job_changed" in seen


def test_queue_event_when_a_print_ends(daemon):
    daemon.wait_connected()
    currents: list = []
    resp = requests.get(daemon.url + "/api/events?events=queue_changed", stream=True, timeout=60)

    def read():  # in a thread, so the test's own deadline holds however quiet the stream is
        try:
            for ev in sse_events(resp):
                currents.append(ev["data"]["data"]["current_job"])
        except (requests.RequestException, AttributeError, ValueError):
            pass

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    job = daemon.post("/api/jobs", files={"gcode": ("a.gcode", gcode_bytes())}).json()
    daemon.wait_state(job["id"], "done")
    wait_until(lambda: list(currents), "a queue_changed event saying the printer is free again",
               10, until=lambda c: job["id"] in c and c[-1] is None
               and c.index(job["id"]) < len(c) - 1)
    resp.close()
    assert job["id"] in currents, currents
    assert currents[-1] is None, f"no queue_changed event said the printer was free again: {currents}"


def test_unknown_event_name(daemon):
    resp = daemon.get("/api/events?events=nonsense")
    assert resp.status_code == 400 and "nonsense" in resp.json()["error"]["message"]


def test_websocket_sees_removal(daemon):
    daemon.post("/api/queue/pause")
    job = daemon.post("/api/jobs", files={"gcode": ("a.gcode", gcode_bytes())}).json()

    before = len(daemon.server.events.subscribers)

    async def watch():
        async with aiohttp.ClientSession() as s:
            async with s.ws_connect(daemon.url + "/api/websocket?events=job_removed") as ws:
                # the handshake's answer goes out a moment before the daemon subscribes it
                await await_until(lambda: len(daemon.server.events.subscribers) > before,
                                  "the websocket subscribed", 10)
                await asyncio.to_thread(daemon.request, "DELETE", f"/api/jobs/{job['id']}")
                msg = await asyncio.wait_for(ws.receive_json(), 10)
                return msg
    msg = asyncio.run(watch())
    assert msg["event"] == "job_removed" and msg["data"] == {"id": job["id"]}
    assert daemon.get(f"/api/jobs/{job['id']}").status_code == 404


@pytest.mark.slow
def test_progress_and_console_events(make_daemon):
    from .conftest import FAST_SETTINGS, conformal_files
    # print_progress goes out once a second of a print: at the tests' simulator speed (200) the
    # job (9,306 lines, 66 s planned) is over when the link is done with its lines, 2.4 s at load
    # 4.7, under 1 s on a link some 2.5 times faster, and none would come. At 20 its moves alone
    # take 3.3 s, however fast the link
    daemon = make_daemon(**{"simulator.speed": 20.0})
    daemon.wait_connected()
    names = "slicing_progress,print_progress,console,printer_status"
    with requests.get(daemon.url + f"/api/events?events={names}", stream=True, timeout=60) as resp:
        daemon.post("/api/printer/gcode", json={"command": "M114"})
        job = daemon.post("/api/jobs", files=conformal_files(settings=FAST_SETTINGS)).json()
        seen: dict[str, list] = {}
        deadline = time.monotonic() + 240     # the slice included, on a loaded machine
        for ev in sse_events(resp):
            seen.setdefault(ev["event"], []).append(ev["data"]["data"])
            if "print_progress" in seen or time.monotonic() > deadline:
                break
    assert "print_progress" in seen, f"no print_progress event for job {job['id']}: {sorted(seen)}"
    assert any(c["direction"] == "send" and c["line"] == "M114" for c in seen["console"])
    fractions = [e["progress"] for e in seen["slicing_progress"] if e["id"] == job["id"]]
    assert fractions and fractions == sorted(fractions)
    assert seen["print_progress"][0]["id"] == job["id"] and seen["print_progress"][0]["line"] > 0
    assert any(s["state"] == "printing" for s in seen["printer_status"])
    daemon.post(f"/api/jobs/{job['id']}/cancel")


def test_a_print_s_last_progress_is_its_end(daemon):
    """A follower of print_progress sees where every print ended: a short print (under the
    daemon's second between reports) too, its last report the file's last line (100 %)."""
    daemon.wait_connected()
    with requests.get(daemon.url + "/api/events?events=print_progress,job_changed",
                      stream=True, timeout=60) as resp:
        job = daemon.post("/api/jobs", files={"gcode": ("short.gcode", gcode_bytes(40))}).json()
        progress, deadline = [], time.monotonic() + 60
        for ev in sse_events(resp):
            data = ev["data"]["data"]
            if ev["event"] == "print_progress" and data["id"] == job["id"]:
                progress.append(data)
            elif data.get("id") == job["id"] and data.get("state") == "done":
                break
            assert time.monotonic() < deadline, "the job did not finish"
    assert progress, "no print_progress for the print"
    assert progress[-1]["line"] == progress[-1]["total_lines"] > 40, progress[-1]
