"""Pause and resume in a 5-axis job: the pose comes back exactly, the nozzle never enters the part."""
import asyncio
import math

import numpy as np
import pytest

from c5xd.link import PauseGeometry, PrinterLink
from c5xd.printer.gcode import ModalState
from c5xd.link.pause import num, pause_moves, resume_moves
from c5xd.sim import Dome, MachineLimits, MachineTruth, start_simulator
from tests.link.helpers import executed, segments_inside
from tests.waiting import await_until

TRUTH = MachineTruth(c_a=(0.0, 0.0, 30.0), c_b=(0.0, 0.0, 34.0), block=None, part=Dome(15.0))
LIMITS = MachineLimits(z=(0.0, 120.0))
GEOM = PauseGeometry(z_max=120.0, safe_z=34.0 + 22.5 + 15.0 + 5.0, lift=5.0, retract=0.8,
                     park_xy=(60.0, 60.0))


def dome_job(rings=(20.0, 30.0, 40.0), step=4.0, h=0.3):
    """Beads on the dome, tool axis along the surface normal, as kinematics would write them."""
    lines = ["G90", "M83", "M104 S210", "G1 F1200", "G0 Z100 F3000"]
    first = True
    for a in rings:
        for phi in np.arange(0.0, 180.0 + 1e-9, step):
            n = np.array([math.sin(math.radians(a)) * math.cos(math.radians(phi)),
                          math.sin(math.radians(a)) * math.sin(math.radians(phi)),
                          math.cos(math.radians(a))])
            b = 90.0 - phi
            x, y, z = TRUTH.to_machine((15.0 + h) * n, a, b)
            if first:     # approach: turn while high, then over, then down
                lines += [f"G0 A{a:.3f} B{b:.3f}", f"G0 X{x:.3f} Y{y:.3f}", f"G0 Z{z:.3f}"]
                first = False
            lines.append(f"G1 X{x:.3f} Y{y:.3f} Z{z:.3f} A{a:.3f} B{b:.3f} E0.05 F1200")
    return lines + ["G0 Z100 F3000"]


def _job_indices(sim, job):
    """Log index of each job line, in order (the link's own lines are skipped)."""
    idx, k = [], 0
    for i, e in enumerate(sim.log):
        if e.n is not None and k < len(job) and e.cmd == job[k]:
            idx.append(i)
            k += 1
    return idx


def _check_pause(sim, job, at):
    """The pose before job line ``at`` equals the pose after line ``at - 1``; nothing in between
    goes through the part; the lift is straight up."""
    idx = _job_indices(sim, job)
    assert len(idx) == len(job), "every job line ran"
    before, after = idx[at - 1], idx[at]
    assert after - before > 5, "pause and resume moves ran between the two job lines"
    saved = sim.log[before].after
    restored = sim.log[after].before
    assert restored[:5] == saved[:5]                      # X Y Z A B bit for bit
    assert restored[5] == pytest.approx(saved[5], abs=1e-12)
    between = sim.log[before + 1:after]
    assert not segments_inside(TRUTH, between)
    moves = [e for e in between if e.before[:5] != e.after[:5]]
    first = moves[0]
    assert first.after[2] > first.before[2] and first.after[:2] == first.before[:2]
    assert first.after[3:5] == first.before[3:5]         # the lift turns no rotary axis
    assert max(e.after[2] for e in between) <= GEOM.z_max
    return between


def test_pause_from_gcode_then_resume_restores_the_pose_exactly_and_misses_the_part():
    job = dome_job()
    at = len(job) // 2
    job = job[:at] + ["M25"] + job[at:]

    async def main():
        sim = await start_simulator("rrf", truth=TRUTH, machine=LIMITS)
        link = PrinterLink(sim.port, pause_geometry=GEOM)
        await link.connect()
        stream = asyncio.create_task(link.stream(job))
        await await_until(lambda: link.status["state"] == "paused", "paused", 5)
        assert sim.log[-1].after[:2] == GEOM.park_xy           # parked
        await link.resume()
        result = await stream
        await link.close()
        await sim.close()
        return sim, result

    sim, result = asyncio.run(main())
    assert result.state == "done"
    plain = [c for c in job if c != "M25"]
    between = _check_pause(sim, plain, at)
    assert not segments_inside(TRUTH, sim.log)               # the whole job, too
    assert any(e.cmd.startswith("G0 X60") for e in between)


def test_live_pause_mid_job_at_speed():
    job = dome_job(step=2.0)

    async def main():
        sim = await start_simulator("marlin", truth=TRUTH, machine=LIMITS, sim_speed=40.0)
        link = PrinterLink(sim.port, pause_geometry=GEOM)
        await link.connect()
        progress = []
        stream = asyncio.create_task(link.stream(job, on_progress=lambda i, n: progress.append(i)))
        await await_until(lambda: progress and progress[-1] >= len(job) // 3, "a third printed",
                          60, interval=0.005)
        await link.pause()
        paused_at = link.status["job"]["last_acked_line"]
        await asyncio.sleep(0.1)   # paused for a while: the time is the point
        await link.resume()
        result = await stream
        await link.close()
        await sim.close()
        return sim, result, paused_at

    sim, result, paused_at = asyncio.run(main())
    assert result.state == "done"
    _check_pause(sim, job, paused_at + 1)


