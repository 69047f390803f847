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

    # long after its M25: the rest cannot end (at 200x) before the page's own pause is pressed
    paused = submit("pausing", gcode_text(100) + "M25\n" + gcode_text(20000))
    d.wait_state(paused, "paused")
    page.wait_for_function("window.notes.some(n => n[0].startsWith('c5xd — pausing: paused'))")
    shot(page, "notifications-1280")
    # a pause pressed on this page is no surprise: not told
    count = page.evaluate("window.notes.length")
    d.post("/api/printer/resume")
    d.wait_state(paused, "printing")
    page.wait_for_function("document.getElementById('p-state').textContent === 'printing'")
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


class Link:
    """A TCP relay between the browser and the daemon that can be cut (every connection closed,
    new ones refused) and mended: the page loses the daemon while the daemon goes on printing."""

    def __init__(self, upstream_port: int):
        import socket
        import threading
        self.up, self.cut_off, self.socks = upstream_port, False, []
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self._threading = threading
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self):
        import socket
        while True:
            try:
                client, _ = self.server.accept()
            except OSError:
                return
            if self.cut_off:
                client.close()
                continue
            upstream = socket.create_connection(("127.0.0.1", self.up))
            self.socks += [client, upstream]
            for a, b in ((client, upstream), (upstream, client)):
                self._threading.Thread(target=self._pump, args=(a, b), daemon=True).start()

    @staticmethod
    def _pump(a, b):
        try:
            while data := a.recv(65536):
                b.sendall(data)
        except OSError:
            pass
        finally:
            for s in (a, b):
                try:
                    s.close()
                except OSError:
                    pass

    def cut(self):
        self.cut_off = True
        for s in self.socks:
            try:
                s.shutdown(2)
            except OSError:
                pass
        self.socks = []

    def mend(self):
        self.cut_off = False

    def close(self):
        self.cut()
        self.server.close()


def test_what_ended_while_the_page_was_away_is_told_on_reconnect(browser, start_daemon):
    d = start_daemon(autostart=False, sim_speed=20.0)
    d.wait_connected()
    link = Link(int(d.url.rsplit(":", 1)[1]))
    pages = []
    try:
        for viewport in (DESKTOP, PHONE):
            context = browser.new_context(viewport=viewport, permissions=["notifications"])
            context.add_init_script(RECORD)
            page = context.new_page()
            page.errors = []
            page.on("pageerror", lambda e, page=page: page.errors.append(str(e)))
            page.goto(f"http://127.0.0.1:{link.port}/")
            page.wait_for_function("document.getElementById('events-pill').textContent === 'live'")
            pages.append(page)
        jobs = {}
        for name, text in (("short", gcode_text(2500)), ("second", gcode_text(300)),
                           ("halts", gcode_text(50) + "M25\n" + gcode_text(20000))):
            r = d.post("/api/jobs", files={"gcode": (f"{name}.gcode", text.encode())})
            jobs[name] = r.json()["id"]
        assert d.post(f"/api/jobs/{jobs['short']}/start").status_code == 200
        for page in pages:
            page.wait_for_function("document.getElementById('p-state').textContent === 'printing'")
        link.cut()   # the page is cut off; the daemon prints on
        for page in pages:
            page.wait_for_function("document.body.classList.contains('daemon-lost')", timeout=15_000)
        # while away: the first print ends, and a second, new to the pages, is sent and ends
        d.wait_state(jobs["short"], "done", timeout=120)
        d.post(f"/api/jobs/{jobs['second']}/start")
        d.wait_state(jobs["second"], "done", timeout=120)
        # and a third pauses itself (its M25): a pause nobody on this page asked for
        d.post(f"/api/jobs/{jobs['halts']}/start")
        d.wait_state(jobs["halts"], "paused", timeout=120)
        link.mend()
        for page, tag in zip(pages, ("1280", "phone")):
            page.wait_for_function("!document.body.classList.contains('daemon-lost')", timeout=20_000)
            for name in ("short", "second"):
                page.wait_for_function("t => window.notes.some(n => n[0] === t)",
                                       arg=f"c5xd — {name}: done while this page was away")
                assert f"{name}: done while this page was away" in page.inner_text("#toasts")
            page.wait_for_function("t => window.notes.some(n => n[0] === t)",
                                   arg="c5xd — halts: paused while this page was away")
            assert "halts: paused while this page was away" in page.inner_text("#toasts")
            body = page.evaluate("window.notes.find(n => n[0].includes('short: done'))[1]")
            assert body.startswith("the print finished at "), body
            page.wait_for_function("document.getElementById('events-pill').textContent === 'live'", timeout=20_000)
            shot(page, f"away-told-{tag}")
            assert page.evaluate("window.notes.length") == 3   # told once each
            assert not page.errors, page.errors
    finally:
        for page in pages:
            page.context.close()
        link.close()
