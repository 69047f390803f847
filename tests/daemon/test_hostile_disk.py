"""A full disk is said plainly (issue 27, item 5), tried as the issue did: the state folder on a
12 MB file system (a real tmpfs, mounted here: root only), a print running, uploads of 1.3 MB
until the disk is full, then the rest of it filled by another writer.

Uploads are refused 507 with the free space before their body is stored, state changes on the
full disk answer 507 (never 500, never a traceback), the print goes on, and after a kill -9 and
a restart every accepted job is there.
"""
from __future__ import annotations

import os
import shutil
import subprocess

import pytest
import requests

from .conftest import gcode_bytes


@pytest.fixture
def small_disk(tmp_path):
    mount = tmp_path / "disk"
    mount.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=12m", "tmpfs", str(mount)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a 12 MB tmpfs here (root only): {r.stderr.strip()}")
    yield mount
    subprocess.run(["umount", "-l", str(mount)], capture_output=True)


def upload(d, i: int) -> requests.Response:
    # 1.3 MB of G-code, as the uploads
    data = gcode_bytes(1) + b"".join(b"G1 X%d Y1 Z53 F3000 ; padding the file to 1.3 MB\n"
                                     % (k % 40) for k in range(26000))
    return requests.post(d.url + "/api/jobs", files={"gcode": (f"u{i}.gcode", data)}, timeout=60)


@pytest.mark.slow
def test_a_full_disk_is_a_507_the_print_goes_on_and_nothing_accepted_is_lost(
        daemon_process, small_disk, tmp_path):
    config = tmp_path / "c5xd.yaml"
    config.write_text("queue:\n  autostart: false\nlimits:\n  disk_reserve_mb: 2\n")
    state = small_disk / "state"
    d = daemon_process("--config", str(config), "--state-dir", str(state), autostart=False)
    d.wait_connected()
    resp = d.post("/api/jobs", files={"gcode": ("long.gcode", gcode_bytes(30000))})
    assert resp.status_code == 201, resp.text
    printing = resp.json()["id"]
    assert d.post(f"/api/jobs/{printing}/start").status_code == 200
    d.wait_state(printing, "printing")

    accepted, refused = [], None
    for i in range(20):
        r = upload(d, i)
        if r.status_code != 201:
            refused = r
            break
        accepted.append(r.json()["id"])
    assert refused is not None and refused.status_code == 507, (refused and refused.text)
    error = refused.json()["error"]
    assert error["code"] == "insufficient_storage"
    assert "MB free" in error["message"] and "limits.disk_reserve_mb" in error["message"]
    assert len(accepted) >= 3
    print(f"disk: {len(accepted)} uploads of 1.3 MB accepted, the next 507: {error['message']}")
    # refused before its body was stored: nothing of it left, the reserve still free
    free = shutil.disk_usage(small_disk).free
    assert free >= 2e6 - 64 * 1024, free
    assert not [p for p in (state / "jobs").iterdir() if p.name not in accepted + [printing]]
    # the free space, as clients see it
    for path in ("/api/server", "/api/c5xd/server"):
        disk = d.get(path).json()["disk"]
        assert abs(disk["free"] - shutil.disk_usage(small_disk).free) < 1e6, (path, disk)
        assert disk["reserve"] == 2_000_000 and disk["total"] <= 12 * 2 ** 20

    # another writer takes the rest of the disk: state changes answer 507, never 500
    filler = small_disk / "filler"
    with open(filler, "wb") as fh:
        try:
            while True:
                fh.write(b"\0" * 65536)
                fh.flush()
        except OSError:
            pass
    answers = []
    for method, path in [("POST", "/api/queue/start"), ("POST", "/api/queue/pause"),
                         ("PATCH", f"/api/jobs/{accepted[0]}"),
                         ("POST", f"/api/jobs/{accepted[-1]}/cancel")] * 3:
        kw = {"json": {"name": "renamed on a full disk"}} if method == "PATCH" else {}
        answers.append((path, requests.request(method, d.url + path, timeout=30, **kw)))
    assert all(r.status_code < 500 or r.status_code == 507 for _, r in answers), \
        [(p, r.status_code, r.text) for p, r in answers]
    full = [r for _, r in answers if r.status_code == 507]
    print("disk full, state changes:", [(p, r.status_code) for p, r in answers])
    assert all(r.json()["error"]["code"] == "insufficient_storage" for r in full)
    assert upload(d, 99).status_code == 507
    # the print goes on with the disk full
    line = d.get("/api/c5xd/printer").json()["job"]["line"]
    d.wait_line(line + 200, timeout=60)
    os.unlink(filler)
    job = d.wait_state(printing, ("done", "failed", "cancelled"), timeout=300)
    assert job["state"] == "done", job["reason"]
    log = d.log_path.read_text()
    assert "Traceback" not in log, log[-3000:]

    d.kill()
    d2 = daemon_process("--config", str(config), "--state-dir", str(state), autostart=False)
    jobs = {j["id"]: j for j in d2.get("/api/jobs", params={"limit": 1000}).json()["jobs"]}
    assert set(accepted) | {printing} <= set(jobs)
    assert jobs[printing]["state"] == "done"
    for job_id in accepted:
        assert d2.get(f"/api/jobs/{job_id}/files/gcode").status_code == 200
