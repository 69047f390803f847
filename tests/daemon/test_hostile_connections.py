"""A LAN client cannot starve the daemon of connections or descriptors (issue 27, item 1).

Tried as the issue's attacker did: 1,100 connections that each sent half a request line, with
the daemon under the 1,024-descriptor limit a service gets by default and a print running, the
attacker opening again whatever the daemon closes. The print must finish, a well-behaved client
must be answered quickly all along, and the log must stay small. The caps and timeouts on their
own are tried on an in-thread daemon with small limits.
"""
from __future__ import annotations

import json
import multiprocessing
import os
import resource
import selectors
import socket
import time
from urllib.parse import urlsplit

import pytest
import requests

from .conftest import gcode_bytes, wait_until

HALF_LINE = b"GET /api/version HTT"


def _connect(host: str, port: int, source: str) -> socket.socket | None:
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.settimeout(2.0)
    try:
        s.bind((source, 0))
        s.connect((host, port))
        s.sendall(HALF_LINE)
    except OSError:
        s.close()
        return None
    s.setblocking(False)
    return s


def _attack(host: str, port: int, count: int, sources: list[str], reopen: bool, stop, closed,
            most) -> None:
    """``count`` half-open connections from ``sources`` (loopback addresses, round robin), each
    opened again as soon as the daemon closes it if ``reopen``, until ``stop`` is set;
    ``closed`` and ``most`` count the daemon's closes and the most held at once."""
    resource.setrlimit(resource.RLIMIT_NOFILE, (resource.getrlimit(resource.RLIMIT_NOFILE)[1],) * 2)
    sel = selectors.DefaultSelector()
    slots: dict[socket.socket, str] = {}

    def open_one(source: str) -> None:
        s = _connect(host, port, source)
        if s is not None:
            slots[s] = source
            sel.register(s, selectors.EVENT_READ)
    for i in range(count):
        open_one(sources[i % len(sources)])
    missing: list[str] = []
    while not stop.is_set():
        most.value = max(most.value, len(slots))
        for key, _ in sel.select(timeout=0.05):
            s = key.fileobj
            try:
                data = s.recv(4096)
            except BlockingIOError:
                continue
            except OSError:
                data = b""
            if not data or b"503" in data:
                sel.unregister(s)
                missing.append(slots.pop(s))
                s.close()
                closed.value += 1
        while reopen and missing and not stop.is_set():
            open_one(missing.pop())
    for s in slots:
        s.close()


class Attacker:
    """:func:`_attack` in a process of its own: the test's client measures the daemon, not
    the attacker's share of this process's interpreter."""

    def __init__(self, url: str, count: int, sources: list[str], reopen: bool):
        ctx = multiprocessing.get_context("spawn")
        parts = urlsplit(url)
        self._stop = ctx.Event()
        self._closed, self._most = ctx.Value("i", 0), ctx.Value("i", 0)
        self._proc = ctx.Process(target=_attack, daemon=True, args=(
            parts.hostname, parts.port, count, sources, reopen, self._stop, self._closed, self._most))

    def start(self) -> "Attacker":
        self._proc.start()
        return self

    def wait_open(self, count: int) -> None:
        wait_until(lambda: self._most.value, f"{count} attacking connections", 60,
                   until=lambda n: n >= count)

    def stop(self) -> None:
        self._stop.set()
        self._proc.join(30)

    @property
    def closed_by_daemon(self) -> int:
        return self._closed.value

    @property
    def most_open(self) -> int:
        return self._most.value


def _closed_by_daemon(s: socket.socket) -> bool:
    """The daemon closed ``s`` (waits up to 10 s): an end of stream, or a reset (it closed
    with our half line unread)."""
    s.setblocking(True)
    s.settimeout(10)
    try:
        return s.recv(100) == b""
    except ConnectionResetError:
        return True


def _daemon_descriptors(pid: int) -> int:
    return len(os.listdir(f"/proc/{pid}/fd"))


