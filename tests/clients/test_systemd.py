"""The systemd unit and the sd_notify protocol, against a real AF_UNIX socket and a real daemon."""
from __future__ import annotations

import shutil
import socket
import subprocess
import time

import pytest

from c5xd.sdnotify import Notifier

from .conftest import REPO

UNIT = REPO / "systemd" / "c5xd.service"


def _messages(sock: socket.socket, until: str, timeout: float) -> list[dict]:
    """Datagrams received (each parsed to a dict) up to and including one holding ``until``."""
    got: list[dict] = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        sock.settimeout(max(0.01, deadline - time.monotonic()))
        try:
            data = sock.recv(4096)
        except socket.timeout:
            break
        fields = dict(line.split("=", 1) for line in data.decode().splitlines())
        got.append(fields)
        if until in fields:
            return got
    raise AssertionError(f"no {until} within {timeout} s; got {got}")


@pytest.fixture
def notify_socket(tmp_path):
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    path = tmp_path / "notify.sock"
    sock.bind(str(path))
    yield sock, str(path)
    sock.close()


def test_daemon_reports_ready_pings_watchdog_and_says_stopping(start_daemon, notify_socket):
    sock, path = notify_socket
    # A 1 s watchdog: pings must come every 0.5 s.
    d = start_daemon(env={"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "1000000"})
    first = _messages(sock, "READY", 10)
    ready = first[-1]
    assert ready["READY"] == "1"
    assert ready["MAINPID"] == str(d.proc.pid)
    assert d.url.split("//")[1] in ready["STATUS"]
    t0 = time.monotonic()
    pings = [m for m in _messages(sock, "WATCHDOG", 3)]
    pings += _messages(sock, "WATCHDOG", 3)
    pings += _messages(sock, "WATCHDOG", 3)
    elapsed = time.monotonic() - t0
    assert sum("WATCHDOG" in m for m in pings) == 3
    assert elapsed < 2.5, f"3 watchdog pings took {elapsed:.2f} s at a 1 s deadline"
    assert any(m.get("STATUS", "").startswith("printer ") for m in first + pings)
    assert d.terminate() == 0
    assert _messages(sock, "STOPPING", 10)[-1]["STOPPING"] == "1"


def test_abstract_namespace_socket(tmp_path):
    name = f"c5xd-test-{time.monotonic_ns()}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind("\0" + name)
    try:
        n = Notifier.from_env({"NOTIFY_SOCKET": "@" + name, "WATCHDOG_USEC": "4000000"})
        assert n.watchdog_interval == 2.0
        assert n.ready("up")
        assert _messages(sock, "READY", 2)[-1] == {"READY": "1", "STATUS": "up",
                                                  "MAINPID": str(__import__("os").getpid())}
        assert n.watchdog()
        assert _messages(sock, "WATCHDOG", 2)[-1] == {"WATCHDOG": "1"}
    finally:
        sock.close()


def test_without_systemd_every_call_is_a_no_op():
    n = Notifier.from_env({})
    assert not n.enabled and n.watchdog_interval is None
    assert not n.ready("up") and not n.watchdog()


def test_watchdog_meant_for_another_pid_is_ignored():
    n = Notifier.from_env({"NOTIFY_SOCKET": "/nonexistent", "WATCHDOG_USEC": "1000000",
                           "WATCHDOG_PID": "1"})
    assert n.watchdog_interval is None


def test_unreachable_socket_is_logged_not_raised(caplog):
    n = Notifier("/nonexistent/notify.sock")
    assert n.ready("up") is False
    assert "sd_notify to /nonexistent/notify.sock failed" in caplog.text


def _unit_for_this_machine(tmp_path) -> str:
    exe = shutil.which("c5xd")
    if exe is None:
        pytest.skip("the c5xd command is not installed (pip install -e .)")
    unit = tmp_path / "c5xd.service"
    unit.write_text(UNIT.read_text().replace("/opt/c5xd/bin/c5xd", exe))
    return str(unit)


def test_unit_passes_systemd_analyze_verify(tmp_path):
    if shutil.which("systemd-analyze") is None:
        pytest.skip("systemd-analyze is not installed (apt-get install systemd)")
    r = subprocess.run(["systemd-analyze", "verify", "--man=no", _unit_for_this_machine(tmp_path)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and not r.stderr.strip(), r.stderr


def test_unit_is_sandboxed(tmp_path):
    text = UNIT.read_text()
    for line in ("Type=notify", "Restart=on-failure", "ProtectSystem=strict", "NoNewPrivileges=yes",
                 "SupplementaryGroups=dialout", "StateDirectory=c5xd", "PrivateTmp=yes",
                 "ProtectHome=yes"):
        assert f"\n{line}\n" in text, line
    assert "\nWatchdogSec=" in text
    if shutil.which("systemd-analyze") is None:
        pytest.skip("systemd-analyze is not installed (apt-get install systemd)")
    r = subprocess.run(["systemd-analyze", "security", "--offline=yes",
                        _unit_for_this_machine(tmp_path)], capture_output=True, text=True, timeout=60)
    if "--offline" in r.stderr and r.returncode != 0:
        pytest.skip(f"this systemd-analyze cannot score units offline: {r.stderr.strip()}")
    score = float(r.stdout.rsplit("Overall exposure level for", 1)[1].split(":")[1].split()[0])
    assert score <= 3.0, r.stdout[-2000:]


def test_unit_leaves_descriptors_for_the_connection_cap():
    """The service's descriptor limit holds the default HTTP connection cap and the 256 the
    daemon keeps for the printer, the database and the jobs (c5xd/http/connections.py): the
    default 1,024 was what a flood of half-open connections used up, failing the print."""
    from c5xd.config import ServerConfig
    from c5xd.http.connections import RESERVE
    limit = [int(line.split("=", 1)[1]) for line in UNIT.read_text().splitlines()
             if line.startswith("LimitNOFILE=")]
    assert limit and limit[0] >= ServerConfig().max_connections + RESERVE + 1024, limit


def _verify(unit: str):
    return subprocess.run(["systemd-analyze", "verify", "--man=no", unit], capture_output=True,
                          text=True, timeout=60)


def test_unit_names_what_exists_and_the_drop_in_recipe_works(tmp_path):
    text = UNIT.read_text()
    # the comment's and Documentation='s files: the install script puts the README there
    install = (REPO / "scripts" / "install.sh").read_text()
    assert "Documentation=file:///usr/local/share/doc/c5xd/README.md\n" in text
    assert "DOC=/usr/local/share/doc/c5xd/README.md" in install
    assert "ExecStart=/opt/c5xd/bin/c5xd --config /etc/c5xd/c5xd.yaml --state-dir /var/lib/c5xd\n" in text
    assert "INSTALL.md" not in text and "scripts/install.sh" in text
    if shutil.which("systemd-analyze") is None:
        pytest.skip("systemd-analyze is not installed (apt-get install systemd)")
    # the recipe the unit's comment and the README give: an empty ExecStart= first
    recipe = text.split("#   [Service]\n", 1)[1].split("[Unit]", 1)[0]
    lines = [l.removeprefix("#   ") for l in recipe.splitlines()]
    assert lines[:2] == ["ExecStart=", "ExecStart=/path/to/c5xd --config /etc/c5xd/c5xd.yaml --state-dir /var/lib/c5xd"]
    unit = _unit_for_this_machine(tmp_path)
    exe = shutil.which("c5xd")
    dropin = tmp_path / "c5xd.service.d"
    dropin.mkdir()
    (dropin / "override.conf").write_text("[Service]\n" + "\n".join(lines[:2]).replace("/path/to/c5xd", exe) + "\n")
    r = _verify(unit)
    assert r.returncode == 0 and not r.stderr.strip(), r.stderr
    # without the empty line systemd refuses it, as the issue found
    (dropin / "override.conf").write_text(f"[Service]\nExecStart={exe} --config /etc/c5xd/c5xd.yaml\n")
    r = _verify(unit)
    assert "more than one ExecStart=" in r.stderr, r.stderr
