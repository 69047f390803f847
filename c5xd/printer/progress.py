"""One progress model for a print, from the G-code's own time estimate.

A print's fraction and time left are not extrapolated from the rate of lines so far (which says
"4:14 left" five seconds before the end of a job whose last lines are its slow ones): each
command of the job's G-code has its planned time, the time its moves take at their feed rates
(distance over F, every axis of the move counted, as RepRapFirmware and Marlin plan a combined
move; G4 dwells), and where the file carries the slicer's own estimate (``M73 R``: minutes
remaining, as PrusaSlicer and Cura write it) that is followed, the planned times spreading it
between its marks. So

- ``progress`` = planned time of the commands acknowledged / planned time of the whole job,
- ``time_left`` = planned time of the rest, in the machine's time (the simulator runs
  ``simulator.speed`` times faster than real time, so its estimate is that much shorter),
- ``finish_at`` = now + time_left (epoch seconds), for a clock time,

and the printer's status, the ``print_progress`` event and the job (``progress.fraction``) give
the same figures: the dashboard's printer card, job panel and queue and ``c5x watch`` show one
model. Until the table is built (in a worker process at print start, then kept beside the job
as ``timetable.npy``), ``progress`` is by lines and ``time_left`` is null: unknown, not guessed.
"""
from __future__ import annotations

import asyncio
import itertools
import json
import logging
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from c5xd.printer.gcode_file import _command, _lines
from c5xd.printer.layers import LayerMarks, layer_at
from kinematics import gcode_words
from kinematics.gcode_moves import gcode_seconds

if TYPE_CHECKING:
    from c5xd.daemon import Daemon

log = logging.getLogger("c5xd.printer.progress")

TABLE = "timetable.npy"
LAYERS = "layers.npy"        # the file's layer marks (c5xd/printer/layers.py), beside it
ESTIMATE = "estimate.json"   # the file's planned seconds and filament, for its metadata


def command_seconds(path: str | Path, machine, limit: int | None = None
                    ) -> tuple[np.ndarray, list[tuple[int, float]]]:
    """Each command's planned seconds (indexed as ``GcodeFile`` numbers its commands; the first
    ``limit`` only, if given) and the file's ``M73 R`` marks as (command index, seconds
    remaining there): the one estimate of how long a command takes, for progress and for the
    streamer's motion clock (c5xd/link/motion.py).

    A command lasts what the machine's firmware makes of it (``machine``: the kinematics
    model; its flavour's motion planner, kinematics/motion.py): each move's speed profile with
    look-ahead and junction speeds, every axis held to its max speed and acceleration, G93
    inverse time, G4 dwells, and the queue emptied where the firmware waits."""
    per, marks, _, _ = _command_moves(path, machine, limit)
    return per, marks


def _command_moves(path: str | Path, machine, limit: int | None = None,
                   layers: LayerMarks | None = None):
    """:func:`command_seconds`, the moves it planned (kinematics/gcode_moves.py) and each
    move's planned seconds; ``layers`` fed every line on the way (the same read)."""
    marks: list[tuple[int, float]] = []      # (command index, seconds remaining there)

    def commands():
        with open(path, "rb") as fh:
            for _, raw in _lines(fh, 0):
                cmd = _command(raw)
                if layers is not None:
                    layers.feed(count[0], raw, cmd)
                if not cmd:
                    continue
                if cmd[:3] in ("M73", "m73"):
                    word, words = gcode_words.parse(cmd)
                    if word == "M73" and "R" in words:
                        marks.append((count[0], words["R"] * 60.0))
                count[0] += 1
                yield cmd

    count = [0]
    per, moves, move_t = gcode_seconds(itertools.islice(commands(), limit), machine)
    return np.asarray(per, dtype=np.float64), marks, moves, np.asarray(move_t, np.float64)


