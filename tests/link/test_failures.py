"""What a job comes to when the printer misbehaves, and how the link comes back."""
import asyncio
import os

import pytest

from c5xd.link import LinkError, PrinterLink
from c5xd.sim import start_simulator
from tests.link.helpers import executed, plain_job
from tests.waiting import await_until


def test_vanished_port_fails_the_job_at_the_last_acked_line_and_the_link_recovers():
    async def main():
        sim = await start_simulator("rrf", faults=dict(vanish_at=3001, vanish_for=0.6))
        events = []
        link = PrinterLink(sim.port, on_event=lambda name, data: events.append(name))
        await link.connect()
        job = plain_job(6000)
        result = await link.stream(job)
        assert result.state == "failed" and "vanished" in result.reason
        ran = executed(sim)
        assert ran == job[:len(ran)]                 # nothing out of order before the loss
        assert result.last_acked_line is not None and result.last_acked_line <= len(ran) - 1
        assert result.last_acked_line >= len(ran) - 1 - 4      # at most the window behind
        assert link.status["connected"] is False
        with pytest.raises(LinkError):
            await link.command("M105")
        await link.wait_connected(5.0)                # the port came back
        again = await link.stream(plain_job(200))
        assert again.state == "done"
        assert executed(sim)[-200:] == plain_job(200)
        assert "disconnected" in events and "reconnected" in events
        await link.close()
        await sim.close()
    asyncio.run(main())


def test_firmware_reset_stops_the_job_and_says_why():
    async def main():
        sim = await start_simulator("marlin", faults=dict(reset_at=1500))
        link = PrinterLink(sim.port)
        await link.connect()
        result = await link.stream(plain_job(3000))
        assert result.state == "failed" and "reset" in result.reason
        assert 1400 <= result.acked < 1500
        # line numbers were renegotiated: the next job runs whole
        again = await link.stream(plain_job(100))
        assert again.state == "done" and executed(sim)[-100:] == plain_job(100)
        await link.close()
        await sim.close()
    asyncio.run(main())


def test_reboots_at_any_moment_never_cost_or_repeat_a_line():
    """A boot banner can arrive while the link is mid-handshake or a tickle is in flight; the
    numbering restarts in wire order, so no later line is mistaken for an earlier one."""
    async def main():
        sim = await start_simulator("rrf")
        link = PrinterLink(sim.port)
        await link.connect()
        for k in range(5):
            sim.reset()
            if k % 2:
                await asyncio.sleep(0.05)   # every other job after a pause: the time is the point
            job = plain_job(300 + k)
            start = len(sim.log)
            result = await link.stream(job)
            if result.state == "failed":     # the banner came after the job had started
                assert "reset" in result.reason and result.acked == 0
                result = await link.stream(job)
            assert result.state == "done", result
            ran = [e.cmd for e in sim.log[start:] if e.n is not None and e.cmd != "M105"]
            # lines already in flight when the firmware rebooted may run (as on a real board:
            # at most the window), then the whole job, once, in order
            head = len(ran) - len(job)
            assert 0 <= head <= 4 and ran[:head] == job[:head] and ran[head:] == job
        await link.close()
        await sim.close()
    asyncio.run(main())


def test_a_fatal_firmware_error_stops_the_job_and_later_lines_never_run():
    async def main():
        sim = await start_simulator("marlin")
        link = PrinterLink(sim.port)
        await link.connect()
        job = plain_job(300) + ["M112"] + plain_job(300)
        result = await link.stream(job)
        assert result.state == "failed" and "halted" in result.reason
        assert link.status["state"] == "halted"
        assert len(executed(sim)) <= 300 + 6         # only what was already in the buffer
        await link.close()
        await sim.close()
    asyncio.run(main())


def test_silent_printer_times_out_but_long_commands_are_exempt():
    async def main():
        sim = await start_simulator("rrf", sim_speed=1.0)
        link = PrinterLink(sim.port, timeout=0.5)
        await link.connect()
        result = await link.stream(["G4 S1.5", "G28", "M400", "G1 X1 F6000"])
        assert result.state == "done", result        # 1.5 s + homing, far over the timeout
        sim.faults.hang_at = sim.firmware.executed + 20
        result = await link.stream(plain_job(100))
        assert result.state == "failed" and "no answer" in result.reason
        assert result.acked < 25
        await link.close()
        await sim.close()
    asyncio.run(main())


def test_emergency_stop_goes_out_of_band_ahead_of_queued_moves():
    async def main():
        sim = await start_simulator("marlin", sim_speed=1.0)
        link = PrinterLink(sim.port, in_flight=4)
        await link.connect()
        slow = [f"G1 X{10 * (i % 2)} F600 " for i in range(40)]   # a second per move
        job = asyncio.create_task(link.stream(["G4 S2"] + slow))
        await asyncio.sleep(0.5)   # into the 2 s dwell, moves queued behind: the time is the point
        await link.emergency_stop()
        result = await job
        assert result.state == "cancelled" and "M112" in result.reason
        # within a moment, not after the queue
        await await_until(lambda: sim.firmware.halted, "the board halted", 1.0)
        assert len([c for c in executed(sim) if c.startswith("G1")]) <= 4
        await link.close()
        await sim.close()
    asyncio.run(main())


