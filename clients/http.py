"""Talking to a running c5xd: where it is, the API key, JSON requests, uploads, live events.

The daemon's URL and key come from (first found wins) the command's flags, the environment
(``C5X_URL``, ``C5X_API_KEY``), or ``~/.config/c5x/config.yaml`` (``url:``, ``api_key:``; the
folder follows ``$XDG_CONFIG_HOME``). Plain stdlib ``urllib``, so the client needs nothing the
daemon does not already pull in.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Iterator

from c5xd import DEFAULT_PORT

DEFAULT_URL = f"http://127.0.0.1:{DEFAULT_PORT}"


class DaemonError(ValueError):
    """The daemon refused a request; the message is its own one-line explanation."""

    def __init__(self, status: int, code: str, message: str):
        super().__init__(f"{message} (HTTP {status} {code})")
        self.status, self.code = status, code


def config_path() -> Path:
    base = os.environ.get("XDG_CONFIG_HOME") or Path.home() / ".config"
    return Path(base) / "c5x" / "config.yaml"


def read_config(path: Path | None = None) -> dict:
    path = path or config_path()
    if not path.exists():
        return {}
    import yaml
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not valid YAML ({exc.__class__.__name__})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a mapping with 'url' and 'api_key'")
    unknown = set(data) - {"url", "api_key"}
    if unknown:
        raise ValueError(f"{path}: unknown option(s) {', '.join(sorted(unknown))}; "
                         f"known: url, api_key")
    return data


def add_connection_arguments(p) -> None:
    p.add_argument("--url", help=f"the daemon's URL (env C5X_URL; default {DEFAULT_URL})")
    p.add_argument("--api-key", help="the daemon's API key (env C5X_API_KEY)")


class Client:
    def __init__(self, url: str | None = None, api_key: str | None = None, timeout: float = 60):
        cfg = read_config() if not (url and api_key) else {}
        self.url = (url or os.environ.get("C5X_URL") or cfg.get("url") or DEFAULT_URL).rstrip("/")
        if not self.url.startswith(("http://", "https://")):
            raise ValueError(f"daemon URL {self.url!r} must start with http:// or https://")
        self.api_key = api_key or os.environ.get("C5X_API_KEY") or cfg.get("api_key")
        self.timeout = timeout

    @classmethod
    def from_args(cls, args) -> "Client":
        return cls(getattr(args, "url", None), getattr(args, "api_key", None))

    # -- requests -------------------------------------------------------------------------
    def _open(self, method: str, path: str, body: bytes | None = None,
              content_type: str | None = None, timeout: float | None = None):
        headers = {"Accept": "application/json"}
        if self.api_key:
            headers["X-Api-Key"] = self.api_key
        if content_type:
            headers["Content-Type"] = content_type
        import urllib.error
        import urllib.request   # here: every `c5x` command imports this module, most never ask the daemon
        req = urllib.request.Request(self.url + path, data=body, method=method, headers=headers)
        try:
            return urllib.request.urlopen(req, timeout=timeout or self.timeout)
        except urllib.error.HTTPError as exc:
            raise _daemon_error(exc) from None
        except urllib.error.URLError as exc:
            reason = getattr(exc.reason, "strerror", None) or exc.reason
            raise ConnectionError(f"cannot reach the daemon at {self.url}: {reason}") from None

    def request(self, method: str, path: str, json_body: Any = None) -> Any:
        body = None if json_body is None else json.dumps(json_body).encode()
        with self._open(method, path, body, "application/json" if body else None) as resp:
            return json.loads(resp.read() or b"null")

    def get(self, path: str) -> Any:
        return self.request("GET", path)

    def post(self, path: str, json_body: Any = None) -> Any:
        return self.request("POST", path, json_body)

    def upload(self, path: str, files: dict[str, Path], fields: dict[str, str]) -> Any:
        """POST multipart/form-data: ``files`` by part name, then plain text ``fields``."""
        import mimetypes
        import uuid
        boundary = uuid.uuid4().hex
        chunks: list[bytes] = []
        for name, file in files.items():
            data = Path(file).read_bytes()
            ctype = mimetypes.guess_type(str(file))[0] or "application/octet-stream"
            chunks.append(_part_header(boundary, name, ctype, Path(file).name) + data + b"\r\n")
        for name, text in fields.items():
            chunks.append(_part_header(boundary, name, "text/plain") + text.encode() + b"\r\n")
        chunks.append(f"--{boundary}--\r\n".encode())
        with self._open("POST", path, b"".join(chunks),
                        f"multipart/form-data; boundary={boundary}") as resp:
            return json.loads(resp.read())

    def events(self, names: list[str]) -> "EventStream":
        """Subscribe now to server-sent events; iterate the result for them, parsed."""
        import urllib.parse
        query = urllib.parse.urlencode({"events": ",".join(names)})
        # The daemon sends a keep-alive every 5 s, so a silent 30 s means it is gone.
        return EventStream(self._open("GET", f"/api/events?{query}", timeout=30))


class EventStream:
    def __init__(self, resp):
        self.resp = resp

    def __iter__(self) -> Iterator[dict]:
        data: list[str] = []
        for raw in self.resp:
            line = raw.decode("utf-8", "replace").rstrip("\r\n")
            if line.startswith("data:"):
                data.append(line[5:].lstrip())
            elif not line and data:
                yield json.loads("\n".join(data))
                data = []

    def close(self) -> None:
        self.resp.close()


def _part_header(boundary: str, name: str, ctype: str, filename: str | None = None) -> bytes:
    disposition = f'form-data; name="{name}"'
    if filename is not None:
        disposition += f'; filename="{filename.replace(chr(34), "_")}"'
    return (f"--{boundary}\r\nContent-Disposition: {disposition}\r\n"
            f"Content-Type: {ctype}\r\n\r\n").encode()


def _daemon_error(exc: urllib.error.HTTPError) -> DaemonError:
    try:
        err = json.loads(exc.read())["error"]
        return DaemonError(exc.code, err.get("code", "error"), err.get("message", ""))
    except (ValueError, KeyError, TypeError):
        return DaemonError(exc.code, "http_error", exc.reason or "request failed")
