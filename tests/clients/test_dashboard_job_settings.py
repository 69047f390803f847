"""The job form's settings of issue 16 and the platter in the preview (real headless Chromium):
layers, angles and patterns per layer, tool and material from the machine, placement and a base
G-code upload are sent as the daemon takes them; a refusal shows the daemon's own message; the
sliced job is drawn on the platter where its placement puts it, or alone in its own frame."""
from __future__ import annotations

import numpy as np

from tests.slicer_gcode import prusa_style_disc

from .conftest import EXAMPLE
from .test_dashboard import (DESKTOP, PHONE, browser, daemon, open_page, pytestmark, shot,  # noqa: F401
                             submit_form, wait_job_state)
from .test_dashboard_preview import COUNT

PLATTER_RIM = [166, 133, 224]   # the platter's top rings, as drawn
B_AXIS = [230, 191, 77]


def fill_conformal(page, **fields) -> None:
    page.click("button[data-tab=new]")
    page.set_input_files("#f-mesh", str(EXAMPLE / "buzzer.stl"))
    page.set_input_files("#f-boundary", str(EXAMPLE / "boundary.json"))
    page.fill("#f-width", "1.0")      # coarse beads: slices in seconds
    page.fill("#f-layer", "0.3")
    for sel, value in fields.items():
        if page.evaluate("s => document.querySelector(s).tagName", f"#{sel}") == "SELECT":
            page.select_option(f"#{sel}", value)
        else:
            page.fill(f"#{sel}", value)


def test_settings_tool_material_base_and_the_part_on_the_platter(open_page, daemon, tmp_path):
    page = open_page()
    page.click("button[data-tab=new]")
    # the machine's tools that print and its materials are offered
    page.wait_for_function("document.querySelectorAll('#f-tool option').length > 1")
    tools = page.evaluate("[...document.querySelectorAll('#f-tool option')].map(o => o.value)")
    machine = daemon.get("/api/c5xd/machine").json()
    assert tools == [""] + [t["name"] for t in machine["tools"] if t["prints"]], tools
    materials = page.evaluate("[...document.querySelectorAll('#f-material option')].map(o => o.value)")
    assert materials == [""] + machine["materials"]
    # the base as a slicer printed it: a 40 mm disc 18 mm tall, 4 mm right of the platter centre
    base = tmp_path / "buzzer-base.gcode"
    base.write_text(prusa_style_disc(154.0, 100.0, 20.0, 18.0, z0=52.0))
    fill_conformal(page, **{"f-layers": "2", "f-angles": "0, 90", "f-patterns": "zigzag",
                            "f-tool": "T1", "f-material": "pla-white"})
    page.set_input_files("#f-base", str(base))
    page.fill("#f-name", "whole part from the page")
    shot(page, "job-settings-1280")
    job_id = submit_form(page)
    job = daemon.get(f"/api/jobs/{job_id}").json()
    s = job["settings"]
    assert (s["layers"], s["angles"], s["patterns"], s["tool"], s["material"]) == \
        (2, [0.0, 90.0], ["zigzag"], "T1", "pla-white"), s
    assert s["placement"] is None and job["sources"]["base"] == "buzzer-base.gcode"
    assert wait_job_state(page, "ready", "failed", timeout=240_000) == "ready", page.inner_text("#j-reason")
    placed = daemon.get(f"/api/jobs/{job_id}/placement").json()
    assert placed["how"] == "base" and abs(placed["matrix"][0][3] - 4.0) < 1e-6, placed

    # the preview: on the platter, the part 4 mm off its centre as the base was printed
    page.wait_for_function("c5x.views.job.layers.platter && c5x.views.job.model && c5x.views.job.layers.toolpath")
    model = np.array(page.evaluate("Array.from(c5x.views.job.model)")).reshape(4, 4).T
    assert np.allclose(model, placed["matrix"], atol=1e-5)
    assert "Placement: base" in page.inner_text("#j-placement") and "⌀45 mm" in page.inner_text("#j-placement")
    page.click("#tab-job .viewbtns button[data-look=top]")
    page.wait_for_timeout(400)
    rim = page.evaluate(COUNT, ["job-canvas", PLATTER_RIM, 40])
    assert rim > 100, rim
    # the platter's centre (P's origin) is drawn at the part's (-4, 0, 0): the part 4 mm off B
    at = page.evaluate("""() => { const v = c5x.views.job;
        return [v.project([0, 0, 0], 'platter'), v.project([-4, 0, 0]), v.project([0, 0, 0])]; }""")
    assert abs(at[0]["x"] - at[1]["x"]) < 0.5 and abs(at[0]["y"] - at[1]["y"]) < 0.5, at
    assert abs(at[0]["x"] - at[2]["x"]) + abs(at[0]["y"] - at[2]["y"]) > 20, at
    page.uncheck("#j-platter")
    page.wait_for_function("!c5x.views.job.model")
    page.wait_for_timeout(400)
    assert page.evaluate(COUNT, ["job-canvas", PLATTER_RIM, 40]) < rim / 10
    assert "own frame" in page.inner_text("#j-placement")
    page.check("#j-platter")
    page.wait_for_function("!!c5x.views.job.model")
    page.click("#tab-job .viewbtns button[data-look=top]")
    page.wait_for_timeout(400)
    shot(page, "platter-top-1280")
    page.click("#tab-job .viewbtns button[data-look=fit]")
    page.wait_for_timeout(300)
    assert page.evaluate(COUNT, ["job-canvas", B_AXIS, 60]) > 20   # the B axis, through the part
    shot(page, "platter-1280")

    phone = open_page(PHONE)
    phone.evaluate("id => c5x.selected = id", job_id)
    phone.click(f'#recent-list li[data-id="{job_id}"] .name, #q-list li[data-id="{job_id}"] .name')
    phone.wait_for_function("c5x.views.job.layers.platter && c5x.views.job.layers.toolpath")
    phone.wait_for_timeout(400)
    assert phone.evaluate(COUNT, ["job-canvas", PLATTER_RIM, 40]) > 100
    b = phone.locator("#j-placement").bounding_box()
    assert b["x"] >= 0 and b["x"] + b["width"] <= PHONE["width"] + 0.5, b
    shot(phone, "platter-phone")

    # printed: the overlay covers the base, not only the conformal layers (the base prints with
    # A and B at home, before the layers set them: the replay once left all of it out)
    page.click("#btn-j-start")
    assert wait_job_state(page, "done", "failed", timeout=240_000) == "done", page.inner_text("#j-reason")
    gcode = daemon.get(daemon.get(f"/api/jobs/{job_id}").json()["files"]["gcode"]).text.splitlines()
    end = next(i for i, ln in enumerate(gcode, 1) if "the base part ends here" in ln)
    replay = daemon.get(f"/api/jobs/{job_id}/paths.json").json()
    base = sum(len(p["points"]) - 1 for p in replay["paths"] if p["lines"][-1] <= end)
    total = sum(len(p["points"]) - 1 for p in replay["paths"])
    assert base > 1000, base
    page.wait_for_function("n => c5x.views.job.layers.printed && c5x.views.job.layers.printed.count === n",
                           arg=2 * total)