def test_networked_board_over_tcp():
    """socket://host:port: a ser2net-style bridge in front of the simulator's pty."""
    async def main():
        import serial_asyncio
        sim = await start_simulator("rrf", faults=dict(checksum_errors=0.02, seed=5))
        pr, pw = await serial_asyncio.open_serial_connection(url=sim.port, baudrate=250000)

        async def pipe(reader, writer):
            while data := await reader.read(4096):
                writer.write(data)

        async def bridge(reader, writer):
            await asyncio.gather(pipe(reader, pw), pipe(pr, writer), return_exceptions=True)

        server = await asyncio.start_server(bridge, "127.0.0.1", 0)
        port = server.sockets[0].getsockname()[1]
        link = PrinterLink(f"socket://127.0.0.1:{port}", reconnect=False)
        await link.connect()
        result = await link.stream(plain_job(2000))
        assert result.state == "done" and executed(sim) == plain_job(2000)
        await link.close()
        server.close()
        pw.close()
        await sim.close()
    asyncio.run(main())


def test_bad_ports_are_one_line_errors():
    async def main():
        with pytest.raises(LinkError, match="/nonexistent/tty"):
            await PrinterLink("/nonexistent/ttyUSB9").connect()
        with pytest.raises(LinkError, match="socket://host:port"):
            await PrinterLink("socket://nohost").connect()
        # pyserial's emulated ports have no descriptor to wait on: said, not a traceback later
        with pytest.raises(LinkError, match="'loop://' is not a serial device"):
            await PrinterLink("loop://").connect()
        with pytest.raises(ValueError, match="in_flight"):
            PrinterLink("/dev/null", in_flight=0)
    asyncio.run(main())


def test_busy_for_ever_does_not_hold_off_the_no_progress_timeout():
    """``busy:`` is life, not progress: a firmware that keeps saying it without taking a line
    (here for 6 s, three times ``stall_timeout``) fails the job after ``stall_timeout``."""
    async def main():
        sim = await start_simulator("marlin", faults=dict(busy_storm_at=40, busy_storm_lines=2000,
                                                          busy_storm_seconds=6.0))
        link = PrinterLink(sim.port, timeout=0.5, stall_timeout=2.0)
        await link.connect()
        t0 = asyncio.get_running_loop().time()
        result = await asyncio.wait_for(link.stream(plain_job(500)), 20)
        took = asyncio.get_running_loop().time() - t0
        await link.close()
        await sim.close()
        return result, took
    result, took = asyncio.run(main())
    assert result.state == "failed" and "no line accepted for" in result.reason
    assert "busy" in result.reason and 2.0 <= took < 6.0
    assert result.acked < 500


def test_an_emergency_stop_while_heating_leaves_a_board_that_answers_after_its_reset():
    """M112 during M109: the wait ends with the heaters off; the reset board answers again
    (before, the simulated board waited for a heater that was off for ever)."""
    async def main():
        sim = await start_simulator("rrf", sim_speed=1.0)         # 8 C/s: M109 S200 takes 22 s
        link = PrinterLink(sim.port, timeout=1.0)
        await link.connect()
        stream = asyncio.create_task(link.stream(["M104 S200", "M109 S200", "G1 X1 F600"]))
        await await_until(lambda: sim.firmware.heaters["T0"][1], "T0's target set", 10)
        await asyncio.sleep(0.2)   # into M109's wait (22 s long): the time is the point
        await link.emergency_stop()
        result = await asyncio.wait_for(stream, 5)
        assert result.state == "cancelled" and "emergency stop" in result.reason
        # the board reads M112 from the pty a moment after the host wrote it (the race this
        # test lost about one run in three when it looked at once)
        await await_until(lambda: sim.firmware.temperatures()["T0"][1] == 0, "T0 off", 2.0)
        sim.reset()
        await link.close()
        again = PrinterLink(sim.port, timeout=1.0)
        await asyncio.wait_for(again.connect(), 10)
        assert any("T:" in line for line in await asyncio.wait_for(again.command("M105"), 5))
        await again.close()
        await sim.close()
    asyncio.run(main())


def test_a_port_whose_driver_has_no_low_latency_setting_opens_as_before():
    """The low-latency request (for FTDI adapters' 16 ms timer) is refused by a pty's driver,
    as by CDC-ACM's: the port opens and is used all the same."""
    import os
    import serial
    from c5xd.link.transport import _ask_low_latency
    master, slave = os.openpty()
    ser = serial.Serial(os.ttyname(slave), timeout=0)
    try:
        assert _ask_low_latency(ser) is False
        ser.write(b"M105\n")
        assert os.read(master, 64) == b"M105\n"
    finally:
        ser.close()
        os.close(master)
        os.close(slave)
