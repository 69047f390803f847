"""The simulator's wire: a real pseudo-terminal, the byte-level faults, and the baud-rate throttle.

The port the host opens (``Simulator.port``) is a symlink to the pty's slave side that stays at the
same path across a vanish/return, the way udev's ``/dev/serial/by-id/...`` names do for a USB
board that is unplugged and plugged back.

Throttle: with ``baud`` set, every byte takes 10/baud seconds (8N1) to arrive and to leave, on a
virtual clock, so a host is held to what a real link of that speed could carry; the bytes in
transit are what a UART and its FIFO would hold. Without it the link is as fast as the pty.

Latency and work: ``latency`` (s) delays every line each way (a USB round trip, a network
bridge); ``work`` (s) is what the firmware spends on each command, one at a time. A command's
``ok`` leaves when its work is done, counted from when the line arrived (not from when this
process got round to it: a board's time on a command is ``work``, this process's CPU is not),
and arrives ``latency`` later. Timers finer than a millisecond need the loop's selector to wait
that finely (``c5x simulate`` uses ``select`` and a 1 ns timer slack then), and a wake-up still
comes tens of µs late: a line is woken ``SPIN_AHEAD`` before it is due and spun to its time,
never sent before it; ``output_lateness`` says how late the lines really left.
"""
from __future__ import annotations

import asyncio
import math
import os
import tempfile
import time
import tty
from collections import deque

import numpy as np

from c5xd.sim.dialects import DIALECTS
from c5xd.sim.faults import Faults
from c5xd.sim.firmware import Firmware, MachineLimits, read_command
from c5xd.sim.geometry import MachineTruth

# Behind a latency, the wire wakes before a line is due and spins to its time (reading what the
# host says meanwhile): a select() wake-up comes 25 us late (median; p99 55 us) on a 2-core VM
# under SCHED_FIFO, and a line leaving late would count against the host. How early: the 90th
# percentile of the last WAKE_SAMPLES wake-ups' lateness, within SPIN_AHEAD (at first) and the
# bounds below, so that a quiet machine spins tens of microseconds a line, not a hundred.
SPIN_AHEAD = 100e-6
SPIN_BOUNDS = (30e-6, 250e-6)
WAKE_SAMPLES = 64
# no line for this long: the firmware runs what its planner holds (Firmware.idle)
IDLE_S = 0.1


