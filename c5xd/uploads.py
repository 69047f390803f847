"""Reading uploads: multipart parts streamed to disk under a size limit, and safe file names.

Nothing a client sends becomes a path: files are stored under fixed names in the job's folder,
and the name a client gave is kept only for display, after checking it holds no path.
"""
from __future__ import annotations

import re
import unicodedata
from dataclasses import dataclass
from pathlib import Path

from aiohttp import web

from .errors import ApiError, bad_request

CHUNK = 256 * 1024
_UNSAFE = re.compile(r"[^A-Za-z0-9._+\- ()\[\]]+")


@dataclass
class Part:
    name: str
    filename: str | None
    path: Path | None = None     # for file parts
    data: bytes | None = None    # for small text parts
    size: int = 0

    def text(self, what: str) -> str:
        raw = self.data if self.data is not None else self.path.read_bytes()
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError:
            raise bad_request(f"{what} is not UTF-8 text") from None


def safe_name(name: str | None, what: str = "file name", default: str = "upload") -> str:
    """The client's file name, checked and cleaned for display.

    A name that tries to leave its folder ('../x', '/etc/x', 'a\\..\\b') is refused outright
    rather than quietly rewritten, so the client learns its upload was wrong.
    """
    if name is None or not name.strip():
        return default
    if "\x00" in name or any(ord(c) < 32 for c in name):
        raise bad_request(f"{what} {name!r} contains control characters")
    parts = re.split(r"[\\/]", name)
    if name.startswith(("/", "\\")) or re.match(r"^[A-Za-z]:", name) or ".." in parts:
        raise bad_request(f"{what} {name!r} must be a plain name, not a path")
    base = unicodedata.normalize("NFKC", parts[-1])
    base = _UNSAFE.sub("_", base).strip(" .")[:120]
    return base or default


def check_length(request: web.Request, limit: int) -> None:
    if request.content_length is not None and request.content_length > limit:
        raise too_large(request.content_length, limit)


def too_large(size: int, limit: int) -> ApiError:
    return ApiError(413, "too_large", f"upload of {size / 1e6:.1f} MB exceeds the limit of "
                                      f"{limit / 1e6:.1f} MB (limits.max_upload_mb)")


async def read_multipart(request: web.Request, dest: Path, limit: int, text_limit: int,
                         file_parts: set[str], text_parts: set[str], endpoint: str) -> dict[str, Part]:
    """Stream the parts of a multipart body: file parts to ``dest``, text parts to memory."""
    if not request.content_type.startswith("multipart/"):
        raise ApiError(415, "unsupported_media_type",
                       f"{endpoint} takes multipart/form-data (got {request.content_type or 'no body'})")
    check_length(request, limit)
    dest.mkdir(parents=True, exist_ok=True)
    parts: dict[str, Part] = {}
    total = 0
    try:
        reader = await request.multipart()
        while (field := await reader.next()) is not None:
            name = field.name or ""
            if name not in file_parts | text_parts:
                known = ", ".join(sorted(file_parts | text_parts))
                raise bad_request(f"unknown part {name!r} (expected: {known})")
            if name in parts:
                raise bad_request(f"part {name!r} was sent twice")
            part = Part(name, field.filename)
            cap = text_limit if name in text_parts else limit
            buf = bytearray() if cap == text_limit else None
            fh = None if buf is not None else open(dest / f"part-{name}", "wb")
            try:
                while chunk := await field.read_chunk(CHUNK):
                    part.size += len(chunk)
                    total += len(chunk)
                    if total > limit:
                        raise too_large(total, limit)
                    if part.size > cap:
                        raise ApiError(413, "too_large", f"part {name!r} is larger than "
                                                         f"{cap // 1024} kB")
                    if buf is not None:
                        buf += chunk
                    else:
                        fh.write(chunk)
            finally:
                if fh:
                    fh.close()
            if buf is not None:
                part.data = bytes(buf)
            else:
                part.path = dest / f"part-{name}"
            parts[name] = part
    except (ValueError, AssertionError) as exc:  # aiohttp's complaints about a malformed body
        raise bad_request(f"malformed multipart body: {exc}") from None
    return parts
