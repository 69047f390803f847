"""One more status client, timed from outside the load: polls ``GET /api/c5xd/printer`` every
``--interval`` seconds for ``--seconds`` and prints its latencies (ms) and its own niceness as
one JSON object.

    python benchmarks/status_probe.py URL [--seconds 6] [--interval 0.05]

``bench_daemon.py --stream-first`` starts it at the daemon's own CPU priority, beside its load
clients running 10 lower: a client starved of CPU counts its own wait for a core as latency,
so the load clients' figure says as much about the machine as about the daemon. The probe's
requests queue in the daemon behind the load clients' like any dashboard's; its own scheduling
does not weigh on the figure. A plain blocking keep-alive connection: nothing else runs here.
"""
from __future__ import annotations

import argparse
import http.client
import json
import os
import sys
import time
from urllib.parse import urlsplit


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("url")
    p.add_argument("--seconds", type=float, default=6.0)
    p.add_argument("--interval", type=float, default=0.05)
    args = p.parse_args()
    where = urlsplit(args.url)
    conn = http.client.HTTPConnection(where.hostname, where.port, timeout=10)
    latencies = []
    end = time.monotonic() + args.seconds
    while time.monotonic() < end:
        t0 = time.perf_counter()
        conn.request("GET", "/api/c5xd/printer")
        resp = conn.getresponse()
        resp.read()
        dt = time.perf_counter() - t0
        if resp.status != 200:
            sys.exit(f"status probe: GET /api/c5xd/printer answered {resp.status}")
        latencies.append(dt * 1000)
        time.sleep(max(0.0, args.interval - dt))
    print(json.dumps({"nice": os.nice(0), "ms": latencies}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
