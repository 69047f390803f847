"""The dashboard in real headless Chromium against a real c5xd on the simulator.

What a person would check: a job uploaded through the page is previewed (the canvas shows the
part and coloured tool-paths), prints, pauses, resumes and finishes; a boundary clicked onto the
part is sliced; the page fits a desktop and a phone screen. Screenshots go to tests/artifacts/.
"""
from __future__ import annotations

import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from .conftest import ARTIFACTS, EXAMPLE, Daemon, gcode_text

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
DESKTOP = {"width": 1280, "height": 800}
PHONE = {"width": 390, "height": 844}

pytestmark = pytest.mark.skipif(not Path(CHROMIUM).exists() and not shutil.which("chromium"),
                                reason="Debian's chromium is not installed (apt-get install chromium)")


@pytest.fixture(scope="module")
def daemon(tmp_path_factory):
    # the shipped default: review, then print (each job waits at ready until started)
    d = Daemon(tmp_path_factory.mktemp("dash") / "state", sim_speed=2000.0, autostart=False)
    d.wait_connected()
    yield d
    d.terminate()


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM if Path(CHROMIUM).exists()
                              else shutil.which("chromium"), args=ARGS)
        yield b
        b.close()


@pytest.fixture
def printing_daemon(tmp_path):
    """A daemon of its own for a print the page pauses: at 2000 times real speed a job's moves
    take next to nothing (the buzzer's 18,577 lines, 130 s planned: 0.07 s), so how long it
    prints is how fast the link streams, and a faster stream ends it before a click's pause
    lands (6,000 lines once did, CI at load ~5). At 20 the moves set the time, whatever the link."""
    d = Daemon(tmp_path / "printing", sim_speed=20.0, autostart=False)
    d.wait_connected()
    yield d
    d.terminate()


@pytest.fixture
def open_page(browser, daemon):
    pages = []

    def open_(viewport=DESKTOP, on=None):
        context = browser.new_context(viewport=viewport)
        page = context.new_page()
        page.errors = []
        page.on("pageerror", lambda e: page.errors.append(str(e)))
        page.set_default_timeout(30_000)
        page.goto((on or daemon).url + "/")
        page.wait_for_function("document.getElementById('events-pill').textContent === 'live'")
        pages.append(page)
        return page
    yield open_
    for page in pages:
        errors = page.errors
        page.context.close()
        assert not errors, f"script errors on the page: {errors}"


def shot(page, name: str) -> None:
    page.screenshot(path=str(ARTIFACTS / f"dashboard-{name}.png"), full_page=True)


def canvas_stats(page, canvas_id: str) -> dict:
    """Share of the canvas not background, and how many pixels are strongly coloured (paths)."""
    return page.evaluate("""id => {
        const c = document.getElementById(id), w = c.width, h = c.height;
        const t = document.createElement('canvas'); t.width = w; t.height = h;
        const g = t.getContext('2d'); g.drawImage(c, 0, 0);
        const d = g.getImageData(0, 0, w, h).data;
        let drawn = 0, coloured = 0;
        for (let i = 0; i < d.length; i += 4) {
            const r = d[i], gg = d[i + 1], b = d[i + 2];
            if (Math.abs(r - 23) + Math.abs(gg - 26) + Math.abs(b - 31) > 30) drawn++;
            if (Math.max(r, gg, b) - Math.min(r, gg, b) > 60) coloured++;
        }
        return {drawn: drawn / (w * h), coloured, w, h};
    }""", canvas_id)


def watch_texts(page, *ids: str) -> None:
    """Record every text these elements show from now on (seen() reads them back)."""
    page.evaluate("""ids => { window.seenTexts = {};
        for (const id of ids) {
            const e = document.getElementById(id), texts = window.seenTexts[id] = [];
            new MutationObserver(() => texts.push(e.textContent)).observe(e, {childList: true, characterData: true, subtree: true});
        } }""", list(ids))


def seen(page, id_: str) -> list[str]:
    return page.evaluate("id => window.seenTexts[id]", id_)


