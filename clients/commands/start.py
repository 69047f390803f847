"""`c5x start`: print a job by id: now if the printer is free, else next in the queue (also a
stored upload, which the queue never starts by itself)."""
from __future__ import annotations

from clients.http import Client, add_connection_arguments
from clients.show import job_line

NAME = "start"
HELP = "print a job now if the printer is free, else next (also a stored upload)"


def add_arguments(p) -> None:
    p.add_argument("job", help="the job's id")
    add_connection_arguments(p)


def run(args) -> int:
    job = Client.from_args(args).post(f"/api/jobs/{args.job}/start")
    where = "printing" if job["state"] in ("printing", "paused") else (
        f"next in the queue (position {job['queue_position'] + 1})"
        if job.get("queue_position") is not None else job["state"])
    print(f"{job_line(job)} — {where}")
    return 0