class Simulator:
    def __init__(self, dialect: str = "rrf", *, sim_speed: float = math.inf,
                 truth: MachineTruth | None = None, faults: Faults | dict | None = None,
                 machine: MachineLimits | None = None, baud: int | None = None,
                 port_dir: str | None = None, rx_lines: int = 32, axes: str = "XYZAB",
                 tools=(0,), latency: float = 0.0, work: float = 0.0):
        if latency < 0 or work < 0:
            raise ValueError(f"latency and work must not be negative, got {latency}, {work}")
        if dialect not in DIALECTS:
            raise ValueError(f"unknown simulator dialect {dialect!r} (known: {', '.join(DIALECTS)})")
        self.faults = faults if isinstance(faults, Faults) else Faults.from_dict(faults)
        self.firmware = Firmware(DIALECTS[dialect](), sim_speed=sim_speed, truth=truth,
                                 limits=machine, say=self._say, axes=axes, tools=tools)
        self.firmware.rng = np.random.default_rng(self.faults.seed)   # probe noise, repeatable
        self.baud = baud
        self.latency, self.work = latency, work
        self._busy_until = 0.0        # the firmware's work on earlier commands ends then
        self._early = 0.0 if (latency or work) else 2e-4   # a line may leave this much early
        self._ahead = SPIN_AHEAD if latency else 0.0      # ... and is woken this much before
        self._wake_at = None            # when the flush timer was set to wake
        self._wakes: list[float] = []   # how late it woke, the last few times
        self._late = [0.0, 0.0, 0]    # lines' lateness leaving: sum, max, count
        self.rx_lines = rx_lines      # the board's receive buffer, in lines; more are lost
        self.overflowed_lines = 0
        self._dir = port_dir or tempfile.mkdtemp(prefix="c5xd-sim-")
        self.port = os.path.join(self._dir, "ttyC5X")
        self._master = self._slave = None
        self._rx = bytearray()
        self._queue: deque[tuple[float, str]] = deque()
        self._wake = asyncio.Event()
        self._rx_clock = 0.0
        self._tx_clock = 0.0
        self._out: deque[tuple[float, bytes]] = deque()
        self._pending = bytearray()
        self._flush_handle = None
        self._task: asyncio.Task | None = None
        self._restore_handle = None
        self.present = False
        self.bytes_in = 0
        self.lines_in = 0
        self.max_queued = 0
        self.dropped_lines = 0
        self.corrupted_lines = 0
        self.dropped_oks = 0

    @property
    def resend_requests(self) -> int:
        return self.firmware.resend_requests

    @property
    def log(self):
        """Executed commands in order (:class:`c5xd.sim.firmware.LogEntry`)."""
        return self.firmware.log

    # ---- lifecycle -------------------------------------------------------------------------
    async def start(self) -> "Simulator":
        self._loop = asyncio.get_running_loop()
        self._open()
        self._task = asyncio.create_task(self._process(), name="c5xd-sim")
        return self

    async def close(self) -> None:
        if self._restore_handle:
            self._restore_handle.cancel()
        if self._task:
            self._task.cancel()
            try:
                await self._task
            except asyncio.CancelledError:
                pass
        self._shut()
        try:
            os.rmdir(self._dir)
        except OSError:
            pass

    def _open(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        tmp = self.port + ".new"
        if os.path.lexists(tmp):
            os.unlink(tmp)
        os.symlink(os.ttyname(self._slave), tmp)
        os.replace(tmp, self.port)
        self._loop.add_reader(self._master, self._read)
        self.present = True
        for line in self.firmware.dialect.boot():
            self._say(line)

    def _shut(self) -> None:
        if self._master is None:
            return
        self._loop.remove_reader(self._master)
        self._loop.remove_writer(self._master)
        if self._flush_handle:
            self._flush_handle.cancel()
            self._flush_handle = None
        for fd in (self._master, self._slave):
            os.close(fd)
        self._master = self._slave = None
        self._queue.clear()
        self._out.clear()
        self._pending.clear()
        self._rx.clear()
        self.present = False
        if os.path.lexists(self.port):
            os.unlink(self.port)

    def vanish(self, back_after: float | None = None) -> None:
        """Take the port away (a USB cable pulled); bring it back after ``back_after`` seconds."""
        self._shut()
        if back_after is not None:
            self._restore_handle = self._loop.call_later(back_after, self.restore)

    def restore(self) -> None:
        """Bring the port back; like a USB board re-enumerating, the firmware has rebooted."""
        if self._master is None:
            self.firmware.reboot()
            self._open()

    def reset(self) -> None:
        """Reboot the firmware: state lost, line numbers back to 0, boot banner sent."""
        self._queue.clear()
        self.firmware.reboot()
        for line in self.firmware.dialect.boot():
            self._say(line)

    def host_action(self, action: str) -> None:
        """Ask the host for something, as firmware does from its menu or a runout sensor."""
        self._say(f"// action:{action}")

    # ---- receiving -------------------------------------------------------------------------
    def _read(self) -> None:
        try:
            data = os.read(self._master, 65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:          # nobody holds the slave open: nothing to read
            return
        self.bytes_in += len(data)
        self._rx += data
        now = time.monotonic()
        while (end := self._rx.find(b"\n")) >= 0:
            raw = bytes(self._rx[:end + 1])
            del self._rx[:end + 1]
            line = raw.decode("ascii", "replace").strip()
            if self.baud:
                self._rx_clock = max(self._rx_clock, now) + len(raw) * 10.0 / self.baud
                arrival = self._rx_clock
            else:
                arrival = now
            arrival += self.latency
            if not line:
                continue
            self.lines_in += 1
            if "M112" in line and _is_emergency(line):   # Marlin's EMERGENCY_PARSER: at once
                self.firmware.emergency_stop()
                continue
            if len(self._queue) >= self.rx_lines:   # a full receive buffer drops what comes
                self.overflowed_lines += 1
                continue
            self._queue.append((arrival, line))
        self.max_queued = max(self.max_queued, len(self._queue))
        if self._queue and self._queue[0][0] > now:
            # behind a latency: wake the firmware when the line is due, not now (waking now to
            # sleep until then is two more loop turns a line, late lines on a busy machine)
            self._loop.call_at(self._queue[0][0], self._wake.set)
        else:
            self._wake.set()

    async def _process(self) -> None:
        while True:
            if not self._queue:
                self._wake.clear()
                try:
                    await asyncio.wait_for(self._wake.wait(), IDLE_S)
                except asyncio.TimeoutError:
                    await self.firmware.idle()
                    await self._wake.wait()
                continue
            arrival, line = self._queue[0]
            wait = arrival - time.monotonic()
            if wait > 0:
                await asyncio.sleep(wait)
                continue
            self._queue.popleft()
            await self._handle(line, arrival)

    @property
    def output_lateness(self) -> dict:
        """How late lines left compared with when they were due (ms: mean, max, lines), and how
        early the wire woke for them at the end (µs)."""
        total, worst, n = self._late
        return {"mean_ms": round(1000 * total / n, 4) if n else None,
                "max_ms": round(1000 * worst, 3), "lines": n,
                "woken_early_us": round(1e6 * self._ahead, 1)}

    async def _handle(self, line: str, arrival: float | None = None) -> None:
        faults, fw = self.faults, self.firmware
        if faults.hang_at is not None and fw.executed + 1 >= faults.hang_at:
            return
        numbered = line.startswith("N") and "*" in line
        if numbered and faults.line_errors and faults.roll(faults.line_errors):
            self.dropped_lines += 1
            return
        if numbered and faults.checksum_errors and faults.roll(faults.checksum_errors):
            self.corrupted_lines += 1
            line = faults.corrupt(line)
        command = fw.check_line(line)
        if command is None:
            return
        count = fw.executed + 1
        if faults.reset_at == count:
            faults.reset_at = None
            self.reset()
            return
        if faults.vanish_at == count:
            faults.vanish_at = None
            self.vanish(faults.vanish_for)
            return
        number = fw.last_n if line.startswith("N") else None
        start = max(arrival if arrival is not None else time.monotonic(), self._busy_until)
        ok = await fw.execute(command, number)
        done = None
        if self.latency or self.work:
            # the board spends ``work`` on a command, however long this process took over it
            # (its lateness shows in output_lateness); one that waited (a move at sim_speed, a
            # dwell, heating) is done when its wait ended
            done = start + self.work
            if fw.waited:
                done = max(done, time.monotonic())
            self._busy_until = done
        if faults.busy_storm_at == count:
            bursts = 20 if faults.busy_storm_seconds > 0 else 1
            for burst in range(bursts):
                for _ in range(faults.busy_storm_lines // bursts):
                    self._say(fw.dialect.busy())
                if faults.busy_storm_seconds > 0:
                    await asyncio.sleep(faults.busy_storm_seconds / bursts)
        if faults.roll(faults.garbage):
            self._say(faults.noise())
        if ok:
            if faults.roll(faults.dropped_oks):
                self.dropped_oks += 1
            else:
                self._say(ok, at=done)

    # ---- sending ---------------------------------------------------------------------------
    def _say(self, text: str, at: float | None = None) -> None:
        """Send ``text`` (at ``at``, when the firmware's work on it is done; else now)."""
        if self._master is None:
            return
        data = (text + "\n").encode("ascii", "replace")
        now = time.monotonic() if at is None else at
        if self.baud:
            self._tx_clock = max(self._tx_clock, now) + len(data) * 10.0 / self.baud
            now = self._tx_clock
        due = now + self.latency
        if self._out and due < self._out[-1][0]:
            due = self._out[-1][0]          # lines leave in the order they were said
        self._out.append((due, data))
        if self._flush_handle is None:      # one write for all a batch of lines has to say
            # (the loop's clock is time.monotonic: a due time is a loop time)
            self._flush_handle = self._flush_timer() if self.latency else \
                self._loop.call_soon(self._flush)

    def _flush(self) -> None:
        if self._flush_handle:
            self._flush_handle.cancel()
            self._flush_handle = None
        now = time.monotonic()
        if self._wake_at is not None and now >= self._wake_at:     # the timer's, not the writer's
            self._woke(now - self._wake_at)
        if self._out and 0 < self._out[0][0] - now <= self._ahead and self._master is not None:
            due = self._out[0][0]
            while now < due:            # woken early on purpose: never send before the due time
                self._read()
                now = time.monotonic()
        while self._out and self._out[0][0] <= now + self._early:
            due, data = self._out.popleft()
            self._pending += data
            if self.latency:
                late = now - due
                self._late[0] += late
                self._late[1] = max(self._late[1], late)
                self._late[2] += 1
        if self._pending and self._master is not None:
            try:
                written = os.write(self._master, self._pending)
                del self._pending[:written]
            except BlockingIOError:
                pass
            except OSError:
                self._pending.clear()
            if self._pending:
                self._loop.add_writer(self._master, self._flush)
            else:
                self._loop.remove_writer(self._master)
        if self._out and self._flush_handle is None and self._master is not None:
            self._flush_handle = self._flush_timer()

    def _flush_timer(self) -> asyncio.TimerHandle:
        self._wake_at = self._out[0][0] - self._ahead
        return self._loop.call_at(self._wake_at, self._flush)

    def _woke(self, late: float) -> None:
        self._wake_at = None
        wakes = self._wakes
        wakes.append(late)
        if len(wakes) >= WAKE_SAMPLES:
            wakes.sort()
            low, high = SPIN_BOUNDS
            self._ahead = min(high, max(low, wakes[int(0.9 * len(wakes))] + 10e-6))
            wakes.clear()


def _is_emergency(line: str) -> bool:
    return read_command(line)[0] == "M112"


async def start_simulator(dialect: str = "rrf", sim_speed: float = math.inf, truth=None,
                          faults=None, machine=None, baud: int | None = None,
                          port_dir: str | None = None, rx_lines: int = 32, axes: str = "XYZAB",
                          tools=(0,), latency: float = 0.0, work: float = 0.0) -> Simulator:
    """Start a simulated printer on a fresh pty; ``sim.port`` is the path to open; ``axes`` are
    the machine's letters (X Y Z, then tilt and rotation), ``tools`` its heated tools' numbers."""
    sim = Simulator(dialect, sim_speed=sim_speed, truth=truth, faults=faults, machine=machine,
                    baud=baud, port_dir=port_dir, rx_lines=rx_lines, axes=axes, tools=tools,
                    latency=latency, work=work)
    return await sim.start()
