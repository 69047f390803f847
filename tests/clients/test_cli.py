"""The `c5x` client against a real daemon: submit, status, queue, pause/resume, cancel, watch,
calibrate; where the URL and key come from; one-line errors."""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import pytest

from .conftest import EXAMPLE, REPO, gcode_text


def c5x(*args: str, env: dict | None = None, home=None, timeout: float = 120):
    base = {k: v for k, v in os.environ.items() if not k.startswith("C5X_")}
    if home is not None:
        base["XDG_CONFIG_HOME"] = str(home)
    return subprocess.run([sys.executable, "-m", "clients.cli", *args], capture_output=True,
                          text=True, cwd=REPO, env={**base, **(env or {})}, timeout=timeout)


@pytest.fixture
def daemon(start_daemon):
    d = start_daemon()
    d.wait_connected()
    return d


@pytest.fixture
def env(daemon, tmp_path):
    return {"C5X_URL": daemon.url, "XDG_CONFIG_HOME": str(tmp_path / "no-config")}


def gcode_file(tmp_path, moves: int, name: str = "plain.gcode"):
    path = tmp_path / name
    path.write_text(gcode_text(moves))
    return path


def job_id(stdout: str) -> str:
    return re.search(r"job ([0-9a-f]{12})", stdout).group(1)


