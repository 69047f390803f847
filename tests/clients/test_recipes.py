"""The curl recipes of docs/http-api.md, run verbatim against a daemon with an API key."""
from __future__ import annotations

import re
import shutil
import subprocess

import pytest

from .conftest import REPO

RECIPES = REPO / "docs" / "http-api.md"
KEY = "recipe-test-key-0123"


def recipe_blocks() -> list[str]:
    text = RECIPES.read_text()
    return re.findall(r"^```sh\n(.*?)^```", text.split("\n## curl recipes\n", 1)[1].split("\n## ", 1)[0], re.M | re.S)


def test_recipes_cover_the_common_actions():
    script = "\n".join(recipe_blocks())
    for action in ("/api/jobs\"", "-F gcode=@", "/api/queue/order", "/api/queue/start",
                   "/api/printer/pause", "/api/printer/resume", "/api/printer/cancel",
                   "/api/printer/gcode", "/api/events", "/files/report", "/api/calibration/run",
                   "-X DELETE", "/export", "/api/jobs/import", "/api/printer/emergency_stop"):
        assert action in script, f"no recipe uses {action}"


@pytest.mark.skipif(shutil.which("curl") is None, reason="curl is not installed")
def test_recipes_run_verbatim(start_daemon, tmp_path):
    config = tmp_path / "c5xd.yaml"
    config.write_text(f"auth:\n  api_keys: [{KEY}]\n")
    # Slow enough that the print is still running when the recipes pause it.
    daemon = start_daemon("--config", str(config), sim_speed=20.0)
    work = tmp_path / "work"
    work.mkdir()
    (work / "examples").symlink_to(REPO / "examples")
    blocks = recipe_blocks()
    assert len(blocks) >= 10
    script = "set -eu\n" + "\n".join(
        f"echo '### recipe {n}' >&2\n{block}" for n, block in enumerate(blocks, 1))
    r = subprocess.run(["bash", "-c", script], cwd=work, capture_output=True, text=True,
                       timeout=200, env={"PATH": "/usr/bin:/bin:/usr/local/bin",
                                         "C5X_URL": daemon.url, "C5X_API_KEY": KEY})
    failed_at = (re.findall(r"### recipe (\d+)", r.stderr) or ["?"])[-1]
    assert r.returncode == 0, f"recipe {failed_at} failed:\n{blocks[int(failed_at) - 1] if failed_at != '?' else ''}\n{r.stderr[-3000:]}"
    assert (work / "buzzer.gcode").stat().st_size > 1000
    assert (work / "buzzer.c5xjob.zip").exists()
    assert '"coverage"' in r.stdout and '"state": "paused"' in r.stdout
    job_id = re.search(r"([0-9a-f]{12})$", r.stdout, re.M).group(1)  # `echo "$JOB"`, after JSON
    job = daemon.get(f"/api/jobs/{job_id}", headers={"X-Api-Key": KEY}).json()
    assert job["state"] == "cancelled" and job["report"]["slicing"]["coverage"] > 0.99
    # Without the key the daemon refuses; the recipes really needed it.
    assert daemon.get("/api/c5xd/printer").status_code == 401
