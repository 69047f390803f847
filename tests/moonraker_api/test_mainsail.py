"""The real Mainsail (built, ``../shared/mainsail/dist``, served from a temporary copy on a port
of its own, so it is another origin) in headless Chromium against c5xd on its simulator and
against the real Moonraker: it connects (no "Cannot connect to Moonraker"), shows the printer
standing by with its heaters and no "Missing configuration", answers ``M115`` in its console,
prints a file started from its file list to "Complete", sets a heater from its temperature
panel, homes and jogs from its toolhead panel, halts with its emergency stop and comes back
with its "Firmware Restart", wears its user's theme from the config root, keeps a folder made in its file list; against c5xd also its pause, resume and cancel
buttons, its status panel's speed mid-print, and the page told when the printer's link is lost and when it is back.

Every wait is for what the page shows (Playwright's waits), never a fixed time."""
from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import pytest
import requests

from tests.daemon.conftest import REPO
from tests.moonraker.stack import free_port
from tests.waiting import wait_until
from .conftest import moonraker_stack, static_site

MAINSAIL = Path(REPO.parent / "shared" / "mainsail" / "dist")
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_MISSING = pytest.mark.skipif(not Path(CHROMIUM).exists() and not shutil.which("chromium"),
                                      reason="Chromium is not installed")
pytestmark = [
    pytest.mark.skipif(not (MAINSAIL / "index.html").is_file(),
                       reason=f"no built Mainsail at {MAINSAIL}"),
    CHROMIUM_MISSING]
PAGE_S = 60_000     # ms: Mainsail's first paint on a loaded 2-core machine
# A Klipper user's macros, as Mainsail's own mainsail.cfg has them: what it checks for
KLIPPER_MACROS = "".join(f"\n[gcode_macro {name}]\nrename_existing: {name}_BASE\ngcode: {name}_BASE\n"
                         for name in ("PAUSE", "RESUME", "CANCEL_PRINT"))


def travel_job(moves: int) -> bytes:
    """Moves without extrusion (a cold Klipper refuses to extrude), above the platter top of
    every shipped machine, as c5xd's upload check wants them."""
    lines = ["G21", "G90", "G28"]
    lines += [f"G1 X{5 + i % 40:.1f} Y{5 + (i * 7) % 40:.1f} Z53.0 F3000" for i in range(moves)]
    return ("\n".join(lines + ["M400"]) + "\n").encode()


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright
    with sync_playwright() as p:
        b = p.chromium.launch(
            executable_path=CHROMIUM if Path(CHROMIUM).exists() else shutil.which("chromium"),
            args=["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run"])
        yield b
        b.close()


@pytest.fixture
def web_port():
    return free_port()


@pytest.fixture
def mainsail(tmp_path, web_port):
    """Serve a copy of Mainsail; ``open(api_url)`` points it at that server and gives its URL."""
    dist = tmp_path / "mainsail"
    shutil.copytree(MAINSAIL, dist)
    with static_site(dist, web_port) as url:
        def serve(api_url: str) -> str:
            host, port = api_url.rsplit("//", 1)[1].rsplit(":", 1)
            config = json.loads((dist / "config.json").read_text())
            config.update(hostname=host, port=int(port))   # its printer: no instance dialog
            (dist / "config.json").write_text(json.dumps(config))
            return url
        yield serve


@dataclass
class Served:
    """A server of Moonraker's API for Mainsail: its URL, and how a G-code file gets into its
    gcodes root (c5xd: a job waiting for review; Moonraker: a file in its folder)."""
    url: str
    add_file: Callable[[str, bytes], None]
    daemon: object = None


@pytest.fixture
def c5xd_for_mainsail(make_daemon, web_port):
    d = make_daemon(**{"server.allowed_origins": [f"http://127.0.0.1:{web_port}"],
                       "queue.autostart": False})
    d.wait_connected()

    def add(name: str, data: bytes) -> None:
        job = d.post("/api/jobs", files={"gcode": (name, data)}).json()
        d.wait_state(job["id"], "ready")
    return Served(d.url, add, d)


@pytest.fixture
def moonraker_for_mainsail(moonraker_stack_env, tmp_path, web_port):
    with moonraker_stack(moonraker_stack_env, tmp_path / "stack",
                         cors_origin=f"http://127.0.0.1:{web_port}",
                         extra_cfg=KLIPPER_MACROS) as stack:
        yield Served(stack.url, lambda name, data: (stack.data / "gcodes" / name).write_bytes(data))


