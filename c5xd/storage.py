"""The daemon's state on disk: one SQLite database (WAL) plus a folder of files per job.

Every write is a small transaction, so calling these from the event loop is cheap; the job
files (meshes, G-code) are written by the request that uploaded them or by the slicing worker.
"""
from __future__ import annotations

import json
import shutil
import sqlite3
import time
from pathlib import Path
from typing import Any

SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY,
    name TEXT NOT NULL,
    kind TEXT NOT NULL,
    state TEXT NOT NULL,
    reason TEXT,
    settings TEXT NOT NULL DEFAULT '{}',
    report TEXT,
    calibration TEXT,
    sources TEXT,
    position INTEGER,
    total_lines INTEGER,
    last_line INTEGER,
    created REAL NOT NULL,
    updated REAL NOT NULL,
    started REAL,
    finished REAL,
    revision INTEGER NOT NULL DEFAULT 0
);
CREATE INDEX IF NOT EXISTS jobs_position ON jobs(position);
CREATE TABLE IF NOT EXISTS settings (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS history (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    job_id TEXT NOT NULL,
    time REAL NOT NULL,
    state TEXT NOT NULL,
    message TEXT
);
CREATE INDEX IF NOT EXISTS history_job ON history(job_id);
CREATE TABLE IF NOT EXISTS calibration (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    time REAL NOT NULL,
    method TEXT NOT NULL,
    routine TEXT,
    offsets TEXT NOT NULL,
    residuals TEXT,
    details TEXT
);
"""

_JSON_COLUMNS = ("settings", "report", "calibration", "sources")
JOB_COLUMNS = ("id", "name", "kind", "state", "reason", "settings", "report", "calibration",
               "sources",
               "position", "total_lines", "last_line", "created", "updated", "started",
               "finished", "revision")


class Storage:
    def __init__(self, state_dir: Path):
        self.root = Path(state_dir)
        self.root.mkdir(parents=True, exist_ok=True)
        self.jobs_dir = self.root / "jobs"
        self.jobs_dir.mkdir(exist_ok=True)
        self.db = sqlite3.connect(self.root / "c5xd.sqlite3", isolation_level=None,
                                  check_same_thread=False)
        self.db.row_factory = sqlite3.Row
        self.db.execute("PRAGMA journal_mode=WAL")
        # NORMAL under WAL survives a crashed process (only power loss can drop the last commit)
        # and commits never fsync; only checkpoints do, and those run in checkpoint(), off the
        # event loop, instead of inside whichever commit fills the log (an fsync behind a busy
        # disk takes hundreds of ms).
        self.db.execute("PRAGMA synchronous=NORMAL")
        self.db.execute("PRAGMA wal_autocheckpoint=0")
        self.db.executescript(SCHEMA)
        self.path = self.root / "c5xd.sqlite3"

    def close(self) -> None:
        self.db.close()

    def checkpoint(self) -> None:
        """Copy the write-ahead log into the database file (blocking: call it from a thread)."""
        with sqlite3.connect(self.path, isolation_level=None) as db:
            db.execute("PRAGMA wal_checkpoint(PASSIVE)")
        db.close()

    # -- jobs -----------------------------------------------------------------------------
    def job_dir(self, job_id: str) -> Path:
        return self.jobs_dir / job_id

    def insert_job(self, job: dict[str, Any]) -> None:
        row = _encode(job)
        cols = [c for c in JOB_COLUMNS if c in row]
        with self.db:
            self.db.execute("BEGIN IMMEDIATE")
            self.db.execute(f"INSERT INTO jobs ({', '.join(cols)}) VALUES "
                            f"({', '.join('?' for _ in cols)})", [row[c] for c in cols])
            self._history(job["id"], job["state"], job.get("reason"))

    def update_job(self, job_id: str, history: str | None = None, **fields: Any) -> None:
        """Update columns; a new ``state`` is also written to the history table. Not the
        position: the queue's order is written by the queue alone (the methods below)."""
        if "position" in fields:
            raise ValueError("a job's queue position is written by the queue (set_order, "
                             "append_to_queue, leave_queue)")
        fields["updated"] = time.time()
        row = _encode(fields)
        sets = ", ".join(f"{k} = ?" for k in row)
        with self.db:
            self.db.execute("BEGIN IMMEDIATE")
            self.db.execute(f"UPDATE jobs SET {sets} WHERE id = ?", [*row.values(), job_id])
            if "state" in fields or history:
                self._history(job_id, fields.get("state", "note"), history or fields.get("reason"))

    def get_job(self, job_id: str) -> dict[str, Any] | None:
        row = self.db.execute("SELECT * FROM jobs WHERE id = ?", (job_id,)).fetchone()
        return _decode(row) if row else None

    @staticmethod
    def _where(states: list[str] | None, queued: bool | None) -> tuple[str, list[Any]]:
        """queued: True, only jobs with a place in the queue; False, only those without."""
        terms, args = [], []
        if states:
            terms.append(f"state IN ({', '.join('?' for _ in states)})")
            args += states
        if queued is not None:
            terms.append("position IS NOT NULL" if queued else "position IS NULL")
        return (" WHERE " + " AND ".join(terms) if terms else ""), args

    def list_jobs(self, states: list[str] | None = None, limit: int = 1000, offset: int = 0,
                  queued: bool | None = None) -> list[dict]:
        return [_decode(r) for r in self._listed("*", states, limit, offset, queued)]

    def brief_jobs(self, states: list[str] | None = None, limit: int = 1000, offset: int = 0,
                   queued: bool | None = None) -> list[dict]:
        """As :meth:`list_jobs`, only id, name and state: no JSON columns decoded (the queue
        is described on every submission; a flood of them must stay cheap)."""
        return [dict(r) for r in self._listed("id, name, state", states, limit, offset, queued)]

    def _listed(self, columns: str, states, limit: int, offset: int, queued):
        where, args = self._where(states, queued)
        return self.db.execute(f"SELECT {columns} FROM jobs{where} ORDER BY position IS NULL, "
                               "position, created LIMIT ? OFFSET ?", [*args, limit, offset])

    def count_jobs(self, states: list[str] | None = None, queued: bool | None = None) -> int:
        where, args = self._where(states, queued)
        return self.db.execute(f"SELECT COUNT(*) FROM jobs{where}", args).fetchone()[0]

    def queued_ids(self) -> list[str]:
        return [r[0] for r in self.db.execute(
            "SELECT id FROM jobs WHERE position IS NOT NULL ORDER BY position")]

    # The queue's order: written by the queue component only (c5xd/jobs/queue.py).
    def set_order(self, ids: list[str]) -> None:
        with self.db:
            self.db.execute("BEGIN IMMEDIATE")
            self.db.executemany("UPDATE jobs SET position = ? WHERE id = ?",
                                ((pos, job_id) for pos, job_id in enumerate(ids)))

    def append_to_queue(self, job_id: str) -> None:
        with self.db:
            self.db.execute("BEGIN IMMEDIATE")
            self.db.execute("UPDATE jobs SET position = ? WHERE id = ?",
                            (self._next_position(), job_id))

    def leave_queue(self, job_id: str) -> None:
        with self.db:
            self.db.execute("UPDATE jobs SET position = NULL WHERE id = ? AND position IS NOT NULL",
                            (job_id,))

    def compact_order(self, waiting: list[str]) -> None:
        """Positions 0..n-1 for the jobs in these states that have one, in their order; none
        for the others (a daemon killed between a job's state and its leaving the queue)."""
        marks = ", ".join("?" for _ in waiting)
        with self.db:
            self.db.execute("BEGIN IMMEDIATE")
            self.db.execute(f"UPDATE jobs SET position = NULL WHERE state NOT IN ({marks})",
                            waiting)
            ids = [r[0] for r in self.db.execute(
                "SELECT id FROM jobs WHERE position IS NOT NULL ORDER BY position, created")]
            self.db.executemany("UPDATE jobs SET position = ? WHERE id = ?",
                                ((pos, job_id) for pos, job_id in enumerate(ids)))

    def delete_job(self, job_id: str) -> None:
        with self.db:
            self.db.execute("DELETE FROM jobs WHERE id = ?", (job_id,))
            self.db.execute("DELETE FROM history WHERE job_id = ?", (job_id,))
        shutil.rmtree(self.job_dir(job_id), ignore_errors=True)

    def _next_position(self) -> int:
        row = self.db.execute("SELECT MAX(position) FROM jobs").fetchone()
        return 0 if row[0] is None else row[0] + 1

    # -- history --------------------------------------------------------------------------
    def _history(self, job_id: str, state: str, message: str | None) -> None:
        self.db.execute("INSERT INTO history (job_id, time, state, message) VALUES (?, ?, ?, ?)",
                        (job_id, time.time(), state, message))

    def history(self, job_id: str | None = None, limit: int = 200) -> list[dict]:
        if job_id:
            rows = self.db.execute("SELECT * FROM history WHERE job_id = ? ORDER BY id DESC "
                                   "LIMIT ?", (job_id, limit))
        else:
            rows = self.db.execute("SELECT * FROM history ORDER BY id DESC LIMIT ?", (limit,))
        return [dict(r) for r in rows]

    # -- settings -------------------------------------------------------------------------
    def get_setting(self, key: str, default: Any = None) -> Any:
        row = self.db.execute("SELECT value FROM settings WHERE key = ?", (key,)).fetchone()
        return json.loads(row[0]) if row else default

    def set_setting(self, key: str, value: Any) -> None:
        with self.db:
            self.db.execute("INSERT INTO settings (key, value) VALUES (?, ?) ON CONFLICT(key) "
                            "DO UPDATE SET value = excluded.value", (key, json.dumps(value)))

    # -- calibration ----------------------------------------------------------------------
    def add_calibration(self, method: str, offsets: dict, residuals: Any = None,
                        routine: str | None = None, details: Any = None) -> dict:
        with self.db:
            cur = self.db.execute(
                "INSERT INTO calibration (time, method, routine, offsets, residuals, details) "
                "VALUES (?, ?, ?, ?, ?, ?)",
                (time.time(), method, routine, json.dumps(offsets), json.dumps(residuals),
                 json.dumps(details)))
        return self.get_calibration(cur.lastrowid)

    def get_calibration(self, cal_id: int) -> dict | None:
        row = self.db.execute("SELECT * FROM calibration WHERE id = ?", (cal_id,)).fetchone()
        return _decode_cal(row) if row else None

    def calibrations(self, limit: int = 100) -> list[dict]:
        rows = self.db.execute("SELECT * FROM calibration ORDER BY id DESC LIMIT ?", (limit,))
        return [_decode_cal(r) for r in rows]


def _encode(fields: dict[str, Any]) -> dict[str, Any]:
    return {k: (json.dumps(v) if k in _JSON_COLUMNS and v is not None else v)
            for k, v in fields.items()}


def _decode(row: sqlite3.Row) -> dict[str, Any]:
    job = dict(row)
    for key in _JSON_COLUMNS:
        if job.get(key) is not None:
            job[key] = json.loads(job[key])
    return job


def _decode_cal(row: sqlite3.Row) -> dict[str, Any]:
    cal = dict(row)
    for key in ("offsets", "residuals", "details"):
        cal[key] = json.loads(cal[key]) if cal[key] is not None else None
    return cal
