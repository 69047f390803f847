"""The link against a firmware simulator we did not write: OctoPrint's VirtualPrinter (Marlin-like),
on a real pty. Every job line runs once, in order, through a clean wire, line noise, dropped oks,
busy keepalives, ADVANCED_OK, the VirtualPrinter's own scripted errors, and a host restart (the
firmware keeps its line counter); its M105 and M114 answers, on the ok line, are read."""
from __future__ import annotations

import asyncio

import pytest

from c5xd.link import PrinterLink
from tests.link.virtual_printer import VirtualPrinterPort
from tests.waiting import await_until

pytestmark = pytest.mark.firmware

ADVANCED_OK = {"okFormatString": "ok N{lastN} P{buffer} B{buffer}"}
# The VirtualPrinter's scripted errors, but for "105:resend_with_timeout": it asks for line 105
# again and at once counts 105 as received (lastN = 105), so the line sent again is refused as
# out of order and 105 never runs, whatever a host does.
SCRIPTED_ERRORS = {"simulated_errors": ["100:resend", "110:missing_lineno", "115:checksum_mismatch"]}


def job(n: int, dwell_every: int = 0) -> list[str]:
    """n distinct short fast moves (a line lost or run twice shows), a dwell now and then."""
    lines = []
    for i in range(n):
        lines.append(f"G1 X{(i % 97) / 10:.1f} Y{(i * 7 % 89) / 10:.1f} F60000")
        if dwell_every and i % dwell_every == dwell_every - 1:
            lines.append("G4 P300")
    return lines


async def _print(vp: VirtualPrinterPort, lines: list[str], **link_options):
    link = PrinterLink(vp.port, baud=115200, **{"timeout": 3.0, **link_options})
    try:
        await link.connect()
        return await asyncio.wait_for(link.stream(lines), 120)
    finally:
        await link.close()


@pytest.mark.parametrize("case, settings, wire", [
    ("clean", {}, {}),
    ("line noise", {}, {"lose": 0.02, "noise": 0.02, "seed": 1}),
    ("dropped oks", {}, {"drop_oks": 0.02, "seed": 2}),
    ("busy", {"sendBusy": True, "busyInterval": 0.1}, {"busy": 0.05, "seed": 3}),
    ("advanced ok", {**ADVANCED_OK, **SCRIPTED_ERRORS}, {"lose": 0.01, "seed": 4}),
])
def test_every_line_runs_once_in_order_on_the_virtual_printer(case, settings, wire):
    vp = VirtualPrinterPort(settings, **wire)
    try:
        lines = job(800, dwell_every=200 if case == "busy" else 0)
        result = asyncio.run(_print(vp, lines))
        assert result.state == "done", (case, result)
        assert vp.executed == lines, case
        if wire.get("lose"):
            # every lost line was sent again (a resend round counts once however many lines it
            # covers, so resends alone can be fewer than the lines lost)
            assert vp.lost > 3 and result.resends >= 1 and vp.numbered >= len(lines) + vp.lost
        if wire.get("drop_oks"):
            assert vp.dropped > 5
    finally:
        vp.close()


@pytest.mark.parametrize("settings", [{}, ADVANCED_OK], ids=["plain ok", "advanced ok"])
def test_a_second_print_after_a_host_restart_resyncs_the_line_numbers(settings):
    """Marlin keeps its line counter across host connections: the restarted host's line 1 is
    answered "Resend: <old count + 1>", a line it never sent. A numbered M110 puts it right."""
    vp = VirtualPrinterPort(settings)
    try:
        first, second = job(300), job(250)[::-1]
        assert asyncio.run(_print(vp, first)).state == "done"
        assert vp.printer.lastN >= 300       # the firmware's counter, kept
        result = asyncio.run(_print(vp, second))
        assert result.state == "done", result
        assert vp.executed == first + second
    finally:
        vp.close()


def test_a_resend_for_a_line_never_sent_mid_job_fails_it_clearly():
    vp = VirtualPrinterPort({})
    lines = job(3000)

    async def main():
        link = PrinterLink(vp.port, timeout=3.0)
        await link.connect()
        stream = asyncio.create_task(link.stream(lines))
        await await_until(lambda: (link.status["job"]["last_acked_line"] or 0) >= 100,
                          "100 lines acknowledged", 60, interval=0.005)
        vp.printer.lastN += 5000          # the firmware's counter jumps (another host, a bug)
        result = await asyncio.wait_for(stream, 30)
        # the link is usable afterwards: the numbering was put right
        reply = await asyncio.wait_for(link.command("M105"), 10)
        await link.close()
        return result, reply

    try:
        result, reply = asyncio.run(main())
        assert result.state == "failed"
        assert "line numbering no longer matches" in result.reason and "asked for line" in result.reason
        assert 100 <= result.acked < len(lines)
        ran = vp.executed
        assert ran == lines[:len(ran)]       # what ran is a prefix, in order, none twice
        assert any("T:" in line for line in reply)
    finally:
        vp.close()


def test_temperatures_of_every_hotend_and_positions_on_the_ok_line():
    vp = VirtualPrinterPort({"numExtruders": 2})

    async def main():
        link = PrinterLink(vp.port, timeout=3.0)
        await link.connect()
        await link.command("M104 T1 S205")
        await link.command("G1 X12.5 Y-3 Z20 F6000")
        await link.command("M400")
        await link.command("M105")
        reply = await link.command("M114")
        status = link.status
        await link.close()
        return reply, status

    try:
        reply, status = asyncio.run(main())
        assert reply[-1].startswith("ok X:")           # the VirtualPrinter answers on the ok line
        assert {"T0", "T1", "B"} <= set(status["temperatures"])
        assert status["temperatures"]["T1"]["target"] == 205
        # "Count: A:0 B:0 C:0" are step counts, not axes
        assert status["position"] == {"X": 12.5, "Y": -3.0, "Z": 20.0, "E": 0.0}
    finally:
        vp.close()
