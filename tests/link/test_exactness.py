"""Exactly once, in order, over a real pty, through injected line faults."""
import asyncio

import pytest

from c5xd.link import PrinterLink
from c5xd.sim import start_simulator
from tests.link.helpers import executed, plain_job


async def _run(dialect, n, faults, in_flight=4, timeout=10.0, rx_lines=32):
    sim = await start_simulator(dialect, faults=faults, rx_lines=rx_lines)
    link = PrinterLink(sim.port, in_flight=in_flight, timeout=timeout)
    try:
        await link.connect()
        job = plain_job(n)
        result = await link.stream(job)
        return sim, job, result
    finally:
        await link.close()
        await sim.close()


@pytest.mark.slow
def test_100k_lines_with_checksum_errors_lost_oks_and_a_busy_storm_run_exactly_once():
    faults = dict(checksum_errors=0.02, dropped_oks=0.005, busy_storm_at=50_000,
                  busy_storm_lines=2000, busy_storm_seconds=1.5, seed=7)
    # the storm keeps the firmware from answering for 1.5 s, three times the timeout: busy:
    # lines are life, so the job carries on
    sim, job, result = asyncio.run(_run("rrf", 100_000, faults, timeout=0.5))
    assert sim.corrupted_lines > 1500 and sim.dropped_oks > 300      # the faults really happened
    assert result.state == "done", result
    assert result.acked == 100_000 and result.last_acked_line == 99_999
    assert executed(sim) == job                  # every line, in order, none twice
    # each bad line costs one rewind: the burst of requests behind it is answered once
    assert sim.corrupted_lines * 0.8 <= result.resends <= sim.corrupted_lines
    assert sim.resend_requests > 1.5 * result.resends        # ... though the firmware asked more
    assert sim.max_queued <= 4 + 2               # the window (plus at most two tickles)


@pytest.mark.slow
def test_marlin_lost_lines_and_line_noise_also_come_out_exact():
    faults = dict(checksum_errors=0.01, line_errors=0.01, dropped_oks=0.01, garbage=0.01, seed=3)
    sim, job, result = asyncio.run(_run("marlin", 20_000, faults, in_flight=6))
    assert sim.dropped_lines > 100 and result.state == "done", result
    assert executed(sim) == job


def test_one_line_in_flight_works_too():
    sim, job, result = asyncio.run(_run("marlin", 500, dict(checksum_errors=0.05, seed=1),
                                        in_flight=1))
    assert result.state == "done" and executed(sim) == job
    assert sim.max_queued <= 3


def test_a_window_larger_than_the_firmware_buffer_costs_resends_not_lines():
    """Lines sent into a full receive buffer are lost; the numbering brings them back."""
    sim, job, result = asyncio.run(_run("marlin", 5000, dict(seed=4), in_flight=12, rx_lines=4))
    assert sim.overflowed_lines > 0 and result.resends > 0
    assert result.state == "done" and executed(sim) == job


def test_console_commands_during_a_stream_go_between_its_lines_and_every_line_runs_once():
    """While a job streams with a full window (its next lines written the moment an ``ok``
    comes), console commands still go out at once, between the job's lines, and are answered;
    the job's lines all run, once, in order."""
    async def main():
        sim = await start_simulator("marlin", latency=0.0005, work=0.0001)
        link = PrinterLink(sim.port, in_flight=4)
        try:
            await link.connect()
            job = plain_job(3000)
            streaming = asyncio.create_task(link.stream(job))
            answers = []
            while not streaming.done():
                answers.append(await link.command("M117 console"))
                await asyncio.sleep(0.01)   # a person's commands between the job's lines: spaced
            return sim, job, await streaming, answers
        finally:
            await link.close()
            await sim.close()

    sim, job, result, answers = asyncio.run(main())
    assert result.state == "done" and executed(sim, exclude=("M105", "M117")) == job
    assert len(answers) > 5 and all(a and a[-1].startswith("ok") for a in answers), answers[:3]
    cmds = [e.cmd.split()[0] for e in sim.log if e.n is not None]
    first, last = cmds.index("G1"), len(cmds) - 1 - cmds[::-1].index("G1")
    inside = cmds[first:last].count("M117")
    assert inside >= len(answers) - 2, (inside, len(answers))   # between the job's lines