def pause_queue(page) -> None:
    # the page goes live before its first look at the queue has answered
    page.wait_for_function("document.getElementById('q-state').textContent !== ''")
    if page.inner_text("#q-state") != "paused":
        page.click("#btn-q-pause")
    page.wait_for_function("document.getElementById('q-state').textContent === 'paused'")


def wait_job_state(page, *states: str, timeout: float = 90_000) -> str:
    page.wait_for_function("s => s.includes(document.getElementById('j-state').textContent)",
                           arg=list(states), timeout=timeout)
    return page.inner_text("#j-state")


def submit_form(page) -> str:
    page.evaluate("document.getElementById('f-result').textContent = ''")  # no stale answer
    page.click("#btn-submit")
    page.wait_for_function("/accepted/.test(document.getElementById('f-result').textContent)"
                           " || document.getElementById('f-result').textContent.length > 40")
    text = page.inner_text("#f-result")
    assert "accepted" in text, text
    return text.split()[1]


def test_upload_preview_print_pause_resume_done(open_page, printing_daemon):
    daemon = printing_daemon          # its 6.5 s of moves
    page = open_page(on=daemon)
    pause_queue(page)
    page.click("button[data-tab=new]")
    page.set_input_files("#f-mesh", str(EXAMPLE / "buzzer.stl"))
    page.set_input_files("#f-boundary", str(EXAMPLE / "boundary.json"))
    page.fill("#f-name", "from the page")
    watch_texts(page, "j-slice-left", "j-slice-pct", "j-print-left")
    job_id = submit_form(page)
    assert page.is_visible("#tab-job")
    assert wait_job_state(page, "ready", "failed") == "ready", page.inner_text("#j-reason")

    # The preview: the part and its tool-paths, coloured by width, with the legend's range.
    page.wait_for_function("c5x.views.job.layers.toolpath && !document.getElementById('j-legend').hidden")
    page.wait_for_timeout(300)
    stats = canvas_stats(page, "job-canvas")
    assert stats["drawn"] > 0.05, stats
    assert stats["coloured"] > 2000, stats
    assert "Coverage" in page.inner_text("#j-report")
    job = daemon.get(f"/api/jobs/{job_id}").json()
    widths = job["report"]["slicing"]["widths_mm"]
    assert page.inner_text("#j-wmin") == f"{widths['min']:.2f}"
    assert page.inner_text("#j-slice-pct") == "100.0%"
    # Slicing reports few steps (0.02 for most of it, then 0.7): once one past the start was
    # shown, the time left must have been too.
    if any(2.0 < float(t.rstrip("%")) < 100.0 for t in seen(page, "j-slice-pct") if t):
        assert any(re.fullmatch(r"\d+:\d\d left", t) for t in seen(page, "j-slice-left")), \
            (seen(page, "j-slice-pct"), seen(page, "j-slice-left"))
    shot(page, "preview-1280")

    # Orbit and zoom change the picture.
    before = page.evaluate("[c5x.views.job.yaw, c5x.views.job.dist]")
    box = page.locator("#job-canvas").bounding_box()
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.mouse.down()
    page.mouse.move(box["x"] + box["width"] / 2 + 120, box["y"] + box["height"] / 2 + 30, steps=5)
    page.mouse.up()
    page.mouse.wheel(0, -400)
    after = page.evaluate("[c5x.views.job.yaw, c5x.views.job.dist]")
    assert after[0] != before[0] and after[1] < before[1]

    # Review, then print: the sliced job waits, its Print button in front of the operator.
    page.wait_for_timeout(1500)
    assert page.inner_text("#j-state") == "ready" and page.inner_text("#p-state") == "idle"
    assert daemon.get(f"/api/jobs/{job_id}").json()["state"] == "ready"
    # the state folder's free space, as GET /api/c5xd/server says it; other tests on the same
    # disk write hundreds of MB a minute, so the page's figure is read fresh between two of ours
    assert re.match(r"[\d.]+ MB free of [\d.]+ MB", page.inner_text("#p-disk"))
    before = daemon.get("/api/c5xd/server").json()["disk"]["free"] / 1e6
    page.evaluate("renderDisk()")
    after = daemon.get("/api/c5xd/server").json()["disk"]["free"] / 1e6
    shown = float(page.inner_text("#p-disk").split()[0])
    assert min(before, after) - 1 <= shown <= max(before, after) + 1, (before, shown, after)
    assert page.is_visible("#btn-j-start") and page.inner_text("#btn-j-start") == "Print"
    print_pause_resume_done(page, daemon, job_id, "1280", start="#btn-j-start")


