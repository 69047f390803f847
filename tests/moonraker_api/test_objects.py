"""The printer objects Mainsail and Fluidd read beside the first ones (``gcode``, ``configfile``,
``idle_timeout``, ``display_status``, ``pause_resume``, ``fan``, ``homed_axes``) and the Klipper
text commands they send as G-code, against c5xd on its simulator and, where the behaviour is
Klipper's, against the real Moonraker + klippy stack: the same checks on both."""
from __future__ import annotations

import asyncio
import time

import pytest

from tests.daemon.conftest import gcode_bytes, wait_status
from .rpc_client import MAINSAIL, RpcClient

# Mainsail's own sequences (its dist: ToolheadControls' doSendMove and the position inputs)
JOG = ("SAVE_GCODE_STATE NAME=_ui_movement\nG91\nG1 X10 F6000\n"
       "RESTORE_GCODE_STATE NAME=_ui_movement")
MOVE_TO = ("SAVE_GCODE_STATE NAME=_ui_movement\nG90\nG1 X25 Y30 F6000\n"
           "RESTORE_GCODE_STATE NAME=_ui_movement")


async def _status(client: RpcClient, **objects) -> dict:
    return (await client.call("printer.objects.query", {"objects": objects}))["status"]


async def _until(client: RpcClient, objects: dict, test, what: str, timeout: float = 20) -> dict:
    """The objects' status once ``test(status)`` holds."""
    return (await client.call_until("printer.objects.query", {"objects": objects},
                                    lambda r: test(r["status"]), what, timeout))["status"]


def test_the_objects_mainsail_reads(api_url):
    asyncio.run(_objects(api_url))


async def _objects(url: str) -> None:
    client = await RpcClient.connect(url)
    try:
        names = set((await client.call("printer.objects.list"))["objects"])
        wanted = {"gcode", "configfile", "idle_timeout", "display_status", "pause_resume"}
        assert wanted <= names, wanted - names
        status = await _status(client, **{n: None for n in wanted})
        settings = status["configfile"]["settings"]
        assert isinstance(settings["printer"]["max_velocity"], (int, float))
        assert settings["stepper_x"]["position_max"] > settings["stepper_x"]["position_min"]
        assert settings["extruder"]["max_temp"] > 0 and settings["heater_bed"]["max_temp"] > 0
        config = status["configfile"]["config"]
        assert {"virtual_sdcard", "pause_resume", "display_status"} <= set(config)
        assert all(isinstance(v, str) for v in config["extruder"].values())   # as written
        commands = status["gcode"]["commands"]
        for name in ("SET_HEATER_TEMPERATURE", "PAUSE", "RESUME", "CANCEL_PRINT", "G28"):
            assert name in commands, name
        assert commands["SET_HEATER_TEMPERATURE"]["help"]
        helps = await client.call("printer.gcode.help")
        assert helps["SET_HEATER_TEMPERATURE"] == commands["SET_HEATER_TEMPERATURE"]["help"]
        assert status["pause_resume"] == {"is_paused": False}
        assert status["display_status"]["progress"] == 0.0
        assert status["idle_timeout"]["state"] in ("Idle", "Ready")
        # what Mainsail's console tells its user to type: the list, as one console answer
        since = time.monotonic()
        assert await client.call("printer.gcode.script", {"script": "HELP"}) == "ok"
        listed = await client.wait_notification(
            "notify_gcode_response", lambda p: "Available extended commands" in p[0], 10, since)
        assert "SET_HEATER_TEMPERATURE" in listed[0]
    finally:
        await client.close()


def test_heaters_and_the_display_message_by_klipper_commands(api_url):
    asyncio.run(_heaters(api_url))


