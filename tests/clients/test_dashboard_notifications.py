"""Notifications (real headless Chromium): a job done, failed, or paused by itself (not from the
page) is told in the page and through the browser's Notification API once it is allowed."""
from __future__ import annotations

from .conftest import gcode_text
from .test_dashboard import DESKTOP, PHONE, browser, pytestmark, shot  # noqa: F401 (fixtures)

# Every Notification the page creates is recorded (the real one is still made).
RECORD = """(() => { window.notes = []; const Real = window.Notification;
  if (!Real) return;
  window.Notification = class extends Real {
    constructor(title, options) { super(title, options); window.notes.push([title, (options || {}).body]); }
  }; })();"""


def test_done_failed_and_paused_by_the_job_are_told(browser, start_daemon):
    d = start_daemon(autostart=False, sim_speed=200.0)
    d.wait_connected()
    context = browser.new_context(viewport=DESKTOP, permissions=["notifications"])
    context.add_init_script(RECORD)
    page = context.new_page()
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(d.url + "/")
    page.wait_for_function("document.getElementById('events-pill').textContent === 'live'")
    assert page.evaluate("Notification.permission") == "granted"
    assert page.is_hidden("#btn-notify")        # allowed already: nothing to ask

    def submit(name: str, text: str) -> str:
        r = d.post("/api/jobs", files={"gcode": (f"{name}.gcode", text.encode()), "print": (None, "true")})
        assert r.status_code == 201, r.text
        return r.json()["id"]

    ok = submit("fine", gcode_text(200))
    d.wait_state(ok, "done")
    page.wait_for_function("window.notes.some(n => n[0] === 'c5xd — fine: done')")
    assert "fine: done" in page.inner_text("#toasts")

    halt = submit("halting", gcode_text(20000))
    d.wait_state(halt, "printing")
    assert d.post("/api/printer/emergency_stop").status_code == 200   # not from the page
    d.wait_state(halt, "failed")
    page.wait_for_function("window.notes.some(n => n[0] === 'c5xd — halting: failed')")
    toast = page.locator("#toasts .toast.bad").last
    assert "emergency stop" in toast.inner_text().lower() or "halt" in toast.inner_text().lower(), toast.inner_text()
    r = d.post("/api/printer/connect")
    assert r.status_code == 200, r.text
    d.post("/api/queue/start")   # the failure held the queue; started again

    paused = submit("pausing", gcode_text(100) + "M25\n" + gcode_text(100))
    d.wait_state(paused, "paused")
    page.wait_for_function("window.notes.some(n => n[0].startsWith('c5xd — pausing: paused'))")
    shot(page, "notifications-1280")
    # a pause pressed on this page is no surprise: not told
    count = page.evaluate("window.notes.length")
    d.post("/api/printer/resume")
    d.wait_state(paused, "printing")
    page.click("#btn-pause")
    d.wait_state(paused, "paused")
    page.wait_for_timeout(1000)
    assert page.evaluate("window.notes.length") == count
    d.post(f"/api/jobs/{paused}/cancel")
    # dismissing a failure's toast
    page.locator("#toasts .toast.bad button").first.click()
    assert not errors, errors
    context.close()


def test_the_page_asks_before_it_notifies(browser, start_daemon):
    d = start_daemon(autostart=False)
    context = browser.new_context(viewport=PHONE)
    page = context.new_page()
    page.goto(d.url + "/")
    page.wait_for_function("document.getElementById('events-pill').textContent === 'live'")
    if page.evaluate("Notification.permission") == "default":
        assert page.is_visible("#btn-notify")
    context.close()