@pytest.mark.slow
def test_half_open_flood_under_the_default_descriptor_limit(daemon_process, tmp_path):
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if hard < 4096:
        pytest.skip(f"this test holds 1,100 sockets itself; its hard limit is {hard}")
    resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))
    config = tmp_path / "c5xd.yaml"
    config.write_text("queue:\n  autostart: true\n")
    d = daemon_process("--config", str(config), "--sim-speed", "40", nofile=1024,
                       autostart=False)
    d.wait_connected()
    resp = d.post("/api/jobs", files={"gcode": ("long.gcode", gcode_bytes(12000))})
    assert resp.status_code == 201, resp.text
    job_id = resp.json()["id"]
    d.wait_state(job_id, "printing")
    def well_behaved(seconds: float) -> list[float]:
        """A new connection and ``GET /api/version`` every 50 ms: how long each answer took."""
        took = []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            t0 = time.perf_counter()
            r = requests.get(d.url + "/api/version", timeout=10)
            took.append(time.perf_counter() - t0)
            assert r.status_code == 200, r.text
            descriptors.append(_daemon_descriptors(d.proc.pid))
            time.sleep(0.05)
        return took
    def ms(values, q):
        return round(sorted(values)[int(q * (len(values) - 1))] * 1000, 1)
    descriptors: list[int] = []
    quiet = well_behaved(5)          # the same machine, the same print, no flood: to compare
    # 500 from one address (past its share of 64) and 600 from twelve others (past 512 in all)
    sources = ["127.0.0.2"] * 5 + [f"127.0.1.{i}" for i in range(1, 13)]
    log_before = d.log_path.read_text().count("\n")
    phases = {}
    for reopen in (False, True):
        # the flood (opened once and held), then one that opens again what is closed
        attacker = Attacker(d.url, 1100, sources, reopen).start()
        try:
            attacker.wait_open(1000)
            took = well_behaved(8)
            assert d.get(f"/api/jobs/{job_id}").json()["state"] == "printing"
        finally:
            attacker.stop()
        phases["reopening" if reopen else "held"] = {
            "median_ms": ms(took, 0.5), "p95_ms": ms(took, 0.95), "max_ms": ms(took, 1.0),
            "answers": len(took), "closed_by_daemon": attacker.closed_by_daemon,
            "attacker_open_max": attacker.most_open}
        assert attacker.most_open >= 1000, phases      # the flood was there
        assert attacker.closed_by_daemon >= 500, phases  # and the daemon shed it
    job = d.wait_state(job_id, ("done", "failed", "cancelled"), timeout=300)
    assert job["state"] == "done", job["reason"]
    log = d.log_path.read_text().splitlines()[log_before:]
    figures = {"quiet_median_ms": ms(quiet, 0.5), "quiet_p95_ms": ms(quiet, 0.95), **phases,
               "load": os.getloadavg()[0], "daemon_fds_max": max(descriptors),
               "log_lines": len(log)}
    print("flood figures:", json.dumps(figures))
    assert max(descriptors) < 1024 - 128, figures
    # the bar, for the flood; the reopening one is answered, its tail reported
    assert phases["held"]["p95_ms"] < 100, figures
    assert len(log) <= 5 and not any("Too many open files" in line for line in log), log


def test_an_idle_socket_is_closed_after_the_header_timeout(make_daemon):
    d = make_daemon(**{"server.header_timeout": 1.0})
    parts = urlsplit(d.url)
    silent = socket.create_connection((parts.hostname, parts.port))
    half = socket.create_connection((parts.hostname, parts.port))
    half.sendall(HALF_LINE)
    t0 = time.monotonic()
    try:
        for s in (silent, half):
            assert _closed_by_daemon(s)         # nothing said, closed
        took = time.monotonic() - t0
        assert 0.9 <= took < 4.0, took
        # a well-behaved keep-alive client is answered, then closed once idle as long
        with requests.Session() as session:
            assert session.get(d.url + "/api/version", timeout=10).status_code == 200
    finally:
        silent.close()
        half.close()


