"""Connection truth, in real headless Chromium: the daemon killed mid-print (SIGKILL, the real
process) and the printer disconnected. The page says plainly what is lost and since when,
greys what it last knew, disables what cannot work, never shows a raw fetch error, and recovers
by itself when the daemon comes back on the same port.
"""
from __future__ import annotations

import socket

import requests

from .conftest import Daemon, gcode_text
from .test_dashboard import DESKTOP, PHONE, browser, pytestmark, shot  # noqa: F401 (fixtures)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def open_live(browser, url: str, viewport: dict):
    page = browser.new_context(viewport=viewport).new_page()
    page.errors = []
    page.on("pageerror", lambda e: page.errors.append(str(e)))
    page.set_default_timeout(30_000)
    page.goto(url + "/")
    page.wait_for_function("document.getElementById('events-pill').textContent === 'live'")
    return page


LOST_CHECK = """() => {
    const b = document.getElementById('conn-banner');
    return !b.hidden && b.textContent.includes('No connection to the c5xd daemon');
}"""


def test_daemon_killed_mid_print_says_so_and_recovers(browser, tmp_path):
    port = free_port()
    state = tmp_path / "state"
    d = Daemon(state, "--port", str(port), sim_speed=5.0, autostart=False)
    try:
        d.wait_connected()
        r = d.post("/api/jobs", files={"gcode": ("long.gcode", gcode_text(20000).encode()),
                                        "print": (None, "true")})
        assert r.status_code == 201, r.text
        job_id = r.json()["id"]
        pages = [open_live(browser, d.url, DESKTOP), open_live(browser, d.url, PHONE)]
        for page in pages:
            page.wait_for_function("document.getElementById('p-state').textContent === 'printing'")
            page.wait_for_function("document.getElementById('j-state').textContent === 'printing'")
            assert page.is_enabled("#btn-pause") and page.is_enabled("#btn-cancel")
        d.kill()   # SIGKILL: no goodbye on the event stream, no answer to anything

        for page, tag in zip(pages, ("1280", "phone")):
            page.wait_for_function(LOST_CHECK, timeout=15_000)
            banner = page.inner_text("#conn-banner")
            assert " since " in banner and "last known" in banner, banner
            assert "this page's last contact with it, by this page's clock" in banner, banner
            # nothing that needs the daemon can be pressed
            for sel in ("#btn-pause", "#btn-resume", "#btn-cancel", "#btn-estop", "#btn-connect",
                        "#btn-q-start", "#btn-j-cancel", "#btn-submit"):
                assert page.is_disabled(sel), f"{sel} is enabled with the daemon gone ({tag})"
            # the last known values are greyed, the pill no longer says the printer prints
            assert page.evaluate("getComputedStyle(document.querySelector('main')).filter").startswith("grayscale")
            pill = page.inner_text("#printer-pill")
            assert pill.startswith("printer unknown") and "last known: printing" in pill, pill
            assert "bad" in page.get_attribute("#printer-pill", "class")
            assert "left" not in page.inner_text("#p-job-left") or "unknown" in page.inner_text("#p-job-left")
            # an action tried anyway answers in words, not the browser's "Failed to fetch"
            message = page.evaluate("api('POST', '/api/printer/pause').then(() => 'answered', e => e.message)")
            assert message.startswith("No answer from the c5xd daemon"), message
            # even a control forced on says it in words (forced and pressed in one turn: the
            # banner's once-a-second refresh turns it off again)
            page.evaluate("(b => { b.disabled = false; b.click(); })(document.getElementById('btn-pause'))")
            page.wait_for_selector("#notice", state="visible")
            assert "No answer from the c5xd daemon" in page.inner_text("#notice")
            assert "Failed to fetch" not in page.inner_text("body")
            page.wait_for_timeout(1200)   # the "since" stays, the "ago" counts on
            assert page.inner_text("#conn-banner").split(" since ")[1][:8] == banner.split(" since ")[1][:8]
            shot(page, f"daemon-lost-{tag}")

        d2 = Daemon(state, "--port", str(port), sim_speed=200.0, autostart=False)
        try:
            for page, tag in zip(pages, ("1280", "phone")):
                page.wait_for_function("document.getElementById('conn-banner').hidden", timeout=20_000)
                page.wait_for_function("document.getElementById('events-pill').textContent === 'live'")
                assert not page.evaluate("document.body.classList.contains('daemon-lost')")
                assert page.is_hidden("#notice")   # the outage's "no answer" went with it
                # the truth after the restart: the interrupted print failed, saying why
                page.wait_for_function("document.getElementById('j-state').textContent === 'failed'")
                assert "daemon" in page.inner_text("#j-reason")
                page.wait_for_function("document.getElementById('p-state').textContent === 'idle'")
                assert page.is_enabled("#btn-submit") and page.is_enabled("#btn-connect")
                assert page.is_disabled("#btn-pause")
                assert d2.get(f"/api/jobs/{job_id}").json()["state"] == "failed"
                shot(page, f"daemon-back-{tag}")
                assert not page.errors, page.errors
        finally:
            d2.terminate()
    finally:
        if d.proc.poll() is None:
            d.terminate()


def test_printer_disconnected_says_so_and_recovers(browser, start_daemon):
    d = start_daemon(autostart=False)
    d.wait_connected()
    page = open_live(browser, d.url, DESKTOP)
    page.wait_for_function("document.getElementById('p-connection').textContent.startsWith('connected')")
    assert page.is_hidden("#conn-banner")
    r = requests.post(d.url + "/api/connection", json={"command": "disconnect"}, timeout=10)
    assert r.status_code == 204, r.text
    page.wait_for_function("!document.getElementById('conn-banner').hidden")
    banner = page.inner_text("#conn-banner")
    assert banner.startswith("The printer is not connected") and " since " in banner, banner
    # the daemon's record of when the link went, by its clock: a page opened afterwards, which
    # never saw the printer connected, says the same moment
    since = d.get("/api/c5xd/printer").json()["connection_since"]
    told = page.evaluate("t => new Date(t * 1000).toLocaleTimeString()", since)
    assert f"since {told} by the daemon's clock" in banner, (banner, told)
    page.wait_for_timeout(1500)
    later = open_live(browser, d.url, PHONE)
    later.wait_for_function("!document.getElementById('conn-banner').hidden")
    assert f"since {told} by the daemon's clock" in later.inner_text("#conn-banner")
    shot(later, "printer-lost-phone")
    later.context.close()
    assert page.evaluate("document.body.classList.contains('printer-lost')")
    for sel in ("#btn-estop", "#btn-pause", "#console-input"):
        assert page.is_disabled(sel), sel
    assert page.is_enabled("#btn-connect") and page.is_enabled("#btn-submit")
    # the last known values stay, greyed and said to be so
    assert "(last known)" in page.inner_text("#p-temps") and "—" not in page.inner_text("#p-axes")
    shot(page, "printer-lost-1280")
    page.click("#btn-connect")
    page.wait_for_function("document.getElementById('conn-banner').hidden")
    assert page.is_enabled("#btn-estop") and page.is_enabled("#console-input")
    assert not page.errors, page.errors
    page.context.close()
