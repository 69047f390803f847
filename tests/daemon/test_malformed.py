"""Malformed requests of every shape are a 4xx JSON error: multipart parts without a name, with a
control character in a file name, nested multiparts, part headers past aiohttp's 8,190-byte line
limit, JSON nested 100,000 deep, wrong content types, damaged job exports. Sent as raw bytes on a
socket, since an HTTP library would refuse to build most of them."""
from __future__ import annotations

import io
import json
import socket
import zipfile

import pytest

from .conftest import conformal_files, gcode_bytes


@pytest.fixture
def daemon(module_daemon):
    """Every request here is refused: one daemon for them all (and none of them makes a job)."""
    return module_daemon

B = "XyZzY"
UPLOADS = ["/api/files/local", "/api/jobs", "/api/jobs/import"]


def raw_post(daemon, path: str, content_type: str, body: bytes, chunked: bool = False):
    host, port = daemon.url[len("http://"):].split(":")
    length = "Transfer-Encoding: chunked" if chunked else f"Content-Length: {len(body)}"
    if chunked:
        body = b"".join(b"%x\r\n%s\r\n" % (len(c), c) for c in
                        (body[i:i + 65536] for i in range(0, len(body), 65536))) + b"0\r\n\r\n"
    with socket.create_connection((host, int(port)), timeout=30) as s:
        s.sendall(f"POST {path} HTTP/1.1\r\nHost: {host}\r\nContent-Type: {content_type}\r\n"
                  f"{length}\r\nConnection: close\r\n\r\n".encode() + body)
        out = b""
        while chunk := s.recv(65536):
            out += chunk
    head, _, payload = out.partition(b"\r\n\r\n")
    status = int(head.split(b" ")[1])
    return status, json.loads(payload) if payload.strip() else None


def part(headers: str, body: bytes = b"G28\r\n") -> bytes:
    return f"--{B}\r\n{headers}\r\n\r\n".encode() + body + b"\r\n"


def multipart(*parts: bytes) -> bytes:
    return b"".join(parts) + f"--{B}--\r\n".encode()


SHAPES = {
    "part without a name": multipart(part('Content-Disposition: form-data; filename="a.gcode"')),
    "part without Content-Disposition": multipart(part("Content-Type: text/plain")),
    "control character in a file name":
        multipart(part('Content-Disposition: form-data; name="file"; filename="a\x01b.gcode"')),
    "DEL in a file name":
        multipart(part('Content-Disposition: form-data; name="gcode"; filename="a\x7fb.gcode"')),
    "nested multipart": multipart(part(
        'Content-Disposition: form-data; name="file"\r\nContent-Type: multipart/mixed; boundary=in',
        b'--in\r\nContent-Disposition: attachment; filename="a.gcode"\r\n\r\nG28\r\n--in--')),
    "part header over 8190 bytes": multipart(part(
        f'Content-Disposition: form-data; name="file"; filename="{"a" * 9000}.gcode"')),
    "body cut short": f'--{B}\r\nContent-Disposition: form-data; name="file"\r\n\r\nG28'.encode(),
    "no boundary in the body": b"hello",
}


def message(path: str, err: dict) -> str:
    """The error's message: OctoPrint's endpoints answer in OctoPrint's shape, {"error": "..."},
    c5xd's own in its {"error": {"code", "message"}}."""
    if path.startswith("/api/files/"):
        assert isinstance(err["error"], str), err
        return err["error"]
    assert set(err["error"]) == {"code", "message"}, err
    return err["error"]["message"]


@pytest.mark.parametrize("path", UPLOADS)
def test_every_malformed_multipart_shape_is_a_400(daemon, path):
    for shape, body in SHAPES.items():
        status, err = raw_post(daemon, path, f"multipart/form-data; boundary={B}", body)
        assert status == 400, (shape, status, err)
        assert message(path, err), (shape, err)
    for ctype in ("multipart/form-data", "multipart/form-data; boundary="):
        status, err = raw_post(daemon, path, ctype, b"x")
        assert status == 400 and "boundary" in message(path, err), (ctype, err)
    status, err = raw_post(daemon, path, "text/plain", b"G28\n")
    assert status == 415 and "multipart/form-data" in message(path, err)
    assert daemon.get("/api/jobs").json()["jobs"] == []