@pytest.fixture(params=["c5xd", pytest.param("moonraker", marks=pytest.mark.firmware)])
def served(request):
    return request.getfixturevalue(f"{request.param}_for_mainsail")


def _dashboard(browser, mainsail, served: Served):
    page = browser.new_page(viewport={"width": 1400, "height": 1000})
    page.goto(mainsail(served.url))
    # the dashboard's temperature panel, filled from the printer's objects
    page.get_by_text("Heater Bed").first.wait_for(timeout=PAGE_S)
    page.get_by_text("Extruder").first.wait_for(timeout=10000)
    return page


def test_mainsail_connects_and_runs_m115(browser, mainsail, served):
    page = _dashboard(browser, mainsail, served)
    try:
        body = page.inner_text("body")
        assert "Cannot connect to Moonraker" not in body
        assert "Standby" in body
        # configfile is in the same subscription as the heaters: its check has run
        assert "Missing configuration" not in body
        box = page.get_by_label("Send code...").first
        box.fill("M115")
        box.press("Enter")
        # the firmware's answer, in Mainsail's console (notify_gcode_response)
        page.get_by_text("FIRMWARE_NAME", exact=False).first.wait_for(timeout=30000)
        box.fill("HELP")    # what its console says to type
        box.press("Enter")
        page.get_by_text("Available extended commands", exact=False).first.wait_for(timeout=30000)
    finally:
        page.close()


def test_a_file_started_from_mainsails_list_completes(browser, mainsail, served):
    served.add_file("from_mainsail.gcode", travel_job(60))
    page = _dashboard(browser, mainsail, served)
    try:
        # the status panel's file list, then its start dialog
        page.get_by_text("from_mainsail", exact=False).first.click()
        dialog = page.locator(".v-dialog--active")
        dialog.get_by_text("from_mainsail", exact=False).first.wait_for(timeout=10000)
        dialog.locator("button", has_text="Print").last.click()
        page.get_by_text("Complete", exact=True).first.wait_for(timeout=120_000)
        if served.daemon is not None:
            jobs = served.daemon.get("/api/jobs").json()["jobs"]
            assert [j["state"] for j in jobs if "from_mainsail" in j["name"]] == ["done"]
    finally:
        page.close()


@pytest.fixture
def slow_c5xd(make_daemon, web_port):
    # slow enough to be caught printing: 2000 moves at speed 5 take minutes
    d = make_daemon(**{"server.allowed_origins": [f"http://127.0.0.1:{web_port}"],
                       "queue.autostart": False, "simulator.speed": 5.0})
    d.wait_connected()
    return d


def _printing_from_mainsail(browser, mainsail, d, name: str, moves: int) -> tuple[dict, object]:
    """A waiting job of ``moves`` travel moves started from Mainsail's file list and start
    dialog, the page showing it printing: (the job, the page)."""
    job = d.post("/api/jobs", files={"gcode": (f"{name}.gcode", travel_job(moves))}).json()
    d.wait_state(job["id"], "ready")
    page = _dashboard(browser, mainsail, Served(d.url, None, d))
    try:
        page.get_by_text(name, exact=False).first.click()
        page.locator(".v-dialog--active button", has_text="Print").last.click()
        page.get_by_text("Printing", exact=False).first.wait_for(timeout=60000)
    except BaseException:
        page.close()
        raise
    return job, page


def test_pause_resume_and_cancel_from_mainsails_buttons(browser, mainsail, slow_c5xd):
    d = slow_c5xd
    job, page = _printing_from_mainsail(browser, mainsail, d, "buttons", 2000)
    try:
        # the status panel's toolbar: pause (warning), resume (success), cancel (error)
        page.locator("button.v-btn--icon.warning--text").first.click()
        page.get_by_text("Paused", exact=False).first.wait_for(timeout=60000)
        assert d.get(f"/api/jobs/{job['id']}").json()["state"] == "paused"
        page.locator("button.v-btn--icon.success--text").first.click()
        page.get_by_text("Printing", exact=False).first.wait_for(timeout=60000)
        d.wait_state(job["id"], "printing")
        page.locator("button.v-btn--icon.warning--text").first.click()
        page.get_by_text("Paused", exact=False).first.wait_for(timeout=60000)
        page.locator("button.v-btn--icon.error--text").first.click()
        page.get_by_text("Cancelled", exact=True).first.wait_for(timeout=60000)
        assert d.wait_state(job["id"], "cancelled")["state"] == "cancelled"
    finally:
        page.close()


