"""`c5x status`: the printer (connection, state, every heater, its axes by their own letters), its
job, the queue."""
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
    # heaters named as the machine config names them (older daemons: the firmware's names)
    temps = printer.get("heaters") or printer.get("temperatures") or {}
    if temps:
        print("heaters   " + "  ".join(f"{name} {_temp(t.get('actual'))}/{_temp(t.get('target'), 0)}°C"
                                       for name, t in temps.items()))
    pos = printer.get("position") or {}
    rotary = printer.get("rotary") or {}
    letters = [a["letter"] for a in printer.get("axes") or []] or list(pos)
    print("position  " + "  ".join(_axis(a, pos.get(a), rotary.get(a)) for a in letters))
    job = printer.get("job")
    if job:
        print(f"job       {job['id']} {job['name']}  {bar(job['progress'])}  line "
              f"{job['line']}/{job['total_lines']}  {duration(job.get('time_left'))} left")
    print(f"queue     {queue['state']}" + (f" ({queue['reason']})" if queue.get("reason") else "")
          + f", {len(queue['jobs'])} waiting")
    return 0


def _temp(value, decimals: int = 1) -> str:
    return "?" if value is None else f"{value:.{decimals}f}"


def _axis(letter: str, value, turns: dict | None) -> str:
    if value is None:
        return f"{letter} ?"
    if turns is not None:       # a platter that turns for ever: its angle, and whole turns
        return f"{letter} {turns['angle']:.2f}° ({turns['turns']:+d} turns)"
    return f"{letter} {value:.3f}"
