"""The preview (real headless Chromium): G-code jobs shown through the daemon's forward-kinematic
replay, the printed-so-far part drawn differently during a print, pan besides orbit and zoom,
a boundary from a file drawn on the part, and boundaries drawn above the beads."""
from __future__ import annotations

from .conftest import EXAMPLE
from .test_dashboard import (DESKTOP, PHONE, browser, daemon, open_page, pytestmark, shot,  # noqa: F401
                             submit_form, submit_gcode_on_the_page, wait_job_state)

# pixels of a colour (within a tolerance) on a canvas
COUNT = """([id, rgb, tol]) => {
    const c = document.getElementById(id), t = document.createElement('canvas');
    t.width = c.width; t.height = c.height;
    const g = t.getContext('2d'); g.drawImage(c, 0, 0);
    const d = g.getImageData(0, 0, t.width, t.height).data;
    let n = 0;
    for (let i = 0; i < d.length; i += 4)
        if (Math.abs(d[i] - rgb[0]) + Math.abs(d[i + 1] - rgb[1]) + Math.abs(d[i + 2] - rgb[2]) < tol) n++;
    return n;
}"""
WHITE, ORANGE = [242, 242, 242], [255, 89, 51]


def test_a_gcode_job_is_previewed_and_printed_so_far_is_drawn(open_page, daemon, tmp_path):
    page = open_page()
    job_id = submit_gcode_on_the_page(page, tmp_path, 20000, "plain preview")
    paths = daemon.get(f"/api/jobs/{job_id}/paths.json")
    assert paths.status_code == 200 and paths.json()["moves"] > 19000, paths.text[:300]
    page.wait_for_function("c5x.views.job.layers.toolpath && c5x.views.job.layers.toolpath.count > 1000")
    assert page.is_visible("#job-canvas")
    page.wait_for_timeout(300)
    assert page.evaluate(COUNT, ["job-canvas", [33, 145, 140], 120]) > 500   # the paths, drawn
    shot(page, "gcode-preview-1280")
    # pan: shift-drag and right-drag move the view's target, not its angle
    view = "[c5x.views.job.target.join(), c5x.views.job.yaw]"
    before = page.evaluate(view)
    box = page.locator("#job-canvas").bounding_box()
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.keyboard.down("Shift")
    page.mouse.move(cx, cy)
    page.mouse.down()
    page.mouse.move(cx + 80, cy + 40, steps=4)
    page.mouse.up()
    page.keyboard.up("Shift")
    after = page.evaluate(view)
    assert after[0] != before[0] and after[1] == before[1], (before, after)
    page.mouse.move(cx, cy)
    page.mouse.down(button="right")
    page.mouse.move(cx - 60, cy, steps=4)
    page.mouse.up(button="right")
    assert page.evaluate(view)[0] != after[0]
    page.click("#tab-job .viewbtns button[data-look=fit]")
    # printed so far: white over the paths, growing as the print goes on
    daemon.post(f"/api/jobs/{job_id}/start")
    page.wait_for_function("document.getElementById('j-state').textContent === 'printing'")
    page.wait_for_function("c5x.views.job.layers.printed && c5x.views.job.layers.printed.count > 20")
    first = page.evaluate("c5x.views.job.layers.printed.count")
    page.wait_for_function("n => c5x.views.job.layers.printed && c5x.views.job.layers.printed.count > n", arg=first)
    page.wait_for_timeout(300)
    assert page.evaluate(COUNT, ["job-canvas", WHITE, 40]) > 50
    shot(page, "gcode-printing-1280")
    daemon.post(f"/api/jobs/{job_id}/cancel")


def test_boundary_from_a_file_is_drawn_and_boundaries_stay_above_the_beads(open_page, daemon):
    page = open_page(PHONE)
    page.click("button[data-tab=new]")
    page.set_input_files("#f-mesh", str(EXAMPLE / "buzzer.stl"))
    page.wait_for_function("c5x.drawing.meshLoaded")
    page.set_input_files("#f-boundary", str(EXAMPLE / "boundary.json"))
    page.wait_for_function("c5x.views.draw.layers['boundary-file']")
    assert "drawn on the part" in page.inner_text("#draw-status")
    page.wait_for_timeout(300)
    assert page.evaluate(COUNT, ["draw-canvas", ORANGE, 90]) > 30
    shot(page, "boundary-file-phone")
    job_id = submit_form(page)
    assert wait_job_state(page, "ready", "failed") == "ready", page.inner_text("#j-reason")
    page.wait_for_function("c5x.views.job.layers.toolpath && c5x.views.job.layers.boundary")
    page.click("#tab-job .viewbtns button[data-look=top]")   # straight down: beads over the surface
    page.wait_for_timeout(400)
    assert page.evaluate(COUNT, ["job-canvas", ORANGE, 90]) > 100   # the outline is not hidden
    shot(page, "boundary-over-beads-phone")
    assert daemon.get(f"/api/jobs/{job_id}").json()["state"] == "ready"
