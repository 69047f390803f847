"""`c5x calibrate`: the current offsets and residuals; run a probe routine; store or pick offsets."""
from __future__ import annotations

import json
import time
from pathlib import Path

from clients.http import Client, add_connection_arguments

NAME = "calibrate"
HELP = ("show the current calibration offsets and residuals; --run ROUTINE probes, --set FILE "
        "stores measured offsets, --activate ID picks an earlier result")


def add_arguments(p) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--run", metavar="ROUTINE", help="run a probe routine (see --routines)")
    g.add_argument("--routines", action="store_true", help="list the probe routines")
    g.add_argument("--set", metavar="FILE", help="store offsets from a JSON file "
                                                  '({"offsets": {...}, "residuals": ...})')
    g.add_argument("--activate", type=int, metavar="ID", help="make an earlier result current")
    g.add_argument("--history", action="store_true", help="list every stored result")
    p.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                   help="a routine parameter (VALUE read as JSON where it parses), repeatable")
    p.add_argument("--json", action="store_true", help="print the answer as JSON")
    add_connection_arguments(p)


def run(args) -> int:
    client = Client.from_args(args)
    if args.routines:
        answer = client.get("/api/calibration/routines")
        if not args.json:
            for r in answer["routines"]:
                print(f"{r['name']:<18} {r['description']}")
            return 0
    elif args.run:
        answer = client.request("POST", "/api/calibration/run",
                                {"routine": args.run, "params": params(args.param)})
    elif args.set:
        body = json.loads(Path(args.set).read_text())
        if not isinstance(body, dict) or "offsets" not in body:
            body = {"offsets": body}
        answer = client.post("/api/calibration", body)
    elif args.activate is not None:
        answer = client.post(f"/api/calibration/{args.activate}/activate")
    else:
        answer = client.get("/api/calibration")
        if args.history and not args.json:
            for cal in answer["history"]:
                print(summary(cal))
            return 0
        answer = answer if args.json else answer["current"]
    if args.json:
        print(json.dumps(answer))
    elif answer is None:
        print("no calibration stored: jobs use the machine file's nominal offsets")
    else:
        print(summary(answer))
        print(json.dumps({"offsets": answer.get("offsets"), "residuals": answer.get("residuals")},
                         indent=2))
    return 0


def summary(cal: dict) -> str:
    when = time.strftime("%Y-%m-%d %H:%M", time.localtime(cal.get("time") or 0))
    return f"#{cal['id']} {when} {cal.get('method')}"


def params(pairs: list[str]) -> dict:
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise ValueError(f"--param {pair!r}: expected KEY=VALUE")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out