def test_refusals_show_the_daemons_message(open_page, daemon):
    page = open_page(PHONE)
    fill_conformal(page, **{"f-placement": "base"})   # base, but no base G-code given
    page.click("#btn-submit")
    page.wait_for_function("document.getElementById('f-result').textContent.includes('base')")
    result = page.inner_text("#f-result")
    direct = daemon.post("/api/jobs", files={
        "mesh": ("buzzer.stl", (EXAMPLE / "buzzer.stl").read_bytes()),
        "boundary": ("boundary.json", (EXAMPLE / "boundary.json").read_bytes()),
        "settings": (None, '{"placement": "base"}')})
    assert direct.status_code == 400 and result == direct.json()["error"]["message"], result
    assert page.is_visible("#notice")
    shot(page, "job-settings-refused-phone")
    # a pattern the daemon does not know: its message, naming the option
    page.select_option("#f-placement", index=0)
    page.fill("#f-patterns", "contour,spiral")
    page.click("#btn-submit")
    page.wait_for_function("document.getElementById('f-result').textContent.includes('patterns')")
    assert "spiral" in page.inner_text("#f-result") or "contour" in page.inner_text("#f-result")
    # an angle that is no number is said on the page, before anything is sent
    page.fill("#f-patterns", "")
    page.fill("#f-angles", "0,ninety")
    page.click("#btn-submit")
    page.wait_for_function("document.getElementById('f-result').textContent.includes('ninety')")
    assert "Angles per layer" in page.inner_text("#f-result")


def test_an_auto_placement_is_shown_on_the_platter_before_the_slice(open_page, daemon):
    # resolved on submission, in the daemon's worker, as the slicer will: not "unresolved"
    # while the job slices (fine beads: the slice takes far longer than the placement)
    page = open_page()
    fill_conformal(page, **{"f-placement": "auto", "f-width": "0.5", "f-layer": "0.2"})
    job_id = submit_form(page)
    page.wait_for_function("/Placement: auto/.test(document.getElementById('j-placement').textContent)",
                           timeout=60_000)
    state = daemon.get(f"/api/jobs/{job_id}").json()["state"]
    assert state in ("queued", "slicing"), state
    assert page.evaluate("!!c5x.views.job.model") and page.evaluate("!!c5x.views.job.layers.platter")
    assert wait_job_state(page, "ready", "failed", timeout=240_000) == "ready", page.inner_text("#j-reason")
    report = daemon.get(f"/api/jobs/{job_id}").json()["report"]["gcode"]["placement"]
    model = np.array(page.evaluate("Array.from(c5x.views.job.model)")).reshape(4, 4).T
    assert np.allclose(model, report["matrix"], atol=1e-5)   # the slice put it there too