def test_watch_shows_a_live_bar_and_exits_with_done(start_daemon, tmp_path):
    # Slow enough that the print lasts several of the daemon's 1 s progress reports.
    daemon = start_daemon(sim_speed=100.0)
    daemon.wait_connected()
    env = {"C5X_URL": daemon.url, "XDG_CONFIG_HOME": str(tmp_path / "no-config")}
    assert c5x("queue", "pause", env=env).returncode == 0
    r = c5x("submit", str(gcode_file(tmp_path, 2500)), env=env)
    assert r.returncode == 0, r.stderr
    jid = job_id(r.stdout)
    watch = subprocess.Popen([sys.executable, "-m", "clients.cli", "watch", jid], cwd=REPO,
                             env={**os.environ, **env}, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    first = watch.stderr.readline()   # its first bar: subscribed, so it misses nothing from here
    assert c5x("queue", "start", env=env).returncode == 0
    out, err = watch.communicate(timeout=120)
    err = first + err
    assert watch.returncode == 0, err
    bars = re.findall(r"^printing\s+\[([#.]{30})\]\s+([\d.]+)%\s+line (\d+)/(\d+)", err, re.M)
    assert len(bars) >= 3, err
    percents = [float(p) for _, p, _, _ in bars]
    assert percents == sorted(percents) and percents[-1] > percents[0]
    assert all(b.count("#") == round(float(p) / 100 * 30) for b, p, _, _ in bars)
    assert re.search(r"^done\s+\[#{30}\] 100\.0%", err, re.M), err
    assert err.rstrip().endswith(f"job {jid} done")


def test_watch_on_a_terminal_redraws_one_line(start_daemon, tmp_path):
    import pty
    daemon = start_daemon(sim_speed=100.0)
    daemon.wait_connected()
    env = {"C5X_URL": daemon.url, "XDG_CONFIG_HOME": str(tmp_path / "no-config")}
    assert c5x("queue", "pause", env=env).returncode == 0
    jid = job_id(c5x("submit", str(gcode_file(tmp_path, 2000)), env=env).stdout)
    leader, follower = pty.openpty()
    watch = subprocess.Popen([sys.executable, "-m", "clients.cli", "watch", jid], cwd=REPO,
                             env={**os.environ, **env}, stdin=follower, stdout=follower,
                             stderr=follower)
    os.close(follower)
    screen = os.read(leader, 4096)   # its first draw: subscribed, so it misses nothing from here
    assert c5x("queue", "start", env=env).returncode == 0
    while True:
        try:
            chunk = os.read(leader, 4096)
        except OSError:  # the watcher exited and the pty closed
            break
        if not chunk:
            break
        screen += chunk
    os.close(leader)
    assert watch.wait(30) == 0
    text = screen.decode()
    redraws = text.split("\r\x1b[K")
    assert len(redraws) >= 4, text  # redrawn in place, not scrolled
    assert sum("printing  [" in r for r in redraws) >= 2
    assert not any("\n" in r for r in redraws[1:-1]), text  # each state on the same line
    assert redraws[-1].strip() == f"job {jid} done"


def test_watch_exit_status_is_the_outcome_cancelled_and_failed(daemon, env, tmp_path):
    assert c5x("queue", "pause", env=env).returncode == 0
    jid = job_id(c5x("submit", str(gcode_file(tmp_path, 50)), env=env).stdout)
    watch = subprocess.Popen([sys.executable, "-m", "clients.cli", "watch", jid], cwd=REPO,
                             env={**os.environ, **env}, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    first = watch.stderr.readline()   # its first bar: subscribed, so it sees the cancel come
    cancel = c5x("cancel", jid, env=env)
    assert cancel.returncode == 0 and "cancelled" in cancel.stdout, cancel.stderr
    _, err = watch.communicate(timeout=60)
    err = first + err
    assert watch.returncode == 4, err
    assert f"job {jid} cancelled: cancelled by request" in err
    # A finished job answers at once, with the same status.
    assert c5x("watch", jid, env=env).returncode == 4

    # A print the firmware halts (M112 in the file) fails; watch says so with 1.
    halt = tmp_path / "halt.gcode"
    halt.write_text("G28\nG1 X10 F3000\nM112\nG1 X20\n")
    assert c5x("queue", "start", env=env).returncode == 0
    r = c5x("submit", str(halt), "--watch", env=env)
    assert r.returncode == 1, r.stderr
    assert re.search(r"job [0-9a-f]{12} failed: .*[Ee]mergency stop", r.stderr), r.stderr


def test_submit_conformal_status_queue_move_and_remove(daemon, env, tmp_path):
    assert c5x("queue", "pause", env=env).returncode == 0
    settings = tmp_path / "s.json"
    settings.write_text(json.dumps({"pattern": "contour", "width": 0.5}))
    r = c5x("submit", str(EXAMPLE / "buzzer.stl"), "--boundary", str(EXAMPLE / "boundary.json"),
            "--settings", str(settings), "--width", "0.6", "--name", "cli buzzer",
            "--registration", "probe", "--json", env=env)
    assert r.returncode == 0, r.stderr
    job = json.loads(r.stdout)
    assert job["name"] == "cli buzzer" and job["settings"]["width"] == 0.6  # the flag wins
    assert job["settings"]["registration"] == "probe"
    a = job_id(c5x("submit", str(gcode_file(tmp_path, 20, "a.gcode")), env=env).stdout)
    b = job_id(c5x("submit", str(gcode_file(tmp_path, 20, "b.gcode")), env=env).stdout)
    listing = c5x("queue", env=env).stdout
    assert listing.index(a) < listing.index(b)
    assert "cli buzzer" in listing
    moved = c5x("queue", "move", b, "1", env=env)
    assert moved.returncode == 0, moved.stderr
    assert [j["id"] for j in daemon.get("/api/queue").json()["jobs"]][0] == b
    assert c5x("queue", "remove", a, env=env).returncode == 0
    assert a not in [j["id"] for j in daemon.get("/api/queue").json()["jobs"]]
    status = c5x("status", env=env)
    assert status.returncode == 0
    assert re.search(r"^printer\s+idle \(simulated\), connected", status.stdout, re.M), status.stdout
    assert re.search(r"^position\s+X [\d.-]+\s+Y [\d.-]+\s+Z [\d.-]+\s+A [\d.-]+\s+B [\d.-]+",
                     status.stdout, re.M)
    assert "queue     paused (paused by request), 2 waiting" in status.stdout
    bad = c5x("queue", "move", b, "9", env=env)
    assert bad.returncode == 2 and bad.stderr.strip() == "c5x queue: queue move needs a position from 1 to 2"


def test_pause_resume_cancel_the_print(daemon, env, tmp_path):
    jid = job_id(c5x("submit", str(gcode_file(tmp_path, 60000)), env=env).stdout)
    daemon.wait_state(jid, "printing")
    r = c5x("pause", env=env)
    assert r.returncode == 0 and r.stdout.startswith(f"printer paused job {jid}"), r.stdout + r.stderr
    again = c5x("pause", env=env)
    assert again.returncode == 2 and "already paused" in again.stderr
    assert c5x("resume", env=env).returncode == 0
    assert daemon.get(f"/api/jobs/{jid}").json()["state"] == "printing"
    r = c5x("cancel", env=env)
    assert r.returncode == 0 and "cancelled" in r.stdout
    assert daemon.wait_state(jid, "cancelled")


def test_calibrate_shows_stores_and_activates(daemon, env, tmp_path):
    assert "no calibration stored" in c5x("calibrate", env=env).stdout
    assert "tool_z_offset" in c5x("calibrate", "--routines", env=env).stdout
    offsets = tmp_path / "cal.json"
    offsets.write_text(json.dumps({"offsets": {"tool_offsets": {"T0": [0, 0, 0.1]}},
                                   "residuals": {"rms_mm": 0.004}}))
    r = c5x("calibrate", "--set", str(offsets), env=env)
    assert r.returncode == 0, r.stderr
    first = re.match(r"#(\d+) ", r.stdout).group(1)
    shown = c5x("calibrate", env=env).stdout
    assert '"rms_mm": 0.004' in shown and "manual" in shown
    offsets.write_text(json.dumps({"tool_offsets": {"T0": [0, 0, 0.2]}}))
    assert c5x("calibrate", "--set", str(offsets), env=env).returncode == 0
    assert c5x("calibrate", "--activate", first, env=env).returncode == 0
    assert daemon.get("/api/calibration").json()["current"]["id"] == int(first)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"offsets": {"nonsense": 1}}))
    r = c5x("calibrate", "--set", str(bad), env=env)
    assert r.returncode == 2 and "unknown entries" in r.stderr and "Traceback" not in r.stderr


