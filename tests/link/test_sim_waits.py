"""A command the firmware waits on (M400, G4) is answered only once every move queued ahead of it
has had its simulated time, as a real board's is: driven over the simulator's real pty, with the
machine the daemon gives it (its planner as the clock, ``Machine.sim_limits``). The pause and
cancel tests lean on this: an M400 answered early would make a pause look instant."""
from __future__ import annotations

import asyncio
import os
import time

import pytest

from c5xd.config import Config
from c5xd.machine.model import Machine
from c5xd.sim import start_simulator
from c5xd.sim.firmware import PLANNER_SLOTS
from kinematics.gcode_moves import gcode_seconds
from tests.waiting import await_until

SPEED = 20.0
START = "G92 X0 Y0 Z50"          # the simulator's and the planner's start alike


def machine() -> Machine:
    return Machine(path=str(Config().machine_path()))


def job(n: int, move_s: float) -> list[str]:
    feed = 40 / move_s * 60      # 40 mm a move
    return [f"G1 X{40 if i % 2 == 0 else 0} Y0 F{feed:g}" for i in range(n)]


def planned(m: Machine, lines: list[str]) -> float:
    per = gcode_seconds(["G90", "M83", START] + lines, m.nominal)[0]
    return float(per.sum())


class Host:
    """The host end of the pty: one line at a time, each sent once the last is answered."""

    def __init__(self, port: str):
        self.fd = os.open(port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        self.buf = b""
        self.lines: asyncio.Queue[str] = asyncio.Queue()
        asyncio.get_running_loop().add_reader(self.fd, self._read)

    def _read(self):
        try:
            self.buf += os.read(self.fd, 65536)
        except BlockingIOError:
            return
        *whole, self.buf = self.buf.split(b"\n")
        for line in whole:
            self.lines.put_nowait(line.decode().strip())

    async def send(self, line: str, timeout: float = 60.0) -> float:
        """Send ``line``; when its ``ok`` came (time.monotonic())."""
        os.write(self.fd, (line + "\n").encode())
        while True:
            reply = await asyncio.wait_for(self.lines.get(), timeout)
            if reply.startswith("ok"):
                return time.monotonic()

    def close(self):
        asyncio.get_running_loop().remove_reader(self.fd)
        os.close(self.fd)


async def _run(moves: list[str], last: str):
    m = machine()
    sim = await start_simulator(dialect="marlin", sim_speed=SPEED, axes=m.letters,
                                machine=m.sim_limits())
    host = Host(sim.port)
    try:
        assert sim.firmware.clock is not None, "the machine's planner times the moves"
        for line in ("G90", "M83", START):
            await host.send(line)
        t0 = time.monotonic()
        acks = [await host.send(line) for line in moves]
        done = await host.send(last)
        return m, t0, acks, done
    finally:
        host.close()
        await sim.close()


@pytest.mark.parametrize("last, extra_s", [("M400", 0.0), ("G4 P500", 0.5)])
def test_a_wait_is_answered_after_the_queued_moves_have_taken_their_time(last, extra_s):
    moves = job(30, 6.0)
    m, t0, acks, done = asyncio.run(_run(moves, last))
    expect = (planned(m, moves) + extra_s) / SPEED
    assert planned(m, moves) > 30 * 5.9           # the moves are the 6 s each they say
    took = done - t0
    assert took >= expect - 0.05, (last, took, expect)
    assert took < expect + 2.0, (last, took, expect)


def test_moves_are_answered_no_more_than_the_planner_ahead_of_the_one_running():
    """The end of a print (its last ``ok``) comes once all but the planner's last 16 moves
    have run, not at once: the clock's held moves are in the board's 16 slots."""
    moves = job(30, 6.0)
    m, t0, acks, done = asyncio.run(_run(moves, "M400"))
    for k, ack in enumerate(acks):
        run = planned(m, moves[:max(0, k + 1 - PLANNER_SLOTS)]) / SPEED
        assert ack - t0 >= run - 0.05, (k, ack - t0, run)
    assert acks[-1] - t0 >= planned(m, moves[:-PLANNER_SLOTS]) / SPEED - 0.05 > 4.0


def test_a_board_left_without_lines_runs_what_it_answered():
    async def run():
        m = machine()
        sim = await start_simulator(dialect="marlin", sim_speed=SPEED, axes=m.letters,
                                    machine=m.sim_limits())
        host = Host(sim.port)
        try:
            for line in ("G90", "M83", START, *job(3, 6.0)):
                await host.send(line)
            # no more lines: the three moves run, as a starved Marlin runs its last block
            await await_until(lambda: len(sim.firmware.planner) == 3, "the held moves running", timeout=5)
            assert sim.firmware.clock.held == 0
        finally:
            host.close()
            await sim.close()
    asyncio.run(run())
