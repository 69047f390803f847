"""The simulator's clock is the machine firmware's planner (c5xd/sim/clock.py): a simulated print
lasts what the time estimate says the real one will, divided by the simulator's speed."""
from __future__ import annotations

import asyncio
import math
import time

import pytest

from c5xd.sim.clock import MotionClock
from c5xd.sim.dialects import DIALECTS
from c5xd.sim.firmware import Firmware, MachineLimits
from kinematics import load_machine
from kinematics.gcode_moves import gcode_seconds
from kinematics.motion import limits
from tests.klipper.klippy import REPO

KLIPPER = load_machine(REPO / "config" / "klipper-5axis.yaml")


def ring_job(n: int = 400) -> list[str]:
    """A ring round the platter, C turning under it and B tilting back and forth, short moves
    whose corners the extra axes' corner velocity holds (as a conformal bead's are), a dwell
    in the middle and a few rotation-only moves."""
    lines = ["G90", "M83", "G92 X175 Y165 Z40"]     # the simulator's and the planner's start alike
    for i in range(n):
        a = 2 * math.pi * i / n
        x, y = 175 + 10 * math.sin(a), 175 - 10 * math.cos(a)
        b, c = 10 * math.sin(4 * a), math.degrees(a)
        lines.append(f"G1 X{x:.3f} Y{y:.3f} B{b:.3f} C{c:.3f} E0.01 F{600 + 600 * (i % 3)}")
        if i == n // 2:
            lines.append("G4 P200")
        if i % 97 == 0:
            lines.append(f"G1 C{c + 2:.3f} E0.005 F900")   # the platter alone
    return lines


def test_the_clock_gives_each_move_what_the_planner_gives_the_whole_file():
    lines = ring_job()
    planned = float(gcode_seconds(lines, KLIPPER)[0].sum())
    clock = MotionClock(limits(KLIPPER), "XYZBC")
    pos, total = dict.fromkeys("XYZBCE", 0.0), 0.0
    for line in lines:
        word, *words = line.split()
        if word == "G1":
            new = dict(pos)
            for w in words:
                if w[0] in new and w[0] != "E":
                    new[w[0]] = float(w[1:])
                elif w[0] == "E":
                    new["E"] += float(w[1:])
            feed = [float(w[1:]) for w in words if w[0] == "F"]
            total += sum(clock.add(tuple(pos.values()), tuple(new.values()), feed[0] / 60, None))
            pos = new
        else:
            total += sum(clock.flush())
            if word == "G92":
                pos.update(X=175.0, Y=165.0, Z=40.0)
        if word == "G4":
            total += 0.2
    total += sum(clock.flush())
    assert planned > 2 * 3.8       # F alone: 3.8 s; B's and C's corners make it far longer
    assert total == pytest.approx(planned, rel=0.01)


def test_a_simulated_print_lasts_the_planned_time_over_the_sim_speed():
    lines = ring_job() + ["M400"]
    planned = float(gcode_seconds(lines, KLIPPER)[0].sum())
    speed = 20.0
    fw = Firmware(DIALECTS["rrf"](), sim_speed=speed, axes="XYZBC",
                  limits=MachineLimits(x=(0, 350), y=(0, 350), z=(0, 300), a=(-100, 100),
                                       motion=limits(KLIPPER)))

    async def run():
        start = time.monotonic()
        for line in lines:
            await fw.execute(line, None)
        return time.monotonic() - start
    took = asyncio.run(run())
    expect = planned / speed       # 0.45 s
    assert expect * 0.97 < took < expect * 1.3 + 0.25, (took, expect)
