"""The link on its own thread: it streams while the daemon's loop is stuck, its calls come back to
the caller's loop, an emergency stop is not queued behind the job; and the simulator's latency."""
import asyncio
import time

from c5xd.link import PrinterLink
from c5xd.link.thread import LinkThread
from c5xd.sim import start_simulator


def moves(n):
    return [f"G1 X{i % 2} F6000" for i in range(n)]     # 1 mm at 100 mm/s: 10 ms each


def test_the_stream_goes_on_while_the_callers_loop_is_blocked():
    """The daemon's loop stops for 0.6 s (a slow request, a big JSON): with the link on its own
    thread, lines keep being acknowledged meanwhile; the job's result arrives on the caller's loop."""
    lt = LinkThread()
    lt.start()
    acked = []

    async def open_there():
        sim = await start_simulator("rrf", sim_speed=5.0)      # 2 ms a move: 500 lines/s
        link = PrinterLink(sim.port)
        await link.connect()
        return sim, link

    async def main():
        sim, link = await lt.call(open_there)
        job = asyncio.ensure_future(lt.call(link.stream, moves(3000),
                                            on_progress=lambda i, total: acked.append(i)))
        while len(acked) < 50:
            await asyncio.sleep(0.01)
        before = len(acked)
        end = time.monotonic() + 0.6                      # this loop is stuck, busy: Python
        while time.monotonic() < end:                     # work holding the GIL, as a
            pass                                          # request handler does
        during = len(acked) - before
        await lt.call(link.emergency_stop)
        result = await asyncio.wait_for(job, 10)
        deadline = time.monotonic() + 2.0             # the board reads M112 a moment later
        while not sim.firmware.halted and time.monotonic() < deadline:
            await asyncio.sleep(0.01)
        await lt.call(link.close)
        await lt.call(sim.close)
        return during, result, sim
    try:
        during, result, sim = asyncio.run(main())
    finally:
        lt.stop()
    assert during > 150, f"only {during} lines acknowledged while the caller's loop was stuck"
    assert result.state == "cancelled" and "M112" in result.reason
    assert sim.firmware.halted


def test_an_emergency_stop_posted_to_the_link_thread_goes_ahead_of_the_job():
    lt = LinkThread()
    lt.start()

    async def open_there():
        sim = await start_simulator("marlin", sim_speed=1.0)
        link = PrinterLink(sim.port, in_flight=4)
        await link.connect()
        return sim, link

    async def main():
        sim, link = await lt.call(open_there)
        slow = [f"G1 X{10 * (i % 2)} F600" for i in range(40)]     # a second per move
        job = asyncio.ensure_future(lt.call(link.stream, ["G4 S2"] + slow))
        await asyncio.sleep(0.5)
        t0 = time.monotonic()
        lt.post(link.emergency_stop_now)       # from this thread: the link's next turn
        result = await asyncio.wait_for(job, 5)
        while not sim.firmware.halted and time.monotonic() - t0 < 2:
            await asyncio.sleep(0.005)
        took = time.monotonic() - t0
        g1 = [e for e in sim.log if e.cmd.startswith("G1")]
        await lt.call(link.close)
        await lt.call(sim.close)
        return result, took, g1, sim
    try:
        result, took, g1, sim = asyncio.run(main())
    finally:
        lt.stop()
    assert result.state == "cancelled" and sim.firmware.halted
    assert took < 0.5 and len(g1) <= 4          # within a moment, not after the queued moves


def test_the_simulators_latency_and_work_time_every_command():
    async def main():
        sim = await start_simulator("marlin", latency=0.005, work=0.002)
        link = PrinterLink(sim.port, in_flight=1)
        await link.connect()
        t0 = time.monotonic()
        for _ in range(10):
            await link.command("G1 X1 F6000")
        took = (time.monotonic() - t0) / 10
        late = sim.output_lateness
        await link.close()
        await sim.close()
        return took, late
    took, late = asyncio.run(main())
    assert took >= 0.012 - 1e-4, took              # 2 x 5 ms on the wire + 2 ms of work
    assert late["lines"] >= 10 and late["mean_ms"] is not None
