"""The README's curl lines, run verbatim against a real ``c5xd --simulate``.

The lines name ``127.0.0.1:7350`` (the default port); the daemon under test listens on a free
port instead (so parallel test runs cannot collide), and curl is pointed at it by a
``connect-to`` line in a private ``.curlrc`` (``CURL_HOME``), which leaves the command lines
themselves untouched.
"""
from __future__ import annotations

import json
import os
import re
import subprocess

import pytest

from c5xd import DEFAULT_PORT

from .conftest import REPO

BEGIN, END = "<!-- curl:begin -->", "<!-- curl:end -->"


def curl_lines() -> tuple[str, list[str]]:
    for source in (REPO / "README.md",):
        if source.exists() and BEGIN in source.read_text():
            text = source.read_text()
            section = text[text.index(BEGIN) + len(BEGIN):text.index(END)]
            blocks = re.findall(r"```sh\n(.*?)```", section, re.S)
            lines = [l for b in blocks for l in b.splitlines() if l.strip() and not l.lstrip().startswith("#")]
            return source.name, lines
    pytest.fail("no curl section between the markers in README.md")


@pytest.mark.slow
def test_readme_curl_lines_run_verbatim(daemon_process, tmp_path):
    source, lines = curl_lines()
    assert lines and all(l.startswith("curl ") for l in lines), lines
    d = daemon_process(autostart=False)   # the README's daemon: the default config
    port = d.url.rsplit(":", 1)[1]
    (tmp_path / ".curlrc").write_text(f"connect-to = 127.0.0.1:{DEFAULT_PORT}:127.0.0.1:{port}\n")
    env = {**os.environ, "CURL_HOME": str(tmp_path)}
    submitted = None
    for line in lines:
        proc = subprocess.run(["bash", "-c", line], cwd=REPO, env=env, capture_output=True,
                              text=True, timeout=120)
        assert proc.returncode == 0, f"{source}: {line}\n{proc.stderr}"
        body = json.loads(proc.stdout)
        assert not isinstance(body.get("error"), dict), f"{source}: {line}\n{body}"
        if "/api/jobs" in line and " -F " in line:
            submitted = body
    assert submitted and submitted["kind"] == "conformal"
    job = d.wait_state(submitted["id"], ("done", "failed", "cancelled"), timeout=180)
    assert job["state"] == "done", job["reason"]
