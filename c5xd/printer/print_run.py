"""The print-run part: one print at a time, from its G-code file to its outcome.

It streams a job through the connection part (:mod:`c5xd.printer.connection`), mirrors pause and resume
(the host's or the firmware's own), runs a cancel's stop lines, and records the last
acknowledged line both in the database (every second) and in a small mapped file rewritten on
every acknowledgement (on the link thread, as the acknowledgement comes), so a daemon killed
mid-print can say exactly where the print stopped. It writes the job's state only through the
job store and says ``print:finished`` on the bus when a print ends.
"""
from __future__ import annotations

import asyncio
import logging
import mmap
import os
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np

from c5xd.http.errors import conflict
from c5xd.link.motion import MotionClock
from c5xd.printer.gcode_file import GcodeFile

if TYPE_CHECKING:
    from c5xd.printer.connection import Connection
    from c5xd.daemon import Daemon

log = logging.getLogger("c5xd.printer")

LINE_FILE = "printing.line"
# commands whose planned times are read before a print's first line (~0.1 s; the whole job's
# come from a worker, 6 s of CPU a million lines, long before the stream gets this far)
HEAD_COMMANDS = 20_000
_LINE_RECORD = 64  # fixed-size record: "job_id line total" padded, rewritten in place


class LineRecorder:
    """The last acknowledged line of the current print, in a file that outlives the daemon.

    One fixed-size record, "job_id acked total file_line", rewritten in place on every
    acknowledgement. The file is mapped (shared): a record is a copy into the page cache, which
    a killed daemon leaves behind as a pwrite would (no fsync: it has to survive the daemon,
    not the machine), but without a system call, so the link thread never lets go of the GIL
    for it (while the daemon's loop runs, every let-go is a wait to get it back).
    """

    def __init__(self, path: Path):
        self.path = path
        self.fd: int | None = None
        self._map: mmap.mmap | None = None
        # written on the link thread, closed on the daemon's: never a write to a closed map
        self._lock = threading.Lock()

    def open(self, job_id: str, total: int) -> None:
        with self._lock:
            self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            os.ftruncate(self.fd, _LINE_RECORD)
            self._map = mmap.mmap(self.fd, _LINE_RECORD)
            self.job_id, self.total = job_id, total
        self.write(0, 0)

    def write(self, acked: int, file_line: int) -> None:
        with self._lock:
            if self._map is not None:
                # a 12-character id and three numbers: far inside the record's 63 characters
                record = f"{self.job_id} {acked} {self.total} {file_line}".ljust(_LINE_RECORD - 1)
                self._map[:] = (record + "\n").encode()

    def close(self) -> None:
        with self._lock:
            if self._map is not None:
                self._map.close()
                self._map = None
            if self.fd is not None:
                os.close(self.fd)
                self.fd = None

    def read(self, job_id: str) -> tuple[int, int] | None:
        """(acknowledged commands, their last one's line number in the G-code file)."""
        try:
            words = self.path.read_text().split()
        except OSError:
            return None
        if len(words) >= 4 and words[0] == job_id:
            return int(words[1]), int(words[3])
        return None


