"""On a slow link the streamer keeps the firmware's window full: with 4 commands in flight
(Marlin's ADVANCED_OK) a line's round trip is shared by four, so the job streams nearly four
times as fast as with one; and the simulated link is never faster than its latency allows."""
from __future__ import annotations

import asyncio
import os
import time
import tty

from c5xd.link import PrinterLink
from c5xd.link.protocol import frame
from c5xd.sim import start_simulator

LATENCY, WORK, LINES = 0.005, 0.0005, 120     # s each way, s per command


def stream_seconds(in_flight: int) -> float:
    async def main():
        sim = await start_simulator("marlin", latency=LATENCY, work=WORK)
        link = PrinterLink(sim.port, in_flight=in_flight)
        await link.connect()
        t0 = time.monotonic()
        result = await link.stream([f"G1 X{i % 7} Y{i % 5} F6000" for i in range(LINES)])
        took = time.monotonic() - t0
        executed = [e.cmd for e in sim.log if e.cmd.startswith("G1")]
        await link.close()
        await sim.close()
        assert result.state == "done" and len(executed) == LINES, (result, len(executed))
        return took
    return asyncio.run(main())


def test_four_in_flight_keep_a_slow_link_busy():
    one, four = stream_seconds(1), stream_seconds(4)
    trip = 2 * LATENCY + WORK
    assert one >= LINES * trip * 0.99, one                  # the latency is really there
    assert four >= LINES / 4 * trip * 0.99, four
    assert one / four > 2.8, f"4 in flight only {one / four:.2f} times as fast as 1 ({one:.3f} s, {four:.3f} s)"


def test_the_simulated_link_is_never_faster_than_the_link_it_models():
    """Four lines written at once: each ``ok`` comes back no sooner than the way in, the
    firmware's work on it and on every line before it (one at a time), and the way out; the
    simulator wakes early on purpose to be on time, and must never answer early."""
    latency, work = 0.004, 0.002

    async def main():
        sim = await start_simulator("marlin", latency=latency, work=work)
        fd = os.open(sim.port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(fd)
        got: list[tuple[float, bytes]] = []
        loop = asyncio.get_running_loop()
        loop.add_reader(fd, lambda: got.append((time.monotonic(), os.read(fd, 4096))))

        async def oks(n):
            while sum(d.count(b"ok") for _, d in got) < n:
                await asyncio.sleep(0.001)
        try:
            os.write(fd, b"M110 N0\n")
            await oks(1)
            got.clear()
            sent = time.monotonic()
            os.write(fd, b"".join((frame(i, f"G1 X{i}") + "\n").encode() for i in range(1, 5)))
            await oks(4)
        finally:
            loop.remove_reader(fd)
            os.close(fd)
            await sim.close()
        arrivals = [t for t, data in got for line in data.split(b"\n") if line.startswith(b"ok")]
        return [t - sent for t in arrivals]

    took = asyncio.run(main())
    for k, t in enumerate(took, 1):
        assert t >= 2 * latency + k * work, f"ok {k} after {1000 * t:.3f} ms: {took}"
