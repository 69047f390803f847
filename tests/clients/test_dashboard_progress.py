"""One progress model in the page (real headless Chromium): the printer card, the job panel and
the queue show the same fraction, time left and finish clock, the daemon's (from the G-code's
time estimate), and the time left is right near the end of a job whose last lines are slow."""
from __future__ import annotations

import math
import re
import threading
import time

import requests

from tests.daemon.test_events import sse_events
from tests.daemon.test_progress import gcode

from .conftest import Daemon
from .test_dashboard import DESKTOP, PHONE, browser, pytestmark, shot  # noqa: F401 (fixtures)
from .test_dashboard_connection import open_live

FIGURES = """id => {
    const t = i => document.getElementById(i).textContent;
    const pill = document.querySelector(`li[data-id="${id}"] .pill`);
    return {card: t('p-job-pct'), panel: t('j-print-pct'), list: pill ? pill.textContent : null,
            cardLeft: t('p-job-left'), panelLeft: t('j-print-left'),
            cardEnds: t('p-job-ends'), panelEnds: t('j-print-ends'), state: t('j-state')};
}"""


def published(url: str) -> tuple[list[dict], threading.Event]:
    """Every print figure the daemon publishes from now on (its printer_status and
    print_progress events, which are what the page shows), with the moment it was published,
    until the event is set."""
    figures: list[dict] = []
    stop, started = threading.Event(), threading.Event()

    def follow():
        with requests.get(url + "/api/events?events=printer_status,print_progress",
                          stream=True, timeout=60) as resp:
            started.set()
            for ev in sse_events(resp):
                data = ev["data"]["data"]
                job = data.get("job") if ev["event"] == "printer_status" else data
                if job and job.get("progress") is not None:
                    figures.append({**job, "at": ev["data"]["time"]})
                if stop.is_set():
                    return
    threading.Thread(target=follow, daemon=True).start()
    started.wait(10)
    return figures, stop


def left_text(seconds: float) -> str:
    """A time left as the page writes it (m:ss, whole seconds, halves up as Math.round)."""
    s = max(0, math.floor(seconds + 0.5))
    return f"{s // 60}:{s % 60:02d} left"


def test_card_panel_and_queue_show_the_daemon_s_one_estimate(browser, tmp_path):
    d = Daemon(tmp_path / "state", sim_speed=5.0, autostart=False)
    try:
        d.wait_connected()
        pages = [open_live(browser, d.url, DESKTOP), open_live(browser, d.url, PHONE)]
        figures, stop = published(d.url)
        job = d.post("/api/jobs", files={"gcode": ("slow-end.gcode", gcode(1000, 400)),
                                          "print": (None, "true")}).json()
        for page in pages:
            page.locator(f'#recent-list li[data-id="{job["id"]}"] .name').click()
            page.wait_for_function("document.getElementById('j-state').textContent === 'printing'")
        samples, late, shown_all = 0, None, []
        shot_taken = False
        while True:
            status = d.get("/api/c5xd/printer").json()["job"]
            if status is None:
                break
            for page in pages:
                f = page.evaluate(FIGURES, job["id"])
                if f["state"] != "printing" or not f["cardLeft"] or "estimating" in f["cardLeft"]:
                    continue
                # one model: the same figures in all three places, at the same moment
                assert f["card"] == f["panel"] and f["list"] == f"printing {f['card']}", f
                assert f["cardLeft"] == f["panelLeft"] and re.fullmatch(r"\d+:\d\d left", f["cardLeft"]), f
                assert f["cardEnds"] == f["panelEnds"] and re.fullmatch(r"· ends \d\d:\d\d( [AP]M)?", f["cardEnds"]), f
                shown = float(f["card"].rstrip("%")) / 100
                shown_all.append((shown, f))
                samples += 1
                if shown > 0.8 and late is None:
                    late = (shown, f)
                if not shot_taken and shown > 0.3:
                    shot(page, "progress-1280")
                    shot(pages[1], "progress-phone")
                    shot_taken = True
            time.sleep(0.3)   # a look every 0.3 s of the print: the samples' spacing is the point
        # when the daemon said it was done, not when this loop next looked
        finished = d.wait_state(job["id"], "done")["finished"]
        stop.set()
        assert samples >= 6, samples
        # each time the page showed is the daemon's figure: one it published, fraction (to the
        # page's 0.1 %) and time left alike, judged however late a loaded machine's page shows it
        def source(shown, f):
            return [p for p in figures if abs(shown - p["progress"]) <= 0.0005 + 1e-9
                    and left_text(p["time_left"]) == f["cardLeft"]]
        for shown, f in shown_all:
            assert source(shown, f), (f, [(p["progress"], p["time_left"]) for p in figures])
        # the estimate near the end is the time that was really left, not a line-rate guess
        assert late is not None
        near_end = source(*late)[-1]
        really = finished - near_end["at"]
        assert abs(near_end["time_left"] - really) <= 2.5, (late, near_end, really)
        for page in pages:
            page.wait_for_function("document.getElementById('j-state').textContent === 'done'")
            assert page.inner_text("#j-print-pct") == "100.0%"
            assert not page.errors, page.errors
            page.context.close()
    finally:
        d.terminate()
