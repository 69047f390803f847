"""A calibration run in the page (real headless Chromium): its progress while it probes, the
printer shown as calibrating, and Stop, after which nothing is stored."""
from __future__ import annotations

from .test_dashboard import DESKTOP, PHONE, browser, pytestmark, shot  # noqa: F401 (fixtures)
from .test_dashboard_connection import open_live


def test_a_probe_routine_shows_progress_and_stops(browser, start_daemon):
    d = start_daemon(autostart=False, sim_speed=5.0)
    d.wait_connected()
    page = open_live(browser, d.url, DESKTOP)
    page.click("button[data-tab=calibration]")
    page.wait_for_selector("#cal-routines li:has-text('b_axis') button")
    page.click("#cal-routines li:has-text('b_axis') button")
    page.wait_for_selector("#cal-running", state="visible")
    page.wait_for_function("/Running b_axis: [1-9]\\d* probe/.test(document.getElementById('cal-running-text').textContent)")
    first = page.inner_text("#cal-running-text")
    page.wait_for_function("t => document.getElementById('cal-running-text').textContent !== t", arg=first)
    assert page.inner_text("#p-state") == "calibrating (b_axis)"
    assert page.inner_text("#printer-pill") == "printer calibrating"
    assert page.is_disabled("#cal-routines li:has-text('platter_centre') button")
    shot(page, "calibration-running-1280")
    page.click("#btn-cal-stop")
    page.wait_for_selector("#cal-running", state="hidden", timeout=60_000)
    page.wait_for_function("/stopped by request/.test(document.getElementById('notice').textContent)")
    assert "nothing stored" in page.inner_text("#notice")
    assert d.get("/api/calibration").json()["history"] == []
    page.wait_for_function("document.getElementById('p-state').textContent === 'idle'")
    assert page.is_enabled("#cal-routines li:has-text('b_axis') button")
    assert not page.errors, page.errors
    page.context.close()
