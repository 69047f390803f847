"""Opening the byte stream to a printer: a serial port (opened by pyserial, read and written by
the loop) or, for networked boards and serial-to-TCP bridges, ``socket://host:port`` /
``tcp://host:port``. Both give a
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
        ser = serial.serial_for_url(port, baudrate=baud, timeout=0, write_timeout=0)
    except (serial.SerialException, ValueError) as exc:
        raise OSError(str(exc)) from None
    if not isinstance(getattr(ser, "fd", None), int):
        # pyserial's emulated ports (loop://, rfc2217://, spy://) have no descriptor a loop can
        # wait on; a serial-to-network bridge is reached as socket://host:port instead
        ser.close()
        raise OSError(f"printer port {port!r} is not a serial device (a path such as "
                      "/dev/ttyACM0) or a socket://host:port address")
    _ask_low_latency(ser)
    source = Source()
    return source, _Port(loop, source, ser)


def _ask_low_latency(ser) -> bool:
    """Ask the driver to hand each byte on at once (ASYNC_LOW_LATENCY). An FTDI adapter
    otherwise holds a short reply such as ``ok`` up to its 16 ms latency timer: one line per
    16 ms, whatever the window. Drivers without the setting (CDC-ACM, CH340, a pty) refuse
    it, and nothing changes for them."""
    try:
        ser.set_low_latency_mode(True)
    except (ValueError, AttributeError, OSError):
        return False
    return True


class _Port:
    """A serial port on the loop, read and written with one ``os.read`` / ``os.write`` each.

    pyserial-asyncio's transport reads through ``Serial.read``, two ``select()`` calls, a timeout
    object and a copy for every chunk, and queues every write for the next loop turn (two epoll
    changes and a turn of latency): per line of a stream that was more than the streamer's own
    work. pyserial still opens and configures the port (baud rate, raw mode, non-blocking); the
    bytes go straight to the descriptor, a write's remainder (the port's buffer full) waits for
    the descriptor to take it, as asyncio's own socket transports do.
    """

    def __init__(self, loop: asyncio.AbstractEventLoop, source: Source, ser):
        self._loop, self._source, self._serial = loop, source, ser
        self._fd = ser.fd
        self._pending = bytearray()
        self._closed = False
        loop.add_reader(self._fd, self._read_ready)

    def _read_ready(self) -> None:
        try:
            data = os.read(self._fd, 65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:       # a pty whose other end closed, a USB board unplugged: EIO
            self._close(serial.SerialException(f"read failed: {exc}"))
            return
        if not data:
            self._close(serial.SerialException("device reports readiness to read but returned "
                                               "no data (device disconnected?)"))
            return
        self._source.data_received(data)

    def write(self, data: bytes) -> None:
        if self._closed:
            return
        if not self._pending:
            try:
                n = os.write(self._fd, data)
            except (BlockingIOError, InterruptedError):
                n = 0
            except OSError as exc:
                raise ConnectionError(f"write to the printer port failed: {exc}") from None
            if n == len(data):
                return
            data = data[n:]
            self._loop.add_writer(self._fd, self._write_ready)
        self._pending += data

    def _write_ready(self) -> None:
        try:
            n = os.write(self._fd, self._pending)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            self._close(serial.SerialException(f"write failed: {exc}"))
            return
        del self._pending[:n]
        if not self._pending:
            self._loop.remove_writer(self._fd)

    def close(self) -> None:
        if self._pending and not self._closed:     # what is still queued, if the port takes it
            try:
                os.write(self._fd, self._pending)
            except OSError:
                pass
        self._close(None)

    def _close(self, exc: Exception | None) -> None:
        if self._closed:
            return
        self._closed = True
        self._loop.remove_reader(self._fd)
        if self._pending:
            self._loop.remove_writer(self._fd)
            self._pending.clear()
        try:
            self._serial.close()
        except Exception:        # a vanished device: closing may fail too, nothing to keep
            pass
        self._loop.call_soon(self._source.connection_lost, exc)
