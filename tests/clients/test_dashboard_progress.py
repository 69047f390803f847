"""One progress model in the page (real headless Chromium): the printer card, the job panel and
the queue show the same fraction, time left and finish clock, the daemon's (from the G-code's
time estimate), and the time left is right near the end of a job whose last lines are slow."""
from __future__ import annotations

import re
import time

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


def test_card_panel_and_queue_show_the_daemon_s_one_estimate(browser, tmp_path):
    d = Daemon(tmp_path / "state", sim_speed=5.0, autostart=False)
    try:
        d.wait_connected()
        pages = [open_live(browser, d.url, DESKTOP), open_live(browser, d.url, PHONE)]
        job = d.post("/api/jobs", files={"gcode": ("slow-end.gcode", gcode(1000, 400)),
                                          "print": (None, "true")}).json()
        for page in pages:
            page.locator(f'#recent-list li[data-id="{job["id"]}"] .name').click()
            page.wait_for_function("document.getElementById('j-state').textContent === 'printing'")
        samples, late = 0, None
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
                assert abs(shown - status["progress"]) < 0.08, (f, status)   # read a moment apart
                samples += 1
                if shown > 0.8 and late is None:
                    late = (time.monotonic(), f["cardLeft"])
                if not shot_taken and shown > 0.3:
                    shot(page, "progress-1280")
                    shot(pages[1], "progress-phone")
                    shot_taken = True
            time.sleep(0.3)
        finished = time.monotonic()
        assert samples >= 6, samples
        # the estimate near the end is the time that was really left, not a line-rate guess
        assert late is not None
        m, sec = (int(v) for v in late[1].split()[0].split(":"))
        assert abs((m * 60 + sec) - (finished - late[0])) <= 2.5, (late, finished - late[0])
        for page in pages:
            page.wait_for_function("document.getElementById('j-state').textContent === 'done'")
            assert page.inner_text("#j-print-pct") == "100.0%"
            assert not page.errors, page.errors
            page.context.close()
    finally:
        d.terminate()
