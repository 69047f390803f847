"""``print_stats.info`` (the layer of how many: Mainsail's and Fluidd's "Layer 2 of 3") from a
file's ``SET_PRINT_STATS_INFO`` lines against the real Klipper (what c5xd follows), from a
slicer's layer comments and c5xd's conformal G-code on c5xd; and ``gcode_move``'s factors as ``M220`` /
``M221`` set them, against both."""
from __future__ import annotations

import asyncio
import time

import pytest

from tests.daemon.conftest import FAST_SETTINGS, conformal_files
from .files_helpers import aupload
from .rpc_client import MAINSAIL, RpcClient

LAYERS = 3
# moves a layer: more than a firmware's queue holds (16), since the layer shown is the last
# acknowledged command's, up to that queue ahead of the head (docs/moonraker-api.md)
MOVES = 40


def layered_gcode(marks) -> bytes:
    """Travel moves over the platter in LAYERS groups, ``marks(k)`` the lines before group k
    (1-based), ``marks(0)`` the header's."""
    lines = ["G21", "G90", *marks(0), "G28", "G1 Z53 F600"]
    for k in range(1, LAYERS + 1):
        lines += marks(k)
        lines += [f"G1 X{10 + (i * 13) % 40:.1f} Y{10 + (i * 7) % 40:.1f} F3000"
                  for i in range(MOVES)]
    return ("\n".join(lines + ["M400"]) + "\n").encode()


def klipper_marks(k: int) -> list[str]:
    # what OrcaSlicer's Klipper profile writes (its layer-change G-code)
    return [f"SET_PRINT_STATS_INFO TOTAL_LAYER={LAYERS}"] if k == 0 else \
        [f"SET_PRINT_STATS_INFO CURRENT_LAYER={k}"]


def cura_marks(k: int) -> list[str]:
    return [f";LAYER_COUNT:{LAYERS}"] if k == 0 else [f";LAYER:{k - 1}"]


def prusa_marks(k: int) -> list[str]:
    return [f"; total layers count = {LAYERS}"] if k == 0 else [";LAYER_CHANGE", f";Z:{k * 0.2:.1f}"]


async def _layers_seen(url: str, name: str, data: bytes, planned: bool = True
                       ) -> tuple[list[dict], dict]:
    """Upload ``data`` as ``name``, its metadata read (``planned``: until c5xd's planner has
    been over it, as Mainsail's file list reads it before its user starts it), then printed:
    every
    print_stats.info pushed while it printed, and the one after it completed."""
    client = await RpcClient.connect(url)
    try:
        await client.call("server.connection.identify", MAINSAIL)
        await client.call("printer.objects.subscribe", {"objects": {"print_stats": None}})
        answer = await aupload(url, name, data)
        assert answer.status_code == 201, answer.text
        await client.call_until("server.files.metadata", {"filename": name},
                                lambda m: not planned or m.get("estimated_time") is not None,
                                f"{name}'s estimate", 60, 0.25)
        since = time.monotonic()
        assert await client.call("printer.print.start", {"filename": name}) == "ok"
        await client.wait_notification(
            "notify_status_update",
            lambda p: p[0].get("print_stats", {}).get("state") == "complete", 120, since)
        pushed = _pushed_info(client, since)
        after = (await client.call("printer.objects.query",
                                   {"objects": {"print_stats": ["info"]}}))["status"]
        return pushed, after["print_stats"]["info"]
    finally:
        await client.close()


def _pushed_info(client: RpcClient, since: float) -> list[dict]:
    """Every print_stats.info pushed to ``client`` since ``since``."""
    return [p[0]["print_stats"]["info"] for at, method, p in client.notifications
            if method == "notify_status_update" and at >= since
            and "info" in p[0].get("print_stats", {})]


def _climbs(pushed: list[dict]) -> list[int]:
    """The current layers pushed, checked to climb and to be of LAYERS."""
    current = [i["current_layer"] for i in pushed if i["current_layer"] is not None]
    assert current == sorted(current) and set(current) <= set(range(1, LAYERS + 1)), pushed
    assert all(i["total_layer"] in (None, LAYERS) for i in pushed), pushed
    return current


