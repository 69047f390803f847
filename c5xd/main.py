"""The ``c5xd`` command: parse flags, load the config, serve until SIGINT/SIGTERM."""
from __future__ import annotations

import argparse
import asyncio
import logging
import signal
import sys

from c5xd import DEFAULT_PORT
from .config import ConfigError, check_machine, load_config


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="c5xd", description="c5xd: the conformal 5-axis printer daemon")
    p.add_argument("--config", metavar="FILE", help="the YAML config file")
    p.add_argument("--simulate", action="store_true", default=None,
                   help="drive the built-in simulated printer (also when no printer port is set)")
    p.add_argument("--sim-speed", type=float, metavar="N",
                   help="the simulator runs N times faster than real time")
    p.add_argument("--sim-part", metavar="FILE",
                   help="the part really on the simulated platter (a mesh in the job's mesh "
                        "frame), which its probe touches; default: the job's own mesh")
    p.add_argument("--moonraker", metavar="URL",
                   help="drive a Klipper printer through Moonraker at URL (http://host:7125) "
                        "instead of a serial port (printer.moonraker.url)")
    p.add_argument("--host", help="listen on this address (default 127.0.0.1)")
    p.add_argument("--port", type=int, help=f"listen on this TCP port (default {DEFAULT_PORT}; 0 = any free)")
    p.add_argument("--state-dir", metavar="DIR", help="where the database and job files live")
    p.add_argument("--machine", metavar="NAME|FILE",
                   help="a bundled machine (c5x machines lists them) or a machine config YAML")
    p.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        config = load_config(args.config, {
            "server.host": args.host, "server.port": args.port, "state_dir": args.state_dir,
            "simulator.enabled": args.simulate, "simulator.speed": args.sim_speed,
            "simulator.part": args.sim_part,
            "machine": args.machine, "printer.moonraker.url": args.moonraker})
        check_machine(config)
    except ConfigError as exc:
        print(f"c5xd: {exc}", file=sys.stderr)
        return 2
    try:
        return asyncio.run(_serve(config))
    except KeyboardInterrupt:
        return 0
    except OSError as exc:
        print(f"c5xd: cannot start: {exc.strerror or exc}", file=sys.stderr)
        return 2


async def _serve(config) -> int:
    from .sdnotify import Notifier, server_status
    from c5xd.http.server import Server, run_server
    notifier = Notifier.from_env()  # before Server(): its workers must not inherit NOTIFY_SOCKET
    server = Server(config)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)

    def ready(url: str) -> None:
        print(f"c5xd: listening on {url} (state in {server.storage.root}"
              f"{', simulated printer' if config.simulate else ''}"
              f"{', Klipper through Moonraker at ' + config.moonraker.url if config.moonraker else ''})", flush=True)
        notifier.ready(f"listening on {url}")
        notifier.start(stop, lambda: server_status(server))

    await run_server(server, stop, ready)
    return 0


if __name__ == "__main__":
    sys.exit(main())