def test_the_messages_say_what_is_wrong(daemon):
    said = {shape: raw_post(daemon, "/api/jobs", f"multipart/form-data; boundary={B}", body)[1]
            ["error"]["message"] for shape, body in SHAPES.items()}
    assert "no name" in said["part without a name"]
    assert "nested multipart" in said["nested multipart"]
    assert "8190" in said["part header over 8190 bytes"]
    assert "header" in said["control character in a file name"].lower()


DEEP = b"[" * 100_000 + b"]" * 100_000


@pytest.mark.parametrize("path,key", [("/api/printer/gcode", "command"), ("/api/calibration", "offsets")])
def test_json_of_any_depth_is_a_400(daemon, path, key):
    status, err = raw_post(daemon, path, "application/json", b'{"%s": %s}' % (key.encode(), DEEP))
    assert status == 400 and "nested" in err["error"]["message"]
    status, err = raw_post(daemon, path, "application/json", b"[" * 40 + b"]" * 40)
    assert status == 400 and "nested more than 32" in err["error"]["message"]


def test_deep_json_in_submission_parts_is_a_400(daemon):
    deep = b"[" * 30_000 + b"]" * 30_000  # within the 64 kB settings limit
    files = conformal_files()
    files["settings"] = (None, b'{"width": ' + deep + b"}")
    err = daemon.post("/api/jobs", files=files).json()["error"]
    assert err["code"] == "invalid_settings" and "nested" in err["message"], err
    files = conformal_files()
    files["boundary"] = ("b.json", b'{"boundaries": ' + DEEP + b"}")
    resp = daemon.post("/api/jobs", files=files)
    assert resp.status_code == 400, resp.text
    assert resp.json()["error"]["code"] == "invalid_boundary" and "'b.json'" in resp.text


def test_json_endpoints_want_json(daemon):
    for ctype in ("text/plain", "application/x-www-form-urlencoded", "multipart/form-data"):
        status, err = raw_post(daemon, "/api/printer/gcode", ctype, b'{"command": "M105"}')
        assert status == 415 and "application/json" in err["error"]["message"], (ctype, err)
    status, err = raw_post(daemon, "/api/printer/gcode", "application/json", b"")
    assert status == 400 and "empty" in err["error"]["message"]


def test_json_bodies_are_limited_while_they_stream_in(daemon):
    """Without a Content-Length (chunked), the limit holds as the bytes arrive."""
    body = b'{"command": "' + b"M105 " * 400_000 + b'"}'  # 2 MB, over the 1 MB limit
    status, err = raw_post(daemon, "/api/printer/gcode", "application/json", body, chunked=True)
    assert status == 413 and "limited" in err["error"]["message"]


def _zip(members: dict[str, bytes], method=zipfile.ZIP_DEFLATED) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", method) as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return buf.getvalue()


@pytest.mark.parametrize("members,words", [
    ({"job.json": b"[" * 50_000}, "nested"),
    ({"job.json": b'{"format": "c5xd-job/1", "sources": [1], "files": {"gcode": "g"}}'}, "objects"),
    ({"job.json": b'{"format": "c5xd-job/1", "files": {"gcode": "missing.gcode"}}'}, "lacks"),
    ({"job.json": b'{"format": "c5xd-job/1", "files": {"gcode": 5}}'}, "unknown file"),
])
def test_damaged_exports_are_a_400(daemon, members, words):
    resp = daemon.post("/api/jobs/import", files={"bundle": ("x.zip", _zip(members))})
    assert resp.status_code == 400 and words in resp.json()["error"]["message"], resp.text


def test_a_corrupt_member_is_a_400(daemon):
    data = bytearray(_zip({"job.json": json.dumps({"format": "c5xd-job/1", "kind": "gcode",
                                                   "files": {"gcode": "job.gcode"}}).encode(),
                           "job.gcode": gcode_bytes() * 20}))
    info = zipfile.ZipFile(io.BytesIO(bytes(data))).getinfo("job.gcode")
    at = info.header_offset + 30 + len(info.filename) + 10  # inside its deflated data
    data[at:at + 30] = b"\xff" * 30
    resp = daemon.post("/api/jobs/import", files={"bundle": ("x.zip", bytes(data))})
    assert resp.status_code == 400, resp.text
