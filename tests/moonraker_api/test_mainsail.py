"""The real Mainsail (built, ``../shared/mainsail/dist``, served from a temporary copy on a port
of its own, so it is another origin) in headless Chromium against c5xd on its simulator and
against the real Moonraker: it connects (no "Cannot connect to Moonraker"), shows the printer
standing by with its heaters, and answers ``M115`` in its console."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import requests

from tests.daemon.conftest import REPO
from tests.moonraker.stack import free_port
from tests.waiting import wait_until

MAINSAIL = Path(REPO.parent / "shared" / "mainsail" / "dist")
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_MISSING = pytest.mark.skipif(not Path(CHROMIUM).exists() and not shutil.which("chromium"),
                                      reason="Chromium is not installed")
pytestmark = [
    pytest.mark.skipif(not (MAINSAIL / "index.html").is_file(),
                       reason=f"no built Mainsail at {MAINSAIL}"),
    CHROMIUM_MISSING]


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
    proc = subprocess.Popen([sys.executable, "-m", "http.server", str(web_port), "--bind",
                             "127.0.0.1"], cwd=dist, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)

    def serve(api_url: str) -> str:
        host, port = api_url.rsplit("//", 1)[1].rsplit(":", 1)
        config = json.loads((dist / "config.json").read_text())
        config.update(hostname=host, port=int(port))   # its printer: no instance dialog
        (dist / "config.json").write_text(json.dumps(config))
        url = f"http://127.0.0.1:{web_port}/"
        wait_until(lambda: _answers(url), "Mainsail's files served", 30)
        return url
    yield serve
    proc.terminate()
    proc.wait(10)


def _answers(url: str) -> bool:
    try:
        return requests.get(url, timeout=5).ok
    except requests.ConnectionError:
        return False


@pytest.fixture
def c5xd_for_mainsail(make_daemon, web_port):
    d = make_daemon(**{"server.allowed_origins": [f"http://127.0.0.1:{web_port}"]})
    d.wait_connected()
    return d.url


@pytest.fixture
def moonraker_for_mainsail(moonraker_stack_env, tmp_path, web_port):
    from tests.moonraker.stack import Stack
    klipper, moonraker, pythons = moonraker_stack_env
    stack = Stack(tmp_path / "stack", klipper, moonraker, pythons)
    conf = stack.data / "config" / "moonraker.conf"
    # Moonraker's own setting for a front end served from another origin
    conf.write_text(conf.read_text().replace(
        "[authorization]\n", f"[authorization]\ncors_domains:\n    http://127.0.0.1:{web_port}\n"))
    stack.start_klippy()
    stack.start_moonraker()
    try:
        wait_until(lambda: (i := stack.info()) and i.get("klippy_state") == "ready",
                   "Moonraker up with klippy ready", 90)
        yield stack.url
    finally:
        stack.close()


@pytest.fixture(params=["c5xd", pytest.param("moonraker", marks=pytest.mark.firmware)])
def server_url(request):
    return request.getfixturevalue(f"{request.param}_for_mainsail")


def test_mainsail_connects_and_runs_m115(browser, mainsail, server_url):
    page = browser.new_page()
    try:
        page.goto(mainsail(server_url))
        # the dashboard's temperature panel, filled from the printer's objects
        page.get_by_text("Heater Bed").first.wait_for(timeout=60000)
        page.get_by_text("Extruder").first.wait_for(timeout=10000)
        body = page.inner_text("body")
        assert "Cannot connect to Moonraker" not in body
        assert "Standby" in body
        box = page.get_by_label("Send code...").first
        box.fill("M115")
        box.press("Enter")
        # the firmware's answer, in Mainsail's console (notify_gcode_response)
        page.get_by_text("FIRMWARE_NAME", exact=False).first.wait_for(timeout=30000)
    finally:
        page.close()
