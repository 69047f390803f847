"""Reading uploads: multipart parts streamed to disk under a size limit, and safe file names.

Nothing a client sends becomes a path: files are stored under fixed names in the job's folder,
and the name a client gave is kept only for display, after checking it holds no path.
"""
from __future__ import annotations

import re
import unicodedata
from dataclasses import dataclass
from pathlib import Path

from aiohttp import BodyPartReader, web
from aiohttp.http_exceptions import HttpProcessingError

from c5xd.http.bodies import next_chunk
from c5xd.http.disk import full_disk_message, is_disk_full, shortfall
from c5xd.http.errors import ApiError, bad_request

CHUNK = 256 * 1024
_UNSAFE = re.compile(r"[^\w.+\- ()\[\]]+")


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


# What safe_name accepts, for the OpenAPI document: no control characters, no folders.
NAME_SCHEMA = {"type": "string", "description": "shown shortened to 120 characters",
               "pattern": "^(?![A-Za-z]:)(?!\\s*\\.\\.\\s*$)[^\\u0000-\\u001f\\u007f/\\\\]*$"}


NAME_LIMIT = 120   # characters of a stored name


def safe_name(name: str | None, what: str = "file name", default: str = "upload") -> str:
    """The client's file name, checked and cleaned for display.

    A name holding a path ('../x', '/etc/x', 'a\\..\\b') is refused outright rather than
    quietly rewritten, so the client learns its upload was wrong.
    """
    if name is None or not name.strip():
        return default
    if "\x00" in name or any(ord(c) < 32 for c in name):
        raise bad_request(f"{what} {name!r} contains control characters")
    # Any folder part is refused, not only '..': a job's files have no folders to go in.
    if re.search(r"[\\/]", name) or re.match(r"^[A-Za-z]:", name) or name.strip() == "..":
        raise bad_request(f"{what} {name!r} must be a plain name, not a path")
    base = unicodedata.normalize("NFKC", name)
    base = _UNSAFE.sub("_", base).strip(" .")
    if len(base) > NAME_LIMIT:  # cut the stem: the extension says what kind of file it is
        stem, dot, ext = base.rpartition(".")
        if not (dot and stem and len(ext) <= 16):
            stem, ext = base, ""
        keep = f".{ext}" if ext else ""
        base = stem[:NAME_LIMIT - len(keep)].rstrip(" .") + keep
    return base or default


def _raw_filename(field) -> str | None:
    """The file name as sent: aiohttp unescapes backslashes (quoted-pairs), which would hide a
    Windows path like '..\\..\\x' from the path check."""
    raw = field.headers.get("Content-Disposition", "")
    m = re.search(r'filename="((?:[^"\\]|\\.)*)"', raw)
    if m and "\\" in m.group(1):
        return m.group(1).replace('\\"', '"')
    return field.filename


def content_disposition(name: str) -> str:
    """An attachment header for a (safe) name, ASCII fallback plus the UTF-8 original."""
    from urllib.parse import quote
    fallback = name.encode("ascii", "replace").decode().replace("?", "_")
    return f"attachment; filename=\"{fallback}\"; filename*=UTF-8''{quote(name)}"


def _reason(exc: Exception) -> str:
    if isinstance(exc, HttpProcessingError):  # "400, message: Invalid HTTP header: b'...'"
        text = exc.message if isinstance(exc.message, str) else str(exc)
    else:
        text = str(exc) or type(exc).__name__
    text = " ".join(text.split())
    return text[:160] + "..." if len(text) > 160 else text


def check_room(request: web.Request, need: int = 0) -> None:
    """507 unless ``need`` more bytes leave the disk reserve free (c5xd/http/disk.py)."""
    if (why := shortfall(request, need)) is not None:
        raise ApiError(507, "insufficient_storage", why)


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
    check_room(request, request.content_length or 0)     # before a byte of the body is stored
    dest.mkdir(parents=True, exist_ok=True)
    parts: dict[str, Part] = {}
    total = 0
    try:
        reader = await request.multipart()
        while (field := await reader.next()) is not None:
            if not isinstance(field, BodyPartReader):
                raise bad_request("a part is itself a multipart body: nested multipart parts "
                                  "are not accepted; send each file as its own part")
            name = field.name or ""
            if not name:
                raise bad_request("a part has no name (each part needs Content-Disposition: "
                                  "form-data; name=\"...\")")
            if name not in file_parts | text_parts:
                known = ", ".join(sorted(file_parts | text_parts))
                raise bad_request(f"unknown part {name!r} (expected: {known})")
            if name in parts:
                raise bad_request(f"part {name!r} was sent twice")
            part = Part(name, _raw_filename(field))
            cap = text_limit if name in text_parts else limit
            buf = bytearray() if cap == text_limit else None
            fh = None if buf is not None else open(dest / f"part-{name}", "wb")
            try:
                while chunk := await next_chunk(request, field.read_chunk(CHUNK), total):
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
                        check_room(request, len(chunk))   # chunked, or another writer
                        fh.write(chunk)
            finally:
                if fh:
                    fh.close()
            if buf is not None:
                part.data = bytes(buf)
            else:
                part.path = dest / f"part-{name}"
            parts[name] = part
    except OSError as exc:
        if is_disk_full(exc):
            raise ApiError(507, "insufficient_storage", full_disk_message(request)) from None
        raise
    except (ValueError, AssertionError, HttpProcessingError) as exc:
        # aiohttp's complaints about a malformed body: a bad or over-long part header, a missing
        # boundary, a body cut short
        raise bad_request(f"malformed multipart body: {_reason(exc)}") from None
    return parts
