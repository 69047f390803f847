"""Opening the byte stream to a printer: a serial port (pyserial-asyncio) or, for networked boards
and serial-to-TCP bridges, ``socket://host:port`` / ``tcp://host:port``. Both give a
:class:`Source` (bytes pushed to a callback as they come) and a writer (``write``, ``close``);
nothing above this module knows which it got.

Bytes are pushed, not pulled: the transport's read callback hands a chunk to the streamer at
once, so an ``ok`` is answered in the same turn of the loop that read it. A reading task
(``await reader.read()``) would wake a loop turn later, a turn that a full firmware window waits
through on every line.
"""
from __future__ import annotations

import asyncio
import os
from typing import Callable
from urllib.parse import urlsplit

import serial
import serial_asyncio

_NETWORK_SCHEMES = ("socket", "tcp")


class Source(asyncio.Protocol):
    """What the port says: ``on_data(chunk)`` per chunk, ``on_lost(reason)`` once at the end.
    Bytes that come before anyone listens are kept and handed over with the first call."""

    def __init__(self):
        self.on_data: Callable[[bytes], None] | None = None
        self.on_lost: Callable[[str], None] | None = None
        self._early: list[bytes] = []
        self._lost: str | None = None

    def listen(self, on_data: Callable[[bytes], None], on_lost: Callable[[str], None]) -> None:
        self.on_data, self.on_lost = on_data, on_lost
        if self._early:
            early, self._early = b"".join(self._early), []
            on_data(early)
        if self._lost is not None:
            on_lost(self._lost)

    def data_received(self, data: bytes) -> None:
        if self.on_data is None:
            self._early.append(data)
        else:
            self.on_data(data)

    def eof_received(self):
        return False                 # close the transport: connection_lost says why

    def connection_lost(self, exc: Exception | None) -> None:
        self._lost = ("port closed (end of stream)" if exc is None else
                      f"port vanished ({type(exc).__name__}: {exc})")
        if self.on_lost is not None:
            self.on_lost(self._lost)


async def open_transport(port: str, baud: int = 250000):
    """Open ``port``: (source, writer). Raises ``OSError`` with a one-line reason when it
    cannot be opened."""
    if not port:
        raise OSError("no printer port given")
    loop = asyncio.get_running_loop()
    scheme = port.split("://", 1)[0].lower() if "://" in port else ""
    if scheme in _NETWORK_SCHEMES:
        url = urlsplit(port)
        if not url.hostname or not url.port:
            raise OSError(f"printer address {port!r} must look like socket://host:port")
        transport, source = await loop.create_connection(Source, url.hostname, url.port)
        return source, transport
    try:
        transport, source = await serial_asyncio.create_serial_connection(
            loop, Source, url=port, baudrate=baud, timeout=0, write_timeout=0)
    except serial.SerialException as exc:
        raise OSError(str(exc)) from None
    return source, _DirectWriter(transport)


class _DirectWriter:
    """pyserial-asyncio's transport queues every write for the next loop turn (two epoll
    changes and a turn of latency per write); when nothing is queued, write the fd at once, as
    asyncio's own socket transports do, and leave only the remainder to the transport."""

    def __init__(self, transport):
        self._transport = transport
        self._fd = transport.serial.fd

    def write(self, data: bytes) -> None:
        if self._transport.get_write_buffer_size() == 0 and not self._transport.is_closing():
            try:
                n = os.write(self._fd, data)
            except (BlockingIOError, InterruptedError):
                n = 0
            except OSError as exc:
                raise ConnectionError(f"write to the printer port failed: {exc}") from None
            data = data[n:]
            if not data:
                return
        self._transport.write(data)

    def close(self) -> None:
        self._transport.close()
