"""On a slow link the streamer keeps the firmware's window full: with 4 commands in flight
(Marlin's ADVANCED_OK) a line's round trip is shared by four, so the job streams nearly four
times as fast as with one; and the simulated link is never faster than its latency allows."""
from __future__ import annotations

import asyncio
import time

from c5xd.link import PrinterLink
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