async def _heaters(url: str) -> None:
    client = await RpcClient.connect(url)
    try:
        await client.call("server.connection.identify", MAINSAIL)
        await client.call("printer.objects.subscribe", {"objects": {
            "extruder": ["target"], "heater_bed": ["target"], "display_status": ["message"]}})
        since = time.monotonic()
        assert await client.call("printer.gcode.script", {
            "script": "SET_HEATER_TEMPERATURE HEATER=extruder TARGET=60"}) == "ok"
        assert await client.call("printer.gcode.script", {
            "script": "SET_HEATER_TEMPERATURE HEATER=heater_bed TARGET=40"}) == "ok"
        for heater, target in (("extruder", 60.0), ("heater_bed", 40.0)):
            await client.wait_notification(
                "notify_status_update",
                lambda p: p[0].get(heater, {}).get("target") == target, 20, since)
        assert await client.call("printer.gcode.script", {"script": "M117 hello five axes"}) == "ok"
        await client.wait_notification(
            "notify_status_update",
            lambda p: p[0].get("display_status", {}).get("message") == "hello five axes", 20, since)
        # a heater the printer has not: an error, and Klipper's "!!" line on the console
        wrong = await client.request("printer.gcode.script", {
            "script": "SET_HEATER_TEMPERATURE HEATER=no_such_heater TARGET=50"})
        assert "error" in wrong and "no_such_heater" in wrong["error"]["message"]
        said = await client.wait_notification(
            "notify_gcode_response", lambda p: p[0].startswith("!!") and "no_such_heater" in p[0],
            10, since)
        assert said
        for script in ("SET_HEATER_TEMPERATURE HEATER=extruder TARGET=0",
                       "SET_HEATER_TEMPERATURE HEATER=heater_bed", "M117"):
            assert await client.call("printer.gcode.script", {"script": script}) == "ok"
        await _until(client, {"extruder": ["target"], "heater_bed": ["target"],
                              "display_status": ["message"]},
                     lambda s: s["extruder"]["target"] == 0.0 and s["heater_bed"]["target"] == 0.0
                     and s["display_status"]["message"] is None, "heaters off, message cleared")
    finally:
        await client.close()


def test_homing_jogs_and_babysteps(api_url):
    asyncio.run(_jogs(api_url))


async def _jogs(url: str) -> None:
    client = await RpcClient.connect(url)
    try:
        before = await _status(client, toolhead=["homed_axes"])
        assert before["toolhead"]["homed_axes"] == ""
        assert await client.call("printer.gcode.script", {"script": "G28"}, timeout=120) == "ok"
        homed = await _until(client, {"toolhead": ["homed_axes"]},
                             lambda s: s["toolhead"]["homed_axes"] == "xyz", "homed")
        assert homed
        # Mainsail's absolute move, in relative mode: the mode is restored after it
        assert await client.call("printer.gcode.script", {"script": "G91"}) == "ok"
        assert await client.call("printer.gcode.script", {"script": MOVE_TO}) == "ok"
        moved = await _until(client, {"toolhead": ["position"], "gcode_move": None},
                             lambda s: s["toolhead"]["position"][:2] == [25.0, 30.0],
                             "at X25 Y30")
        assert moved["gcode_move"]["absolute_coordinates"] is False
        assert await client.call("printer.gcode.script", {"script": "G90"}) == "ok"
        assert await client.call("printer.gcode.script", {"script": "G1 F4200"}) == "ok"
        await _until(client, {"gcode_move": ["speed"]},
                     lambda s: s["gcode_move"]["speed"] == 4200.0, "the feed at F4200")
        # its jog button: relative for the one move at its own feed, then as before
        assert await client.call("printer.gcode.script", {"script": JOG}) == "ok"
        jogged = await _until(client, {"toolhead": ["position"], "gcode_move": None},
                              lambda s: s["toolhead"]["position"][0] == 35.0, "at X35")
        assert jogged["gcode_move"]["absolute_coordinates"] is True
        assert jogged["gcode_move"]["speed"] == 4200.0
        # its babystep buttons and "clear"
        assert await client.call("printer.gcode.script",
                                 {"script": "SET_GCODE_OFFSET Z_ADJUST=+0.05 MOVE=1"}) == "ok"
        await _until(client, {"gcode_move": ["homing_origin"]},
                     lambda s: abs(s["gcode_move"]["homing_origin"][2] - 0.05) < 1e-9,
                     "a 0.05 mm babystep")
        assert await client.call("printer.gcode.script",
                                 {"script": "SET_GCODE_OFFSET Z=0 MOVE=1"}) == "ok"
        await _until(client, {"gcode_move": ["homing_origin"]},
                     lambda s: abs(s["gcode_move"]["homing_origin"][2]) < 1e-9, "offset cleared")
        unknown = await client.request("printer.gcode.script",
                                       {"script": "RESTORE_GCODE_STATE NAME=never_saved"})
        assert "error" in unknown and "never_saved" in unknown["error"]["message"]
    finally:
        await client.close()


