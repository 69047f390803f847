"""schemathesis, a client we did not write, against the real daemon: thousands of generated
requests from /openapi.json (examples, coverage, fuzzing and stateful phases; every check, see
schemathesis.toml) find no 5xx, no undocumented status or content type, no schema-valid request
refused where the schema can say what is valid, no invalid one accepted, and a correct Allow on
every 405."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

CONFIG = Path(__file__).with_name("schemathesis.toml")
pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(shutil.which("schemathesis") is None,
                                 reason="schemathesis is not installed (pip install schemathesis)")]


def test_schemathesis_finds_no_server_error_and_no_undocumented_response(make_daemon, tmp_path):
    # an instantaneous simulator: console moves and dwells the fuzzer sends take no time
    d = make_daemon(**{"simulator.speed": float("inf")})
    d.wait_connected()
    # one worker: schemathesis's workers are threads, and with two CPython 3.11.7's ast.parse
    # (hypothesis describing its filters) raced into "AST constructor recursion depth mismatch"
    proc = subprocess.run(
        [shutil.which("schemathesis"), "--config-file", str(CONFIG), "run",
         d.url + "/openapi.json", "--seed", "1", "--workers", "1", "--max-failures", "50",
         "--continue-on-failure", "--report", "junit", "--report-junit-path",
         str(tmp_path / "junit.xml")],
        capture_output=True, text=True, timeout=480, cwd=tmp_path)
    out = proc.stdout + proc.stderr
    summary = out[out.rfind("SUMMARY"):] if "SUMMARY" in out else out[-3000:]
    assert proc.returncode == 0, out[-12000:]
    assert "Stateful" in summary and "generated" in summary, summary
    assert d.get("/healthz").json()["ok"]
    print(summary, file=sys.stderr)
