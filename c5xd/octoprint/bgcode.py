"""Binary G-code (``.bgcode``, PrusaSlicer's and PrusaLink's format) decoded to text G-code.

Written from the format's public description (libbgcode's ``doc/specifications.md``): a
10-byte file header (``GCDE``, version, checksum type), then blocks, each a header (type,
compression, sizes), its parameters, its payload and a CRC32 of the three. Only G-code blocks
matter to a printer; metadata is checked and skipped, thumbnails are kept as the comment
blocks text G-code carries them in (``decode_file``). Compression is none,
Deflate (zlib) or Heatshrink with a 2^11 or 2^12 window (the ISC-licensed heatshrink2 wheel, a
C extension with aarch64 wheels); the G-code inside is plain text or MeatPack, which PrusaSlicer
uses by default. Our own code, so no GPL library sits in the daemon.

Decoding a large file keeps a CPU busy for a while (MeatPack is a byte-serial code), so it runs
in its own process (``python -m c5xd.octoprint.bgcode SRC DST``), away from the event loop and
the print stream.
"""
from __future__ import annotations

import asyncio
import os
import re
import struct
import sys
import zlib
from pathlib import Path

from c5xd.http.errors import ApiError, bad_request

MAGIC = b"GCDE"
TIMEOUT = 300.0
MAX_BLOCK = 256 * 1024 * 1024  # a G-code block larger than this is not a real file

BLOCK_GCODE, BLOCK_THUMBNAIL = 1, 5
BLOCK_NAMES = {0: "file metadata", 1: "G-code", 2: "slicer metadata", 3: "printer metadata",
               4: "print metadata", 5: "thumbnail"}
NONE, DEFLATE, HEATSHRINK_11_4, HEATSHRINK_12_4 = range(4)
ENCODING_TEXT, ENCODING_MEATPACK, ENCODING_MEATPACK_COMMENTS = range(3)


def is_bgcode(path: Path) -> bool:
    with open(path, "rb") as fh:
        return fh.read(4) == MAGIC


# -- blocks ---------------------------------------------------------------------------------
def _inflate(payload: bytes, size: int, compression: int) -> bytes:
    if compression == NONE:
        return payload
    if compression == DEFLATE:
        out = zlib.decompress(payload)
    elif compression in (HEATSHRINK_11_4, HEATSHRINK_12_4):
        import heatshrink2
        out = heatshrink2.decompress(payload, window_sz2=11 if compression == HEATSHRINK_11_4
                                     else 12, lookahead_sz2=4)
    else:
        raise ValueError(f"unknown compression {compression}")
    if len(out) != size:
        raise ValueError(f"decompressed to {len(out)} bytes where the header says {size}")
    return out


def blocks(data: bytes):
    """(type, parameters, payload) of every block, checksums checked (ValueError otherwise)."""
    if len(data) < 10 or data[:4] != MAGIC:
        raise ValueError("not binary G-code: the file does not start with GCDE")
    _version, checksum = struct.unpack_from("<IH", data, 4)
    if checksum not in (0, 1):
        raise ValueError(f"unknown checksum type {checksum}")
    pos, number = 10, 0
    while pos < len(data):
        number += 1
        where = f"block {number} (byte {pos})"
        if pos + 8 > len(data):
            raise ValueError(f"{where}: the file ends inside the block header")
        kind, compression, size = struct.unpack_from("<HHI", data, pos)
        if compression > HEATSHRINK_12_4:
            raise ValueError(f"{where}: unknown compression {compression}")
        head = 8
        stored = size
        if compression != NONE:
            if pos + 12 > len(data):
                raise ValueError(f"{where}: the file ends inside the block header")
            stored, = struct.unpack_from("<I", data, pos + 8)
            head = 12
        if size > MAX_BLOCK or stored > MAX_BLOCK:
            raise ValueError(f"{where}: declares {max(size, stored)} bytes, more than a real file")
        params = 6 if kind == BLOCK_THUMBNAIL else 2
        end = pos + head + params + stored
        if end + 4 * checksum > len(data):
            raise ValueError(f"{where}: the file ends inside the block")
        if checksum and zlib.crc32(data[pos:end]) != struct.unpack_from("<I", data, end)[0]:
            raise ValueError(f"{where}: wrong CRC32 checksum")
        try:
            payload = _inflate(data[pos + head + params:end], size, compression)
        except (zlib.error, ValueError) as exc:
            raise ValueError(f"{where} ({BLOCK_NAMES.get(kind, kind)}): {exc}") from None
        yield kind, data[pos + head:pos + head + params], payload
        pos = end + 4 * checksum


# -- MeatPack -------------------------------------------------------------------------------
# Two characters per byte, low nibble first; 0xF means "the next whole byte is the character".
# 0xFF 0xFF CMD switches packing and the no-spaces table (where ' ' becomes 'E').
PACKED = "0123456789. \nGX"
SIGNAL, ENABLE, DISABLE, RESET, NO_SPACES, SPACES = 0xFF, 251, 250, 249, 247, 246
_WORD_START = re.compile(r"(?<=[0-9.A-Z])(?=[A-Z])")
_COMMAND = re.compile(r"[GMT]\d")


def _pair_table(alphabet: str) -> list[tuple[str, int, str]]:
    """For each byte: (text before any escaped byte, escapes, text after it)."""
    table = []
    for b in range(256):
        lo, hi = b & 0xF, b >> 4
        if lo != 0xF and hi != 0xF:
            table.append((alphabet[lo] + alphabet[hi], 0, ""))
        elif lo == 0xF and hi == 0xF:
            table.append(("", 2, ""))
        elif lo == 0xF:
            table.append(("", 1, alphabet[hi]))
        else:
            table.append((alphabet[lo], 1, ""))
    return table


