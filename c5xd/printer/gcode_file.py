"""A G-code job read from disk as it streams: its commands by index, without the file in memory.

A print of a 150 MB file is millions of commands; as Python strings in lists they take a
gigabyte or more (twice over, when each layer keeps its own copy). Here one pass over the file
(in a thread, at print start) notes where every BLOCK-th command starts; a command is then found
by reading its block from the file, and only the last two blocks read are held. The streamer
asks for commands in order (and for one a window behind), so each block is read once, and the
next block is read ahead in a thread of its own: reading 2,048 lines is milliseconds of Python
(tens under load), which the link thread would otherwise spend with the firmware's buffer
draining (the longest gap of a print came at block boundaries).

The file is opened once per print and read by position (``os.pread``: the stream's thread and
the read-ahead share the descriptor without a seek between them). Opening it again for every
block made each block a chance to fail: with the daemon's descriptors used up (a flood of
half-open connections), the print failed ``[Errno 24] Too many open files`` at its next block.

Items are ``(index, command)``, the command as ``clean_line`` leaves it (no comment, no checksum
or line number of the file's own): what ``Link.stream`` sends, as it numbers the lists it is
given; ``file_line(index)`` is the command's line in the file.
"""
from __future__ import annotations

import os
import threading
from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import numpy as np

from kinematics.gcode_words import clean as clean_line

BLOCK = 2048
READ = 256 * 1024


def _lines(fh, offset: int):
    """(byte offset, line bytes without its newline) from ``offset`` on."""
    fh.seek(offset)
    rest = b""
    while True:
        data = fh.read(READ)
        if not data:
            if rest:
                yield offset, rest
            return
        data = rest + data
        start = 0
        while (end := data.find(b"\n", start)) >= 0:
            yield offset + start, data[start:end]
            start = end + 1
        offset += start
        rest = data[start:]


class _At:
    """A descriptor read by position: ``seek`` and ``read`` as ``_lines`` uses them, without
    moving the descriptor's own offset (two threads read it)."""

    def __init__(self, fd: int):
        self.fd, self.pos = fd, 0

    def seek(self, offset: int) -> None:
        self.pos = offset

    def read(self, size: int) -> bytes:
        data = os.pread(self.fd, size, self.pos)
        self.pos += len(data)
        return data


def _command(raw: bytes) -> str:
    s = raw.strip()
    if not s or s[:1] == b";":
        return ""
    if b"(" not in s and b"*" not in s and b";" not in s and s[:1] not in b"Nn" and s != b"%":
        return s.decode("utf-8", "replace")     # what clean_line would leave, without its work
    return clean_line(raw.decode("utf-8", "replace"))


class GcodeFile(Sequence):
    cleaned = True      # Link.stream takes it as it is, without a cleaned copy

    def __init__(self, path: Path, offsets: np.ndarray, lines: np.ndarray, count: int,
                 fd: int | None = None):
        self.path = Path(path)
        self._fd = fd           # owned from here: closed by close()
        self._fd_lock = threading.Lock()
        self._offsets, self._first_lines, self._count = offsets, lines, count
        self._cache: dict[int, tuple[list[tuple[int, str]], list[int]]] = {}
        self._ahead: tuple[int, Future] | None = None     # (block, its read under way)
        self._reader: ThreadPoolExecutor | None = None

    @classmethod
    def scan(cls, path: Path) -> "GcodeFile":
        """One pass: the byte offset and file line number of every BLOCK-th command."""
        offsets, first_lines, count = [], [], 0
        fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
        try:
            for number, (offset, raw) in enumerate(_lines(_At(fd), 0), 1):
                if _command(raw):
                    if count % BLOCK == 0:
                        offsets.append(offset)
                        first_lines.append(number)
                    count += 1
        except BaseException:
            os.close(fd)
            raise
        return cls(path, np.array(offsets, dtype=np.int64), np.array(first_lines, dtype=np.int64),
                   count, fd)

    def __len__(self) -> int:
        return self._count

    def __getitem__(self, index):
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(self._count))]
        if index < 0:
            index += self._count
        if not 0 <= index < self._count:
            raise IndexError(index)
        return self._block(index)[0][index % BLOCK]

    def file_line(self, index: int) -> int:
        """The file line (from 1) the command at ``index`` is on."""
        return self._block(index)[1][index % BLOCK]

    def _block(self, index: int) -> tuple[list[tuple[int, str]], list[int]]:
        block = index // BLOCK
        if block not in self._cache:
            ahead = self._ahead
            read = ahead[1].result() if ahead is not None and ahead[0] == block else \
                self._read(block)
            self._cache = {b: c for b, c in self._cache.items() if b == block - 1}
            self._cache[block] = read
            if (block + 1) * BLOCK < self._count and (ahead is None or ahead[0] <= block):
                if self._reader is None:
                    self._reader = ThreadPoolExecutor(1, thread_name_prefix="c5xd-gcode-ahead")
                self._ahead = (block + 1, self._reader.submit(self._read, block + 1))
        return self._cache[block]

    def _read(self, block: int) -> tuple[list[tuple[int, str]], list[int]]:
        """A block's commands and their file lines (read by position: the read ahead runs in
        another thread on the same descriptor)."""
        commands: list[tuple[int, str]] = []
        lines: list[int] = []
        index, number = block * BLOCK, int(self._first_lines[block])
        for _, raw in _lines(_At(self._descriptor()), int(self._offsets[block])):
            command = _command(raw)
            if command:
                commands.append((index + len(commands), command))
                lines.append(number)
                if len(commands) == BLOCK:
                    break
            number += 1
        return commands, lines

    def _descriptor(self) -> int:
        with self._fd_lock:
            if self._fd is None:
                self._fd = os.open(self.path, os.O_RDONLY | os.O_CLOEXEC)
            return self._fd

    def close(self) -> None:
        ahead, self._ahead = self._ahead, None
        if self._reader is not None:
            self._reader.shutdown(wait=False, cancel_futures=True)
            self._reader = None
        if ahead is not None and not ahead[1].done():
            # a read under way ends before the descriptor it reads is closed (not waited for
            # here: close runs on the daemon's loop)
            ahead[1].add_done_callback(lambda _: self._close_descriptor())
        else:
            self._close_descriptor()

    def _close_descriptor(self) -> None:
        with self._fd_lock:
            if self._fd is not None:
                os.close(self._fd)
                self._fd = None
