"""scripts/install.sh, run for real into a temporary root (``--root``): it builds the wheel from
this checkout, makes a fresh virtualenv, installs the wheel and its dependencies from PyPI,
creates the user, writes the config and the unit. Then what a new user would do: start that
installed ``c5xd --simulate`` from an empty folder, submit the example job with curl and see it
done; run the script again (an upgrade) and ``--uninstall`` it (the state stays).

Needs root (the script refuses otherwise) and PyPI; the one install takes about a minute."""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.waiting import wait_until

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO / "scripts" / "install.sh"
EXAMPLE = REPO / "examples" / "buzzer"
KEY = re.compile(r"^    ([A-Za-z0-9_-]{40,})$", re.M)

pytestmark = [pytest.mark.network, pytest.mark.slow,
              pytest.mark.skipif(os.geteuid() != 0, reason="scripts/install.sh runs as root")]


def _clean_env(**extra) -> dict:
    """No PYTHONPATH: what runs must be what the script installed, not this checkout."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return {**env, **extra}


def install(root: Path, *args: str) -> subprocess.CompletedProcess:
    proc = subprocess.run(["bash", str(SCRIPT), "--root", str(root), *args], capture_output=True,
                          text=True, env=_clean_env(PYTHON=sys.executable), timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    root = tmp_path_factory.mktemp("root")
    return root, install(root)


def test_install_lays_out_venv_user_config_and_enabled_unit(installed, tmp_path):
    root, proc = installed
    venv = root / "opt" / "c5xd"
    assert (venv / "bin" / "c5xd").is_file() and (venv / "bin" / "c5x").is_file()
    # the wheel's own files, not this checkout's
    where = subprocess.run([str(venv / "bin" / "python"), "-c", "import c5xd, slicing; print(c5xd.__file__, slicing.__file__)"],
                           capture_output=True, text=True, cwd=tmp_path, env=_clean_env())
    assert where.returncode == 0 and where.stdout.count(str(venv / "lib")) == 2, where
    no_embreex = subprocess.run([str(venv / "bin" / "python"), "-c", "import embreex"],
                                capture_output=True, text=True, env=_clean_env())
    assert "No module named 'embreex'" in no_embreex.stderr

    # the user, in dialout
    passwd = (root / "etc" / "passwd").read_text()
    assert re.search(r"^c5xd:x:\d+:\d+:[^:]*:/var/lib/c5xd:/usr/sbin/nologin$", passwd, re.M)
    dialout = next(l for l in (root / "etc" / "group").read_text().splitlines() if l.startswith("dialout:"))
    assert "c5xd" in dialout.rsplit(":", 1)[1].split(",")

    # the config: new key, printed once, readable by root and the c5xd group only
    config = root / "etc" / "c5xd" / "c5xd.yaml"
    keys = KEY.findall(proc.stdout)
    assert len(keys) == 1 and f"'{keys[0]}'" in config.read_text()
    assert config.stat().st_mode & 0o777 == 0o640 and config.stat().st_uid == 0
    group = next(l for l in (root / "etc" / "group").read_text().splitlines() if l.startswith("c5xd:"))
    assert config.stat().st_gid == int(group.split(":")[2])
    check = subprocess.run(
        [str(venv / "bin" / "python"), "-c", "import sys; from c5xd.config import load_config, check_machine; "
         "c = load_config(sys.argv[1]); check_machine(c); print(c.server.host, c.server.port, c.machine_path())",
         str(config)], capture_output=True, text=True, cwd=tmp_path, env=_clean_env())
    assert check.returncode == 0, check.stderr
    host, port, machine = check.stdout.split()
    assert host == "0.0.0.0" and port == "7350"
    assert machine.startswith(str(venv / "lib")) and machine.endswith("c5xd/bundled/e3d-toolchanger.yaml")

    # the unit: ExecStart into the venv, enabled, its Documentation= file there
    unit = root / "etc" / "systemd" / "system" / "c5xd.service"
    text = unit.read_text()
    assert "\nExecStart=/opt/c5xd/bin/c5xd --config /etc/c5xd/c5xd.yaml --state-dir /var/lib/c5xd\n" in text
    wants = root / "etc" / "systemd" / "system" / "multi-user.target.wants" / "c5xd.service"
    assert wants.is_symlink() and os.readlink(wants) == "/etc/systemd/system/c5xd.service"
    doc = re.search(r"^Documentation=file://(\S+)$", text, re.M).group(1)
    assert (root / doc.lstrip("/")).read_text() == (REPO / "README.md").read_text()
    # the pages and the picture the README links to are beside it, so its links work there too
    beside = (root / doc.lstrip("/")).parent
    pages = re.findall(r"\]\(((?:docs/|LICENSE)[^)#]*)", (REPO / "README.md").read_text())
    assert "docs/install.md" in pages and "docs/images/dashboard.png" in pages and "LICENSE" in pages
    for page in pages:
        if (REPO / page).exists():
            assert (beside / page).read_bytes() == (REPO / page).read_bytes(), page
    if shutil.which("systemd-analyze") is None:
        pytest.skip("systemd-analyze is not installed (apt-get install systemd)")
    # the unit as written, with its paths mapped into the temporary root
    mapped = tmp_path / "c5xd.service"
    mapped.write_text(text.replace("/opt/c5xd/bin/c5xd", str(venv / "bin" / "c5xd")))
    r = subprocess.run(["systemd-analyze", "verify", "--man=no", str(mapped)], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0 and not r.stderr.strip(), r.stderr


def _curl(*args: str) -> str:
    proc = subprocess.run(["curl", "-fsS", "--max-time", "60", *args], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def test_installed_daemon_prints_the_example_from_an_empty_folder(installed, tmp_path):
    if shutil.which("curl") is None:
        pytest.skip("curl is not installed (apt-get install curl)")
    root, _ = installed
    venv = root / "opt" / "c5xd"
    empty = tmp_path / "empty"
    empty.mkdir()
    listed = subprocess.run([str(venv / "bin" / "c5x"), "machines"], capture_output=True, text=True,
                            cwd=empty, env=_clean_env())
    assert listed.returncode == 0 and len(listed.stdout.splitlines()) == 4, listed.stderr
    proc = subprocess.Popen([str(venv / "bin" / "c5xd"), "--simulate", "--sim-speed", "1000", "--port", "0",
                             "--state-dir", str(tmp_path / "state"), "--log-level", "WARNING"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=empty,
                            env=_clean_env(), start_new_session=True)
    try:
        line = proc.stdout.readline()
        m = re.search(r"listening on (http://\S+)", line)
        assert m, f"{line!r} {proc.stderr.read() if proc.poll() is not None else ''}"
        url = m.group(1)
        assert "<html" in _curl(url + "/dashboard/").lower()
        job = json.loads(_curl("-F", f"mesh=@{EXAMPLE / 'buzzer.stl'}", "-F", f"boundary=@{EXAMPLE / 'boundary.json'}",
                               "-F", f"settings=@{EXAMPLE / 'settings.json'}",
                               "-F", "print=true", url + "/api/jobs"))   # nothing prints unasked
        job = wait_until(lambda: json.loads(_curl(f"{url}/api/jobs/{job['id']}")), "the job's end",
                         240, interval=0.5, until=lambda j: j["state"] in ("done", "failed", "cancelled"))
        assert job["state"] == "done", job
        assert job["report"]["slicing"]["coverage"] > 0.999 and job["report"]["slicing"]["paths"] == 1  # the contour rings, joined
        assert list(empty.iterdir()) == [], "c5xd wrote into the folder it was started from"
    finally:
        proc.terminate()
        proc.wait(30)


def test_running_it_again_upgrades_in_place_and_keeps_the_config(installed):
    root, first = installed
    config = root / "etc" / "c5xd" / "c5xd.yaml"
    before = config.read_text()
    init = next((root / "opt" / "c5xd" / "lib").glob("python*/site-packages/c5xd/__init__.py"))
    mtime = init.stat().st_mtime_ns
    again = install(root)
    assert config.read_text() == before
    assert not KEY.search(again.stdout), "the API key is shown only when it is made"
    assert "kept /etc/c5xd/c5xd.yaml" in again.stdout and "upgraded in place" in again.stdout
    assert init.stat().st_mtime_ns > mtime, "c5xd itself was not reinstalled"


def test_uninstall_removes_all_but_config_and_state(installed):
    root, _ = installed
    state = root / "var" / "lib" / "c5xd"
    state.mkdir(parents=True, exist_ok=True)
    (state / "c5xd.sqlite").write_text("jobs")
    out = install(root, "--uninstall").stdout
    assert "kept /etc/c5xd/c5xd.yaml, /var/lib/c5xd" in out
    for gone in ("opt/c5xd", "etc/systemd/system/c5xd.service", "usr/lib/sysusers.d/c5xd.conf",
                 "etc/systemd/system/multi-user.target.wants/c5xd.service", "usr/local/share/doc/c5xd"):
        assert not (root / gone).exists() and not (root / gone).is_symlink(), gone
    assert (state / "c5xd.sqlite").read_text() == "jobs"
    assert (root / "etc" / "c5xd" / "c5xd.yaml").is_file()
