"""OctoPrint-compatibility fixtures: the daemon tests' real server, plus the helpers to upload
as slicers do and to hold a print on the printer (paused) while something else is tried."""
from __future__ import annotations


import pytest

from tests.daemon.conftest import Daemon, daemon, gcode_bytes, make_daemon  # noqa: F401
from tests.waiting import holds_for, wait_until as wait_for  # noqa: F401

KEY = "octo-test-key-1"


def upload(d, name="part.gcode", data=None, headers=None, **fields):
    """POST /api/files/local as a slicer does: the file part plus text parts."""
    return d.post("/api/files/local", files={"file": (name, data or gcode_bytes())},
                  data={k: str(v) for k, v in fields.items()}, headers=headers or {})




def hold_a_print(d) -> str:
    """Start a long G-code job and pause it: the printer is busy until it is resumed."""
    d.wait_connected()
    job = d.post("/api/jobs", files={"gcode": ("long.gcode", gcode_bytes(4000))}).json()
    d.wait_state(job["id"], "printing")
    # paused once some of it has printed (a loaded machine may take a while for the first move)
    wait_for(lambda: (d.get("/api/job").json()["progress"]["completion"] or 0) > 0, "progress", 30)
    wait_for(lambda: d.post("/api/printer/pause").status_code == 202, "the pause")
    d.wait_state(job["id"], "paused")
    return job["id"]


@pytest.fixture
def keyed(make_daemon):
    """A daemon that wants an API key (so bad keys can be refused)."""
    return make_daemon(**{"auth.api_keys": [KEY]})
