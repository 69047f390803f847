#!/usr/bin/env python3
"""The README's picture: the dashboard showing the example job's conformal preview.

Runs what the README's first command runs (``c5xd --simulate``, the default config: a job waits
at "ready" for review), on a free port and a fresh state folder, submits the bundled buzzer job
as the README's curl line does, waits until it is sliced, opens the dashboard in headless
Chromium (Debian's, through playwright, as the browser tests do) and saves the page:

    PYTHONPATH=$PWD python3 scripts/screenshot_dashboard.py            # docs/images/dashboard.png
    PYTHONPATH=$PWD python3 scripts/screenshot_dashboard.py --out x.png --width 390 --height 844
"""
from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import time
import urllib.request
import uuid
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "buzzer"
CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def get(url: str) -> dict:
    with urllib.request.urlopen(url, timeout=30) as r:
        return json.load(r)


def submit(url: str) -> dict:
    """POST /api/jobs with the README's three parts: mesh, boundary, settings."""
    boundary = uuid.uuid4().hex
    body = b""
    for field, path in (("mesh", EXAMPLE / "buzzer.stl"), ("boundary", EXAMPLE / "boundary.json"),
                        ("settings", EXAMPLE / "settings.json")):
        body += (f"--{boundary}\r\nContent-Disposition: form-data; name=\"{field}\"; "
                 f"filename=\"{path.name}\"\r\n\r\n").encode() + path.read_bytes() + b"\r\n"
    body += f"--{boundary}--\r\n".encode()
    request = urllib.request.Request(url + "/api/jobs", data=body, method="POST", headers={
        "Content-Type": f"multipart/form-data; boundary={boundary}"})
    with urllib.request.urlopen(request, timeout=120) as r:
        return json.load(r)


def wait_for(what: str, check, timeout: float):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        result = check()
        if result:
            return result
        time.sleep(0.5)
    sys.exit(f"screenshot: gave up waiting for {what} after {timeout:.0f} s")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "images" / "dashboard.png")
    ap.add_argument("--width", type=int, default=1280)
    ap.add_argument("--height", type=int, default=800)
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright   # a test dependency: only this script needs it

    with tempfile.TemporaryDirectory() as state:
        daemon = subprocess.Popen(
            [sys.executable, "-m", "c5xd.main", "--simulate", "--sim-speed", "50", "--port", "0",
             "--state-dir", state, "--log-level", "WARNING"],
            cwd=REPO, stdout=subprocess.PIPE, text=True)
        try:
            m = re.search(r"listening on (http://\S+)", daemon.stdout.readline())
            if not m:
                sys.exit("screenshot: c5xd did not start")
            url = m.group(1)
            wait_for("the simulated printer", lambda: get(url + "/api/c5xd/printer")["connection"] == "connected", 60)
            job = submit(url)
            ready = wait_for("the job to be sliced", lambda: get(f"{url}/api/jobs/{job['id']}")["state"]
                             in ("ready", "failed") and get(f"{url}/api/jobs/{job['id']}"), 600)
            if ready["state"] != "ready":
                sys.exit(f"screenshot: the example job failed: {ready.get('reason')}")
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
                page = browser.new_page(viewport={"width": args.width, "height": args.height})
                page.set_default_timeout(60_000)
                page.goto(url + "/")
                page.wait_for_function("document.getElementById('events-pill').textContent === 'live'")
                page.click(f"li[data-id='{job['id']}']")
                page.wait_for_function("c5x.views.job.layers.toolpath && !document.getElementById('j-legend').hidden")
                page.wait_for_timeout(500)   # the frame after the last layer was added
                args.out.parent.mkdir(parents=True, exist_ok=True)
                page.screenshot(path=str(args.out))
                browser.close()
        finally:
            daemon.terminate()
            daemon.wait(30)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