def command_speeds(moves, move_t: np.ndarray, dwell: np.ndarray) -> np.ndarray:
    """(2, commands): each command's planned speed, mm/s in planned time, as the toolhead
    (X/Y/Z) and the extruder (E) move under it, Klipper's ``live_velocity`` and
    ``live_extruder_velocity`` (motion_report) for the command under way. A move's is its
    length over its planned time (its speed profile's mean: acceleration and the junctions
    counted, as the firmware plans it); a command that moves nothing holds the last move's
    (an ``M106`` between two moves does not stop the head), but a dwell (``G4``) is 0."""
    n = len(dwell)
    xyz = np.sqrt(np.einsum("ij,ij->i", moves.delta[:, :3], moves.delta[:, :3]))
    length = np.bincount(moves.command, weights=xyz, minlength=n)[:n]
    feed = np.bincount(moves.command, weights=np.abs(moves.delta[:, -1]), minlength=n)[:n]
    secs = np.bincount(moves.command, weights=move_t, minlength=n)[:n]
    moved = np.zeros(n, bool)
    moved[moves.command[moves.command < n]] = True
    timed = secs > 0
    out = np.zeros((2, n))
    np.divide(length, secs, out=out[0], where=timed)
    np.divide(feed, secs, out=out[1], where=timed)
    # each command takes the values of the last command that moved or dwelt (forward fill)
    source = np.where(moved | (dwell > 0), np.arange(n), -1)
    np.maximum.accumulate(source, out=source)
    held = source >= 0
    out[:, held] = out[:, source[held]]
    out[:, ~held] = 0.0
    out[:, dwell > 0] = 0.0
    return out


def planned_seconds(path: str | Path, machine) -> tuple[np.ndarray, bool]:
    """The cumulative planned seconds at the end of each command of a G-code file, and whether
    ``M73 R`` marks shaped it."""
    shaped, marked, _ = planned_timetable(path, machine)
    return shaped, marked


def planned_timetable(path: str | Path, machine) -> tuple[np.ndarray, bool, np.ndarray]:
    """(cumulative seconds shaped by the slicer's ``M73 R`` marks where the file has them,
    whether it has, cumulative planned seconds as the moves' own times say)."""
    per, marks = command_seconds(path, machine)
    planned = np.cumsum(per)
    shaped, marked = _shaped(planned, marks)
    return shaped, marked, planned


def planned_figures(path: str | Path, machine
                    ) -> tuple[np.ndarray, bool, np.ndarray, float, np.ndarray, np.ndarray]:
    """:func:`planned_timetable`, the filament the file feeds (mm of E: the sum of every
    move's E change, retractions netted out), each command's speeds (:func:`command_speeds`)
    and the layer marks (c5xd/printer/layers.py), from the one pass over the file."""
    layers = LayerMarks()
    per, marks, moves, move_t = _command_moves(path, machine, layers=layers)
    planned = np.cumsum(per)
    shaped, marked = _shaped(planned, marks)
    filament = float(moves.delta[:, -1].sum()) if len(moves.delta) else 0.0   # E is last
    return (shaped, marked, planned, filament, command_speeds(moves, move_t, moves.dwell),
            layers.table())


def _shaped(planned: np.ndarray, marks: list[tuple[int, float]]) -> tuple[np.ndarray, bool]:
    if len(marks) < 2 or not len(planned):
        return planned, False
    # The slicer's marks: the time done at each is its first "remaining" minus this one; the
    # planned times spread it between marks (np.interp over the planned clock).
    idx = np.array([m[0] for m in marks])
    done = marks[0][1] - np.array([m[1] for m in marks])
    at = np.maximum.accumulate(planned[np.minimum(idx, len(planned) - 1)])
    at = at + np.arange(len(at)) * 1e-9            # strictly increasing for interp
    done = np.maximum.accumulate(done)
    shaped = np.interp(planned, at, done)
    # after the last mark the planned times go on
    tail = planned > at[-1]
    shaped[tail] = done[-1] + (planned[tail] - at[-1])
    return shaped, True