def print_pause_resume_done(page, daemon, job_id: str, tag: str, start: str = "#btn-q-start") -> None:
    """Start it from the page (the job's Print or the queue's start), pause and resume the
    print, and see it finish."""
    page.click(start)
    assert wait_job_state(page, "printing", "done") == "printing"
    page.click("#btn-pause")
    state = wait_job_state(page, "paused", "done", "failed", "cancelled")
    assert state == "paused", f"the job was {state} before the pause took: {page.inner_text('#j-reason')}"
    page.wait_for_function("document.getElementById('p-state').textContent === 'paused'")
    page.wait_for_timeout(500)  # lines already in the firmware's queue may still be acknowledged
    line = daemon.get(f"/api/jobs/{job_id}").json()["progress"]["line"]
    page.wait_for_timeout(1000)
    assert daemon.get(f"/api/jobs/{job_id}").json()["progress"]["line"] == line  # really paused
    assert page.is_enabled("#btn-resume") and not page.is_enabled("#btn-pause")
    shot(page, f"paused-{tag}")
    page.click("#btn-resume")
    state = wait_job_state(page, "done", "failed", "cancelled", timeout=120_000)
    assert state == "done", page.inner_text("#j-reason")
    assert page.inner_text("#j-print-pct") == "100.0%"
    if tag == "1280":  # the buzzer prints long enough for the daemon's estimate to show
        assert any(re.fullmatch(r"\d+:\d\d left", t) for t in seen(page, "j-print-left")), \
            seen(page, "j-print-left")
    page.wait_for_function("document.getElementById('p-state').textContent === 'idle'")
    shot(page, f"done-{tag}")


def submit_gcode_on_the_page(page, tmp_path, moves: int, name: str) -> str:
    """A G-code file submitted through the New job tab; its id once it is ready."""
    path = tmp_path / "plain.gcode"
    path.write_text(gcode_text(moves))
    page.click("button[data-tab=new]")
    page.check("input[name=kind][value=gcode]")
    page.set_input_files("#f-gcode", str(path))
    page.fill("#f-name", name)
    job_id = submit_form(page)
    assert wait_job_state(page, "ready") == "ready"
    return job_id


def test_gcode_job_through_the_page_prints_pauses_resumes_and_finishes(open_page, printing_daemon,
                                                                        tmp_path):
    daemon = printing_daemon
    page = open_page(PHONE, on=daemon)
    pause_queue(page)
    # 1,500 moves of 7 mm at 50 mm/s: 10.6 s of moves on this simulator, however fast the link
    job_id = submit_gcode_on_the_page(page, tmp_path, 1500, "plain from a phone")
    assert page.inner_text("#j-title") == "plain from a phone (gcode)"
    print_pause_resume_done(page, daemon, job_id, "phone")


def _surface_targets(radius: float, count: int, phase: float = 0.0) -> np.ndarray:
    """Points on the part's top at this radius: where a vertical ray from above meets it."""
    import trimesh
    mesh = trimesh.load(EXAMPLE / "buzzer.stl")
    a = phase + np.arange(count) * 2 * np.pi / count
    origins = np.column_stack([radius * np.cos(a), radius * np.sin(a), np.full(count, 100.0)])
    loc, ray, _ = mesh.ray.intersects_location(origins, np.tile([0.0, 0.0, -1.0], (count, 1)))
    top = np.full(count, -np.inf)
    np.maximum.at(top, ray, loc[:, 2])
    return np.column_stack([origins[:, :2], top])