def test_mainsail_is_told_when_the_printer_is_lost_and_back(browser, mainsail, c5xd_for_mainsail):
    served = c5xd_for_mainsail
    page = _dashboard(browser, mainsail, served)
    try:
        printer = served.daemon.server.printer
        printer.conn.thread.post(printer.sim.vanish, None)   # the USB cable pulled, for good
        # Klipper's "disconnected", in Mainsail's words
        page.get_by_text("Moonraker can't connect to Klipper!").first.wait_for(timeout=60000)
        assert "DISCONNECTED" in page.inner_text("body").upper()
        assert served.daemon.get("/api/c5xd/printer").json()["connection"] != "connected"
        # the cable back: the link reopens the port by itself, the page its dashboard
        printer.conn.thread.post(printer.sim.restore)
        page.get_by_text("Moonraker can't connect to Klipper!").first.wait_for(
            state="detached", timeout=60000)
        page.get_by_text("Heater Bed").first.wait_for(timeout=60000)
        assert "Standby" in page.inner_text("body")
    finally:
        page.close()


def _objects(served: Served, **objects) -> dict:
    query = "&".join(f"{k}={','.join(v)}" for k, v in objects.items())
    return requests.get(f"{served.url}/printer/objects/query?{query}",
                        timeout=30).json()["result"]["status"]


def test_mainsails_heater_field_home_jog_and_babystep_buttons(browser, mainsail, served):
    """What its panels send (SET_HEATER_TEMPERATURE, G28, the SAVE/RESTORE_GCODE_STATE jog,
    SET_GCODE_OFFSET's babystep) reaches the printer, the same on both servers."""
    page = _dashboard(browser, mainsail, served)
    try:
        field = page.locator("tr", has_text="Extruder").first.locator("input").first
        field.fill("60")
        field.press("Enter")
        wait_until(lambda: _objects(served, extruder=["target"]), "extruder at 60", 30,
                   until=lambda s: s["extruder"]["target"] == 60.0)
        # where G28 leaves X, as each server's configfile says it (Klipper's position_endstop;
        # c5xd's from the machine file: its home, else its minimum)
        home = float(_objects(served, configfile=["settings"])["configfile"]["settings"]
                     ["stepper_x"]["position_endstop"])
        page.get_by_role("button", name="ALL").first.click()      # home all
        wait_until(lambda: _objects(served, toolhead=["homed_axes"]), "homed", 60,
                   until=lambda s: s["toolhead"]["homed_axes"] == "xyz")
        x0 = wait_until(lambda: _objects(served, toolhead=["position"]), "X at home", 30,
                        until=lambda s: s["toolhead"]["position"][0] == home)
        assert x0
        page.get_by_role("button", name="+10").first.click()       # X +10
        moved = wait_until(lambda: _objects(served, toolhead=["position"],
                                            gcode_move=["absolute_coordinates"]),
                           f"X at {home + 10:g}", 30,
                           until=lambda s: s["toolhead"]["position"][0] == home + 10)
        assert moved["gcode_move"]["absolute_coordinates"] is True   # the jog's G91 undone
        page.get_by_role("button", name="+0.05").first.click()     # its babystep up
        wait_until(lambda: _objects(served, gcode_move=["homing_origin"]), "0.05 mm up", 30,
                   until=lambda s: abs(s["gcode_move"]["homing_origin"][2] - 0.05) < 1e-9)
        page.get_by_text("Z-Offset: 0.050", exact=False).first.wait_for(timeout=30000)
        field.fill("0")
        field.press("Enter")
        wait_until(lambda: _objects(served, extruder=["target"]), "extruder off", 30,
                   until=lambda s: s["extruder"]["target"] == 0.0)
    finally:
        page.close()


def test_mainsails_emergency_stop_and_firmware_restart(browser, mainsail, served):
    """Its top bar's emergency stop halts the printer (Klipper's shutdown, said on the page),
    and its "Firmware Restart" brings the printer back to its dashboard."""
    page = _dashboard(browser, mainsail, served)
    try:
        page.get_by_text("EMERGENCY STOP").first.click()
        page.get_by_text("SHUTDOWN", exact=False).first.wait_for(timeout=30000)
        assert _objects(served, webhooks=["state"])["webhooks"]["state"] == "shutdown"
        page.get_by_role("button", name="Firmware Restart").first.click()
        page.get_by_text("Heater Bed").first.wait_for(timeout=90000)
        wait_until(lambda: _objects(served, webhooks=["state"]), "ready again", 60,
                   until=lambda s: s["webhooks"]["state"] == "ready")
        assert "Standby" in page.inner_text("body")
    finally:
        page.close()


