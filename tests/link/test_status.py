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
