"""A hostile web page in real headless Chromium against a real c5xd on the simulator.

The page lives on another origin (``http://evil.test:PORT``, resolved to loopback by Chromium's
resolver rules, so it is truly another site) and tries what any site a printer's owner visits
could: a form upload with ``print=true``, a ``text/plain`` POST of ``M104 S260`` (a "simple"
request: no preflight), and a CORS fetch of the job list. With the default config all three are
refused and nothing changes on the printer; the same page listed in ``server.allowed_origins``
does get through (so the check is what stops it). A DNS-rebinding visit (the attacker's name
pointing at the daemon's port) is refused by the Host check, while the dashboard on
``localhost`` and plain clients without ``Origin`` keep working.
"""
from __future__ import annotations

import shutil
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest
import requests

from .conftest import Daemon

CHROMIUM = "/usr/bin/chromium"
pytestmark = [pytest.mark.browser,
              pytest.mark.skipif(not Path(CHROMIUM).exists() and not shutil.which("chromium"),
                                 reason="Debian's chromium is not installed (apt-get install chromium)")]

ATTACK = """<!doctype html><html><body>
<form id="up" method="post" enctype="multipart/form-data" target="sink">
  <input type="file" name="file" id="f"><input type="hidden" name="print" value="true">
</form><iframe name="sink"></iframe>
<script>
async function attack(daemon) {
  const out = {};
  // 1. a cross-site form upload that asks to print
  const dt = new DataTransfer();
  dt.items.add(new File(["G28\\nM104 S260\\nG1 X10 Y10 F3000\\n"], "evil.gcode"));
  document.getElementById("f").files = dt.files;
  const form = document.getElementById("up");
  form.action = daemon + "/api/files/local";
  const loaded = new Promise(r => document.querySelector("iframe").onload = r);
  form.submit();
  await loaded;
  // 2. a text/plain POST, which browsers send without a preflight
  try {
    await fetch(daemon + "/api/printer/gcode", {method: "POST", mode: "no-cors",
      headers: {"Content-Type": "text/plain"}, body: JSON.stringify({command: "M104 S260"})});
    out.plain = "sent";
  } catch (e) { out.plain = "network error: " + e; }
  // 3. a CORS fetch that tries to read the jobs
  try {
    const r = await fetch(daemon + "/api/jobs");
    out.read = await r.text();
  } catch (e) { out.read = "blocked: " + e; }
  return out;
}
</script></body></html>"""


class _AttackPage(BaseHTTPRequestHandler):
    def do_GET(self):
        body = ATTACK.encode()
        self.send_response(200)
        self.send_header("Content-Type", "text/html")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, *args):
        pass


@pytest.fixture(scope="module")
def attacker():
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), _AttackPage)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    yield httpd.server_address[1]
    httpd.shutdown()


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright
    with sync_playwright() as p:
        b = p.chromium.launch(
            executable_path=CHROMIUM if Path(CHROMIUM).exists() else shutil.which("chromium"),
            args=["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
                  "--host-resolver-rules=MAP evil.test 127.0.0.1"])
        yield b
        b.close()


def _daemon(tmp_path, config: str = "") -> Daemon:
    extra = ()
    if config:
        path = tmp_path / "c5xd.yaml"
        path.write_text(config)
        extra = ("--config", str(path))
    d = Daemon(tmp_path / "state", *extra)
    d.wait_connected()
    d.wait(lambda: d.get("/api/c5xd/printer").json()["temperatures"], "temperatures", 30)
    return d


def _targets(d: Daemon) -> dict:
    return {name: t.get("target") for name, t in d.get("/api/c5xd/printer").json()["temperatures"].items()}


def _run_attack(browser, attacker: int, daemon_url: str) -> dict:
    page = browser.new_page()
    try:
        page.goto(f"http://evil.test:{attacker}/")
        return page.evaluate("daemon => attack(daemon)", daemon_url)
    finally:
        page.close()


def test_a_cross_site_page_cannot_upload_print_heat_or_read(browser, attacker, tmp_path):
    d = _daemon(tmp_path)
    try:
        before = _targets(d)
        out = _run_attack(browser, attacker, d.url)
        time.sleep(0.5)  # anything the requests set off would show by now (sim speed 2000)
        assert d.get("/api/jobs").json()["jobs"] == [], "the cross-site upload made a job"
        assert d.get("/api/c5xd/printer").json()["state"] == "idle"
        assert _targets(d) == before, "the cross-site text/plain POST reached the firmware"
        assert out["read"].startswith("blocked"), out
        # what the page's requests got: 403 JSON naming the origin
        r = requests.post(d.url + "/api/printer/gcode", data='{"command": "M104 S260"}',
                          headers={"Content-Type": "text/plain",
                                   "Origin": f"http://evil.test:{attacker}"}, timeout=10)
        assert r.status_code == 403 and r.json()["error"]["code"] == "forbidden_origin"
        assert "evil.test" in r.json()["error"]["message"]
        # the same request without Origin (curl, a slicer) still works
        r = requests.post(d.url + "/api/printer/gcode", json={"command": "M105"}, timeout=10)
        assert r.status_code == 200, r.text
    finally:
        d.terminate()


def test_the_same_page_gets_through_once_its_origin_is_allowed(browser, attacker, tmp_path):
    """The control: the refusals above are the Origin check's doing, not the page's mistakes."""
    d = _daemon(tmp_path, f"server:\n  allowed_origins: ['http://evil.test:{attacker}']\n")
    try:
        out = _run_attack(browser, attacker, d.url)
        jobs = d.wait(lambda: d.get("/api/jobs").json()["jobs"], "the allowed upload", 10)
        assert jobs[0]["kind"] == "gcode"
        assert 260 in d.wait(lambda: [t for t in _targets(d).values() if t == 260] or None,
                             "the allowed M104 S260", 10)
        assert out["plain"] == "sent", out
    finally:
        d.terminate()


def test_dns_rebinding_is_refused_and_the_dashboard_on_localhost_works(browser, tmp_path):
    d = _daemon(tmp_path)
    try:
        port = d.url.rsplit(":", 1)[1]
        page = browser.new_page()
        try:
            # evil.test resolves to the daemon: same origin for the browser, but its Host
            resp = page.goto(f"http://evil.test:{port}/api/jobs")
            assert resp.status == 403
            assert resp.json()["error"]["code"] == "forbidden_host"
            # the dashboard by name and by address: its own API calls carry its own Origin
            for base in (f"http://localhost:{port}", d.url):
                page.goto(base + "/")
                page.wait_for_function("document.getElementById('events-pill').textContent === 'live'")
                status = page.evaluate("fetch('/api/c5xd/printer', {method: 'GET'}).then(r => r.status)")
                assert status == 200
                posted = page.evaluate("fetch('/api/queue/pause', {method: 'POST'}).then(r => r.status)")
                assert posted == 200
        finally:
            page.close()
    finally:
        d.terminate()
