"""The console feed on the event stream: each typed command once, every line tagged with whose
it is, so a console can hide the daemon's own polling (c5xd/printer/console.py)."""
from __future__ import annotations

import json
import threading
import time

import requests

from c5xd.printer.console import SOURCES

from .conftest import gcode_bytes


def collect(url: str, until, event: str = "console") -> tuple[list[dict], threading.Thread]:
    """The console's lines from now on, from ``console`` events (one a line) or
    ``console_lines`` (gathered), until ``until(lines)`` holds (30 s at most): what the test
    waits for, not a fixed time, which a busy machine can spend before the lines come."""
    lines: list[dict] = []
    started = threading.Event()

    def run():
        with requests.get(url + f"/api/events?events={event}", stream=True, timeout=60) as resp:
            started.set()
            end = time.monotonic() + 30
            for raw in resp.iter_lines(decode_unicode=True):
                if raw and raw.startswith("data:"):
                    data = json.loads(raw[5:])
                    assert not data.get("dropped"), "the test's client fell behind"
                    if event == "console_lines":
                        lines.extend({"direction": d, "source": s, "line": line}
                                     for d, s, line in data["data"]["lines"])
                    else:
                        lines.append(data["data"])
                    if until(lines) or time.monotonic() > end:
                        return
    t = threading.Thread(target=run, daemon=True)
    t.start()
    started.wait(10)
    time.sleep(0.2)
    return lines, t


def polled(lines: list[dict]) -> set[str]:
    """The commands of the daemon's own polling among these lines."""
    return {l["line"].split("*")[0].split()[-1] for l in lines
            if l["source"] == "poll" and l["direction"] == "send"}


def test_typed_commands_once_and_polling_tagged(daemon):
    daemon.wait_connected()
    answered: dict = {}     # where the lines stood once the typed commands were answered

    def polls_since(lines):   # both polls (every 2 s) out since then, and a report back
        later = lines[answered["at"]:] if answered else []
        return polled(later) >= {"M105", "M114"} and any(
            l["source"] == "poll" and l["direction"] == "recv" and "T" in l["line"] for l in later)
    lines, t = collect(daemon.url, polls_since)
    for command in ("M115", "M114"):
        r = daemon.post("/api/printer/gcode", json={"command": command})
        assert r.status_code == 200, r.text
    answered["at"] = len(lines)
    t.join(20)
    assert lines and all(l["source"] in SOURCES for l in lines)
    user = [l for l in lines if l["source"] == "user"]
    sent = [l["line"] for l in user if l["direction"] == "send"]
    assert sent == ["M115", "M114"]                 # once each, as typed
    assert any(l["direction"] == "recv" and "X:" in l["line"] for l in user)   # M114's answer
    assert any(l["direction"] == "recv" and "FIRMWARE" in l["line"].upper() for l in user)
    # the daemon's own polling, M105 and M114 every 2 s, is there but tagged as such
    poll = [l for l in lines if l["source"] == "poll"]
    assert polled(lines) >= {"M105", "M114"}
    assert any(l["direction"] == "recv" and "T" in l["line"] for l in poll)
    assert not [l for l in lines if l["source"] not in ("user", "poll")], \
        [l for l in lines if l["source"] not in ("user", "poll")][:5]


def test_a_print_s_lines_are_the_job_s(daemon):
    daemon.wait_connected()
    # until the job's last line (M400) has gone out
    lines, t = collect(daemon.url, lambda lines: any(
        l["source"] == "job" and l["direction"] == "send" and "M400" in l["line"] for l in lines))
    job = daemon.post("/api/jobs", files={"gcode": ("p.gcode", gcode_bytes(400))}).json()
    daemon.wait_state(job["id"], "done")
    t.join(20)
    job_lines = [l for l in lines if l["source"] == "job"]
    assert sum(l["direction"] == "send" and "G1 X" in l["line"] for l in job_lines) > 100
    assert not any(l["source"] == "user" for l in lines)
    assert not any("G1 X" in l["line"] for l in lines if l["source"] != "job")

