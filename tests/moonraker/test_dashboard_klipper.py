"""The dashboard, in real headless Chromium, on a Klipper printer behind a real Moonraker: the
printer card shows the firmware connection as a Klipper user checks it (Klipper's state and
its own message, the Moonraker URL, a print Klipper runs that is not a c5xd job), and follows
a Klipper shutdown, its restart and Moonraker going away."""
from __future__ import annotations

import pytest
import requests

from tests.clients.test_dashboard import DESKTOP, browser, pytestmark as chromium, shot  # noqa: F401

from .test_daemon_restart import _job_text, _klipper
from .test_through_moonraker import running, stack  # noqa: F401 (fixtures)
from tests.waiting import wait_until

pytestmark = [chromium, pytest.mark.firmware, pytest.mark.slow]


def _firmware_says(page, *words: str, timeout: float = 30_000) -> str:
    page.wait_for_function("""words => {
        const d = document.getElementById('p-firmware');
        return !d.hidden && words.every(w => d.textContent.includes(w));
    }""", arg=list(words), timeout=timeout)
    return page.inner_text("#p-firmware")


def test_the_printer_card_shows_klipper_and_moonraker_as_they_are(running, browser):
    stack, c5xd = running
    page = browser.new_context(viewport=DESKTOP).new_page()
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(c5xd.url + "/")
    text = _firmware_says(page, "Klipper ready", f"via Moonraker {stack.url}")
    assert page.is_visible("#p-firmware-label")
    message = stack.query(webhooks=["state_message"])["webhooks"]["state_message"]
    assert message and message.splitlines()[0] in text      # Klipper's own words

    # a file Mainsail started: Klipper busy with it, and the card says it is not ours
    resp = requests.post(stack.url + "/server/files/upload", timeout=60, data={"print": "true"},
                         files={"file": ("theirs.gcode", _job_text(pauses=(0.5,)).encode())})
    assert resp.ok, resp.text
    wait_until(lambda: _klipper(stack)["state"] == "paused", "Klipper paused in their file", 60)
    _firmware_says(page, "Klipper is paused theirs.gcode, not a c5xd job")
    shot(page, "klipper-foreign-print")
    stack.post("/printer/print/cancel")
    page.wait_for_function("!document.getElementById('p-firmware').textContent.includes('theirs')")

    # a Klipper shutdown, in Klipper's words, then its restart
    assert c5xd.post("/api/printer/gcode", json={"command": "M112"}).status_code == 200
    wait_until(lambda: stack.info()["klippy_state"] == "shutdown", "Klipper shut down", 30)
    said = stack.query(webhooks=["state_message"])["webhooks"]["state_message"].splitlines()[0]
    _firmware_says(page, "Klipper shutdown", said)
    assert page.get_attribute("[data-klipper]", "data-klipper") == "shutdown"
    shot(page, "klipper-shutdown")
    assert c5xd.post("/api/printer/connect").status_code == 200
    _firmware_says(page, "Klipper ready", timeout=90_000)

    # Moonraker gone: what Klipper does is not known, and the card says so
    stack.stop_moonraker()
    _firmware_says(page, "Klipper unknown", f"via Moonraker {stack.url} (not connected)")
    assert errors == []
