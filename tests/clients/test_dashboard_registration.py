"""Registration on the dashboard (real headless Chromium, a real daemon whose simulated part is
a deviated buzzer): the job form offers it, "Probe the part" probes, and the preview shows the
probed points and the deviation as a colour map on the part before anything prints."""
from __future__ import annotations

import pytest

from tests.daemon.test_registration import deviated

from .conftest import EXAMPLE, Daemon
from .test_dashboard import browser, pytestmark, shot, submit_form, wait_job_state  # noqa: F401
# pixels leaning red (r over b by 60) and leaning blue (b over r by 40: the greys lean 25) on a canvas
TINTS = """id => {
    const c = document.getElementById(id), t = document.createElement('canvas');
    t.width = c.width; t.height = c.height;
    const g = t.getContext('2d'); g.drawImage(c, 0, 0);
    const d = g.getImageData(0, 0, t.width, t.height).data;
    let red = 0, blue = 0;
    for (let i = 0; i < d.length; i += 4) {
        if (d[i] - d[i + 2] > 60 && d[i] - d[i + 1] > 40) red++;
        if (d[i + 2] - d[i] > 40) blue++;
    }
    return [red, blue];
}"""


@pytest.fixture
def registering_daemon(tmp_path):
    part = deviated(tmp_path / "real-buzzer.stl")
    d = Daemon(tmp_path / "state", "--sim-part", str(part), sim_speed=2000.0, autostart=False)
    d.wait_connected()
    from c5xd.printer.connection import Connection
    from kinematics import load_machine
    g = load_machine(str(EXAMPLE.parents[1] / "config" / "e3d-toolchanger.yaml")).config.geometry
    shift = Connection.SIM_AS_BUILT      # calibrated to the simulated machine's true axes
    offsets = {"c_A": [a + b for a, b in zip(g.c_A, shift["c_A"])],
               "c_B": [a + b for a, b in zip(g.c_B, shift["c_B"])]}
    assert d.post("/api/calibration", json={"offsets": offsets}).status_code == 201
    yield d
    d.terminate()


def test_the_form_offers_registration_and_the_preview_shows_the_part_as_probed(browser, registering_daemon):
    d = registering_daemon
    page = browser.new_page(viewport={"width": 1280, "height": 900})
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.set_default_timeout(60_000)
    page.goto(d.url + "/")
    page.wait_for_function("document.getElementById('events-pill').textContent === 'live'")
    page.click("button[data-tab=new]")
    page.set_input_files("#f-mesh", str(EXAMPLE / "buzzer.stl"))
    page.wait_for_function("c5x.drawing.meshLoaded")
    page.set_input_files("#f-boundary", str(EXAMPLE / "boundary.json"))
    page.fill("#f-width", "1.0")
    page.fill("#f-layer", "0.3")
    page.select_option("#f-registration", "probe")
    job_id = submit_form(page)
    assert d.get(f"/api/jobs/{job_id}").json()["settings"]["registration"] == "probe"
    assert wait_job_state(page, "ready", "failed", timeout=240_000) == "ready"
    page.wait_for_function("!document.getElementById('btn-j-register').hidden")
    page.wait_for_timeout(300)
    page.wait_for_function("c5x.views.job.layers.toolpath")
    page.click("#tab-job .viewbtns button[data-look=top]")
    page.evaluate("c5x.views.job.clearLines('toolpath')")   # the part alone: its colours, not the beads'
    page.wait_for_timeout(500)
    before = page.evaluate(TINTS, "job-canvas")
    page.click("#btn-j-register")
    page.wait_for_function("!document.getElementById('j-devlegend').hidden", timeout=240_000)
    job = d.get(f"/api/jobs/{job_id}").json()
    reg = job["report"]["registration"]
    page.wait_for_function("n => c5x.views.job.layers.probes && c5x.views.job.layers.probes.count === n",
                           arg=reg["probes"])
    assert "probes in" in page.inner_text("#j-report") and "shift" in page.inner_text("#j-report")
    page.wait_for_function("c5x.views.job.layers.toolpath")   # sliced again on the part as probed
    page.click("#tab-job .viewbtns button[data-look=top]")
    page.evaluate("c5x.views.job.clearLines('toolpath')")
    page.wait_for_timeout(500)
    # the warp lifts the rim, the tilt lowers one side: both ends of the ramp are on the part
    reds, blues = page.evaluate(TINTS, "job-canvas")
    shot(page, "registration-deviation-1280")
    assert reds > before[0] + 500 and blues > before[1] + 300, (before, reds, blues)
    assert float(page.inner_text("#j-devmax")) > 0.05
    page.close()
    assert not errors, errors
