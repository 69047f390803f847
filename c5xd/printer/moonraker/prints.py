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

Never lost to a daemon restart either: a print outlives c5xd, so a daemon that stops while
Klipper prints one of its jobs leaves the job as it is (``printing`` or ``paused``), and the
next one takes it back (:meth:`MoonrakerPrints.reclaim`, from the job store's recovery) without
starting anything: ``print_stats`` naming the job's file in our folder, in a print newer than
the one before its start (kept in the database as the start goes out), is followed on as any
print; one that ended meanwhile ends the job as Klipper (or Moonraker's job history) says it
did. While it is being taken back, nothing else starts.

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
# the database's record of the print whose start went to Klipper: what a restarted daemon
# needs to take it back (its file, Moonraker's history count and print_stats before the start)
RECORD = "moonraker.print"
# Moonraker's job history statuses for a print that ended, as c5xd's job states
HISTORY_STATES = {"completed": "done", "cancelled": "cancelled"}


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
        self.reclaiming = False    # a restarted daemon's: Klipper not yet asked where it is
        self.decided = asyncio.Event()     # set once a reclaimed print's fate is known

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
        final, reason, saver, left = "failed", None, None, False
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
            if run.armed:       # Klipper prints on: the next daemon takes it back
                left = True
            reason = (f"the daemon stopped before {run.remote} was started on Klipper; "
                      "nothing was printed")
            raise
        except Exception as exc:
            log.exception("printing %s through Moonraker", run.job["id"])
            reason = f"printing failed at line {run.acked} of {run.total}: {exc}"
        finally:
            run.streaming.set()
            if left:
                self._leave(run, saver)
            else:
                self._finish(run, saver, final, reason, self._klipper_report(run))

    def _leave(self, run: KlipperRun, saver: asyncio.Task | None) -> None:
        """The daemon stops under a print Klipper goes on with: the job stays printing (or
        paused) at its last line, and the record stays for the next daemon to take it back."""
        if saver:
            saver.cancel()
        self.storage.update_job(run.job["id"], last_line=run.acked)
        self.recorder.close()
        self.run = None
        log.info("job %s: the daemon stops while Klipper has %s (line %d of %d): the next "
                 "start takes it back", run.job["id"], run.remote, run.acked, run.total)

    def _finish(self, run, saver, final, reason, extra) -> None:
        record = self.storage.get_setting(RECORD)
        if record and record.get("job") == run.job["id"]:
            self.storage.set_setting(RECORD, None)
        super()._finish(run, saver, final, reason, extra)

    # -- a restarted daemon taking a print back -----------------------------------------------
    def reclaim(self, job: dict) -> bool:
        """A job a stopped daemon left printing or paused: taken back if its start went to
        Klipper (True: followed from here, nothing else starts meanwhile); False: it never
        reached Klipper, and the job store fails it as after any crash."""
        record = self.storage.get_setting(RECORD)
        if not record or record.get("job") != job["id"] or self.run is not None:
            return False
        run = self.run = KlipperRun(job)
        run.remote = str(record["remote"])
        run.before = tuple(record["before"]) if record.get("before") else None
        run.reclaiming = True
        found = self.recorder.read(job["id"])
        run.acked = max(int(job.get("last_line") or 0), found[0] if found else 0)
        run.started = float(job.get("started") or time.time())
        if job["state"] == "paused":
            run.paused_at = time.time()
        run.task = asyncio.get_running_loop().create_task(self._reclaim(run, record))
        return True

    async def _reclaim(self, run: KlipperRun, record: dict) -> None:
        from c5xd.jobs.files import FILES
        final, reason, saver, left = "failed", None, None, False
        run.ended = asyncio.get_running_loop().create_future()
        try:
            path = self.storage.job_dir(run.job["id"]) / FILES["gcode"]
            acked = run.acked
            saver = self._begin(run, await asyncio.to_thread(CommandIndex.scan, path))
            run.acked = min(acked, run.total)
            self.recorder.write(run.acked, run.file_line(run.acked - 1) if run.acked else 0)
            log.info("job %s: the daemon restarted while Klipper had %s; asking Klipper where "
                     "it is", run.job["id"], run.remote)
            # however long it takes: Klipper prints on without Moonraker and without us
            k = self.conn.klipper
            while not self.conn.ready and not (self.conn.client.connected and
                                               k.klippy in ("shutdown", "error")):
                await asyncio.sleep(0.2)
            if not self.conn.ready:
                final, reason = "failed", (
                    f"Klipper is {k.klippy} ({k.klippy_message or 'no reason given'}) after the "
                    f"daemon restarted: the print of {run.remote} stopped at line {run.acked} "
                    f"of {run.total} or earlier")
                return
            if not self._newer_print(run):
                final, reason = await self._ended_meanwhile(run, record)
                return
            log.info("job %s: Klipper is %s %s: followed again at line %d of %d", run.job["id"],
                     k.print_state, run.remote, run.acked, run.total)
            # armed only now: the watcher (_follow) must not judge the print before this did
            run.armed, run.seen, run.reclaiming = True, True, False
            run.decided.set()
            run.disconnects = self.conn.klippy_disconnects
            run.streaming.set()
            run.begin_timing()
            self._follow()
            final, reason = await run.ended
        except asyncio.CancelledError:
            left = True         # stopped again: the record stays, the next daemon looks again
            raise
        except Exception as exc:
            log.exception("taking back %s from Klipper", run.job["id"])
            reason = f"taking the print back from Klipper failed at line {run.acked}: {exc}"
        finally:
            run.reclaiming = False
            run.decided.set()
            run.streaming.set()
            if left:
                self._leave(run, saver)
            else:
                self._finish(run, saver, final, reason, self._klipper_report(run))

    async def _ended_meanwhile(self, run: KlipperRun, record: dict) -> tuple[str, str | None]:
        """Klipper shows no print of our file newer than the one before its start: it ended
        while no daemon followed it (Moonraker's job history says how), or it never began."""
        k = self.conn.klipper
        try:
            found = await self.conn.call("server.history.list", {"limit": 50, "order": "desc"})
        except MoonrakerError as exc:
            return "failed", (f"the daemon restarted and Klipper shows no print of {run.remote}"
                              f" ({k.print_state}, {k.filename or 'no file'}); Moonraker's job "
                              f"history cannot say how it ended ({exc})")
        ours = [j for j in found.get("jobs", []) if j.get("filename") == run.remote]
        before = record.get("history")
        if before is not None and len(ours) <= int(before):
            return "failed", (f"the daemon stopped as it started {run.remote}: Klipper shows no "
                              "print of it, and it is not sent again (a job never starts "
                              "twice): start the job again")
        status = str(ours[0].get("status") or "unknown") if ours else "unknown"
        final = HISTORY_STATES.get(status, "failed")
        if final == "done":
            run.acked = run.total
            return "done", None
        return final, (f"Klipper's print of {run.remote} ended while the daemon was stopped: "
                       f"{status} in Moonraker's job history (last line seen {run.acked} of "
                       f"{run.total})")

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
        # in the database before the start goes out: a daemon killed from here on leaves
        # what the next one needs to take the print back, or to know it never began
        self.storage.set_setting(RECORD, {"job": run.job["id"], "remote": run.remote,
                                          "history": history, "before": list(run.before)})
        run.armed = True
        try:
            await self.conn.call("printer.print.start", {"filename": run.remote}, timeout=60)
            return True, None
        except AnswerLost as exc:
            log.warning("the start of %s: %s; looking whether Klipper started it", run.remote, exc)
            return await self._confirm(run, history, str(exc))
        except MoonrakerError as exc:   # NotSent among them: nothing went out
            run.armed = False
            self.storage.set_setting(RECORD, None)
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

    async def _require_run(self, job_id: str | None = None) -> KlipperRun:
        run = self.run
        if isinstance(run, KlipperRun) and run.reclaiming and self.conn.ready:
            # Klipper has just said where it is (the status shows it): the decision is a
            # moment away
            try:
                await asyncio.wait_for(run.decided.wait(), 10)
            except asyncio.TimeoutError:
                pass
        if isinstance(run, KlipperRun) and run.reclaiming and (job_id is None or
                                                               run.job["id"] == job_id):
            # Klipper may be printing it: nothing is sent until it says where the print is
            raise conflict(f"job {run.job['id']} is being taken back after a daemon restart: "
                           f"c5xd waits for Klipper to say where {run.remote} is ("
                           f"{self.conn.error or 'Klipper ' + self.conn.klipper.klippy}); use "
                           "Mainsail meanwhile, or try again once the printer is connected",
                           "printer_error")
        return await super()._require_run(job_id)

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
        if isinstance(run, KlipperRun) and run.reclaiming:
            await self._require_run(job_id)     # says why not
        if run is not None and not run.streaming.is_set():
            run.cancel_requested = True   # _print sees it before the start
            if run.registering is not None:     # probing the part: no command after this one
                run.registering.ask_stop()
        run = await self._require_run(job_id)
        run.cancel_requested = True
        await self._cancel(run)    # this kind's stop lines; no job starts until they have gone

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