def _polygon_area(points: np.ndarray) -> float:
    x, y = points[:, 0], points[:, 1]
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def test_draw_boundary_with_hole_on_the_part_and_slice(open_page, daemon):
    page = open_page()
    pause_queue(page)
    page.click("button[data-tab=new]")
    page.set_input_files("#f-mesh", str(EXAMPLE / "buzzer.stl"))
    page.wait_for_function("c5x.drawing.meshLoaded")
    page.click("#btn-draw")
    page.click("#tab-new .viewbtns button[data-look=top]")  # straight down onto the part
    assert page.evaluate("c5x.views.draw.pitch") > 1.5
    box = page.locator("#draw-canvas").bounding_box()

    def click_on_part(target):
        sp = page.evaluate("p => c5x.views.draw.project(p)", [float(v) for v in target])
        page.mouse.click(box["x"] + sp["x"], box["y"] + sp["y"])

    outer = _surface_targets(13.0, 8)
    hole = _surface_targets(5.0, 5, phase=0.3)
    for p in outer:
        click_on_part(p)
    page.click("#btn-hole")
    for p in hole:
        click_on_part(p)
    assert page.inner_text("#draw-status") == "Outer loop: 8 point(s); holes: 5 point(s)"
    loops = page.evaluate("c5x.drawing.loops")
    assert [len(loop) for loop in loops] == [8, 5]
    for drawn, wanted in ((loops[0], outer), (loops[1], hole)):
        err = np.linalg.norm(np.array(drawn) - wanted, axis=1)
        assert err.max() < 0.5, f"picked points stray {err.max():.2f} mm from where was clicked"
    page.wait_for_timeout(300)
    assert canvas_stats(page, "draw-canvas")["coloured"] > 30  # the loops are drawn
    shot(page, "boundary-drawn-1280")

    page.select_option("#f-pattern", "zigzag")
    page.fill("#f-width", "0.6")
    job_id = submit_form(page)
    assert wait_job_state(page, "ready", "failed") == "ready", page.inner_text("#j-reason")
    job = daemon.get(f"/api/jobs/{job_id}").json()
    assert job["settings"]["pattern"] == "zigzag" and job["settings"]["width"] == 0.6
    sent = daemon.get(f"/api/jobs/{job_id}/files/boundary").json()["boundaries"]
    assert np.allclose(sent[0], loops[0], atol=1e-3) and np.allclose(sent[1], loops[1], atol=1e-3)
    report = job["report"]["slicing"]
    planar = _polygon_area(outer) - _polygon_area(hole)
    # The region's area is measured on the dome, a few per cent above its plan area.
    assert 0.97 * planar < report["region_area_mm2"] < 1.15 * planar, (report["region_area_mm2"], planar)
    assert report["coverage"] > 0.9
    page.wait_for_function("c5x.views.job.layers.toolpath")
    page.wait_for_timeout(300)
    shot(page, "boundary-sliced-1280")
    assert canvas_stats(page, "job-canvas")["coloured"] > 1000


def test_gcode_upload_reorder_and_remove(open_page, daemon, tmp_path):
    page = open_page()
    pause_queue(page)
    ids = []
    for n in range(2):
        path = tmp_path / f"plain{n}.gcode"
        path.write_text(gcode_text(50))
        page.click("button[data-tab=new]")
        page.check("input[name=kind][value=gcode]")
        page.set_input_files("#f-gcode", str(path))
        page.fill("#f-name", "")
        ids.append(submit_form(page))
    page.wait_for_function("ids => ids.every(id => document.querySelector(`#q-list li[data-id='${id}']`))", arg=ids)
    order = lambda: [j["id"] for j in daemon.get("/api/queue").json()["jobs"]]
    first, second = order().index(ids[0]), order().index(ids[1])
    assert first < second
    page.click(f"#q-list li[data-id='{ids[1]}'] button[aria-label='move up']")
    page.wait_for_function("ids => { const li = [...document.querySelectorAll('#q-list li')].map(l => l.dataset.id);"
                           " return li.indexOf(ids[1]) < li.indexOf(ids[0]); }", arg=ids)
    assert order().index(ids[1]) < order().index(ids[0])
    page.on("dialog", lambda d: d.accept())
    for job_id in ids:
        page.click(f"#q-list li[data-id='{job_id}'] button[aria-label='remove']")
        page.wait_for_selector(f"#q-list li[data-id='{job_id}']", state="detached")
    assert not set(ids) & set(order())