# -- c5xd's own: its fans, its firmware, its print -------------------------------------------
def test_the_part_fan_and_refusals(make_daemon):
    d = make_daemon()
    d.wait_connected()
    asyncio.run(_fan(d))


async def _fan(d) -> None:
    client = await RpcClient.connect(d.url)
    try:
        assert "fan" in (await client.call("printer.objects.list"))["objects"]
        assert (await _status(client, fan=None))["fan"] == {"speed": 0.0, "rpm": None}
        assert await client.call("printer.gcode.script", {"script": "M106 S127"}) == "ok"
        await _until(client, {"fan": ["speed"]},
                     lambda s: abs(s["fan"]["speed"] - 127 / 255) < 1e-3, "fan at 127/255")
        assert await client.call("printer.gcode.script",
                                 {"script": "SET_FAN_SPEED FAN=fan SPEED=0.25"}) == "ok"
        await _until(client, {"fan": ["speed"]}, lambda s: s["fan"]["speed"] == 0.25, "fan 25 %")
        since = time.monotonic()
        # out of range, a fan it has not, a Klipper command RepRapFirmware has no equivalent of:
        # each refused with its reason, on the console too, and nothing of the script is sent
        for script, words in (("SET_FAN_SPEED FAN=fan SPEED=2", "SPEED must be 0 to 1"),
                              ("SET_FAN_SPEED FAN=hotend_fan SPEED=1", "unknown fan 'hotend_fan'"),
                              ("M104 S60\nBED_MESH_CALIBRATE",
                               'Unknown command:"BED_MESH_CALIBRATE": c5xd measures the part'),
                              ("SET_PIN PIN=led VALUE=1", "RepRapFirmware printer"),
                              ("SET_VELOCITY_LIMIT VELOCITY=100", "machine config's limits"),
                              ("RESTORE_GCODE_STATE MOVE=1", "MOVE=1 is not supported")):
            answer = await client.request("printer.gcode.script", {"script": script})
            assert answer["error"]["code"] == 400 and words in answer["error"]["message"], answer
            await client.wait_notification(
                "notify_gcode_response", lambda p: p[0].startswith("!! ") and words in p[0],
                10, since)
        assert (await _status(client, extruder=["target"]))["extruder"]["target"] == 0.0
        since = time.monotonic()     # Klipper's GET_POSITION: the firmware's own report
        assert await client.call("printer.gcode.script", {"script": "GET_POSITION"}) == "ok"
        await client.wait_notification("notify_gcode_response", lambda p: "X:" in p[0], 10,
                                       since)
        over = await client.request("printer.gcode.script",
                                    {"script": "SET_HEATER_TEMPERATURE HEATER=extruder TARGET=999"})
        assert over["error"]["code"] == 400 and "limit" in over["error"]["message"]
        assert d.server.printer.status()["commanded"]["fans"] == {"0": 0.25}   # c5xd's own status
    finally:
        await client.close()


def test_emergency_stop_and_firmware_restart_forget_the_homing(make_daemon):
    d = make_daemon()
    d.wait_connected()
    asyncio.run(_restart(d))


async def _restart(d) -> None:
    client = await RpcClient.connect(d.url)
    try:
        await client.call("printer.gcode.script", {"script": "G28 X Y"}, timeout=60)
        await _until(client, {"toolhead": ["homed_axes"]},
                     lambda s: s["toolhead"]["homed_axes"] == "xy", "X and Y homed")
        since = time.monotonic()
        assert await client.call("printer.gcode.script", {"script": "M112"}) == "ok"
        await client.wait_notification("notify_klippy_shutdown", timeout=30, since=since)
        halted = await _status(client, toolhead=["homed_axes"], webhooks=["state"])
        assert halted == {"toolhead": {"homed_axes": ""}, "webhooks": {"state": "shutdown"}}
        since = time.monotonic()
        assert await client.call("printer.gcode.script", {"script": "FIRMWARE_RESTART"}) == "ok"
        await client.wait_notification("notify_klippy_ready", timeout=30, since=since)
        assert (await _status(client, toolhead=["homed_axes"]))["toolhead"]["homed_axes"] == ""
        assert await client.call("printer.firmware_restart") == "ok"   # Mainsail's button
    finally:
        await client.close()