def test_url_and_key_from_flags_env_and_config_file(start_daemon, tmp_path):
    key = "s3cret-key-123"
    config = tmp_path / "c5xd.yaml"
    config.write_text(f"auth:\n  api_keys: [{key}]\n")
    d = start_daemon("--config", str(config))
    home = tmp_path / "home"
    (home / "c5x").mkdir(parents=True)
    no_key = c5x("status", "--url", d.url, home=home)
    assert no_key.returncode == 2 and "API key is required" in no_key.stderr
    assert c5x("status", "--url", d.url, "--api-key", key, home=home).returncode == 0
    assert c5x("status", home=home, env={"C5X_URL": d.url, "C5X_API_KEY": key}).returncode == 0
    (home / "c5x" / "config.yaml").write_text(f"url: {d.url}\napi_key: {key}\n")
    assert c5x("status", home=home).returncode == 0
    wrong = c5x("status", "--api-key", "wrong-key-000", home=home)  # the flag beats the file
    assert wrong.returncode == 2 and "not valid" in wrong.stderr
    (home / "c5x" / "config.yaml").write_text("url: [unclosed\n")
    r = c5x("status", home=home)
    assert r.returncode == 2 and "config.yaml: not valid YAML" in r.stderr


def test_errors_are_one_line(tmp_path):
    gone = c5x("status", "--url", "http://127.0.0.1:9", home=tmp_path)
    assert gone.returncode == 2
    assert gone.stderr.strip() == "c5x status: cannot reach the daemon at http://127.0.0.1:9: Connection refused"
    r = c5x("submit", str(EXAMPLE / "buzzer.stl"), "--url", "http://127.0.0.1:9", home=tmp_path)
    assert r.returncode == 2 and "needs --boundary" in r.stderr
    r = c5x("watch", "--url", "ftp://x", home=tmp_path)
    assert r.returncode == 2 and "must start with http://" in r.stderr


def test_daemon_refusals_are_shown_with_its_message(daemon, env, tmp_path):
    empty = tmp_path / "empty.gcode"
    empty.write_text("")
    r = c5x("submit", str(empty), env=env)
    assert r.returncode == 2
    assert r.stderr.strip() == "c5x submit: G-code 'empty.gcode' is empty (HTTP 400 invalid_gcode)"
    r = c5x("watch", "0123456789ab", env=env)
    assert r.returncode == 2 and "no job with id '0123456789ab'" in r.stderr


def test_start_prints_a_stored_upload(daemon, env, tmp_path):
    import requests
    up = requests.post(daemon.url + "/api/files/local", timeout=30,
                       files={"file": ("stored.gcode", gcode_text(50).encode())}).json()["job"]
    assert up["stored"] is True
    listed = c5x("queue", env=env).stdout
    assert "(no job waiting)" in listed and f"stored {up['id']}" in listed
    r = c5x("start", up["id"], env=env)
    assert r.returncode == 0 and up["id"] in r.stdout, r.stdout + r.stderr
    assert daemon.wait_state(up["id"], "done")
    again = c5x("start", up["id"], env=env)
    assert again.returncode != 0 and "only a waiting job" in again.stderr
    assert again.stderr.count("\n") == 1
