"""One print on a Klipper printer behind Moonraker: the job's G-code uploaded into Moonraker's
``gcodes/c5xd/`` folder, started there once (``printer.print.start``), and followed through
Klipper's ``print_stats`` and ``virtual_sdcard`` until Klipper says how it ended.

c5xd's job state is Klipper's: ``printing`` and ``paused`` as ``print_stats`` says (a pause
from Mainsail or a ``PAUSE`` in the file shows here too), and the outcome is ``print_stats``'
``complete`` (done), ``cancelled`` or ``error`` (failed, with Klipper's message); a Klipper
shutdown or a klippy restart under the print fails it with what Klipper said. While Moonraker's
websocket is down the job stays as it was and the printer shows offline; once it is back the
subscription's first answer says where the print got to, ended meanwhile or not.

Never started twice: the start is sent once. If its answer is lost (the websocket closed, or
no answer in time), c5xd waits for Moonraker again and looks: ``print_stats`` naming our file
in a print newer than the one before the start (its durations reset), or a new entry for the
file in Moonraker's job history, means it started, and it is followed as any print; otherwise
the job fails saying the start's answer was lost and it was not sent again.

Progress is the job's commands Klipper has run (``virtual_sdcard.file_position`` by
:mod:`.file_index`), recorded as the serial print run records acknowledged lines, so the
progress model, the dashboard and the OctoPrint API show the same figures.
"""
from __future__ import annotations

import asyncio
import logging
import re
import time
from typing import TYPE_CHECKING

from c5xd.http.errors import conflict
from c5xd.printer.moonraker.client import AnswerLost, MoonrakerError
from c5xd.printer.moonraker.file_index import CommandIndex
from c5xd.printer.moonraker.objects import ACTIVE, FINAL
from c5xd.printer.print_run import PrintRun, PrintRunner

if TYPE_CHECKING:
    from c5xd.daemon import Daemon
    from c5xd.printer.moonraker.connection import MoonrakerConnection

log = logging.getLogger("c5xd.printer.moonraker")

FOLDER = "c5xd"               # ours, in Moonraker's gcodes root
CONFIRM_WAIT_S = 120.0        # how long a lost start's answer waits for Moonraker to look
STATE_WAIT_S = 15.0           # a pause's or resume's wait for print_stats to follow


def remote_name(job: dict) -> str:
    """The file's name in our folder: the job's name (as Mainsail lists it) and its id."""
    stem = re.sub(r"\.gcode$", "", str(job.get("name") or "job"), flags=re.I)
    stem = re.sub(r"[^A-Za-z0-9._-]+", "_", stem).strip("._-")[:60] or "job"
    return f"{stem}-{job['id']}.gcode"


class KlipperRun(PrintRun):
    def __init__(self, job: dict):
        super().__init__(job)
        self.remote = f"{FOLDER}/{remote_name(job)}"
        self.before: tuple | None = None   # print_stats before the start (print_snapshot)
        self.armed = False         # the start went out: print_stats of our file is ours
        self.seen = False          # Klipper has shown it printing (or paused)
        self.ended: asyncio.Future | None = None   # (state, reason) once Klipper says so
        self.disconnects = 0       # klippy's disconnects when the start went out

    def end(self, state: str, reason: str | None) -> None:
        if self.ended is not None and not self.ended.done():
            self.ended.set_result((state, reason))


