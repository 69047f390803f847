"""The link on its own thread: it streams while the daemon's loop is stuck, its calls come back to
the caller's loop, an emergency stop is not queued behind the job; and the simulator's latency."""
import asyncio
import threading
import time

import pytest

from c5xd.link import PrinterLink
from c5xd.link.thread import LinkThread
from c5xd.sim import start_simulator
from tests.waiting import await_until


def moves(n):
    return [f"G1 X{i % 2} F6000" for i in range(n)]     # 1 mm at 100 mm/s: 10 ms each


def run_queue_wait(native_id: int) -> float | None:
    """Seconds this thread has spent ready to run but waiting for a CPU (Linux's schedstat),
    or None where the kernel does not say."""
    try:
        with open(f"/proc/self/task/{native_id}/schedstat") as f:
            return int(f.read().split()[1]) / 1e9
    except (OSError, IndexError, ValueError):
        return None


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

    async def native_id():
        return threading.get_native_id()

    async def main():
        sim, link = await lt.call(open_there)
        threads = (threading.get_native_id(), await lt.call(native_id))   # the caller's, the link's
        job = asyncio.ensure_future(lt.call(link.stream, moves(3000),
                                            on_progress=lambda i, total: acked.append(i)))
        await await_until(lambda: len(acked) >= 50, "50 lines acknowledged", 30)
        before = len(acked)
        waited = [run_queue_wait(t) for t in threads]
        end = time.monotonic() + 0.6                      # this loop is stuck, busy: Python
        while time.monotonic() < end:                     # work holding the GIL, as a
            pass                                          # request handler does
        during = len(acked) - before
        waited = [None if w is None else run_queue_wait(t) - w for t, w in zip(threads, waited)]
        await lt.call(link.emergency_stop)
        result = await asyncio.wait_for(job, 10)
        deadline = time.monotonic() + 2.0             # the board reads M112 a moment later
        while not sim.firmware.halted and time.monotonic() < deadline:
            await asyncio.sleep(0.01)
        await lt.call(link.close)
        await lt.call(sim.close)
        return during, waited, result, sim
    try:
        during, waited, result, sim = asyncio.run(main())
    finally:
        lt.stop()
    assert result.state == "cancelled" and "M112" in result.reason
    assert sim.firmware.halted
    assert during > 0, "no line acknowledged while the caller's loop was stuck"
    if during <= 150 and any(w is not None and w > 0.15 for w in waited):
        # The bar (half the simulator's 500 lines/s) is the link's share of a machine that runs
        # both threads. On one loaded by other work the kernel leaves them waiting for a CPU (and
        # a GIL holder that waits holds the link up too): 125-159 lines at load 6.9-8.6 with one
        # thread or both waiting 164-375 ms of the 600; 201-250 lines with 21-265 ms, load 3.4
        pytest.skip(f"{during} lines acknowledged while the caller's loop was stuck, on a machine"
                    f" that kept the caller's and the link's threads waiting for a CPU "
                    f"{waited[0] * 1000:.0f} and {waited[1] * 1000:.0f} ms of the 600")
    assert during > 150, f"only {during} lines acknowledged while the caller's loop was stuck " \
        f"(waiting for a CPU: the caller's thread {waited[0]}, the link's {waited[1]} s)"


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
        await asyncio.sleep(0.5)   # into the 2 s dwell, moves queued behind: the time is the point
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
