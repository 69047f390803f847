"""`c5x stream`: send a G-code file straight to a printer (no daemon), with the daemon's engine."""
from __future__ import annotations

import json
import math
import sys

NAME = "stream"
HELP = "stream a G-code file to a printer's serial port and print a JSON summary"


def add_arguments(p) -> None:
    p.add_argument("gcode", help="the G-code file")
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--port", help="serial device, or socket://host:port for a networked board")
    where.add_argument("--simulate", action="store_true", help="stream to the built-in simulator")
    p.add_argument("--baud", type=int, default=250000, help="baud rate (default 250000)")
    p.add_argument("--in-flight", type=int, default=4,
                   help="commands kept in the firmware's buffer (default 4; 1 = one at a time)")
    p.add_argument("--timeout", type=float, default=10.0, help="seconds of silence before failing")
    p.add_argument("--dialect", choices=["rrf", "marlin"], default="rrf", help="simulator dialect")
    p.add_argument("--sim-speed", type=float, default=math.inf,
                   help="simulator speed-up (default: moves take no time)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")


def run(args) -> int:
    import asyncio   # here, not at the top: `c5x` reads every command module to list them
    if args.baud <= 0:
        raise ValueError(f"--baud must be positive, got {args.baud}")
    if args.in_flight < 1:
        raise ValueError(f"--in-flight must be at least 1, got {args.in_flight}")
    with open(args.gcode, encoding="utf-8", errors="replace") as f:
        lines = f.read().splitlines()
    summary = asyncio.run(_stream(args, lines))
    print(json.dumps(summary))
    return 0 if summary["state"] == "done" else 1


async def _stream(args, lines: list[str]) -> dict:
    import asyncio
    from c5xd.link import LinkError, PrinterLink

    sim = None
    port = args.port
    if args.simulate:
        from c5xd.sim import start_simulator
        sim = await start_simulator(args.dialect, sim_speed=args.sim_speed)
        port = sim.port
    last = [0.0]

    def progress(index, total):
        if not args.quiet and sys.stderr.isatty():
            now = asyncio.get_running_loop().time()
            if now - last[0] > 0.5:
                last[0] = now
                print(f"\rline {index + 1} of {len(lines)}", end="", file=sys.stderr)

    link = PrinterLink(port, args.baud, in_flight=args.in_flight, timeout=args.timeout,
                       reconnect=False)
    try:
        try:
            await link.connect()
        except LinkError as exc:
            raise OSError(str(exc)) from None
        result = await link.stream(lines, on_progress=progress)
    finally:
        await link.close()
        if sim is not None:
            await sim.close()
    out = {"lines": result.lines, "resends": result.resends, "seconds": result.seconds,
           "state": result.state, "reason": result.reason, "acked": result.acked,
           "last_acked_line": result.last_acked_line, "tickles": result.tickles,
           "lines_per_second": round(result.lines / result.seconds, 1) if result.seconds else None,
           "bytes_sent": result.bytes_sent}
    return out
