"""`c5x watch`: follow a job live — slicing, then printing — and exit with its outcome."""
from __future__ import annotations

import sys
import time

from clients.http import Client, add_connection_arguments
from clients.show import FINAL, OUTCOME_STATUS, bar, duration

NAME = "watch"
HELP = ("follow a job's slicing and printing with a live progress bar; exit status 0 when it "
        "is done, 1 failed, 4 cancelled")

EVENTS = ["job_changed", "job_removed", "slicing_progress", "print_progress"]


def add_arguments(p) -> None:
    p.add_argument("job", nargs="?", help="the job's id (default: the one printing, else the "
                                          "queue's first)")
    add_connection_arguments(p)


def run(args) -> int:
    client = Client.from_args(args)
    return follow(client, args.job or default_job(client))


def default_job(client: Client) -> str:
    current = client.get("/api/c5xd/printer").get("job")
    if current:
        return current["id"]
    queue = client.get("/api/queue")["jobs"]
    if not queue:
        raise ValueError("nothing is printing and the queue is empty: name a job to watch")
    return queue[0]["id"]


class Bar:
    """One status line: redrawn in place on a terminal, a new line per change elsewhere."""

    def __init__(self, out=sys.stderr):
        self.out = out
        self.tty = out.isatty()
        self.last = None
        self.stage_started: dict[str, float] = {}

    def show(self, state: str, fraction: float | None, detail: str, left: float | None,
             ends: float | None = None) -> None:
        now = time.monotonic()
        self.stage_started.setdefault(state, now)
        if state == "slicing" and left is None and fraction:
            # The daemon reports slicing as a fraction only: extrapolate from the rate so far.
            spent = now - self.stage_started[state]
            left = spent * (1 - fraction) / fraction if spent > 0.5 else None
        text = f"{state:<9} {bar(fraction)}  {detail}".rstrip()
        if left is not None and state in ("slicing", "printing"):
            text += f"  {duration(left)} left"
        if ends is not None and state == "printing":   # the daemon's estimate, as a clock time
            text += f", ends {time.strftime('%H:%M', time.localtime(ends))}"
        key = (state, round((fraction or 0) * (100 if self.tty else 20)))
        if self.tty:
            self.out.write("\r\x1b[K" + text)
        elif key != self.last:
            self.out.write(text + "\n")
        self.last = key
        self.out.flush()

    def end(self, text: str) -> None:
        self.out.write(("\r\x1b[K" if self.tty else "") + text + "\n")
        self.out.flush()


def follow(client: Client, job_id: str) -> int:
    stream = client.events(EVENTS)  # subscribed before the first look, so no change is missed
    job = client.get(f"/api/jobs/{job_id}")
    view = Bar()
    state = job["state"]
    # time left and finish from the daemon's progress model (print_progress), as the dashboard
    left = (job.get("progress") or {}).get("time_left")
    ends = (job.get("progress") or {}).get("finish_at")

    def render(job: dict) -> None:
        p = job.get("progress") or {}
        if state == "slicing":
            view.show(state, p.get("slicing"), "", None)
        elif state in ("printing", "paused"):
            total = p.get("total_lines")
            view.show(state, p.get("fraction"), f"line {p.get('line') or 0}/{total or '?'}",
                      left, ends)
        elif state == "ready" and not job.get("started"):
            # review, then print: it waits until someone starts it
            view.show(state, 0.0, f"waiting to be started: c5x start {job_id}", None)
        else:
            view.show(state, p.get("fraction") if state != "queued" else 0.0, "", None)

    render(job)
    for event in ([] if state in FINAL else stream):
        data = event.get("data") or {}
        if data.get("id") != job_id:
            continue
        name = event["event"]
        if name == "job_removed":
            view.end(f"job {job_id} was removed")
            return OUTCOME_STATUS["cancelled"]
        if name == "job_changed":
            job, state = data, data["state"]
        elif name == "slicing_progress":
            job = {**job, "progress": {**job.get("progress", {}), "slicing": data["progress"]}}
        elif name == "print_progress":
            left, ends = data.get("time_left"), data.get("finish_at")
            job = {**job, "progress": {**job.get("progress", {}), "line": data["line"],
                                       "total_lines": data["total_lines"],
                                       "fraction": data["progress"]}}
        render(job)
        if state in FINAL:
            break
    stream.close()
    if state not in FINAL:
        raise ConnectionError(f"the daemon closed the event stream while job {job_id} was "
                              f"{state}")
    reason = f": {job['reason']}" if job.get("reason") else ""
    view.end(f"job {job_id} {state}{reason}")
    return OUTCOME_STATUS[state]