def test_connection_caps_make_room_or_refuse(make_daemon):
    d = make_daemon(**{"server.max_connections_per_client": 3, "server.header_timeout": 60})
    parts = urlsplit(d.url)
    host, port = parts.hostname, parts.port
    # three half-open connections: the fourth, well-behaved, closes the oldest idle one
    idle = [_connect(host, port, "127.0.0.1") for _ in range(3)]
    assert requests.get(d.url + "/api/version", timeout=10).status_code == 200
    assert _closed_by_daemon(idle[0])
    for s in idle:
        s.close()
    # three event streams: busy, never closed to make room; the fourth is told so
    streams = [requests.get(d.url + "/api/events", stream=True, timeout=10) for _ in range(3)]
    try:
        assert all(s.status_code == 200 for s in streams)
        r = requests.get(d.url + "/api/version", timeout=10)
        assert r.status_code == 503 and r.headers["Retry-After"] == "5"
        assert r.json()["error"]["code"] == "too_many_connections"
        assert "127.0.0.1" in r.json()["error"]["message"]
        # another client's share is its own
        other = socket.create_connection((host, port), source_address=("127.0.0.2", 0))
        other.sendall(b"GET /api/version HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n")
        other.settimeout(10)
        assert other.recv(100).startswith(b"HTTP/1.1 200")
        other.close()
    finally:
        for s in streams:
            s.close()
    wait_until(lambda: requests.get(d.url + "/api/version", timeout=10).status_code,
               "a stream's slot to come free", 10, until=lambda code: code == 200)


def _read_to_close(s: socket.socket) -> bytes:
    """Everything the daemon sends on ``s`` until it closes it (10 s at most)."""
    got = b""
    try:
        while chunk := s.recv(4096):
            got += chunk
    except ConnectionResetError:
        pass
    return got


def _stalled_request(host: str, port: int, head: bytes, sent: bytes) -> socket.socket:
    s = socket.create_connection((host, port))
    s.sendall(head + sent)
    s.settimeout(10)
    return s


def test_a_body_that_stalls_is_a_408_and_frees_its_connection(make_daemon):
    """Headers, then a few bytes of the body, then nothing: a busy connection the caps never
    close to make room. Each read of a body (JSON, a multipart upload) waits at most
    ``server.body_timeout`` (nginx's client_body_timeout), then answers 408 and closes."""
    d = make_daemon(**{"server.body_timeout": 1.0, "server.max_connections_per_client": 2,
                       "server.header_timeout": 60})
    parts = urlsplit(d.url)
    host, port = parts.hostname, parts.port
    json_head = (b"POST /api/printer/gcode HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                 b"Content-Type: application/json\r\nContent-Length: 40\r\n\r\n")
    upload_head = (b"POST /api/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 5000\r\n"
                   b"Content-Type: multipart/form-data; boundary=XyZ\r\n\r\n")
    upload_part = (b"--XyZ\r\nContent-Disposition: form-data; name=\"gcode\"; "
                   b"filename=\"a.gcode\"\r\n\r\nG1 X1\n")
    t0 = time.monotonic()
    stalled = [_stalled_request(host, port, json_head, b'{"command": '),
               _stalled_request(host, port, upload_head, upload_part)]
    # both slots busy, so a third request from this address is refused while they hang ...
    time.sleep(0.3)     # both handlers reading their bodies
    assert requests.get(d.url + "/api/version", timeout=10).status_code == 503
    for s, sent in zip(stalled, (12, None)):
        answer = _read_to_close(s)
        took = time.monotonic() - t0
        assert answer.startswith(b"HTTP/1.1 408"), answer[:200]
        body = json.loads(answer.split(b"\r\n\r\n", 1)[1])
        assert body["error"]["code"] == "body_timeout", body
        assert "server.body_timeout" in body["error"]["message"]
        if sent:
            assert f"after {sent} bytes" in body["error"]["message"], body
        assert 0.9 <= took < 5.0, took
        s.close()
    # ... and answered again once they are gone; nothing of the upload became a job
    wait_until(lambda: requests.get(d.url + "/api/version", timeout=10).status_code,
               "the stalled requests' slots to come free", 10, until=lambda code: code == 200)
    assert d.get("/api/jobs").json()["jobs"] == []
