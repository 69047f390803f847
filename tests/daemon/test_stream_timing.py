"""A print's timing figures (the job's report, ``max_line_gap_ms`` and ``max_send_delay_ms``)
measure the stream, from the moment the link has the job: not the status polls the idle
firmware answered while the daemon was still reading a large G-code file."""
from __future__ import annotations

import time

from c5xd.printer.print_run import PrintRun


def test_the_longest_gap_counts_from_the_link_having_the_job():
    run = PrintRun({"id": "j1", "name": "big.gcode"})
    # the poll's M105 goes out and is answered while the file is being read (0.2 s here)
    run.note_send()
    run.note_ok()
    time.sleep(0.2)
    run.begin_timing()            # the link has the job: its first line goes
    for _ in range(5):
        run.note_send()
        time.sleep(0.002)
        run.note_ok()
    run.note_send()
    stats = run.stats()
    assert stats["max_line_gap_ms"] < 100, stats
    assert stats["max_send_delay_ms"] < 100, stats
    assert stats["max_line_gap_ms"] >= 2, stats      # the job's own gaps are still measured


def test_a_stall_during_the_print_is_reported():
    run = PrintRun({"id": "j2", "name": "job.gcode"})
    run.begin_timing()
    run.note_send()
    time.sleep(0.01)
    run.note_ok()
    time.sleep(0.15)              # the host sat on the "ok" for 150 ms
    run.note_send()
    stats = run.stats()
    assert stats["max_send_delay_ms"] >= 150 and stats["max_line_gap_ms"] >= 160, stats
    assert stats["max_line_gap_at"][0] == 0