class MoonrakerPrints(PrintRunner):
    conn: "MoonrakerConnection"

    def __init__(self, server: "Daemon", connection: "MoonrakerConnection", *, publish_status):
        super().__init__(server, connection, publish_status=publish_status)
        connection.watch(self._follow)

    def start_job(self, job: dict) -> None:
        self.server.jobs.set_state(job["id"], "printing", started=time.time(), reason=None,
                                   last_line=0)
        self.run = KlipperRun(job)
        self.run.task = asyncio.get_running_loop().create_task(self._print(self.run))

    async def _print(self, run: KlipperRun) -> None:
        from c5xd.jobs.files import FILES
        final, reason, saver = "failed", None, None
        run.ended = asyncio.get_running_loop().create_future()
        try:
            if (unregistered := await self._registered(run)) is not None:
                final, reason = unregistered
                return
            path = self.storage.job_dir(run.job["id"]) / FILES["gcode"]
            saver = self._begin(run, await asyncio.to_thread(CommandIndex.scan, path))
            if (early := self._stopped_early(run)) is not None:
                final, reason = early
                return
            folder, name = run.remote.split("/", 1)
            try:
                await self.conn.upload(path, folder, name)
            except MoonrakerError as exc:
                final, reason = "failed", f"not started: {exc}"
                return
            if (early := self._stopped_early(run)) is not None:
                final, reason = early
                return
            started, why = await self._start(run)
            if not started:
                final, reason = "failed", why
                return
            run.streaming.set()
            run.begin_timing()
            self._follow()           # it may have ended before the start's answer came
            final, reason = await run.ended
        except asyncio.CancelledError:
            reason = (f"the daemon stopped while Klipper printed {run.remote} (at line "
                      f"{run.acked} of {run.total}); c5xd no longer follows it: see Mainsail")
            raise
        except Exception as exc:
            log.exception("printing %s through Moonraker", run.job["id"])
            reason = f"printing failed at line {run.acked} of {run.total}: {exc}"
        finally:
            run.streaming.set()
            self._finish(run, saver, final, reason, self._klipper_report(run))

    def _klipper_report(self, run: KlipperRun) -> dict:
        """What the job's history keeps of Klipper's own account of the print."""
        out: dict = {"klipper_file": run.remote}
        k = self.conn.klipper
        if run.armed and (run.seen or self._newer_print(run)):
            for field in ("print_duration", "total_duration", "filament_used"):
                value = k.get("print_stats", field)
                if isinstance(value, (int, float)):
                    out[f"klipper_{field}"] = round(float(value), 3)
        return out

    async def _start(self, run: KlipperRun) -> tuple[bool, str | None]:
        """``printer.print.start``, sent once; (started, why not)."""
        history = await self._history_count(run.remote)
        run.before = self.conn.klipper.print_snapshot()
        run.disconnects = self.conn.klippy_disconnects
        run.armed = True
        try:
            await self.conn.call("printer.print.start", {"filename": run.remote}, timeout=60)
            return True, None
        except AnswerLost as exc:
            log.warning("the start of %s: %s; looking whether Klipper started it", run.remote, exc)
            return await self._confirm(run, history, str(exc))
        except MoonrakerError as exc:   # NotSent among them: nothing went out
            run.armed = False
            return False, f"Klipper did not start {run.remote}: {exc}"

    async def _confirm(self, run: KlipperRun, history: int | None,
                       lost: str) -> tuple[bool, str | None]:
        """After a lost start's answer: did Klipper start the file? Never sent again."""
        deadline = time.monotonic() + CONFIRM_WAIT_S
        while not self.conn.ready and time.monotonic() < deadline:
            await asyncio.sleep(0.2)
        if run.seen or self._newer_print(run):
            return True, None
        if self.conn.ready:
            now = await self._history_count(run.remote)
            if history is not None and now is not None and now > history:
                run.seen = True
                return True, None
            return False, (f"the start of {run.remote} went to Moonraker and its answer was "
                           f"lost ({lost}); Klipper shows no print of it, and it is not sent "
                           "again (a job never starts twice): start the job again")
        return False, (f"the start of {run.remote} went to Moonraker and its answer was lost "
                       f"({lost}); Moonraker was not back within {CONFIRM_WAIT_S:g} s to say "
                       "whether Klipper started it: look in Mainsail before printing it again")

    async def _history_count(self, remote: str) -> int | None:
        try:
            found = await self.conn.call("server.history.list", {"limit": 50, "order": "desc"})
        except MoonrakerError:
            return None
        return sum(1 for j in found.get("jobs", []) if j.get("filename") == remote)

    def _newer_print(self, run: KlipperRun) -> bool:
        k = self.conn.klipper
        return k.filename == run.remote and k.print_state != "standby" and \
            k.print_snapshot() != run.before

    # -- following Klipper ---------------------------------------------------------------------
    def _follow(self) -> None:
        """After every change of Klipper's objects: the run's progress, pause and outcome."""
        run = self.run
        if not isinstance(run, KlipperRun) or not run.armed or run.ended is None \
                or run.ended.done():
            return
        conn, k = self.conn, self.conn.klipper
        if not conn.client.connected:
            return      # shown as offline; the subscription's first answer tells the rest
        if k.klippy == "shutdown":
            if conn.shutdown_asked:
                return      # Klipper's words for it are on their way
            run.end("failed", f"Klipper shut down at line {run.acked} of {run.total}: "
                              f"{k.klippy_message or 'no reason given'}")
            return
        if conn.klippy_disconnects != run.disconnects and conn.ready and \
                not (k.filename == run.remote and k.print_state in ACTIVE):
            run.end("failed", f"klippy restarted at line {run.acked} of {run.total}: "
                              "the print stopped there")
            return
        if not conn.ready:
            return
        position = k.file_position(run.remote)
        if position is not None and run.total:
            done = run.commands.done_at(position)
            if done > run.acked:
                self.recorder.write(done, run.file_line(done - 1))
                run.acked = done
        if k.filename != run.remote:
            if run.seen and k.filename:
                run.end("failed", f"Klipper printed another file ({k.filename}) at line "
                                  f"{run.acked} of {run.total}")
            return
        state = k.print_state
        if state in ACTIVE:
            run.seen = True
            self.mirror_pause(state == "paused")
        elif state in FINAL and (run.seen or k.print_snapshot() != run.before):
            message = self.conn.klipper.get("print_stats", "message") or ""
            where = f"line {run.acked} of {run.total}"
            if state == "complete":
                run.acked = run.total
                run.end("done", None)
            elif state == "cancelled":
                run.end("cancelled", f"cancelled {'by request' if run.cancel_requested else 'on Klipper'} at {where}")
            else:
                run.end("failed", f"Klipper: {message or 'print error'} at {where}")
        elif state == "standby" and run.seen:
            run.end("cancelled", f"Klipper's print was reset (SDCARD_RESET_FILE) at line "
                                 f"{run.acked} of {run.total}")

    # -- pause, resume, cancel, emergency stop ---------------------------------------------------
    async def _call(self, what: str, method: str) -> None:
        try:
            await self.conn.call(method, timeout=60)
        except MoonrakerError as exc:
            raise conflict(f"cannot {what}: {exc}", "printer_error") from None

    async def _until(self, run: KlipperRun, check, what: str) -> None:
        deadline = time.monotonic() + STATE_WAIT_S
        while not check() and time.monotonic() < deadline and not run.ended.done():
            await asyncio.sleep(0.05)
        if not check() and not run.ended.done():
            raise conflict(f"Klipper was asked to {what} and does not show it yet "
                           f"(print_stats: {self.conn.klipper.print_state})", "printer_error")

    async def pause_job(self) -> None:
        run = await self._require_run()
        if run.paused_at:
            raise conflict(f"job {run.job['id']} is already paused")
        await self._pause(run)

    async def _pause(self, run: KlipperRun) -> None:
        await self._call("pause", "printer.print.pause")   # Klipper's PAUSE (and its macros)
        await self._until(run, lambda: run.paused_at is not None, "pause")

    async def resume_job(self) -> None:
        run = await self._require_run()
        if not run.paused_at:
            raise conflict(f"job {run.job['id']} is not paused")
        await self._call("resume", "printer.print.resume")
        await self._until(run, lambda: run.paused_at is None, "resume")

    async def cancel_job(self, job_id: str | None = None) -> None:
        run = self.run
        if run is not None and not run.streaming.is_set():
            run.cancel_requested = True   # _print sees it before the start
            if run.registering is not None:     # probing the part: no command after this one
                run.registering.ask_stop()
        run = await self._require_run(job_id)
        run.cancel_requested = True
        await self._stop_lines(run)

    async def _stop_lines(self, run: KlipperRun) -> None:
        """Klipper's CANCEL_PRINT, then as on every stop path: heaters off, the nozzle lifted
        from where it really is, the end script (which hands B and C back to Klipper); the
        queue told once the print has ended."""
        if run.armed and not run.streaming.is_set():
            # the start is on its way: a CANCEL_PRINT before it lands would cancel nothing
            await asyncio.wait_for(run.streaming.wait(), CONFIRM_WAIT_S + 90)
        if run.armed and not run.ended.done():
            await self._call("cancel", "printer.print.cancel")
            await self._after_cancel(run)
        if run.task:
            await asyncio.gather(run.task, return_exceptions=True)
        self.server.bus.emit("printer:ready")

    async def _after_cancel(self, run: KlipperRun) -> None:
        machine = self.machine
        z = None
        try:
            found = await self.conn.call("printer.objects.query",
                                         {"objects": {"gcode_move": ["gcode_position", "axis_map"]}})
            gm = found["status"]["gcode_move"]
            z = float(gm["gcode_position"][gm["axis_map"].get(machine.linear[2:3] or "Z", 2)])
        except (MoonrakerError, KeyError, IndexError, TypeError, ValueError) as exc:
            log.warning("the nozzle's height after a cancel: %s (lifting relative)", exc)
        from c5xd.link import LinkError
        try:
            await self.conn.script(machine.heaters_off() +
                                   machine.lift_and_end(z, run.job["name"]))
        except LinkError as exc:
            raise conflict(f"cancelled, but the stop lines did not reach Klipper: {exc}",
                           "printer_error") from None

    async def emergency_stop(self) -> None:
        """Klipper's emergency stop (M112: a shutdown); the print fails."""
        run = self.run
        if run:
            run.estop = True
        self.conn.halt("emergency stop: restart Klipper (POST /api/printer/connect: "
                       "FIRMWARE_RESTART) once it is safe")
        await self._call("stop", "printer.emergency_stop")
        if isinstance(run, KlipperRun):
            run.end("failed", f"emergency stop at line {run.acked} of {run.total}")
            if run.task:
                await asyncio.gather(run.task, return_exceptions=True)
        self.server.queue.hold("emergency stop")
