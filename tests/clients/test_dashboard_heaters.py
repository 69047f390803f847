"""Heaters in the page (real headless Chromium): every heater by its configured name, the tool in
use marked, set and off from the page, refused (disabled) while a job prints, and a live graph."""
from __future__ import annotations

import time

from tests.waiting import wait_until

from .conftest import gcode_text
from .test_dashboard import DESKTOP, PHONE, browser, canvas_stats, pytestmark, shot  # noqa: F401
from .test_dashboard_connection import open_live


def row(page, name: str) -> str:
    return page.inner_text(f'#p-temps tr[data-heater="{name}"]')


def test_heaters_by_name_set_off_guarded_and_graphed(browser, start_daemon):
    # heating at 8 °C/s times the speed: at 50x the tool is at 200 °C within half a second,
    # before a status poll can show it heating
    d = start_daemon(autostart=False, sim_speed=2.0)
    status = d.wait_connected()
    names = list(status["heaters"])
    tool = next(n for n in names if status["heaters"][n]["tool"] is not None)
    page = open_live(browser, d.url, DESKTOP)
    page.wait_for_selector(f'#p-temps tr[data-heater="{tool}"]')
    assert [page.get_attribute(r, "data-heater") for r in ["#p-temps tr"]] and \
        page.evaluate("[...document.querySelectorAll('#p-temps tr')].map(r => r.dataset.heater)") == names
    # set the tool from the page: it heats, and the page says so
    page.fill(f'#p-temps tr[data-heater="{tool}"] input', "200")
    page.click(f'#p-temps tr[data-heater="{tool}"] .set-btn')
    page.wait_for_function("n => document.querySelector(`#p-temps tr[data-heater='${n}']`).textContent.includes('/ 200 °C')", arg=tool)
    page.wait_for_function("n => document.querySelector(`#p-temps tr[data-heater='${n}']`).textContent.includes('heating')", arg=tool)
    assert d.get("/api/c5xd/printer").json()["heaters"][tool]["target"] == 200
    # a few samples on the graph (one a poll; a loaded machine polls late)
    wait_until(lambda: canvas_stats(page, "heater-graph")["coloured"], "a graph of a few samples",
               20, 0.25, until=lambda coloured: coloured > 50)
    # the tool in use is marked
    tool_no = status["heaters"][tool]["tool"]
    assert d.post("/api/printer/gcode", json={"command": f"T{tool_no}"}).status_code == 200
    page.wait_for_function("n => document.querySelector(`#p-temps tr[data-heater='${n}']`).textContent.includes('in use')", arg=tool)
    shot(page, "heaters-1280")
    phone = open_live(browser, d.url, PHONE)
    phone.wait_for_selector(f'#p-temps tr[data-heater="{tool}"]')
    phone.wait_for_timeout(1200)
    b = phone.locator("#p-temps").bounding_box()
    assert b["x"] >= 0 and b["x"] + b["width"] <= PHONE["width"] + 0.5, b
    shot(phone, "heaters-phone")
    phone.context.close()
    # off
    page.click(f'#p-temps tr[data-heater="{tool}"] .off-btn')
    page.wait_for_function("n => document.querySelector(`#p-temps tr[data-heater='${n}']`).textContent.includes('/ 0 °C')", arg=tool)
    # guarded while printing: the daemon refuses, the page has the controls off and says why
    r = d.post("/api/jobs", files={"gcode": ("long.gcode", gcode_text(20000).encode()), "print": (None, "true")})
    assert r.status_code == 201
    page.wait_for_function("document.getElementById('p-state').textContent === 'printing'")
    page.wait_for_function("document.querySelector('#p-temps .set-btn').disabled")
    assert "pause it" in page.get_attribute("#p-temps .set-btn", "title")
    assert page.is_disabled(f'#p-temps tr[data-heater="bed"] .off-btn')
    assert d.post("/api/printer/heaters/bed", json={"target": 0}).status_code == 409
    d.post(f"/api/jobs/{r.json()['id']}/cancel")
    assert not page.errors, page.errors
    page.context.close()


# (columns holding a coloured pixel, columns) of the graph between two times, drawn now: the
# page's own mapping of a time to x (the last 10 minutes over the width less 30 px)
SPAN = """([t0, t1]) => {
    const now = Date.now() / 1000;
    drawHeaterGraph(now);
    const c = document.getElementById('heater-graph'), g = c.getContext('2d');
    const dpr = window.devicePixelRatio || 1, w = c.clientWidth;
    const px = t => Math.round((w - (now - t) / 600 * (w - 30)) * dpr);
    const x0 = px(t0), x1 = px(t1);
    const d = g.getImageData(x0, 0, Math.max(1, x1 - x0), c.height).data, cols = Math.max(1, x1 - x0);
    const hit = new Set();
    for (let i = 0; i < d.length; i += 4)
        if (d[i + 3] > 0 && Math.max(d[i], d[i + 1], d[i + 2]) - Math.min(d[i], d[i + 1], d[i + 2]) > 60)
            hit.add((i / 4) % cols);
    return [hit.size, x1 - x0];
}"""


def test_a_page_opened_or_reloaded_mid_print_draws_the_daemons_history(browser, start_daemon):
    d = start_daemon(autostart=False, sim_speed=2.0)
    d.wait_connected()
    assert d.post("/api/printer/heaters/bed", json={"target": 60}).status_code == 200
    r = d.post("/api/jobs", files={"gcode": ("long.gcode", gcode_text(20000).encode()), "print": (None, "true")})
    assert r.status_code == 201, r.text
    d.wait_state(r.json()["id"], "printing")

    def history_the_page_must_show(h):   # what it is judged by below, with a second to spare
        bed = [(t, a, g) for t, a, g in zip(h["time"], h["heaters"]["bed"]["actual"],
                                            h["heaters"]["bed"]["target"]) if a is not None]
        return (len(bed) >= 6 and time.time() - bed[0][0] > 10 and any(g == 60 for *_, g in bed)
                and bed[-1][1] > bed[0][1])
    # the daemon's samples (every 2 s) from before any page looks
    wait_until(lambda: d.get("/api/printer/heaters/history").json(), "six samples, 10 s of them",
               60, interval=0.5, until=history_the_page_must_show)
    for viewport, tag in ((DESKTOP, "1280"), (PHONE, "phone")):
        page = open_live(browser, d.url, viewport)
        for look in ("opened", "reloaded"):
            if look == "reloaded":
                page.reload()
                page.wait_for_function("document.getElementById('events-pill').textContent === 'live'")
            opened = page.evaluate("Date.now() / 1000")
            page.wait_for_function("c5x.heat.loaded >= 6")
            bed = page.evaluate("c5x.heat.history.get('bed')")
            assert opened - bed[0][0] > 9, (look, opened, bed[:3])   # from before the page was
            assert any(p[2] == 60 for p in bed) and bed[-1][1] > bed[0][1], bed
            # drawn: every column of the graph between the first sample and the page's opening
            # (what the page never saw itself) holds a heater's line
            drawn, columns = page.evaluate(SPAN, [bed[0][0] + 0.5, opened - 0.5])
            assert columns >= 3 and drawn == columns, (look, drawn, columns)
            shot(page, f"heater-history-{look}-{tag}")
        assert not page.errors, page.errors
        page.context.close()
    d.post(f"/api/jobs/{r.json()['id']}/cancel")
