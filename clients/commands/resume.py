"""`c5x resume`: resume the paused print."""
from __future__ import annotations

import time

from clients.http import Client, add_connection_arguments
from clients.show import bar

NAME = "resume"
HELP = "resume the paused print"


def add_arguments(p) -> None:
    add_connection_arguments(p)


def run(args) -> int:
    return printer_action(args, "resume")


# a pause or cancel is answered at once ("pausing"); how long its moves in flight may take is
# the daemon's printer.motion_ahead plus the move under way (docs/streaming.md)
WAIT_S = 600.0


def printer_action(args, action: str) -> int:
    """POST /api/printer/ACTION and say where the print stands, once it got there."""
    client = Client.from_args(args)
    status = client.post(f"/api/printer/{action}")
    deadline = time.monotonic() + WAIT_S
    while status["state"] in ("pausing", "cancelling") and time.monotonic() < deadline:
        time.sleep(0.2)
        status = client.get("/api/c5xd/printer")
    job = status.get("job")
    where = f" job {job['id']} {bar(job['progress'])}" if job else ""
    print(f"printer {status['state']}{where}")
    return 0
