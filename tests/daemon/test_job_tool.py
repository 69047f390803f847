"""Per-job tool and material through HTTP (issue 16 item 3): a 400 naming the setting, else the
G-code selects the job's tool and heats its heater."""
from __future__ import annotations

import pytest

from .conftest import conformal_files


@pytest.mark.slow
def test_the_daemon_refuses_a_tool_it_has_not_and_prints_with_the_one_asked(daemon):
    for settings, said in (({"tool": "T9"}, "setting 'tool'"), ({"material": "abs"}, "setting 'material'"),
                           ({"tool": "T2"}, "no tool 'T2' to print with")):
        resp = daemon.post("/api/jobs", files=conformal_files(settings=settings))
        assert resp.status_code == 400, resp.text
        err = resp.json()["error"]
        assert err["code"] == "invalid_settings" and said in err["message"], err
    resp = daemon.post("/api/jobs", files=conformal_files(settings={"tool": "T0", "material": "pla-white"}))
    assert resp.status_code == 201, resp.text
    job = daemon.wait_state(resp.json()["id"], ["ready", "printing", "done"], timeout=240)
    gcode = daemon.get(f"/api/jobs/{job['id']}/files/gcode").text
    assert "M568 P0 S205.0 A2" in gcode and "\nT0\n" in gcode and "\nT1\n" not in gcode