class PrintRun:
    """One print's record: its job, its commands, how far the firmware got, its timing."""

    def __init__(self, job: dict):
        self.job = job
        self.commands: Sequence[tuple[int, str]] = ()   # a GcodeFile once the print starts
        self.acked = 0
        self.reported = -1   # the last acknowledged line stored and published
        self.started = time.time()
        self.paused_at: float | None = None
        self.paused_total = 0.0
        self.cancel_requested = False
        # "pausing" / "cancelling" from the request until the printer gets there: the request
        # answers at once, the stop runs as a task of its own (PrintRunner._in_background)
        self.stopping: str | None = None
        self.actions: set[asyncio.Task] = set()
        self.last_action: dict | None = None     # how the last pause or cancel ended
        self.estop = False
        self.task: asyncio.Task | None = None
        # The longest wait between two lines sent while printing: a stalled event loop shows
        # here first (what the firmware sees as a stutter).
        self.streaming = asyncio.Event()  # set once the link has the job (pause/cancel wait)
        self.last_send: float | None = None
        self.last_ok: float | None = None
        self.max_gap = 0.0    # between two lines sent (includes the firmware's own waits)
        self.max_delay = 0.0  # from an "ok" to the next line sent: the host's own reaction
        self.max_gap_at: tuple[int, float] | None = None  # (acked lines, wall time) at the gap
        self.timing = False   # set once the link has the job (begin_timing)
        self.registering = None   # the part's probing under way (a RoutineRun), before streaming

    def begin_timing(self) -> None:
        """The link has the job: gaps count from here (on the link thread). Before, the file
        was being read and the firmware idle, answering status polls: no stutter to measure."""
        self.last_send = self.last_ok = None
        self.timing = True

    def note_send(self) -> None:
        if not self.timing:
            return
        now = time.monotonic()
        if self.last_send is not None and not self.paused_at and now - self.last_send > self.max_gap:
            self.max_gap = now - self.last_send
            self.max_gap_at = (self.acked, time.time())
        if self.last_ok is not None and not self.paused_at:
            self.max_delay = max(self.max_delay, now - self.last_ok)
        self.last_send = now
        self.last_ok = None

    def note_ok(self) -> None:
        if self.timing and self.last_ok is None:
            self.last_ok = time.monotonic()

    def stats(self) -> dict:
        return {"lines": self.total, "acked": self.acked, "seconds": round(self.elapsed(), 2),
                "max_line_gap_ms": round(self.max_gap * 1000, 2),
                "max_line_gap_at": self.max_gap_at,
                "max_send_delay_ms": round(self.max_delay * 1000, 2)}

    @property
    def total(self) -> int:
        return len(self.commands)

    def file_line(self, index: int) -> int:
        return self.commands.file_line(index) if hasattr(self.commands, "file_line") else index + 1

    def elapsed(self) -> float:
        paused = self.paused_total + ((time.time() - self.paused_at) if self.paused_at else 0)
        return time.time() - self.started - paused

    def time_left(self) -> float | None:
        if self.acked < 10:
            return None
        return round(self.elapsed() / self.acked * (self.total - self.acked), 1)


