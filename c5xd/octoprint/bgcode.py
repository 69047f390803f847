"""Binary G-code (``.bgcode``, PrusaSlicer's and PrusaLink's format) decoded to text G-code.

The decoding is gcode-lib's (blocks, checksums, Deflate, Heatshrink, MeatPack), a pure-Python
wheel, so it installs on a Raspberry Pi as anywhere. Pure
Python decompression of a large file keeps a CPU busy for a while, so it runs in its own
process (``python -m c5xd.octoprint.bgcode SRC DST``), away from the event loop and the print
stream. Without gcode-lib an upload of binary G-code is refused with 415, saying so.
"""
from __future__ import annotations

import asyncio
import os
import sys
from pathlib import Path

from ..errors import ApiError, bad_request

MAGIC = b"GCDE"
TIMEOUT = 300.0


def is_bgcode(path: Path) -> bool:
    with open(path, "rb") as fh:
        return fh.read(4) == MAGIC


def available() -> bool:
    try:
        import gcode_lib  # noqa: F401
    except ImportError:
        return False
    return True


def decode_text(data: bytes) -> str:
    """The G-code text of a .bgcode file's bytes (ValueError for a bad file)."""
    try:
        # gcode-lib's block reader, which its read_bgcode calls before parsing every line into
        # objects: the text alone takes 0.05 s for 7 MB where the parse-and-render takes 6-11 s
        from gcode_lib._bgcode import _bgcode_split
    except ImportError:  # a gcode-lib that moved it: the public, slower way
        from gcode_lib import read_bgcode, to_text
        return to_text(read_bgcode(data))
    return _bgcode_split(data)[3]


def decode_file(src: Path, dst: Path) -> int:
    """Write the text G-code of ``src`` to ``dst``; the number of lines."""
    text = decode_text(Path(src).read_bytes())
    Path(dst).write_text(text, encoding="utf-8")
    return text.count("\n")


async def decode(src: Path, dst: Path, name: str) -> None:
    """Decode an uploaded .bgcode into ``dst``, in a worker process."""
    if not available():
        raise ApiError(415, "unsupported_media_type",
                       f"{name!r} is binary G-code (.bgcode), and this c5xd cannot decode it: "
                       f"install gcode-lib, or export plain G-code from the slicer")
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
