"""Touch probing through Moonraker on mainline Klipper: what a part's registration sends
(``G38.2 Z<end> F<feed>``, then ``M114``) made Klipper's way (``PROBE``, the ``probe`` object's
``last_z_result``), and the touches Klipper cannot make refused before anything moves.

What this Klipper can and cannot do without hardware: a ``[probe]`` on a free pin of the
linux-process MCU is accepted and ``PROBE`` runs, but the MCU side is a file (``-o``): there
is no MCU process to read a pin, so every probing move runs its whole way and "triggers" at
its end, Z's ``position_min`` (klippy/mcu.py, ``TriggerDispatch.wait_end`` completes at once,
``MCU_endstop.home_wait`` returns the move's end), and ``QUERY_PROBE`` always says open. So
here the probe "touches" at ``position_min``, which the test sets (-2): a touch reaching
below it finds it, one ending above it finds nothing, as G38.2 says of a part that is not
there; a part's registration, whose touches all end far above it, touches nothing and prints
nothing. The real daemon runs in this process (tests/daemon/conftest.py), its connection to the
real Moonraker, and the routine on it as calibration and registration run theirs."""
from __future__ import annotations

import asyncio
import re
import threading

import pytest

from c5xd.link.protocol import parse_position
from tests.daemon.conftest import FAST_SETTINGS, Daemon, conformal_files
from tests.klipper.klippy import REPO, step_sizes, stepper_travel
from tests.waiting import wait_until


pytestmark = [pytest.mark.firmware, pytest.mark.slow]

# a Z probe on a free pin; Z allowed 2 mm under its endstop, where every probe "triggers" here
PROBE_CFG = "\n[probe]\npin: gpio27\nz_offset: 1.0\n\n[stepper_z]\nposition_min: -2\n"
TRIGGER_Z = -2.0


@pytest.fixture
def daemon(ready_stack, tmp_path):
    yield from _daemon(ready_stack(PROBE_CFG), tmp_path, "klipper-5axis")


@pytest.fixture
def with_probe_tool(ready_stack, tmp_path):
    """The Klipper machine with a probe tool (what a registration needs), T1 on the same head."""
    text = (REPO / "config" / "klipper-5axis.yaml").read_text()
    tool = "  - {name: T0, number: 0,"
    assert tool in text
    text = text.replace(tool, "  - {name: T1, number: 1, kind: probe, offset: [0.0, 0.0, 0.0]}\n"
                        + tool, 1)
    machine = tmp_path / "klipper-5axis-probe.yaml"
    machine.write_text(text)
    yield from _daemon(ready_stack(PROBE_CFG), tmp_path, str(machine))


def _daemon(stack, tmp_path, machine: str):
    d = Daemon(tmp_path / "state", **{"machine": machine,
                                      "printer.moonraker.url": stack.url}).start()
    try:
        wait_until(lambda: d.get("/api/c5xd/printer").json()["state"] == "idle",
                   "c5xd connected to Klipper", 60)
        yield d, stack
    finally:
        d.stop()


def _routine(d: Daemon, routine):
    """``routine(link)`` on the daemon's connection, as calibration and registration run theirs."""
    conn = d.server.printer.conn
    return asyncio.run_coroutine_threadsafe(conn.run_on_link(routine), d.loop).result(120)


def _z(lines: list[str]) -> float:
    return next(p["Z"] for p in map(parse_position, lines) if p)


def test_a_touch_down_along_z_is_klippers_probe_and_reads_where_it_triggered(daemon):
    d, stack = daemon

    async def touches(link):
        out = {}
        for line in ("G28", "G90", "G1 X175 Y175 Z10 F3000"):
            await link.command(line)
        # registration's touch: towards Z-5 at 300 mm/min, the trigger (-2) within its reach
        out["reached"] = await link.command("G38.2 Z-5 F300")
        out["m114"] = await link.command("M114")
        await link.command("G1 Z10 F3000")
        # G-code offsets apart: the touch is in G-code coordinates, as M114's
        await link.command("SET_GCODE_OFFSET Z=1.5")
        out["offset"] = await link.command("G38.2 Z-6 F300")
        out["offset_m114"] = await link.command("M114")
        await link.command("SET_GCODE_OFFSET Z=0")
        await link.command("G1 Z10 F3000")
        # a touch whose end is above where the probe triggers: nothing within its reach
        out["short"] = await link.command("G38.2 Z1 F300")
        out["short_m114"] = await link.command("M114")     # PROBE went on down to its minimum
        await link.command("G1 Z10 F3000")
        out["short3"] = await link.command("G38.3 Z1 F300")
        await link.command("G1 Z10 F3000")
        # sideways and upwards: no Klipper command for them; refused, nothing moves
        out["sideways"] = await link.command("G38.2 X150 F300")
        out["up"] = await link.command("G38.2 Z20 F300")
        out["after"] = await link.command("M114")
        return out

    before = stack.klippy_log.read_text().count("probe: at ")
    out = _routine(d, touches)
    # the four touches down, each one PROBE on Klipper (its log is written by a thread of its own)
    wait_until(lambda: stack.klippy_log.read_text().count("probe: at ") - before >= 4,
               f"Klipper's log showing 4 probes ({out})", 10)
    assert stack.klippy_log.read_text().count("probe: at ") - before == 4

    assert not any(r.lower().startswith("error") for r in out["reached"]), out["reached"]
    assert _z(out["m114"]) == pytest.approx(TRIGGER_Z, abs=1e-3)
    assert stack.query(probe=["last_z_result"])["probe"]["last_z_result"] is not None
    # 1.5 mm of G-code offset: the same trigger, 1.5 mm lower in G-code coordinates
    assert not any(r.lower().startswith("error") for r in out["offset"]), out["offset"]
    assert _z(out["offset_m114"]) == pytest.approx(TRIGGER_Z - 1.5, abs=1e-3)

    short = [r for r in out["short"] if r.startswith("Error:")]
    assert short and "no contact down to Z1.0000" in short[0] and "Z-2.0000" in short[0], out
    assert _z(out["short_m114"]) == pytest.approx(TRIGGER_Z, abs=1e-3)
    # G38.3: the same, but not an error (it is the touch that may find nothing)
    assert not any(r.startswith("Error:") for r in out["short3"]), out["short3"]
    assert any("no contact down to Z1.0000" in r for r in out["short3"]), out["short3"]

    for key, axis in (("sideways", "X"), ("up", "+Z")):
        refused = [r for r in out[key] if r.startswith("Error:")]
        assert refused and "only comes down along Z" in refused[0] and axis in refused[0], out
    after = parse_position(next(r for r in out["after"] if parse_position(r)))
    assert after["X"] == pytest.approx(175.0) and after["Z"] == pytest.approx(10.0)
    # B and C were registered for the routine and handed back after it
    assert set(stack.query(gcode_move=["axis_map"])["gcode_move"]["axis_map"]) == set("XYZE")


