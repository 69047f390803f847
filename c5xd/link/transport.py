"""Opening the byte stream to a printer: a serial port (pyserial-asyncio) or, for networked boards
and serial-to-TCP bridges, ``socket://host:port`` / ``tcp://host:port``. Both give asyncio
``(StreamReader, StreamWriter)``; nothing above this module knows which it got."""
from __future__ import annotations

import asyncio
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
        return await serial_asyncio.open_serial_connection(
            url=port, baudrate=baud, limit=limit, timeout=0, write_timeout=0)
    except serial.SerialException as exc:
        raise OSError(str(exc)) from None