def test_pause_resume_and_cancel_print_as_commands(make_daemon):
    """Klipper's PAUSE, RESUME and CANCEL_PRINT in a script are c5xd's pause, resume and
    cancel, mid-print (where any other line is refused); with nothing printing each is refused
    with Klipper's words."""
    d = make_daemon(**{"simulator.speed": 5.0})
    d.wait_connected()
    asyncio.run(_pause_resume(d))


async def _pause_resume(d) -> None:
    client = await RpcClient.connect(d.url)
    try:
        idle = await client.request("printer.gcode.script", {"script": "RESUME"})
        assert idle["error"]["message"] == "Print is not paused, resume aborted"
        d.post("/api/jobs", files={"gcode": ("commands.gcode", gcode_bytes(3000))})
        await _until(client, {"print_stats": ["state"], "idle_timeout": ["state"]},
                     lambda s: s["print_stats"]["state"] == "printing"
                     and s["idle_timeout"]["state"] == "Printing", "printing", 60)
        busy = await client.request("printer.gcode.script", {"script": "M115"})
        assert busy["error"]["code"] == 409   # the console's check, as at every door
        assert await client.call("printer.gcode.script", {"script": "PAUSE"}) == "ok"
        paused = await _until(client, {"print_stats": ["state"], "pause_resume": None,
                                       "idle_timeout": ["state"]},
                              lambda s: s["pause_resume"]["is_paused"], "paused", 60)
        assert paused["print_stats"]["state"] == "paused"
        assert paused["idle_timeout"]["state"] == "Ready"
        assert await client.call("printer.gcode.script", {"script": "RESUME"}) == "ok"
        await _until(client, {"pause_resume": None, "print_stats": ["state"]},
                     lambda s: not s["pause_resume"]["is_paused"]
                     and s["print_stats"]["state"] == "printing", "printing again", 60)
        assert await client.call("printer.gcode.script", {"script": "CANCEL_PRINT"}) == "ok"
        await _until(client, {"print_stats": ["state"]},
                     lambda s: s["print_stats"]["state"] == "cancelled", "cancelled", 60)
        wait_status(d, lambda s: s["job"] is None, "the job off the printer", 30)
        # Mainsail's "clear" after a print: print_stats back to standby
        assert await client.call("printer.gcode.script", {"script": "SDCARD_RESET_FILE"}) == "ok"
        cleared = await _status(client, print_stats=["state", "filename"])
        assert cleared["print_stats"] == {"state": "standby", "filename": ""}
    finally:
        await client.close()


MARLIN_FAN = [("SET_FAN_SPEED FAN=fan SPEED=0.5", "M106 S128"),
              ("SET_HEATER_TEMPERATURE HEATER=extruder1 TARGET=55", "M104 T1 S55"),
              ("SET_GCODE_OFFSET Z_ADJUST=-0.02", "M290 Z-0.02"),
              ("SET_DISPLAY_TEXT MSG=layer_two", "M117 layer_two"),
              ("SET_FAN_SPEED FAN=fan SPEED=0", "M107")]
RRF_FAN = [("SET_FAN_SPEED FAN=fan SPEED=0.5", "M106 P0 S0.5"), *MARLIN_FAN[1:]]


@pytest.mark.parametrize("flavour,expected", [("rrf", RRF_FAN), ("marlin", MARLIN_FAN)])
def test_each_flavour_gets_its_own_spelling(make_daemon, tmp_path, flavour, expected):
    """What a Klipper command becomes is the firmware's spelling (the console's store shows
    the lines sent), and the objects read it back in the firmware's sense (a fan of 0.5 is
    128/255 to Marlin, S0.5 to RepRapFirmware)."""
    from tests.daemon.conftest import REPO
    machine = tmp_path / f"{flavour}.yaml"
    text = (REPO / "config" / "e3d-toolchanger.yaml").read_text()
    machine.write_text(text.replace("flavour: rrf ", f"flavour: {flavour} ", 1))
    d = make_daemon(machine=str(machine))
    d.wait_connected()
    asyncio.run(_spellings(d, expected))


