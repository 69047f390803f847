"""`c5x cancel`: cancel a job (its slicing, its print, or its place in the queue)."""
from __future__ import annotations

import time

from clients.commands.resume import WAIT_S
from clients.http import Client, add_connection_arguments
from clients.show import job_line

NAME = "cancel"
HELP = "cancel a job by id, or the current print when no id is given"


def add_arguments(p) -> None:
    p.add_argument("job", nargs="?", help="the job's id (default: the one printing)")
    add_connection_arguments(p)


def run(args) -> int:
    client = Client.from_args(args)
    job_id = args.job
    if job_id is None:
        current = client.get("/api/c5xd/printer").get("job")
        if not current:
            raise ValueError("nothing is printing: name the job to cancel")
        job_id = current["id"]
    job = client.post(f"/api/jobs/{job_id}/cancel")
    # a print's cancel is answered at once: its stop lines run after the moves already planned
    deadline = time.monotonic() + WAIT_S
    while job["state"] in ("printing", "paused") and time.monotonic() < deadline:
        time.sleep(0.2)
        job = client.get(f"/api/jobs/{job_id}")
    print(job_line(job))
    return 0
