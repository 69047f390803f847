"""The sd_notify protocol, spoken by the daemon itself: readiness, status, watchdog, stopping.

systemd (``Type=notify``) passes an AF_UNIX datagram socket in ``$NOTIFY_SOCKET`` (a path, or
``@name`` for the abstract namespace) and, with ``WatchdogSec=``, the deadline in
``$WATCHDOG_USEC``. Each message is newline-separated ``KEY=VALUE`` assignments. Outside systemd
the variables are absent and every call is a no-op, so the daemon needs no mode switch.

The watchdog pings come from a task on the daemon's own event loop: if the loop stalls, the
pings stop and systemd restarts the service, which is the point of having a watchdog.
"""
from __future__ import annotations

import asyncio
import logging
import os
import socket
from typing import Callable, Mapping

log = logging.getLogger("c5xd.sdnotify")


class Notifier:
    def __init__(self, address: str | None, watchdog_usec: int | None = None):
        self.address = address
        self.watchdog_usec = watchdog_usec
        self._sock: socket.socket | None = None
        self._task: asyncio.Task | None = None

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None, unset: bool = True) -> "Notifier":
        """Read (and by default remove) the variables, so worker processes never inherit them."""
        env = os.environ if env is None else env
        address = env.get("NOTIFY_SOCKET") or None
        usec = _watchdog_usec(env)
        if unset and env is os.environ:
            for name in ("NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID"):
                os.environ.pop(name, None)
        return cls(address, usec)

    @property
    def enabled(self) -> bool:
        return self.address is not None

    @property
    def watchdog_interval(self) -> float | None:
        """Seconds between pings: half the deadline, as sd_watchdog_enabled(3) advises."""
        return self.watchdog_usec / 2e6 if self.watchdog_usec else None

    def send(self, **fields: object) -> bool:
        """Send one message; False (and a log line) if it could not be delivered."""
        if self.address is None:
            return False
        message = "\n".join(f"{k}={v}" for k, v in fields.items()).encode()
        target = "\0" + self.address[1:] if self.address.startswith("@") else self.address
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            self._sock.sendto(message, target)
        except OSError as exc:
            log.warning("sd_notify to %s failed: %s", self.address, exc)
            return False
        return True

    def ready(self, status: str) -> bool:
        return self.send(READY=1, STATUS=status, MAINPID=os.getpid())

    def status(self, text: str) -> bool:
        return self.send(STATUS=text)

    def watchdog(self) -> bool:
        return self.send(WATCHDOG=1)

    def stopping(self, status: str = "stopping") -> bool:
        return self.send(STOPPING=1, STATUS=status)

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def start(self, stop: asyncio.Event, status: Callable[[], str] | None = None) -> None:
        """Run ``run`` as a task of the current loop (kept here, so it is not collected)."""
        if self.enabled and self._task is None:
            self._task = asyncio.get_running_loop().create_task(self.run(stop, status))

    async def run(self, stop: asyncio.Event, status: Callable[[], str] | None = None) -> None:
        """Ping the watchdog (and refresh STATUS=) until ``stop`` is set, then say STOPPING=1."""
        if not self.enabled:
            return
        interval = self.watchdog_interval or 5.0
        last_status = None
        try:
            while not stop.is_set():
                fields: dict[str, object] = {}
                if self.watchdog_interval:
                    fields["WATCHDOG"] = 1
                text = _safe(status) if status else None
                if text and text != last_status:
                    fields["STATUS"] = last_status = text
                if fields:
                    self.send(**fields)
                try:
                    await asyncio.wait_for(stop.wait(), interval)
                except asyncio.TimeoutError:
                    pass
            self.stopping()
        finally:
            self.close()


def _watchdog_usec(env: Mapping[str, str]) -> int | None:
    pid = env.get("WATCHDOG_PID")
    if pid and pid.strip() != str(os.getpid()):
        return None  # the watchdog is meant for another process (e.g. a wrapper)
    try:
        usec = int(env.get("WATCHDOG_USEC") or 0)
    except ValueError:
        return None
    return usec if usec > 0 else None


def _safe(fn: Callable[[], str]) -> str | None:
    try:
        return " ".join(str(fn()).split())
    except Exception:  # a status line is never worth a missed watchdog ping
        log.exception("building the sd_notify status line")
        return None


def server_status(server) -> str:
    """One line for ``systemctl status``: the printer's state and the current job's progress."""
    status = server.printer.status()
    text = f"printer {status['state']}"
    job = status.get("job")
    if job:
        text += f", job {job['id']} {job['progress'] * 100:.0f}%"
    waiting = len(server.storage.queued_ids())
    return text + f", {waiting} job(s) waiting"
