"""`c5x status`: the printer (connection, state, temperatures, X Y Z A B), its job, the queue."""
from __future__ import annotations

import json

from clients.http import Client, add_connection_arguments
from clients.show import bar, duration

NAME = "status"
HELP = "show the printer's state, temperatures and position, the current job and the queue"


def add_arguments(p) -> None:
    p.add_argument("--json", action="store_true", help="print {printer, queue} as JSON")
    add_connection_arguments(p)


def run(args) -> int:
    client = Client.from_args(args)
    printer, queue = client.get("/api/c5xd/printer"), client.get("/api/queue")
    if args.json:
        print(json.dumps({"printer": printer, "queue": queue}))
        return 0
    state = printer["state"] + (" (simulated)" if printer.get("simulated") else "")
    print(f"printer   {state}, {printer['connection']}"
          + (f": {printer['error']}" if printer.get("error") else ""))
    temps = printer.get("temperatures") or {}
    if temps:
        print("heaters   " + "  ".join(
            f"{name} {t.get('actual', 0):.1f}/{t.get('target', 0):.0f}°C"
            for name, t in sorted(temps.items())))
    pos = printer.get("position") or {}
    print("position  " + "  ".join(
        f"{axis} {pos[axis]:.3f}" if pos.get(axis) is not None else f"{axis} ?" for axis in "XYZAB"))
    job = printer.get("job")
    if job:
        print(f"job       {job['id']} {job['name']}  {bar(job['progress'])}  line "
              f"{job['line']}/{job['total_lines']}  {duration(job.get('time_left'))} left")
    print(f"queue     {queue['state']}" + (f" ({queue['reason']})" if queue.get("reason") else "")
          + f", {len(queue['jobs'])} waiting")
    return 0
