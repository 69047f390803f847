"""`c5x queue`: list the queue, start or pause it, move a job, remove one."""
from __future__ import annotations

import json

from clients.http import Client, add_connection_arguments
from clients.show import job_line

NAME = "queue"
HELP = "the job queue: list (default), start, pause, move JOB POSITION, remove JOB"


def add_arguments(p) -> None:
    p.add_argument("action", nargs="?", default="list",
                   choices=["list", "start", "pause", "move", "remove"])
    p.add_argument("job", nargs="?", help="for move and remove: the job's id")
    p.add_argument("position", nargs="?", type=int,
                   help="for move: the new place, 1 = next to print")
    p.add_argument("--json", action="store_true", help="print the queue as JSON")
    add_connection_arguments(p)


def run(args) -> int:
    client = Client.from_args(args)
    if args.action in ("move", "remove") and not args.job:
        raise ValueError(f"queue {args.action} needs a job id")
    if args.action == "start":
        queue = client.post("/api/queue/start")
    elif args.action == "pause":
        queue = client.post("/api/queue/pause")
    elif args.action == "move":
        queue = client.request("PUT", "/api/queue/order",
                               {"jobs": moved(client.get("/api/queue"), args.job, args.position)})
    elif args.action == "remove":
        client.request("DELETE", f"/api/jobs/{args.job}")
        queue = client.get("/api/queue")
    else:
        queue = client.get("/api/queue")
    if args.json:
        print(json.dumps(queue))
        return 0
    print(f"queue {queue['state']}" + (f" ({queue['reason']})" if queue.get("reason") else ""))
    if queue.get("current_job"):
        print(f"printing  {queue['current_job']}")
    jobs = {j["id"]: j for j in client.get("/api/jobs?state=queued,slicing,ready")["jobs"]}
    for n, entry in enumerate(queue["jobs"], 1):
        print(f"{n:>3}. {job_line(jobs.get(entry['id'], entry))}")
    if not queue["jobs"]:
        print("     (no job waiting)")
    for entry in queue.get("stored") or []:  # uploads sent without print: `c5x start ID` prints one
        print(f"stored {job_line(jobs.get(entry['id'], entry))}")
    return 0


def moved(queue: dict, job_id: str, position: int | None) -> list[str]:
    ids = [j["id"] for j in queue["jobs"]]
    if job_id not in ids:
        raise ValueError(f"job {job_id} is not waiting in the queue")
    if position is None or not 1 <= position <= len(ids):
        raise ValueError(f"queue move needs a position from 1 to {len(ids)}")
    ids.remove(job_id)
    ids.insert(position - 1, job_id)
    return ids