def test_pause_moves_respect_limits():
    saved = ModalState(position=dict(X=1.0, Y=2.0, Z=118.0, A=30.0, B=-45.0, E=3.0), feed=1200.0,
                       relative_e=True)
    low = PauseGeometry(z_max=120.0, safe_z=150.0, park_xy=(60.0, 60.0))
    lines = pause_moves(saved, low)
    assert "G0 Z120 F600" in lines                     # clamped to z_max ...
    assert not any(line.startswith("G0 X") for line in lines)   # ... below safe_z: no park
    high = PauseGeometry(z_max=200.0, safe_z=50.0, lift=5.0)
    saved.position["Z"] = 10.0
    assert "G0 Z50 F600" in pause_moves(saved, high)    # up to safe_z, not just +lift
    back = resume_moves(saved, high)
    order = [next(i for i, l in enumerate(back) if l.startswith(p)) for p in ("G0 A", "G0 X", "G0 Z10")]
    assert order == sorted(order)                       # rotary, then XY, then down
    assert back[-1] == "G1 F1200" and "M83" in back and not any(l.startswith("G92") for l in back)


def test_the_part_check_can_fail():
    """A move straight through the dome is caught (so the checks above mean something)."""
    from c5xd.sim.firmware import LogEntry
    top = tuple(TRUTH.to_machine((0, 0, 16.0), 0, 0)) + (0.0, 0.0, 0.0)
    below = top[:2] + (top[2] - 10.0,) + top[3:]
    assert segments_inside(TRUTH, [LogEntry(1, "G1", 0.0, top, below, 0)]) == [0]


def test_firmware_action_pause_and_resume_and_cancel_with_end_script():
    job = dome_job(step=1.0)
    end_script = ["M104 S0", "G0 Z110 F3000"]

    def acked(link):
        return (link.status["job"] or {}).get("last_acked_line") or 0

    first_bead = next(i for i, c in enumerate(job) if "E0.05" in c)
    async def main():
        sim = await start_simulator("marlin", truth=TRUTH, machine=LIMITS, sim_speed=40.0)
        link = PrinterLink(sim.port, pause_geometry=GEOM)
        await link.connect()
        stream = asyncio.create_task(link.stream(job))
        await await_until(lambda: acked(link) > first_bead, "beads printed", 30)
        sim.host_action("pause")
        await await_until(lambda: link.status["state"] == "paused", "paused", 5)
        sim.host_action("resume")
        await await_until(lambda: link.status["state"] == "printing", "printing again", 5)
        resumed = acked(link)
        await await_until(lambda: acked(link) > resumed + 5, "printing on after the resume", 30)
        await link.cancel(end_script)
        result = await stream
        await link.close()
        await sim.close()
        return sim, result

    sim, result = asyncio.run(main())
    assert result.state == "cancelled"
    ran = executed(sim)
    assert ran[-2:] == end_script                     # the end script ran last
    beads = [c for c in job if "E0.05" in c]
    ran_beads = [c for c in ran if "E0.05" in c]
    assert 0 < len(ran_beads) < len(beads) and ran_beads == beads[:len(ran_beads)]
    assert not segments_inside(TRUTH, sim.log)


def test_safe_height_from_the_machine_clears_the_part_at_every_tilt():
    geom = PauseGeometry.for_machine(z_max=120.0, c_a=TRUTH.c_a, c_b=TRUTH.c_b,
                                     platter_radius=22.5, part_height=15.0, margin=1.0)
    a, b = np.meshgrid(np.linspace(-95, 95, 39), np.linspace(0, 360, 37))
    rim = np.array([[22.5 * math.cos(t), 22.5 * math.sin(t), 0.0] for t in np.linspace(0, 6.3, 64)]
                   + [[0.0, 0.0, 15.0]])
    highest = max(TRUTH.to_machine(p, ai, bi)[2] for ai, bi in zip(a.ravel()[::7], b.ravel()[::7])
                  for p in rim)
    assert highest < geom.safe_z < highest + 10.0


def test_relative_moves_and_absolute_extrusion_carry_on_exactly_after_a_pause():
    """G91 moves and M82 extrusion after the pause land where they would have without it."""
    body = [f"G1 X0.5 Y-0.25 Z0.125 E0.{i + 1:02d} F1500" for i in range(40)]
    job = ["G90", "M82", "G92 E0", "G1 X10 Y10 Z50 A10 B20 F3000", "G91"] + body

    async def run(lines):
        sim = await start_simulator("rrf", truth=TRUTH, machine=LIMITS)
        link = PrinterLink(sim.port, pause_geometry=GEOM)
        await link.connect()
        stream = asyncio.create_task(link.stream(lines))
        if "M0" in lines:
            await await_until(lambda: link.status["state"] == "paused", "paused", 5)
            await link.resume()
        result = await stream
        await link.close()
        await sim.close()
        assert result.state == "done"
        return sim

    straight = asyncio.run(run(job))
    paused = asyncio.run(run(job[:25] + ["M0"] + job[25:]))
    assert paused.log[-1].after == straight.log[-1].after       # X Y Z A B and E, exactly
    assert paused.firmware.relative_axes and not paused.firmware.relative_e


@pytest.mark.parametrize("v", [1.2e-05, -3.5e-07, 0.1 + 0.2, 1e16, 123456789.123, 0.0, -0.0, 5.0])
def test_resume_numbers_read_back_exactly_and_carry_no_exponent(v):
    # an E position left by relative moves that nearly cancel is 1e-05 small; "G92 E1.2e-05"
    # would set E1.2, then E-05 (firmwares read no exponent)
    from kinematics.gcode_words import words
    text = num(v)
    assert "e" not in text.lower()
    assert words(f"G92 E{text}") == {"E": v}
