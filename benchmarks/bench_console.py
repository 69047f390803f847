"""The dashboard's console during a fast print: how long a script round trip in the page takes.

    nice -n 10 python3 benchmarks/bench_console.py [--seconds 60] [--moves 900000]

Runs a real ``c5xd --simulate`` (the simulator at --sim-speed 1e9: moves take no time, so the
stream runs as fast as the link allows), opens the dashboard in headless Chromium
(/usr/bin/chromium) at 1280×800 on its Console tab (the print's lines shown, every line on the
page's event stream), prints a G-code job of short moves and, for --seconds, times a trivial
script call in the page (``page.evaluate``, a round trip through the page's main thread) every
50 ms. Prints the round trips' p50 / p95 / max, the print's line rate and the console lines the
page took in. Bar (issue 15): p95 ≤ 100 ms during a print streaming ≥ 5,000 G-code lines/s
(each shown with its answer, so about twice that into the page).
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def printed_line(daemon) -> tuple[int, float]:
    job = daemon.get("/api/c5xd/printer").json()["job"]
    return (job["line"] if job else 0), time.monotonic()


def measure_console(page, daemon, seconds: float, every: float = 0.05) -> dict:
    """Round trips of a script call in the page while the print streams, and the print's rate."""
    trips = []
    received0 = page.evaluate("c5x.console.received")
    line0, t0 = printed_line(daemon)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        start = time.perf_counter()
        page.evaluate("1")
        trips.append((time.perf_counter() - start) * 1000)
        time.sleep(every)
    line1, t1 = printed_line(daemon)
    received = page.evaluate("c5x.console.received") - received0
    trips.sort()
    return {"samples": len(trips), "p50_ms": round(statistics.median(trips), 1),
            "p95_ms": round(trips[int(0.95 * (len(trips) - 1))], 1),
            "max_ms": round(trips[-1], 1),
            "lines_per_s": round((line1 - line0) / (t1 - t0)),
            "console_lines_per_s": round(received / (t1 - t0)),
            "buffered": page.evaluate("c5x.console.list.length"),
            "rows_in_page": page.evaluate("document.getElementById('console-rows').children.length")}


def start_print(daemon, moves: int) -> str:
    from tests.clients.conftest import gcode_text
    r = daemon.post("/api/jobs", files={"gcode": ("fast.gcode", gcode_text(moves).encode()),
                                        "print": (None, "true")})
    assert r.status_code == 201, r.text
    job_id = r.json()["id"]
    daemon.wait_state(job_id, "printing", timeout=120)
    return job_id


def open_console(browser, url: str):
    page = browser.new_context(viewport={"width": 1280, "height": 800}).new_page()
    page.goto(url + "/")
    page.wait_for_function("document.getElementById('events-pill').textContent === 'live'")
    page.click("button[data-tab=console]")
    page.wait_for_function("c5x.console.received > 0 || document.getElementById('con-count').textContent !== ''")
    return page


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--moves", type=int, default=900_000)
    args = ap.parse_args()
    import tempfile

    from playwright.sync_api import sync_playwright

    from tests.clients.conftest import Daemon
    with tempfile.TemporaryDirectory() as tmp, sync_playwright() as p:
        daemon = Daemon(Path(tmp) / "state", sim_speed=1e9, autostart=False)
        try:
            daemon.wait_connected()
            browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
            page = open_console(browser, daemon.url)
            job_id = start_print(daemon, args.moves)
            page.wait_for_timeout(2000)   # under way, the console full
            figures = measure_console(page, daemon, args.seconds)
            daemon.post(f"/api/jobs/{job_id}/cancel")
            browser.close()
        finally:
            daemon.terminate()
    load = os.getloadavg()
    print(f"console open {args.seconds:.0f} s during a print: script round trip p50 "
          f"{figures['p50_ms']} ms, p95 {figures['p95_ms']} ms, max {figures['max_ms']} ms "
          f"({figures['samples']} samples); print {figures['lines_per_s']} lines/s, page took "
          f"{figures['console_lines_per_s']} console lines/s, {figures['buffered']} buffered, "
          f"{figures['rows_in_page']} rows in the page; load {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    ok = figures["p95_ms"] <= 100 and figures["lines_per_s"] >= 5000
    print("bar (p95 <= 100 ms during a print of >= 5,000 G-code lines/s):", "met" if ok else "NOT met")
    if figures["lines_per_s"] < 5000:
        print(f"the print itself streamed {figures['lines_per_s']} G-code lines/s (< 5,000): the "
              "bar was not tested (the link's rate on this machine, not the page's)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