class ProgressModel:
    def __init__(self, server: "Daemon"):
        self.server = server
        self.tables: dict[str, tuple[np.ndarray, str]] = {}   # job id -> (cumulative s, source)
        self.planned: dict[str, np.ndarray] = {}   # job id -> cumulative s, the moves' own
        self.speeds: dict[str, np.ndarray] = {}    # job id -> (2, commands) planned mm/s
        self.layers: dict[str, np.ndarray] = {}    # job id -> its layer marks
        self.finished_layers: tuple[str, np.ndarray] | None = None   # the last print's
        self._pool: ProcessPoolExecutor | None = None
        self._building: dict[str, asyncio.Task] = {}
        self._estimating: dict[str, asyncio.Future] = {}
        server.bus.subscribe("job:state_changed", self._job_changed)

    @property
    def speed(self) -> float:
        """Machine seconds per planned second: the simulator runs N times faster."""
        cfg = self.server.config
        return 1.0 / cfg.simulator.speed if cfg.simulate else 1.0

    async def stop(self) -> None:
        for task in [*self._building.values(), *self._estimating.values()]:
            task.cancel()
        if self._pool is not None:
            from c5xd.jobs.workers import close_pool
            close_pool(self._pool)

    def _job_changed(self, id: str, old: str | None, new: str) -> None:
        if new == "printing" and id not in self.tables and id not in self._building:
            self._building[id] = asyncio.get_running_loop().create_task(self._build(id))
        elif new in ("done", "failed", "cancelled", "queued"):
            self.tables.pop(id, None)     # re-sliced or finished: built again when it prints
            self.planned.pop(id, None)
            self.speeds.pop(id, None)
            marks = self.layers.pop(id, None)
            if marks is not None and new != "queued":
                self.finished_layers = (id, marks)   # print_stats.info after the print

    async def _build(self, job_id: str) -> None:
        try:
            table, source, planned, speeds, layers = await self._table(job_id)
            self.tables[job_id] = (table, source)
            self.planned[job_id] = planned
            self.speeds[job_id] = speeds
            self.layers[job_id] = layers
        except Exception as exc:   # no estimate: progress by lines, time left unknown
            log.warning("no time estimate for job %s: %s", job_id, exc)
        finally:
            self._building.pop(job_id, None)

    async def _table(self, job_id: str
                     ) -> tuple[np.ndarray, str, np.ndarray, np.ndarray, np.ndarray]:
        """The job's table from its cache beside the G-code, else planned in a worker (which
        writes the cache and the file's summary, :data:`ESTIMATE`)."""
        from c5xd.jobs.files import FILES
        folder = self.server.storage.job_dir(job_id)
        gcode, cached, marks = folder / FILES["gcode"], folder / TABLE, folder / LAYERS
        if cached.exists() and marks.exists() and cached.stat().st_mtime >= gcode.stat().st_mtime:
            data = await asyncio.to_thread(np.load, cached)
            # not a table from before it kept the moves' own times and the speeds
            if data.ndim == 2 and len(data) == 4:
                return (data[0, :-1], ("m73" if data[0, -1] else "planned"), data[1, :-1],
                        data[2:, :-1], await asyncio.to_thread(np.load, marks))
        table, marked, planned, speeds, layers = await asyncio.shield(self._plan_once(job_id))
        return table, ("m73" if marked else "planned"), planned, speeds, layers

    def _plan_once(self, job_id: str) -> asyncio.Future:
        """The planner's run over the job's file: one at a time per job, whoever asks (the
        print's table, the file's metadata)."""
        building = self._estimating.get(job_id)
        if building is None:
            building = asyncio.ensure_future(self._plan(job_id))
            self._estimating[job_id] = building
            building.add_done_callback(lambda _: self._estimating.pop(job_id, None))
        return building

    async def _plan(self, job_id: str
                    ) -> tuple[np.ndarray, bool, np.ndarray, np.ndarray, np.ndarray]:
        from c5xd.jobs.files import FILES
        from c5xd.jobs.workers import batch_pool, in_pool
        folder = self.server.storage.job_dir(job_id)
        if self._pool is None:
            self._pool = batch_pool()
        machine = self.server.machine.shared()
        # the first print's submit starts the worker: off the loop, which it held for
        # 2.7-3.0 s (the forkserver still importing) at a print's start under load
        table, marked, planned, filament, speeds, layers = await in_pool(
            self._pool, planned_figures, str(folder / FILES["gcode"]), machine)
        await asyncio.to_thread(np.save, folder / LAYERS, layers)
        await asyncio.to_thread(np.save, folder / TABLE, np.vstack(
            [np.append(table, float(marked)), np.append(planned, 0.0),
             np.hstack([speeds, np.zeros((2, 1))])]))
        summary = {"seconds": float(table[-1]) if len(table) else 0.0,
                   "estimate": "m73" if marked else "planned",
                   "filament_mm": round(filament, 2), "commands": int(len(table))}
        await asyncio.to_thread((folder / ESTIMATE).write_text, json.dumps(summary))
        return table, marked, planned, speeds, layers

    def known_estimate(self, job_id: str) -> dict | None:
        """A job's G-code as the planner sees it before it prints (what Moonraker's file
        metadata shows), if it has been planned since the file last changed: ``seconds`` the
        whole job in the machine's time (the simulator's speed counted, as :meth:`figures`),
        ``filament_mm``, ``estimate`` (m73 or planned). A few hundred bytes read."""
        from c5xd.jobs.files import FILES
        folder = self.server.storage.job_dir(job_id)
        try:
            if (folder / ESTIMATE).stat().st_mtime < (folder / FILES["gcode"]).stat().st_mtime:
                return None
            found = json.loads((folder / ESTIMATE).read_text())
            return {"seconds": round(found["seconds"] * self.speed, 1),
                    "filament_mm": found["filament_mm"], "estimate": found["estimate"]}
        except (OSError, ValueError, KeyError):
            return None     # not planned yet (or the job went)

    async def file_estimate(self, job_id: str) -> dict | None:
        """:meth:`known_estimate`, planned first if need be (once per file, in a worker: the
        same run that gives the print's table); None when the file cannot be planned."""
        if (found := self.known_estimate(job_id)) is not None:
            return found
        try:
            await asyncio.shield(self._plan_once(job_id))
        except Exception as exc:   # gone meanwhile, or the planner's complaint: no estimate
            log.warning("no time estimate for job %s's file: %s", job_id, exc)
            return None
        return self.known_estimate(job_id)

    async def motion_seconds(self, job_id: str, total: int, timeout: float = 600.0
                             ) -> np.ndarray | None:
        """The print's cumulative planned seconds per command in the machine's time (the
        simulator's speed counted), for the streamer's motion clock, once built; None when
        there is no table for ``total`` commands."""
        building = self._building.get(job_id)
        if building is not None:
            try:
                await asyncio.wait_for(asyncio.shield(building), timeout)
            except asyncio.TimeoutError:
                return None
        planned = self.planned.get(job_id)
        if planned is None or len(planned) != total:
            return None
        return planned * self.speed

    def velocity(self, job_id: str, acked: int, total: int) -> tuple[float, float]:
        """(toolhead, extruder) mm/s of the command under way, in the machine's time (the
        simulator's speed counted, as :meth:`figures`' times): the planned speed of the last
        command the firmware acknowledged, which it has planned and is running (or queued
        behind the moves still running: as close as a host that sees only the acks gets).
        (0, 0) before the table is built or before the first ack."""
        speeds = self.speeds.get(job_id)
        if speeds is None or speeds.shape[1] != total or not 0 < acked <= total:
            return 0.0, 0.0
        v, ve = speeds[:, acked - 1] / self.speed
        return round(float(v), 3), round(float(ve), 3)

    def layer(self, job_id: str, acked: int) -> tuple[int | None, int | None]:
        """(current, total) layer once ``acked`` commands are acknowledged, from the file's
        marks (c5xd/printer/layers.py), for the print under way or the last one; (None, None)
        where the file has none, or before the table is built."""
        marks = self.layers.get(job_id)
        if marks is None and self.finished_layers and self.finished_layers[0] == job_id:
            marks = self.finished_layers[1]
        return (None, None) if marks is None else layer_at(marks, acked)

    def figures(self, job_id: str, acked: int, total: int) -> dict:
        """The print's progress, time left and finish time: the one model every client shows."""
        found = self.tables.get(job_id)
        if found is None or len(found[0]) != total or not total or found[0][-1] <= 0:
            return {"progress": round(acked / total, 4) if total else 0.0, "time_left": None,
                    "finish_at": None, "estimate": "lines"}
        table, source = found
        whole = float(table[-1])
        done = float(table[acked - 1]) if acked > 0 else 0.0
        left = (whole - done) * self.speed
        return {"progress": round(done / whole, 4), "time_left": round(left, 1),
                "finish_at": round(time.time() + left, 1), "estimate": source,
                "planned_s": round(whole * self.speed, 1)}
