"""Klipper's ``motion_report``, which Mainsail's status panel reads for its "Speed" (NaN without
it) and Fluidd for its live position, velocity and steppers: at rest against c5xd on its
simulator and the real Moonraker, and on c5xd while a file prints moves at a known feed."""
from __future__ import annotations

import asyncio
import time

from .files_helpers import aupload, sliced_gcode
from .rpc_client import MAINSAIL, RpcClient

FEED = 50.0   # mm/s: sliced_gcode's XY moves (F3000)
# c5xd's simulator runs this many times faster than real time, and so does its head (its
# figures are in the machine's time): long enough a print for several pushes (24 moves of up
# to 55 mm: ~4 s). At speed 1 the simulator stopped answering for 10 s 16 moves into this file
# ("no answer from the printer", the print failed): not this test's subject.
SIM_SPEED = 4.0


def test_motion_report_at_rest(api_url):
    asyncio.run(_at_rest(api_url))


def test_motion_report_while_printing(make_daemon):
    """c5xd only: the real stack's klippy writes its MCU commands to a file (no MCU), so
    nothing ties its print time to the clock and its live_velocity stays 0 through a whole
    print (seen: not one push of it in 18 s of printing this file)."""
    d = make_daemon(**{"simulator.speed": SIM_SPEED})
    d.wait_connected()
    asyncio.run(_while_printing(d.url, SIM_SPEED))


async def _at_rest(url: str) -> None:
    client = await RpcClient.connect(url)
    try:
        await client.call("server.connection.identify", MAINSAIL)
        assert "motion_report" in (await client.call("printer.objects.list"))["objects"]
        status = (await client.call("printer.objects.query", {"objects": {
            "motion_report": None, "toolhead": ["position"]}}))["status"]
        report = status["motion_report"]
        # where toolhead says, rotary axes and all, and nothing moving
        assert report["live_position"] == status["toolhead"]["position"]
        assert report["live_velocity"] == 0.0 and report["live_extruder_velocity"] == 0.0
        # Fluidd's steppers list (src/store/printer/getters.ts getSteppers)
        assert {"stepper_x", "stepper_y", "stepper_z", "extruder"} <= set(report["steppers"])
        assert "toolhead" in report["trapq"]
    finally:
        await client.close()


async def _while_printing(url: str, time_scale: float) -> None:
    client = await RpcClient.connect(url)
    try:
        await client.call("server.connection.identify", MAINSAIL)
        await client.call("printer.objects.subscribe", {"objects": {
            "motion_report": None, "print_stats": ["state"]}})
        since = time.monotonic()
        answer = await aupload(url, "speed.gcode", sliced_gcode(moves=24), print="true")
        assert answer.status_code == 201, answer.text
        await client.wait_notification(
            "notify_status_update",
            lambda p: p[0].get("print_stats", {}).get("state") == "printing", 60, since)
        await client.wait_notification(
            "notify_status_update",
            lambda p: p[0].get("print_stats", {}).get("state") == "complete", 120, since)
        speeds = [p[0]["motion_report"]["live_velocity"]
                  for at, name, p in client.notifications
                  if name == "notify_status_update" and at >= since
                  and "live_velocity" in p[0].get("motion_report", {})]
        # mid-print the head moves at about the file's feed (the planner's speed of the move
        # under way: its mean, so a little under F), never faster
        feed = FEED * time_scale
        assert any(feed * 0.5 < v <= feed + 1e-6 for v in speeds), speeds
        assert max(speeds) <= feed + 1e-6, speeds
        # at the end: still (the last push, or the query after it)
        after = (await client.call_until(
            "printer.objects.query", {"objects": {"motion_report": None}},
            lambda r: r["status"]["motion_report"]["live_velocity"] == 0.0,
            "the head still after the print", 10))["status"]["motion_report"]
        assert after["live_extruder_velocity"] == 0.0
    finally:
        await client.close()


def test_motion_report_is_still_while_paused(make_daemon):
    d = make_daemon(**{"simulator.speed": SIM_SPEED})
    d.wait_connected()
    asyncio.run(_paused(d.url))


async def _paused(url: str) -> None:
    client = await RpcClient.connect(url)
    try:
        await client.call("server.connection.identify", MAINSAIL)
        await client.call("printer.objects.subscribe", {"objects": {
            "motion_report": ["live_velocity"], "print_stats": ["state"]}})
        since = time.monotonic()
        answer = await aupload(url, "paused.gcode", sliced_gcode(moves=400), print="true")
        assert answer.status_code == 201, answer.text
        await client.wait_notification(
            "notify_status_update",
            lambda p: p[0].get("motion_report", {}).get("live_velocity", 0) > 0, 60, since)
        assert await client.call("printer.print.pause") == "ok"
        paused = await client.call_until(
            "printer.objects.query", {"objects": {"motion_report": ["live_velocity"],
                                                  "print_stats": ["state"]}},
            lambda r: r["status"]["print_stats"]["state"] == "paused", "paused", 60)
        assert paused["status"]["motion_report"]["live_velocity"] == 0.0
        assert await client.call("printer.print.cancel") == "ok"
    finally:
        await client.close()
