"""`c5x simulate`: run the built-in printer simulator on a pty until interrupted."""
from __future__ import annotations

import json
import math
import signal
import sys

NAME = "simulate"
HELP = "run the simulated 5-axis printer on a pseudo-terminal; prints the port to open"


def add_arguments(p) -> None:
    p.add_argument("--dialect", choices=["rrf", "marlin"], default="rrf")
    p.add_argument("--sim-speed", type=float, default=math.inf,
                   help="run moves and heating this many times faster (default: no motion time)")
    p.add_argument("--baud", type=int, help="throttle the wire to this baud rate (8N1)")
    p.add_argument("--faults", default="{}",
                   help='fault injection as JSON, e.g. \'{"checksum_errors": 0.02, "dropped_oks": 0.005}\'')
    p.add_argument("--port-dir", help="directory for the port symlink (default: a fresh temp dir)")
    p.add_argument("--latency-ms", type=float, default=0.0,
                   help="delay every line by this much each way (a USB or network round trip)")
    p.add_argument("--work-ms", type=float, default=0.0,
                   help="the firmware's own time per command, one command at a time")


def run(args) -> int:
    import asyncio   # here, not at the top: `c5x` reads every command module to list them
    try:
        faults = json.loads(args.faults)
    except json.JSONDecodeError as exc:
        raise ValueError(f"--faults is not JSON: {exc}") from None
    if not isinstance(faults, dict):
        raise ValueError("--faults must be a JSON object")
    if args.baud is not None and args.baud <= 0:
        raise ValueError(f"--baud must be positive, got {args.baud}")
    if args.latency_ms < 0 or args.work_ms < 0:
        raise ValueError("--latency-ms and --work-ms must not be negative")
    if args.latency_ms or args.work_ms:
        # sub-millisecond timers: epoll waits whole milliseconds, select() microseconds, and
        # the kernel's default 50 us timer slack would add to each wait
        import selectors
        _fine_timer_slack()
        loop = asyncio.SelectorEventLoop(selectors.SelectSelector())
        try:
            loop.run_until_complete(_serve(args, faults))
        finally:
            loop.close()
    else:
        asyncio.run(_serve(args, faults))
    return 0


def _fine_timer_slack() -> None:
    try:
        import ctypes
        ctypes.CDLL(None).prctl(29, 1, 0, 0, 0)     # PR_SET_TIMERSLACK: 1 ns
    except (OSError, AttributeError):
        pass


async def _serve(args, faults) -> None:
    import asyncio
    from c5xd.sim import start_simulator

    sim = await start_simulator(args.dialect, sim_speed=args.sim_speed, faults=faults,
                                baud=args.baud, port_dir=args.port_dir,
                                latency=args.latency_ms / 1000.0, work=args.work_ms / 1000.0)
    print(sim.port, flush=True)
    stop = asyncio.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):      # end cleanly: report, remove the port
        asyncio.get_running_loop().add_signal_handler(sig, stop.set)
    try:
        await stop.wait()
    finally:
        print(json.dumps({"executed": sim.firmware.executed, "lines_in": sim.lines_in,
                          "bytes_in": sim.bytes_in, "output_lateness": sim.output_lateness}),
              file=sys.stderr, flush=True)
        await sim.close()