def test_calibration_page_shows_offsets_and_residuals(open_page, daemon):
    first = daemon.post("/api/calibration", json={
        "offsets": {"tool_offsets": {"T0": [0.0, 0.0, 0.0]}}, "method": "manual",
        "residuals": {"rms_mm": 0.0123}}).json()
    second = daemon.post("/api/calibration", json={
        "offsets": {"tool_offsets": {"T0": [0.1, -0.2, 0.05]}}, "method": "manual",
        "residuals": {"rms_mm": 0.0456, "max_mm": 0.09}})
    assert second.status_code == 201, second.text
    page = open_page()
    page.click("button[data-tab=calibration]")
    page.wait_for_function("/#/.test(document.getElementById('cal-current').textContent)")
    offsets = page.inner_text("#cal-offsets")
    assert "tool_offsets.T0" in offsets and "0.1, -0.2, 0.05" in offsets
    assert "0.0456" in page.inner_text("#cal-residuals")
    assert "tool_z_offset" in page.inner_text("#cal-routines")
    page.click(f"#cal-history li:has-text('#{first['id']} ') button")
    page.wait_for_function("id => document.getElementById('cal-current').textContent.startsWith(`Current: #${id},`)",
                           arg=first["id"])
    assert "0.0123" in page.inner_text("#cal-residuals")
    assert daemon.get("/api/calibration").json()["current"]["id"] == first["id"]
    shot(page, "calibration-1280")


def test_probe_routine_run_from_the_page_shows_its_residuals(open_page, daemon):
    page = open_page()
    page.click("button[data-tab=calibration]")
    page.click("#cal-routines li:has-text('platter_centre') button")
    page.wait_for_function("/probe:platter_centre/.test(document.getElementById('cal-current').textContent)")
    assert "fit rms" in page.inner_text("#cal-current")
    cal = daemon.get("/api/calibration").json()["current"]
    assert cal["routine"] == "platter_centre"
    rows = page.locator("#cal-residuals tr")
    assert rows.count() >= 1 and "c_B" in page.inner_text("#cal-offsets")
    shown = [float(v) for v in page.inner_text("#cal-residuals td:nth-child(2)").split(",")]
    assert np.allclose(shown, cal["residuals"], atol=1e-6)
    shot(page, "calibration-probe-1280")


def test_console_sends_gcode_and_shows_the_reply(open_page):
    page = open_page()
    page.click("button[data-tab=console]")
    page.fill("#console-input", "M115")
    page.click("#console-form button")
    page.wait_for_function("/› M115/.test(document.getElementById('console-log').textContent)")
    page.wait_for_function("document.getElementById('console-log').textContent.split('\\n').length > 1")
    assert page.input_value("#console-input") == ""


@pytest.mark.parametrize("viewport", [DESKTOP, PHONE], ids=["1280x800", "phone-390x844"])
def test_layout_fits_and_key_controls_are_visible(open_page, viewport):
    page = open_page(viewport)
    width = viewport["width"]
    tag = f"{width}x{viewport['height']}"
    for tab, controls in (("job", ["#btn-pause", "#btn-q-start", "#btn-q-pause"]),
                          ("new", ["#f-mesh", "#btn-draw", "#btn-submit", "#draw-canvas"]),
                          ("console", ["#console-input"]),
                          ("calibration", ["#cal-offsets"])):
        page.click(f"button[data-tab={tab}]")
        overflow = page.evaluate("document.documentElement.scrollWidth")
        assert overflow <= width, f"{tab} tab is {overflow} px wide in a {width} px viewport"
        for sel in ["nav button[data-tab=job]", "nav button[data-tab=new]", *controls]:
            loc = page.locator(sel)
            loc.scroll_into_view_if_needed()
            assert loc.is_visible(), f"{sel} is not visible on the {tab} tab at {tag}"
            b = loc.bounding_box()
            assert b["x"] >= 0 and b["x"] + b["width"] <= width + 0.5, f"{sel} sticks out at {tag}"
        page.evaluate("window.scrollTo(0, 0)")
        shot(page, f"{tab}-{tag}")
    # The preview canvas keeps a usable size on a phone.
    page.click("button[data-tab=new]")
    b = page.locator("#draw-canvas").bounding_box()
    assert b["width"] >= min(300, width - 40) and b["height"] >= 250
    assert math.isclose(page.evaluate("window.innerWidth"), width)


