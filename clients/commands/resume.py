"""`c5x resume`: resume the paused print."""
from __future__ import annotations

from clients.http import Client, add_connection_arguments
from clients.show import bar

NAME = "resume"
HELP = "resume the paused print"


def add_arguments(p) -> None:
    add_connection_arguments(p)


def run(args) -> int:
    return printer_action(args, "resume")


def printer_action(args, action: str) -> int:
    """POST /api/printer/ACTION and say where the print stands."""
    status = Client.from_args(args).post(f"/api/printer/{action}")
    job = status.get("job")
    where = f" job {job['id']} {bar(job['progress'])}" if job else ""
    print(f"printer {status['state']}{where}")
    return 0
