"""A front end served from another origin: CORS as Moonraker gives its ``cors_domains``
(c5xd's ``server.allowed_origins``), checked against both servers, and a page in Chromium that
reads c5xd over HTTP and authenticates its websocket inside it (``identify``'s ``api_key``),
which a browser's page must do: it cannot put a key on the upgrade request."""
from __future__ import annotations

import pytest
import requests

from tests.moonraker.stack import free_port
from tests.waiting import wait_until
from .conftest import moonraker_stack, static_site
from .test_mainsail import CHROMIUM_MISSING, browser  # noqa: F401  (the module's Chromium)

KEY = "cors-test-key-1"


@pytest.fixture
def page_port():
    return free_port()


@pytest.fixture
def c5xd_cors(make_daemon, page_port):
    d = make_daemon(**{"server.allowed_origins": [f"http://127.0.0.1:{page_port}"]})
    d.wait_connected()
    return d.url


@pytest.fixture
def moonraker_cors(moonraker_stack_env, tmp_path, page_port):
    with moonraker_stack(moonraker_stack_env, tmp_path / "stack",
                         cors_origin=f"http://127.0.0.1:{page_port}") as stack:
        yield stack.url


@pytest.fixture(params=["c5xd", pytest.param("moonraker", marks=pytest.mark.firmware)])
def cors_url(request):
    return request.getfixturevalue(f"{request.param}_cors")


def test_cors_for_an_allowed_origin(cors_url, page_port):
    origin = f"http://127.0.0.1:{page_port}"
    # the browser's preflight before a request with a key header or a JSON body
    for path, method, headers in (("/server/info", "GET", "x-api-key"),
                                  ("/printer/gcode/script", "POST", "content-type")):
        pre = requests.options(cors_url + path, timeout=30, headers={
            "Origin": origin, "Access-Control-Request-Method": method,
            "Access-Control-Request-Headers": headers})
        assert pre.status_code == 204, (path, pre.status_code, pre.text)
        assert pre.headers["Access-Control-Allow-Origin"] == origin
        assert method in pre.headers["Access-Control-Allow-Methods"]
        assert headers.lower() in pre.headers["Access-Control-Allow-Headers"].lower()
    got = requests.get(cors_url + "/server/info", headers={"Origin": origin}, timeout=30)
    assert got.status_code == 200 and got.headers["Access-Control-Allow-Origin"] == origin
    # an error is readable by the page too
    missing = requests.get(cors_url + "/server/files/metadata?filename=no_such.gcode",
                           headers={"Origin": origin}, timeout=30)
    assert missing.status_code == 404
    assert missing.headers["Access-Control-Allow-Origin"] == origin
    # another site's page gets no leave to read anything
    other = requests.get(cors_url + "/server/info", headers={"Origin": "http://evil.example"},
                         timeout=30)
    assert "Access-Control-Allow-Origin" not in other.headers
    plain = requests.get(cors_url + "/server/info", timeout=30)   # no Origin: no CORS
    assert "Access-Control-Allow-Origin" not in plain.headers


# -- in the browser -----------------------------------------------------------------------
PAGE = """<!doctype html><title>front end</title><script>
async function tryAll(base, key) {
  const out = {};
  try {
    const r = await fetch(base + "/server/info", {headers: {"X-Api-Key": key}});
    const body = await r.json();
    out.http = r.status + ": " + (body.result ? body.result.klippy_state : body.error.message);
  } catch (e) { out.http = "blocked: " + e.name; }
  out.socket = await new Promise((done) => {
    const ws = new WebSocket(base.replace("http", "ws") + "/websocket");
    const answers = {};
    ws.onopen = () => {
      ws.send(JSON.stringify({jsonrpc: "2.0", id: 1, method: "server.info"}));
      ws.send(JSON.stringify({jsonrpc: "2.0", id: 2, method: "server.connection.identify",
        params: {client_name: "page", version: "1", type: "web", url: "http://x", api_key: key}}));
      ws.send(JSON.stringify({jsonrpc: "2.0", id: 3, method: "server.info"}));
    };
    ws.onmessage = (m) => {
      const msg = JSON.parse(m.data);
      if (msg.id) answers[msg.id] = msg.error ? "error: " + msg.error.message
                                               : (msg.result.klippy_state || "identified");
      if (answers[1] && answers[2] && answers[3]) { ws.close(); done(answers); }
    };
    ws.onerror = () => done({error: "socket failed"});
  });
  return out;
}
</script>"""


@pytest.fixture
def page_site(tmp_path, page_port):
    site = tmp_path / "site"
    site.mkdir()
    (site / "index.html").write_text(PAGE)
    with static_site(site, page_port) as url:
        yield url


def _connected(d) -> None:
    wait_until(lambda: d.get("/api/c5xd/printer", headers={"X-Api-Key": KEY}).json(),
               "the printer connected", 30, until=lambda s: s["connection"] == "connected")


@CHROMIUM_MISSING
def test_a_page_on_another_origin_authenticates_in_the_socket(browser, page_site, make_daemon,
                                                              page_port):
    """The page's fetch with a key needs CORS (its preflight); its socket opens without a key
    and is answered only after identify names one."""
    allowed = make_daemon(**{"server.allowed_origins": [f"http://127.0.0.1:{page_port}"],
                             "auth.api_keys": [KEY], "auth.trusted_networks": []})
    _connected(allowed)
    page = browser.new_page()
    try:
        page.goto(page_site)
        out = page.evaluate("([base, key]) => tryAll(base, key)", [allowed.url, KEY])
        assert out["http"] == "200: ready", out
        assert out["socket"] == {"1": "error: Unauthorized", "2": "identified", "3": "ready"}, out
        wrong = page.evaluate("([base, key]) => tryAll(base, key)", [allowed.url, "wrong-key"])
        assert wrong["http"].startswith("401: "), wrong   # refused, and the page may read why
        assert wrong["socket"]["2"].startswith("error") and wrong["socket"]["3"] == \
            "error: Unauthorized", wrong
    finally:
        page.close()


@CHROMIUM_MISSING
def test_a_page_from_an_origin_not_allowed_reads_nothing(browser, page_site, make_daemon):
    d = make_daemon(**{"auth.api_keys": [KEY], "auth.trusted_networks": []})
    _connected(d)
    page = browser.new_page()
    try:
        page.goto(page_site)
        out = page.evaluate("([base, key]) => tryAll(base, key)", [d.url, KEY])
        assert out["http"].startswith("blocked"), out
        assert out["socket"] == {"error": "socket failed"}, out   # the Origin check: 403
    finally:
        page.close()