def test_dashboard_with_an_api_key(browser, start_daemon, tmp_path):
    key = "dash-key-0123456"
    config = tmp_path / "keyed.yaml"
    config.write_text(f"auth:\n  api_keys: [{key}]\n")
    d = start_daemon("--config", str(config))
    # the page's own files are open (they hold no data); what it asks the API is not
    assert d.get("/dashboard/").status_code == 200 and d.get("/dashboard/app.js").status_code == 200
    assert d.get("/api/status").status_code == 401
    assert d.post("/dashboard/").status_code in (401, 405)
    context = browser.new_context(viewport=DESKTOP)
    page = context.new_page()
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(f"{d.url}/?api_key={key}")  # / redirects to /dashboard/, keeping the key
    page.wait_for_function("document.getElementById('events-pill').textContent === 'live'")
    page.wait_for_function("document.getElementById('p-connection').textContent.startsWith('connected')")
    assert page.url.startswith(f"{d.url}/dashboard/?api_key=")
    assert page.is_hidden("#key-form")
    context.close()

    # Opened without the key: the page asks for it, a wrong one is refused, the right one kept.
    context = browser.new_context(viewport=DESKTOP)
    page = context.new_page()
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(f"{d.url}/dashboard/")
    page.wait_for_selector("#key-form", state="visible")
    assert "API key is required" in page.inner_text("#key-why")
    page.fill("#key-input", "not-the-key")
    page.click("#key-save")
    page.wait_for_selector("#key-form", state="visible")
    page.wait_for_function("document.getElementById('key-why').textContent.includes('not valid')")
    page.fill("#key-input", key)
    page.click("#key-save")
    page.wait_for_function("document.getElementById('p-connection').textContent.startsWith('connected')")
    page.wait_for_function("document.getElementById('events-pill').textContent === 'live'")
    assert page.is_hidden("#key-form") and "api_key" not in page.url
    page.reload()   # remembered by this browser
    page.wait_for_function("document.getElementById('p-connection').textContent.startsWith('connected')")
    assert page.is_hidden("#key-form")
    context.close()
    assert not errors, errors


def test_a_refused_submission_says_why_on_the_page(open_page, tmp_path):
    page = open_page()
    far = tmp_path / "far.json"
    far.write_text('{"boundaries": [[[0, 0, 40], [5, 0, 40], [0, 5, 40]]]}')
    page.click("button[data-tab=new]")
    page.set_input_files("#f-mesh", str(EXAMPLE / "buzzer.stl"))
    page.set_input_files("#f-boundary", str(far))
    page.click("#btn-submit")
    page.wait_for_function("!/Uploading/.test(document.getElementById('f-result').textContent)"
                           " && document.getElementById('f-result').textContent")
    text = page.inner_text("#f-result")
    assert "boundary" in text and "loop 0" in text and "point 0" in text, text
    assert page.is_visible("#notice") and page.inner_text("#notice") == text
    assert page.is_enabled("#btn-submit")
    # Nothing to submit at all: the page says what is missing without asking the daemon.
    page.set_input_files("#f-mesh", [])
    page.click("#btn-submit")
    page.wait_for_function("document.getElementById('notice').textContent === 'Choose a mesh file.'")


