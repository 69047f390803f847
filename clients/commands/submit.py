"""`c5x submit`: send a job to the daemon — a mesh with its boundary and settings, or G-code."""
from __future__ import annotations

import json
from pathlib import Path

from clients.commands.slice import add_slicing_options
from clients.http import Client, add_connection_arguments

NAME = "submit"
HELP = "submit a job to a running c5xd: MESH --boundary B.json [slicing options], or FILE.gcode"

GCODE_EXTS = (".gcode", ".gco", ".g", ".nc")


def add_arguments(p) -> None:
    p.add_argument("file", help="the part's mesh (STL, OBJ, PLY, 3MF), or a G-code file")
    p.add_argument("--boundary", help="boundary file (JSON: outer loop, then holes); for a mesh")
    p.add_argument("--settings", help="a JSON file of slicing options (flags below override it)")
    p.add_argument("--gcode", action="store_true", help="FILE is G-code whatever its extension")
    p.add_argument("--name", help="the job's name (default: the file's name)")
    add_slicing_options(p)
    p.add_argument("--registration", choices=("off", "probe"),
                   help="probe: before the first layer the printer probes the part, fits its "
                        "real pose and shape, and prints on that surface (default off)")
    p.add_argument("--print", action="store_true", dest="print_",
                   help="print it once it is ready (sliced) and the printer is free; otherwise "
                        "it waits at ready for `c5x start ID` (unless queue.autostart is on)")
    p.add_argument("--watch", action="store_true",
                   help="then follow the job like `c5x watch` (exit status: its outcome)")
    p.add_argument("--json", action="store_true", help="print the accepted job as JSON")
    add_connection_arguments(p)


def slicing_settings(args) -> dict:
    from clients.commands.slice import settings_from_args
    settings: dict = {}
    if args.settings:
        try:
            settings = json.loads(Path(args.settings).read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"--settings {args.settings}: not valid JSON ({exc.msg} at line "
                             f"{exc.lineno})") from None
        if not isinstance(settings, dict):
            raise ValueError(f"--settings {args.settings}: expected a JSON object of options")
    return {**settings, **settings_from_args(args)}


def run(args) -> int:
    client = Client.from_args(args)
    path = Path(args.file)
    fields = {"name": args.name} if args.name else {}
    if args.print_:
        fields["print"] = "true"
    if args.gcode or path.suffix.lower() in GCODE_EXTS:
        if args.boundary or args.settings:
            raise ValueError("a G-code job takes no --boundary or --settings")
        job = client.upload("/api/jobs", {"gcode": path}, fields)
    else:
        if not args.boundary:
            raise ValueError(f"{args.file}: a mesh needs --boundary B.json (or pass --gcode)")
        settings = slicing_settings(args)
        if getattr(args, "placement", None) in ("auto", "machine", "identity", "base"):
            settings["placement"] = args.placement
        elif getattr(args, "placement", None):
            raise ValueError("c5x submit: --placement takes auto, machine, identity or base (a matrix goes in "
                             "--settings)")
        if args.registration:
            settings["registration"] = args.registration
        fields["settings"] = json.dumps(settings)
        files = {"mesh": path, "boundary": Path(args.boundary)}
        if getattr(args, "base", None):   # the whole part: the base's G-code printed first
            files["base"] = Path(args.base)
        job = client.upload("/api/jobs", files, fields)
    if args.json:
        print(json.dumps(job))
    else:
        print(f"job {job['id']} ({job['name']}) accepted: {job['state']}")
    if args.watch:
        from clients.commands.watch import follow
        return follow(client, job["id"])
    return 0
