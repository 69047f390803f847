"""What the link reports: temperatures while heating, positions, line numbers."""
import asyncio
import time

from c5xd.link import PrinterLink
from c5xd.sim import start_simulator


def test_heating_waits_reports_temperatures_and_does_not_time_out():
    async def main():
        sim = await start_simulator("marlin", sim_speed=50.0)     # 8 C/s, 50x: 180 C in 0.45 s
        link = PrinterLink(sim.port, timeout=0.3)
        await link.connect()
        start = time.monotonic()
        result = await link.stream(["M104 S200", "M109 S200", "G1 X12.5 Y-3 Z20 A15 B30 F6000"])
        waited = time.monotonic() - start
        assert result.state == "done", result
        assert waited > 0.3                          # the firmware really took its time
        await link.command("M105")
        await link.command("M114")
        status = link.status
        assert abs(status["temperatures"]["T0"]["actual"] - 200) < 1.0
        assert status["temperatures"]["T0"]["target"] == 200
        assert status["position"] == {"X": 12.5, "Y": -3.0, "Z": 20.0, "A": 15.0, "B": 30.0, "E": 0.0}
        assert status["connected"] and status["state"] == "idle"
        assert status["lines"]["acked"] == status["lines"]["sent"] >= 3
        await link.close()
        await sim.close()
    asyncio.run(main())


def _targets(link):
    return {k: v["target"] for k, v in link.status["temperatures"].items()}


def test_the_simulator_heats_per_tool_and_reports_every_heater():
    """RRF's tool temperatures (M568 P S R A, G10 P S R, tool change to standby), M104 T, M116;
    every heater in every M105 answer, read by the link."""
    async def main():
        sim = await start_simulator("rrf", sim_speed=100.0, tools=(0, 1, 3))
        link = PrinterLink(sim.port, timeout=2.0)
        await link.connect()
        await link.command("M568 P1 S205")          # tool 1 not selected: its heater stays off
        await link.command("M105")
        assert _targets(link) == {"T0": 0.0, "T1": 0.0, "T3": 0.0, "B": 0.0}
        await link.command("M568 P1 A2")            # active: 205
        await link.command("G10 P0 S200 R150")      # tool 0 selected: active at once
        await link.command("M104 T3 S60")
        await link.command("M140 S55")
        await link.command("M105")
        assert _targets(link) == {"T0": 200.0, "T1": 205.0, "T3": 60.0, "B": 55.0}
        await link.command("T1")                    # tool 0 put down: its standby temperature
        await link.command("M105")
        assert _targets(link) == {"T0": 150.0, "T1": 205.0, "T3": 60.0, "B": 55.0}
        start = time.monotonic()
        await link.command("M116 P1")               # waits for tool 1 only: 185 C at 800 C/s
        assert time.monotonic() - start > 0.15
        await link.command("M105")
        assert abs(link.status["temperatures"]["T1"]["actual"] - 205) < 1.0
        reply = await link.command("M104 T2 S200")  # no heater on tool 2: the firmware says so
        assert any("no heater T2" in line for line in reply)
        assert "T2" not in _targets(link)               # ... and the link makes none up
        # a target set is known once its command is acknowledged, not at the next M105
        await link.command("M104 T3 S0")
        await link.command("M140 S0")
        assert _targets(link) == {"T0": 150.0, "T1": 205.0, "T3": 0.0, "B": 0.0}
        await link.command("M105")
        assert _targets(link) == {"T0": 150.0, "T1": 205.0, "T3": 0.0, "B": 0.0}   # as the board says
        await link.close()
        await sim.close()
    asyncio.run(main())