def _keep_polling(url: str) -> tuple[dict, "threading.Event", "threading.Thread"]:
    """What an app does after asking for a key: poll its Location until the answer."""
    import threading

    import requests
    r = requests.post(url + "/plugin/appkeys/request", json={"app": "Home Assistant", "user": "admin"},
                      timeout=10)
    assert r.status_code == 201
    poll, result, stop = r.headers["Location"], {}, threading.Event()

    def run():
        while not stop.is_set():
            answer = requests.get(poll, timeout=10)
            if answer.status_code != 202:
                result["answer"] = answer
                return
            stop.wait(0.5)   # the app asks again, or the test is over
    t = threading.Thread(target=run, daemon=True)
    t.start()
    return result, stop, t


def test_an_app_asking_for_access_is_allowed_or_denied_on_the_page(open_page, daemon):
    page = open_page()
    for decision, button in ((True, "button.allow"), (False, "button.deny")):
        result, stop, poller = _keep_polling(daemon.url)
        try:
            card = page.locator("#appkeys-card")
            card.wait_for(state="visible")
            text = card.inner_text()
            assert "Home Assistant asks for access" in text and "for admin" in text
            assert card.locator("button.allow").is_visible() and card.locator("button.deny").is_visible()
            if decision:
                shot(page, "appkeys")
            card.locator(button).click()
            poller.join(15)
        finally:
            stop.set()
        answer = result["answer"]
        if decision:
            assert answer.status_code == 200 and len(answer.json()["api_key"]) > 20
        else:
            assert answer.status_code == 404
        page.wait_for_function("document.getElementById('appkeys-card').hidden")
    keys = daemon.get("/api/c5xd/appkeys").json()["keys"]
    assert [k["app"] for k in keys] == ["Home Assistant"]  # the allowed one only
    apps = page.locator("#apps-card")
    apps.wait_for(state="visible")
    assert "Home Assistant (admin)" in apps.inner_text()
    page.on("dialog", lambda d: d.accept())
    apps.locator("button.revoke").click()
    page.wait_for_function("document.getElementById('apps-card').hidden")
    assert daemon.get("/api/c5xd/appkeys").json()["keys"] == []


def test_a_stored_upload_is_printed_from_the_page(open_page, daemon):
    import requests
    page = open_page()
    r = requests.post(daemon.url + "/api/files/local", timeout=30,
                      files={"file": ("stored-from-slicer.gcode", gcode_text().encode())})
    assert r.status_code == 201 and r.json()["job"]["stored"] is True
    job_id = r.json()["job"]["id"]
    item = page.locator(f'#recent-list li[data-id="{job_id}"]')
    item.wait_for()
    assert "stored" in item.inner_text()
    item.locator(".name").click()
    page.locator("#btn-j-start").wait_for(state="visible")
    page.click("#btn-j-start")
    assert wait_job_state(page, "done") == "done"
    assert page.locator("#btn-j-start").is_hidden()


def test_on_a_phone_the_job_tab_shows_preview_and_report_first(open_page, daemon):
    from tests.daemon.conftest import FAST_SETTINGS, conformal_files
    job = daemon.post("/api/jobs", files=conformal_files(settings=FAST_SETTINGS)).json()
    daemon.wait_state(job["id"], ("ready", "failed"), timeout=120)
    page = open_page(PHONE)
    page.locator(f'li[data-id="{job["id"]}"] .name').click()
    page.wait_for_function("c5x.views.job.layers.toolpath")
    page.wait_for_function("document.getElementById('j-report').textContent.includes('Coverage')")
    page.evaluate("window.scrollTo(0, 0)")
    top = lambda sel: page.locator(sel).bounding_box()["y"]
    # the preview and the report come before the printer card, the queue and the job list
    for first in ("#job-canvas", "#j-report"):
        for later in ("#printer-card", "#queue-card", "#recent-list"):
            assert top(first) < top(later), f"{first} is below {later} on a phone"
    assert top("#job-canvas") < 844, "the preview does not start on the first screen"
    shot(page, "job-first-phone")
