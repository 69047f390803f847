"""The daemon's parts: typed lookup, the internal bus, the job store's transition table."""
from __future__ import annotations

import logging

import pytest

from c5xd.bus import Bus
from c5xd.jobs.store import STATES, TRANSITIONS, JobManager
from c5xd.machine.model import Machine
from c5xd.printer.printer import Printer
from c5xd.jobs.queue import JobQueue

from .conftest import gcode_bytes


def test_the_transition_table_covers_every_state_and_nothing_leaves_a_state_unnamed():
    assert set(TRANSITIONS) == set(STATES)
    assert all(targets <= set(STATES) for targets in TRANSITIONS.values())
    assert "printing" not in TRANSITIONS["done"] and "ready" not in TRANSITIONS["printing"]


def test_the_store_refuses_a_transition_the_table_does_not_allow(daemon):
    daemon.wait_connected()
    job = daemon.post("/api/jobs", files={"gcode": ("a.gcode", gcode_bytes(20))}).json()
    assert daemon.wait_state(job["id"], "done")["state"] == "done"
    with pytest.raises(RuntimeError, match="no transition from done to printing"):
        daemon.server.jobs.transition(job["id"], "printing")
    assert daemon.get(f"/api/jobs/{job['id']}").json()["state"] == "done"
    history = daemon.get(f"/api/jobs/{job['id']}/history").json()["history"]
    assert [h["state"] for h in reversed(history)] == ["ready", "printing", "done"]


def test_typed_lookup(daemon):
    s = daemon.server
    assert s.lookup(Printer) is s.printer and s.lookup(JobQueue) is s.queue
    assert s.lookup(JobManager) is s.jobs and s.lookup(Machine) is s.machine
    with pytest.raises(LookupError):
        s.lookup(int)
    with pytest.raises(AttributeError):
        s.no_such_part       # no __getattr__ magic: a typo is an error, not a component


def test_the_bus_runs_every_listener_even_after_one_fails(caplog):
    bus, seen = Bus(), []
    bus.subscribe("print:finished", lambda id, state: 1 / 0)
    bus.subscribe("print:finished", lambda id, state: seen.append((id, state)))
    with caplog.at_level(logging.ERROR, logger="c5xd.bus"):
        bus.emit("print:finished", id="j1", state="done")
    assert seen == [("j1", "done")] and "ZeroDivisionError" in caplog.text
    with pytest.raises(ValueError, match="unknown bus event"):
        bus.emit("print:finishd", id="j1", state="done")
