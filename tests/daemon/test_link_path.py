"""A job through the daemon takes the link's fast path, as `c5x stream` does: its lines go out
on the streamer's send-ahead path, and the link thread does not wake the daemon's loop for each
of them (benchmarks/bench_window.py --daemon measures what that is worth). The printer is a
simulated board behind a 1 ms link (as in bench_window) on a thread of its own, so the link
thread waits for every ``ok`` as it would for a real board."""
from __future__ import annotations

import asyncio

import pytest

from c5xd.link.streamer import Streamer
from c5xd.link.thread import LinkThread
from c5xd.sim import start_simulator

from .conftest import gcode_bytes
from .test_console_feed import collect


# the board moves in no time (a simulator at infinite speed on a port of its own), where the
# daemon plans a real printer's: its motion clock (printer.motion_ahead) would hold the board to
# the moves' real time, so it is set past the whole job's
INSTANT_BOARD = {"simulator.enabled": False, "printer.motion_ahead": 600}


@pytest.fixture
def slow_board():
    board = LinkThread("test-board")
    board.start()
    sim = asyncio.run_coroutine_threadsafe(
        start_simulator("marlin", latency=0.001, work=0.0002), board.loop).result(10)
    yield sim
    asyncio.run_coroutine_threadsafe(sim.close(), board.loop).result(10)
    board.stop()


def test_a_job_s_lines_go_out_on_the_send_ahead_path(make_daemon, slow_board, monkeypatch):
    """The chunks of ``ok``s the port reads while the job streams have the job's next lines
    written before they are parsed (Streamer._send_ahead), not after (the ordinary _pump)."""
    chunks, ahead = [], []
    on_data, commit = Streamer._on_data, Streamer._commit_ahead

    def counted_data(self, chunk):          # the real methods, counted
        chunks.append(self._job is not None)
        return on_data(self, chunk)

    def counted_commit(self, sent):
        ahead.append(len(sent[0]))
        return commit(self, sent)
    monkeypatch.setattr(Streamer, "_on_data", counted_data)
    monkeypatch.setattr(Streamer, "_commit_ahead", counted_commit)
    daemon = make_daemon(**INSTANT_BOARD, **{"printer.port": slow_board.port})
    daemon.wait_connected()
    job = daemon.post("/api/jobs", files={"gcode": ("p.gcode", gcode_bytes(600))}).json()
    done = daemon.wait_state(job["id"], "done")
    assert done["progress"]["line"] == done["progress"]["total_lines"] == 605
    during = sum(chunks)          # chunks read while a job streamed
    assert sum(ahead) > 300 and len(ahead) > during / 2, \
        f"{len(ahead)} of {during} chunks sent ahead ({sum(ahead)} lines)"


def test_a_print_s_lines_reach_the_console_whole_and_in_batches(make_daemon, slow_board):
    """Every line of a print is in the console, in order, yet the link thread hands them to the
    daemon's loop in batches: waking that loop for each line made the link thread wait for the
    GIL after its next read and write, every line (c5xd/printer/connection.py)."""
    daemon = make_daemon(**INSTANT_BOARD, **{"printer.port": slow_board.port})
    daemon.wait_connected()
    loop = daemon.loop
    wakes = []
    real = loop.call_soon_threadsafe

    def counted(*args, **kwargs):   # the real call, counted: each wakes the daemon's loop
        wakes.append(args[0])
        return real(*args, **kwargs)

    def whole(lines):   # every line sent and answered
        job = [l for l in lines if l["source"] == "job"]
        sent = sum(l["direction"] == "send" for l in job)
        return sum(l["direction"] == "send" and "G1 X" in l["line"] for l in job) >= 600 \
            and sum(l["direction"] == "recv" for l in job) >= sent
    lines, t = collect(daemon.url, whole, "console_lines")
    loop.call_soon_threadsafe = counted
    try:
        job = daemon.post("/api/jobs", files={"gcode": ("p.gcode", gcode_bytes(600))}).json()
        daemon.wait_state(job["id"], "done")
    finally:
        del loop.call_soon_threadsafe
    t.join(20)
    sent = [l["line"] for l in lines if l["source"] == "job" and l["direction"] == "send"]
    assert sum("G1 X" in line for line in sent) == 600
    # the job's lines and the status polls between them, every number once, in order
    numbers = [int(l["line"].split()[0][1:]) for l in lines
               if l["direction"] == "send" and l["line"][:1] == "N"]
    assert numbers == list(range(numbers[0], numbers[0] + len(numbers))), "lines lost or reordered"
    oks = [l for l in lines if l["source"] == "job" and l["direction"] == "recv"]
    assert len(oks) >= len(sent)
    assert len(wakes) < len(sent) / 5, f"{len(wakes)} wake-ups of the daemon's loop for {len(sent)} lines"