def test_a_refused_command_is_said_in_mainsails_console(browser, mainsail, c5xd_for_mainsail):
    """A Klipper command the printer has not: Mainsail's console shows it in Klipper's words
    and why (the "!!" answer), and nothing reached the firmware."""
    page = _dashboard(browser, mainsail, c5xd_for_mainsail)
    try:
        box = page.get_by_label("Send code...").first
        box.fill("BED_MESH_CALIBRATE")
        box.press("Enter")
        page.get_by_text('Unknown command:"BED_MESH_CALIBRATE"',
                         exact=False).first.wait_for(timeout=30000)
        assert "c5xd measures the part itself" in page.inner_text("body")
        store = requests.get(f"{c5xd_for_mainsail.url}/server/gcode_store", timeout=30).json()
        sent = [e["message"] for e in store["result"]["gcode_store"] if e["type"] == "command"]
        assert "BED_MESH_CALIBRATE" not in sent
    finally:
        page.close()


def test_mainsails_status_panel_shows_the_speed_mid_print(browser, mainsail, make_daemon,
                                                         web_port):
    """Its status panel's "Speed" is motion_report's live_velocity (a number of mm/s, not
    "NaN mm/s"): the planned speed of the move under way, in the simulator's time (F3000 at
    speed 20: up to 1000 mm/s). (At speed 5 this print failed partway, "failed while
    printing": a fault outside this panel, reported, not fixed here.)"""
    import re
    d = make_daemon(**{"server.allowed_origins": [f"http://127.0.0.1:{web_port}"],
                       "queue.autostart": False, "simulator.speed": 20.0})
    d.wait_connected()
    job, page = _printing_from_mainsail(browser, mainsail, d, "velocityjob", 1000)
    try:
        # the status panel's "Speed" column, once the moves at F3000 run
        speed = page.locator("strong", has_text="Speed").first.locator("xpath=..")
        wait_until(lambda: re.search(r"(\d+) mm/s", speed.inner_text()), "a speed shown", 60,
                   until=lambda m: m is not None and 500 <= int(m[1]) <= 1000)
        assert "NaN" not in page.inner_text("body")
        assert d.get(f"/api/jobs/{job['id']}").json()["state"] == "printing"
        # done with it (Mainsail offers its cancel button once paused)
        assert requests.post(f"{d.url}/printer/print/cancel", timeout=30).ok
        page.get_by_text("Cancelled", exact=True).first.wait_for(timeout=60000)
    finally:
        page.close()


THEME_CSS = b"body { outline: 3px solid rgb(1, 2, 3) !important; }\n"


def test_mainsail_takes_its_theme_from_the_config_root(browser, mainsail, served):
    """A Mainsail user's theme (config/.theme/custom.css, uploaded as Moonraker takes it):
    Mainsail finds it in the config root on connect, links it, and the page wears it."""
    up = requests.post(f"{served.url}/server/files/upload", timeout=60,
                       files={"file": ("custom.css", THEME_CSS)},
                       data={"root": "config", "path": ".theme"})
    assert up.status_code == 201, up.text
    page = _dashboard(browser, mainsail, served)
    try:
        link = page.locator("link#customStylesheet")
        link.wait_for(state="attached", timeout=30000)
        assert "/server/files/config/.theme/custom.css" in link.get_attribute("href")
        page.wait_for_function("getComputedStyle(document.body).outlineColor === "
                               "'rgb(1, 2, 3)'", timeout=30000)
    finally:
        page.close()


def test_a_folder_made_in_mainsails_file_list_stays_there_empty(browser, mainsail, served):
    """Mainsail's "Create new Directory" on its G-Code Files page: the folder is listed, empty,
    and still there when the page is opened again."""
    page = _dashboard(browser, mainsail, served)
    try:
        page.get_by_text("G-Code Files").first.click()
        page.locator("button[title='Create new Directory']").first.click()
        dialog = page.locator(".v-dialog--active")
        dialog.locator("input").first.fill("from_mainsail")
        dialog.get_by_text("Create", exact=True).click()
        page.get_by_text("from_mainsail").first.wait_for(timeout=30000)
        listed = requests.get(f"{served.url}/server/files/directory", params={"path": "gcodes"},
                              timeout=30).json()["result"]
        assert "from_mainsail" in [d["dirname"] for d in listed["dirs"]]
    finally:
        page.close()
    again = _dashboard(browser, mainsail, served)      # a page opened anew lists it too
    try:
        again.get_by_text("G-Code Files").first.click()
        again.get_by_text("from_mainsail").first.wait_for(timeout=30000)
    finally:
        again.close()