_SPACED = _pair_table(PACKED)
_UNSPACED = _pair_table(PACKED.replace(" ", "E"))


def meatpack_text(data: bytes) -> str:
    out: list[str] = []
    emit = out.append
    table, packing, unspaced = _SPACED, False, False
    raw, after = 0, ""
    i, n = 0, len(data)
    while i < n:
        b = data[i]
        i += 1
        if b == SIGNAL and i < n and data[i] == SIGNAL:
            cmd = data[i + 1] if i + 1 < n else -1
            i += 2
            if cmd in (ENABLE, DISABLE, RESET):
                packing = cmd == ENABLE
            if cmd in (RESET, SPACES):
                table = _SPACED
            elif cmd == NO_SPACES:
                table, unspaced = _UNSPACED, True
            continue
        if raw:
            emit(chr(b))
            raw -= 1
            if not raw and after:
                emit(after)
                after = ""
        elif packing:
            before, raw, after = table[b]
            emit(before)
        else:
            emit(chr(b))
    text = "".join(out)
    if unspaced:
        # no-spaces mode drops the spaces between words; put them back in the commands (not in
        # comments) so that every reader of the text, ours and the firmware's, sees words
        text = "\n".join(_respace(line) for line in text.split("\n"))
    return text


def _respace(line: str) -> str:
    code, sep, comment = line.partition(";")
    if not _COMMAND.match(code):  # only G/M/T words are one letter each; leave the rest alone
        return line
    return _WORD_START.sub(" ", code) + sep + comment


# -- the file -------------------------------------------------------------------------------
def decode_text(data: bytes) -> str:
    """The G-code text of a .bgcode file's bytes (ValueError for a bad file)."""
    parts = []
    for kind, params, payload in blocks(data):
        if kind != BLOCK_GCODE:
            continue
        encoding, = struct.unpack("<H", params)
        if encoding == ENCODING_TEXT:
            try:
                parts.append(payload.decode("utf-8"))
            except UnicodeDecodeError as exc:
                raise ValueError(f"a G-code block is not UTF-8 text ({exc.reason} at byte "
                                 f"{exc.start})") from None
        elif encoding in (ENCODING_MEATPACK, ENCODING_MEATPACK_COMMENTS):
            parts.append(meatpack_text(payload))
        else:
            raise ValueError(f"a G-code block has unknown encoding {encoding}")
    if not parts:
        raise ValueError("the file holds no G-code block")
    return "".join(parts)


THUMBNAIL_WORDS = {0: "thumbnail", 1: "thumbnail_JPG", 2: "thumbnail_QOI"}


def thumbnail_comments(data: bytes) -> str:
    """A .bgcode file's preview images as the comment blocks a text G-code carries them in
    (``; thumbnail begin WxH N`` ... ``; thumbnail end``, base64 in lines of 78, as PrusaSlicer
    writes them), so the decoded file keeps its pictures for whoever shows them (Moonraker's
    thumbnails: c5xd/moonraker/thumbnails.py)."""
    import base64
    out = []
    for kind, params, payload in blocks(data):
        if kind != BLOCK_THUMBNAIL:
            continue
        fmt, width, height = struct.unpack("<HHH", params)
        word = THUMBNAIL_WORDS.get(fmt)
        if word is None:
            continue
        encoded = base64.b64encode(payload).decode()
        out += [f"; {word} begin {width}x{height} {len(encoded)}",
                *(f"; {encoded[i:i + 78]}" for i in range(0, len(encoded), 78)),
                f"; {word} end", ";"]
    return "".join(line + "\n" for line in out)


def decode_file(src: Path, dst: Path) -> int:
    """Write the text G-code of ``src`` to ``dst``, its preview images first as comments; the
    number of lines."""
    data = Path(src).read_bytes()
    text = thumbnail_comments(data) + decode_text(data)
    Path(dst).write_text(text, encoding="utf-8")
    return text.count("\n")


async def decode(src: Path, dst: Path, name: str) -> None:
    """Decode an uploaded .bgcode into ``dst``, in a worker process."""
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "c5xd.octoprint.bgcode", str(src), str(dst),
        stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.PIPE,
        env={**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [
            str(Path(__file__).resolve().parents[2]), os.environ.get("PYTHONPATH")]))})
    try:
        _, err = await asyncio.wait_for(proc.communicate(), TIMEOUT)
    except asyncio.TimeoutError:
        proc.kill()
        await proc.wait()
        raise ApiError(413, "too_large", f"decoding {name!r} took longer than {TIMEOUT:g} s")
    if proc.returncode != 0:
        reason = (err.decode("utf-8", "replace").strip().splitlines() or ["unknown error"])[-1]
        raise bad_request(f"{name!r} is not valid binary G-code: {reason}", "invalid_gcode")


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print("usage: python -m c5xd.octoprint.bgcode SRC.bgcode DST.gcode", file=sys.stderr)
        return 2
    try:
        os.nice(10)
    except OSError:
        pass
    try:
        decode_file(Path(argv[0]), Path(argv[1]))
    except Exception as exc:  # any failure to decode is a bad file, said in one line
        print(f"{type(exc).__name__}: {exc}" if not isinstance(exc, ValueError) else str(exc),
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