async def _spellings(d, expected) -> None:
    client = await RpcClient.connect(d.url)
    try:
        for script, line in expected:
            assert await client.call("printer.gcode.script", {"script": script}) == "ok"
            # (the store follows the console feed, which gathers its lines for up to 50 ms)
            await client.call_until(
                "server.gcode_store", {"count": 5},
                lambda r: line in [e["message"] for e in r["gcode_store"] if e["type"] == "command"],
                f"{line!r} on the console for {script!r}", 10)
            if line.startswith("M106"):
                status = await _until(client, {"fan": ["speed"]},
                                      lambda s: s["fan"]["speed"] > 0, "the fan on")
                assert abs(status["fan"]["speed"] - 0.5) < 0.005, status
        done = await _status(client, display_status=["message"], gcode_move=["homing_origin"])
        assert done["display_status"]["message"] == "layer_two"
        assert abs(done["gcode_move"]["homing_origin"][2] + 0.02) < 1e-9
    finally:
        await client.close()


@pytest.fixture(params=["c5xd", pytest.param("moonraker", marks=pytest.mark.firmware)])
def respond_url(request, tmp_path):
    """c5xd's URL, or the real stack's with Klipper's [respond] configured (Mainsail users'
    macros use RESPOND; Klipper has it only with that section)."""
    if request.param == "c5xd":
        return request.getfixturevalue("c5xd_url")
    from .conftest import moonraker_stack
    env = request.getfixturevalue("moonraker_stack_env")
    stack = moonraker_stack(env, tmp_path / "stack", extra_cfg="\n[respond]\n")
    request.addfinalizer(lambda: stack.__exit__(None, None, None))
    return stack.__enter__().url


def test_status_respond_and_the_limits_on_the_console(respond_url):
    asyncio.run(_console_commands(respond_url))


async def _console_commands(url: str) -> None:
    client = await RpcClient.connect(url)
    try:
        await client.call("server.connection.identify", MAINSAIL)

        async def said(script: str, test) -> str:
            since = time.monotonic()
            assert await client.call("printer.gcode.script", {"script": script}) == "ok"
            return (await client.wait_notification("notify_gcode_response",
                                                   lambda p: test(p[0]), 10, since))[0]

        await said("STATUS", lambda line: line == "// Klipper state: Ready")
        await said('RESPOND MSG="hello five axes"', lambda line: line == "echo: hello five axes")
        await said("RESPOND TYPE=command MSG=homed", lambda line: line == "// homed")
        await said("RESPOND TYPE=error MSG=careful", lambda line: line == "!! careful")
        await said("RESPOND PREFIX=c5x: MSG=hi", lambda line: line == "c5x: hi")
        # what Mainsail's machine limits show, in Klipper's words: the toolhead's figures
        limits = await said("SET_VELOCITY_LIMIT", lambda line: "max_velocity:" in line)
        toolhead = (await client.call("printer.objects.query", {"objects": {"toolhead": [
            "max_velocity", "max_accel", "square_corner_velocity"]}}))["status"]["toolhead"]
        for name, value in toolhead.items():
            assert f"// {name}: {value:.6f}" in limits.split("\n"), (name, limits)
        assert await client.call("printer.gcode.script", {"script": "CLEAR_PAUSE"}) == "ok"
        # a command the printer does not have: Klipper's words on both consoles (Klipper says
        # it and runs the rest; c5xd refuses the script, sending nothing)
        since = time.monotonic()
        await client.request("printer.gcode.script", {"script": "BED_MESH_CALIBRATE"})
        await client.wait_notification(
            "notify_gcode_response", lambda p: 'Unknown command:"BED_MESH_CALIBRATE"' in p[0],
            10, since)
    finally:
        await client.close()