@pytest.mark.firmware
def test_layers_from_set_print_stats_info(moonraker_url):
    """What c5xd follows (c5xd/printer/layers.py), as Klipper does it. Not against c5xd: on
    its Marlin and RepRapFirmware machines the upload check takes G, M and T lines only (a
    400 naming the line); on a Klipper-flavour machine the line goes to Klipper and c5xd reads
    it the same way."""
    pushed, after = asyncio.run(_layers_seen(moonraker_url, "klipper_layers.gcode",
                                             layered_gcode(klipper_marks), planned=False))
    _climbs(pushed)
    # after the print, where it ended, as Klipper keeps it
    assert after == {"total_layer": LAYERS, "current_layer": LAYERS}


@pytest.fixture
def slow_c5xd_url(make_daemon):
    # slow enough that each layer is pushed: ~4 s a layer at speed 5
    d = make_daemon(**{"simulator.speed": 5.0, "queue.autostart": False})
    d.wait_connected()
    return d.url


@pytest.mark.parametrize("slicer, marks", [("cura", cura_marks), ("prusaslicer", prusa_marks)])
def test_every_layer_is_shown_as_it_prints(slow_c5xd_url, slicer, marks):
    """c5xd: from the slicers' comments (Klipper reads no comments: there Moonraker's
    metadata has the layer count, not print_stats)."""
    pushed, after = asyncio.run(_layers_seen(slow_c5xd_url, f"{slicer}.gcode",
                                             layered_gcode(marks)))
    assert _climbs(pushed) and set(_climbs(pushed)) == set(range(1, LAYERS + 1)), pushed
    assert {"total_layer": LAYERS, "current_layer": 1} in pushed, pushed
    assert after == {"total_layer": LAYERS, "current_layer": LAYERS}


def test_a_conformal_jobs_layers(make_daemon):
    """c5xd's own conformal G-code of two layers: its layers as its slicer counted them
    (``; layer k of N`` comments; a single-layer job writes none, and shows none)."""
    d = make_daemon(**{"simulator.speed": 50.0})
    d.wait_connected()
    asyncio.run(_conformal(d))


async def _conformal(d) -> None:
    client = await RpcClient.connect(d.url)
    try:
        await client.call("server.connection.identify", MAINSAIL)
        await client.call("printer.objects.subscribe", {"objects": {"print_stats": None}})
        since = time.monotonic()
        job = d.post("/api/jobs", files=conformal_files(
            settings={**FAST_SETTINGS, "layers": 2})).json()
        await client.wait_notification(
            "notify_status_update",
            lambda p: p[0].get("print_stats", {}).get("state") == "complete", 300, since)
        gcode = d.get(f"/api/jobs/{job['id']}/files/gcode").text
        counted = sorted({line.split()[2] for line in gcode.splitlines()
                          if line.startswith("; layer ") and " of " in line})
        total = int(next(line.split()[4].rstrip(":") for line in gcode.splitlines()
                         if line.startswith("; layer ")))
        pushed = _pushed_info(client, since)
        assert total >= 2 and len(counted) == total
        assert {i["total_layer"] for i in pushed} <= {None, total}, pushed
        after = (await client.call("printer.objects.query",
                                   {"objects": {"print_stats": ["info"]}}))["status"]
        assert after["print_stats"]["info"] == {"total_layer": total, "current_layer": total}
    finally:
        await client.close()


def test_speed_and_flow_factors_as_sent(api_url):
    asyncio.run(_factors(api_url))


async def _factors(url: str) -> None:
    client = await RpcClient.connect(url)
    try:
        await client.call("server.connection.identify", MAINSAIL)
        for script, factors in (("M220 S150\nM221 S90", (1.5, 0.9)),
                                ("M220 S100\nM221 S100", (1.0, 1.0))):
            assert await client.call("printer.gcode.script", {"script": script}) == "ok"
            move = (await client.call("printer.objects.query", {"objects": {
                "gcode_move": ["speed_factor", "extrude_factor"]}}))["status"]["gcode_move"]
            assert (move["speed_factor"], move["extrude_factor"]) == factors, move
    finally:
        await client.close()