class PrintRunner:
    def __init__(self, server: "Daemon", connection: "Connection", *, publish_status):
        self.server = server
        self.storage = server.storage
        self.conn = connection
        self.run: PrintRun | None = None
        # a cancel whose stop lines still run: the print's stream ends at once, its lift and
        # end script after the moves already planned
        self.cancelling: PrintRun | None = None
        self.recorder = LineRecorder(self.storage.root / LINE_FILE)
        self._publish_status = publish_status
        connection.listen_wire(self._on_wire)

    @property
    def machine(self):
        return self.server.machine

    @property
    def current_job_id(self) -> str | None:
        return self.run.job["id"] if self.run else None

    def job_progress(self, job_id: str) -> tuple[int, int] | None:
        if self.run and self.run.job["id"] == job_id:
            return self.run.acked, self.run.total
        return None

    def _on_wire(self, direction: str, text: str) -> None:
        # on the link thread, as each line goes or comes: the gaps a firmware sees
        run = self.run
        if run is not None:
            if direction == "send":
                run.note_send()
            elif text.startswith("ok"):
                run.note_ok()

    async def stop(self) -> None:
        for task in list(self.run.actions) if self.run else ():
            task.cancel()
        if self.run and self.run.task:
            # A graceful stop mid-print: the job is failed honestly, as after a crash.
            self.run.task.cancel()
            await asyncio.gather(self.run.task, return_exceptions=True)

    def mirror_pause(self, paused: bool) -> None:
        """The firmware can pause a job itself (filament runout, an action command)."""
        run = self.run
        if run is None:
            return
        if paused and not run.paused_at:
            run.paused_at = time.time()
            self.server.jobs.set_state(run.job["id"], "paused", last_line=run.acked)
        elif not paused and run.paused_at:
            run.paused_total += time.time() - run.paused_at
            run.paused_at = None
            self.server.jobs.set_state(run.job["id"], "printing", last_line=run.acked)

    def recovered_line(self, job_id: str, default: int) -> tuple[int, int | None]:
        """After a crash: the job's last acknowledged command and its G-code file line."""
        found = self.recorder.read(job_id)
        if found is None or found[0] < default:
            return default, None
        return found

    def reclaim(self, job: dict) -> bool:
        """A serial print ends with the daemon (the line stream stops): nothing to take back."""
        return False

    # -- printing -------------------------------------------------------------------------
    def start_job(self, job: dict) -> None:
        jobs = self.server.jobs
        jobs.set_state(job["id"], "printing", started=time.time(), reason=None, last_line=0)
        self.run = PrintRun(job)
        self.run.task = asyncio.get_running_loop().create_task(self._print(self.run))

    async def _print(self, run: PrintRun) -> None:
        job_id = run.job["id"]
        final, reason = "failed", None
        saver = result = timer = None
        try:
            if (unregistered := await self._registered(run)) is not None:
                final, reason = unregistered
                return
            from c5xd.jobs.files import FILES
            path = self.storage.job_dir(job_id) / FILES["gcode"]
            # read from disk as it streams (c5xd/printer/gcode_file.py), never held whole in memory
            saver = self._begin(run, await asyncio.to_thread(GcodeFile.scan, path))
            if (early := self._stopped_early(run)) is not None:
                final, reason = early
                return
            # the link keeps the planned motion it sends ahead of the machine under
            # printer.motion_ahead seconds, so a pause never trails minutes of moves: the first
            # commands' planned times now, the whole job's from a worker while they go
            clock = None
            if not self.machine.flavour.bounds_queue_time:
                clock = await self._motion_clock(path)
            if clock is not None:
                timer = asyncio.get_running_loop().create_task(self._load_clock(run, clock))
            if (early := self._stopped_early(run)) is not None:
                final, reason = early
                return
            stream = self.conn.stream(run.commands, on_progress=self._progress_cb(run),
                                      on_start=run.begin_timing, clock=clock)
            # the link loop runs calls in the order they come: the stream takes the job before a
            # pause or cancel sent after this can look for it
            run.streaming.set()
            result = await stream
            final, reason = self._outcome(run, result)
        except asyncio.CancelledError:
            reason = (f"the daemon stopped while printing; last acknowledged line {run.acked} of "
                      f"{run.total}; not restarted")
            raise
        except Exception as exc:
            if run.cancel_requested:
                final, reason = "cancelled", "cancelled by request"
            elif run.estop:
                final, reason = "failed", "emergency stop"
            else:
                log.exception("printing %s", job_id)
                reason = f"printing failed at line {run.acked} of {run.total}: {exc}"
        finally:
            if timer:
                timer.cancel()
            extra = {"resends": result.resends, "link_seconds": result.seconds} \
                if result is not None else {}
            self._finish(run, saver, final, reason, extra)

    def _finish(self, run: PrintRun, saver: asyncio.Task | None, final: str,
                reason: str | None, extra: dict) -> None:
        """The print's outcome written (its state, reason, line and statistics), the queue told."""
        job_id = run.job["id"]
        if saver:
            saver.cancel()
            # the last figures once more: a print shorter than the saver's second, and the
            # end of every print, would otherwise never reach a follower (one at 82 % at done)
            self._report_progress(run)
        self.recorder.close()
        if isinstance(run.commands, GcodeFile):
            run.commands.close()
        self.run = None
        job = self.storage.get_job(job_id)
        if job:
            self.server.jobs.set_state(job_id, final, reason=reason, last_line=run.acked,
                                       total_lines=run.total,
                                       report={**(job["report"] or {}),
                                               "print": {**run.stats(), **extra}})
        self._publish_status()
        self.server.bus.emit("print:finished", id=job_id, state=final)

    async def _registered(self, run: PrintRun) -> tuple[str, str] | None:
        """A job with registration on is probed and sliced on the part as it is, before its
        G-code is read: what prints is the corrected G-code (c5xd/probing/registrations.py).
        None: it may print; else (state, reason)."""
        if (run.job.get("settings") or {}).get("registration") != "probe":
            return None
        failed = await self.server.registration.before_print(run)
        if failed is None:
            return None
        return ("cancelled" if run.cancel_requested else "failed",
                f"{failed}; nothing was printed")

    def _begin(self, run: PrintRun, commands) -> asyncio.Task:
        """The job's commands known: their count stored, the line record opened, progress
        saved every second from now (the task that does it)."""
        run.commands = commands
        self.storage.update_job(run.job["id"], total_lines=run.total)
        self.recorder.open(run.job["id"], run.total)
        return asyncio.get_running_loop().create_task(self._save_progress(run))

    @staticmethod
    def _stopped_early(run: PrintRun) -> tuple[str, str] | None:
        """(state, reason) when a stop came before the job reached the printer."""
        if run.estop:
            return "failed", "emergency stop before the print started"
        if run.cancel_requested:
            return "cancelled", "cancelled by request before it started"
        return None

    async def _motion_clock(self, path: Path) -> MotionClock | None:
        from c5xd.printer.progress import command_seconds
        clock = MotionClock(None, self.server.config.printer.motion_ahead,
                            self.machine.flavour.planner_moves)
        try:
            head, _ = await asyncio.to_thread(command_seconds, path, self.machine.shared(),
                                              HEAD_COMMANDS)
        except Exception as exc:     # no machine model, an unreadable move: the window alone
            log.warning("no motion times for %s (%s): a pause waits for the lines in flight",
                        path, exc)
            return None
        clock.load(np.cumsum(head) * self.server.progress.speed)
        return clock

    async def _load_clock(self, run: PrintRun, clock: MotionClock) -> None:
        seconds = await self.server.progress.motion_seconds(run.job["id"], run.total)
        if seconds is not None:
            clock.load(seconds)

    def _outcome(self, run: PrintRun, result) -> tuple[str, str | None]:
        """The job's final state from the link's StreamResult."""
        if result.last_acked_line is not None:
            run.acked = result.last_acked_line + 1
        where = f"line {run.acked} of {run.total}"
        if run.estop:
            return "failed", f"emergency stop at {where}"
        if result.state == "done":
            run.acked = run.total
            return "done", None
        if result.state == "cancelled" or run.cancel_requested:
            return "cancelled", f"cancelled by request at {where}"
        return "failed", f"printing failed at {where}: {result.reason}"

    def _progress_cb(self, run: PrintRun):
        def on_progress(index: int, total: int) -> None:
            # on disk first: a status naming a line the record does not hold yet would be
            # wrong after a kill in between
            self.recorder.write(index + 1, run.file_line(index))
            run.acked = index + 1  # the link reports the 0-based index of the last ack
        return on_progress

    async def _save_progress(self, run: PrintRun) -> None:
        warned = False
        while True:
            await asyncio.sleep(1.0)
            try:
                self._report_progress(run)
            except Exception as exc:   # a full disk: the line record (mapped) still holds it
                if not warned:
                    log.warning("job %s: progress not stored (%s); the print goes on",
                                run.job["id"], exc)
                    warned = True

    def _report_progress(self, run: PrintRun) -> None:
        """The last acknowledged line stored and published, if it moved since it last was."""
        acked = run.acked
        if acked == run.reported:
            return
        run.reported = acked
        self.storage.update_job(run.job["id"], last_line=acked)
        self.server.events.publish("print_progress", {
            "id": run.job["id"], "line": acked, "total_lines": run.total,
            **self.server.progress.figures(run.job["id"], acked, run.total)})

    async def _require_run(self, job_id: str | None = None) -> PrintRun:
        run = self.run
        if run is None:
            raise conflict("nothing is printing")
        if job_id is not None and run.job["id"] != job_id:
            raise conflict(f"job {job_id} is not the one printing")
        if not run.streaming.is_set() and not run.cancel_requested:
            if run.registering is not None:
                raise conflict(f"job {run.job['id']} is probing its part (registration): "
                               "cancel it, or wait until it prints")
            try:  # the job was just started: its G-code is still being read
                await asyncio.wait_for(run.streaming.wait(), 30)
            except asyncio.TimeoutError:
                raise conflict("the print is still starting; try again") from None
        return run

    async def _link_call(self, what: str, coro) -> None:
        from c5xd.link import LinkError
        try:
            await coro
        except LinkError as exc:
            raise conflict(f"cannot {what}: {exc}", "printer_error") from None

    def _in_background(self, run: PrintRun, action: str, coro) -> None:
        """A pause or cancel goes on after its request is answered: it ends in ``print_action``
        (``state``: where it got, or ``failed`` with the error) and a status."""
        task = asyncio.get_running_loop().create_task(coro)
        run.actions.add(task)

        def done(t: asyncio.Task) -> None:
            run.actions.discard(t)
            if run.stopping == {"pause": "pausing", "cancel": "cancelling"}[action]:
                run.stopping = None
            error = None if t.cancelled() else t.exception()
            if error is not None:
                log.warning("%s of job %s: %s", action, run.job["id"], error)
            run.last_action = {
                "action": action, "id": run.job["id"],
                "state": "failed" if error or t.cancelled() else
                ("paused" if action == "pause" else "cancelled"),
                "error": (str(getattr(error, "message", error)) if error else
                          "stopped" if t.cancelled() else None)}
            self.server.events.publish("print_action", run.last_action)
            self._publish_status()
        task.add_done_callback(done)

    async def pause_job(self) -> str:
        """Start a pause; "pausing" at once (the request is answered). The lines in flight
        and the planned motion ahead (printer.motion_ahead) run first, then the nozzle
        lifts; ``print_action`` and the job's ``paused`` say when it got there."""
        run = await self._require_run()
        if run.paused_at:
            raise conflict(f"job {run.job['id']} is already paused")
        if run.stopping == "cancelling":
            raise conflict(f"job {run.job['id']} is being cancelled")
        if run.stopping != "pausing":
            run.stopping = "pausing"
            self._in_background(run, "pause", self._pause(run))
            self._publish_status()
        return "pausing"

    async def _pause(self, run: PrintRun) -> None:
        await self._link_call("pause", self.conn.pause())
        self.mirror_pause(True)

    async def resume_job(self) -> None:
        run = await self._require_run()
        if not run.paused_at:
            raise conflict(f"job {run.job['id']} is not paused")
        await self._link_call("resume", self.conn.resume())
        self.mirror_pause(False)

    async def cancel_job(self, job_id: str | None = None) -> str:
        """Start a cancel; "cancelling" at once. The unsent lines are dropped and the heaters
        switched off now; the moves already planned run out, then the nozzle lifts and the
        job ends ``cancelled`` (``print_action``, ``job_changed``)."""
        run = self.run
        if run is not None and not run.streaming.is_set():
            run.cancel_requested = True  # _print sees it before streaming
            if run.registering is not None:     # probing the part: no command after this one
                run.registering.ask_stop()
        run = await self._require_run(job_id)
        if run.stopping != "cancelling":
            run.cancel_requested = True
            run.stopping = "cancelling"
            self._in_background(run, "cancel", self._cancel(run))
            self._publish_status()
        return "cancelling"

    async def _cancel(self, run: PrintRun) -> None:
        self.cancelling = run
        try:
            await self._stop_lines(run)
        finally:
            if self.cancelling is run:
                self.cancelling = None
            # the next job waited for the stop lines (can_start: none while cancelling)
            self.server.bus.emit("printer:ready")

    async def _stop_lines(self, run: PrintRun) -> None:
        if run.streaming.is_set():
            machine = self.machine
            z = machine.linear[2:3] or "Z"
            # heaters off at once, then lift from where the nozzle really is, then the end script
            await self._link_call("cancel", self.conn.cancel(
                lambda position: machine.lift_and_end(position.get(z), run.job["name"]),
                before=machine.heaters_off()))
        if run.task:
            await asyncio.gather(run.task, return_exceptions=True)

    async def emergency_stop(self) -> None:
        """M112 ahead of everything, whatever the print is doing; the print fails."""
        run = self.run  # the print may end (and self.run go None) while we wait below
        if run:
            run.estop = True
        self.conn.halt("emergency stop: reconnect (POST /api/printer/connect) once it is safe")
        await self._link_call("stop", self.conn.emergency_stop())
        if run and run.task:
            try:
                await asyncio.wait_for(asyncio.gather(run.task, return_exceptions=True), 5)
            except asyncio.TimeoutError:
                run.task.cancel()
        self.server.queue.hold("emergency stop")