def test_a_sideways_touch_routine_is_refused_before_anything_moves(daemon):
    d, stack = daemon
    before = stack.get("/server/gcode_store?count=200")["gcode_store"]
    resp = d.post("/api/calibration/run", json={"routine": "platter_centre"})
    assert resp.status_code == 422, resp.text
    error = resp.json()["error"]
    message = error if isinstance(error, str) else error.get("message", str(error))
    assert "platter_centre" in message and "Klipper has no touch probing along X or Y" in message
    assert "nothing was moved" in message
    after = stack.get("/server/gcode_store?count=200")["gcode_store"]
    assert [e for e in after if e not in before] == []      # not one line reached Klipper


def test_a_registration_probes_every_point_with_klippers_probe_and_prints_nothing_untouched(
        with_probe_tool):
    """A job with registration on, printed through Moonraker: each planned point is probed with
    Klipper's PROBE (the part turned under it by B and C); here every probe triggers at Z's
    position_min (-2, far under the part), below each touch's reach, so no point touched and the
    job fails before its G-code goes to Klipper, as with a part that is not there."""
    d, stack = with_probe_tool
    before = stack.klippy_log.read_text().count("probe: at ")
    resp = d.post("/api/jobs", files=conformal_files(
        settings={**FAST_SETTINGS, "registration": "probe"}))
    assert resp.status_code == 201, resp.text
    job = d.wait_state(resp.json()["id"], ("failed", "done", "cancelled"), timeout=420)
    assert job["state"] == "failed", job["reason"]
    m = re.search(r"the probe did not trigger at point \d+ .* \(nor at (\d+) more\)", job["reason"])
    assert m and "nothing was printed" in job["reason"], job["reason"]
    untouched = int(m.group(1)) + 1
    wait_until(lambda: stack.klippy_log.read_text().count("probe: at ") - before >= untouched,
               f"Klipper's log showing {untouched} probes", 10)
    probes = stack.klippy_log.read_text().count("probe: at ") - before
    assert untouched >= 6 and probes >= untouched, (probes, untouched)
    # the part turned under the probe between points: B and C moved (Klipper's MCU stream)
    size, moved = step_sizes(), stepper_travel(stack.klippy_decode())
    for axis in "BC":
        assert (moved[axis].high - moved[axis].low) * size[axis] > 10, (axis, moved[axis])
    # nothing of the job reached Klipper's print: no upload, no print
    files = [f["path"] for f in stack.get("/server/files/list?root=gcodes")]
    assert not [f for f in files if job["id"] in f], files
    assert stack.query(print_stats=["state"])["print_stats"]["state"] == "standby"
    # B and C handed back after the probing (the heaters off, the probe lifted: the stop path)
    assert set(stack.query(gcode_move=["axis_map"])["gcode_move"]["axis_map"]) == set("XYZE")
    assert stack.query(extruder=["target"])["extruder"]["target"] == 0


def test_moonraker_lost_under_a_calibration_routine_is_said_and_nothing_stored(daemon):
    """Moonraker stopped while b_axis probes: the routine's request ends in a 502 naming the
    routine, how far it got and what was lost (not a 500), and no calibration is stored."""
    d, stack = daemon
    assert d.post("/api/printer/gcode", json={"command": "G28"}).status_code == 200
    stored = d.get("/api/calibration").json()
    before = stack.klippy_log.read_text().count("probe: at ")
    answer = {}
    call = threading.Thread(target=lambda: answer.update(
        resp=d.post("/api/calibration/run", json={"routine": "b_axis"})))
    call.start()
    wait_until(lambda: stack.klippy_log.read_text().count("probe: at ") - before >= 3,
               "the routine probing on Klipper", 60)
    stack.stop_moonraker()
    call.join(120)
    resp = answer["resp"]
    assert resp.status_code == 502, resp.text
    message = resp.json()["error"]["message"]
    assert "routine b_axis: the printer was lost after" in message and "probe(s)" in message
    assert "nothing stored" in message
    assert d.get("/api/calibration").json() == stored
