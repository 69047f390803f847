"""Opening the byte stream to a printer: a serial port (pyserial-asyncio) or, for networked boards
and serial-to-TCP bridges, ``socket://host:port`` / ``tcp://host:port``. Both give asyncio
``(StreamReader, StreamWriter)``; nothing above this module knows which it got."""
from __future__ import annotations

import asyncio
import os
from urllib.parse import urlsplit

import serial
import serial_asyncio

_NETWORK_SCHEMES = ("socket", "tcp")


async def open_transport(port: str, baud: int = 250000, *, limit: int = 1 << 16):
    """Open ``port``; raises ``OSError`` with a one-line reason when it cannot be opened."""
    if not port:
        raise OSError("no printer port given")
    scheme = port.split("://", 1)[0].lower() if "://" in port else ""
    if scheme in _NETWORK_SCHEMES:
        url = urlsplit(port)
        if not url.hostname or not url.port:
            raise OSError(f"printer address {port!r} must look like socket://host:port")
        return await asyncio.open_connection(url.hostname, url.port, limit=limit)
    try:
        reader, writer = await serial_asyncio.open_serial_connection(
            url=port, baudrate=baud, limit=limit, timeout=0, write_timeout=0)
    except serial.SerialException as exc:
        raise OSError(str(exc)) from None
    return reader, _DirectWriter(writer)


class _DirectWriter:
    """pyserial-asyncio's transport queues every write for the next loop turn (two epoll
    changes and a turn of latency per write); when nothing is queued, write the fd at once, as
    asyncio's own socket transports do, and leave only the remainder to the transport."""

    def __init__(self, writer: asyncio.StreamWriter):
        self._writer = writer
        self._transport = writer.transport
        self._fd = writer.transport.serial.fd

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
        self._writer.write(data)

    def close(self) -> None:
        self._writer.close()

    async def drain(self) -> None:
        await self._writer.drain()
