"""No NaN or Infinity in the pushed streams (issue 27, item 3): a non-finite number in an
event reaches every client as null, in JSON its ``JSON.parse`` takes, on the SSE stream, the
c5xd websocket and OctoPrint's push socket alike (``json.dumps`` writes them bare, which ended
a browser's stream for good)."""
from __future__ import annotations

import asyncio
import json

import aiohttp
import requests


def _strict(text: str):
    def refuse(word):
        raise AssertionError(f"{word} in a pushed message: {text[:200]}")
    return json.loads(text, parse_constant=refuse)


def _publish_nan(d) -> None:
    d.loop.call_soon_threadsafe(d.server.events.publish, "printer_status",
                                {"state": "idle", "temperatures": {"T0": {"actual": float("nan"),
                                                                          "target": float("inf")}}})


def test_sse_nulls_non_finite_numbers(daemon):
    with requests.get(daemon.url + "/api/events?events=printer_status", stream=True,
                      timeout=10) as resp:
        assert resp.status_code == 200
        _publish_nan(daemon)
        for line in resp.iter_lines(decode_unicode=True):
            if line.startswith("data:"):
                event = _strict(line[5:])
                if event["data"].get("temperatures", {}).get("T0", {}).get("actual", 0) is None:
                    assert event["data"]["temperatures"]["T0"]["target"] is None
                    break


def test_websockets_null_non_finite_numbers(daemon):
    async def run():
        async with aiohttp.ClientSession() as session:
            async with session.ws_connect(daemon.url + "/api/websocket") as ws:
                for _ in range(40):     # published again until the subscription has one
                    _publish_nan(daemon)
                    try:
                        msg = await asyncio.wait_for(ws.receive(), 0.5)
                    except asyncio.TimeoutError:
                        continue
                    event = _strict(msg.data)
                    # the daemon's own statuses come too (before the printer connects, with
                    # no heaters in them): only the one published here has T0 nulled
                    if event.get("event") == "printer_status" and (event["data"].get(
                            "temperatures") or {}).get("T0", {}).get("actual", 0) is None:
                        assert event["data"]["temperatures"]["T0"]["target"] is None
                        return
                raise AssertionError("no printer_status with the nulled number came")
    asyncio.run(run())
