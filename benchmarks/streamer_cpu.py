"""The streamer's own CPU per line, whatever the machine's load: the real ``Streamer`` (framing,
checksums, modal state, resend history, window bookkeeping, ``ok`` parsing) against an
in-process board that answers each line with its own Marlin ADVANCED_OK ``ok N<n> P15 B<free>``,
one chunk per ``ok`` a loop turn later, as a pty delivers them at print speed. Nothing waits on
time, so the figure is the thread's CPU (``time.thread_time``) over the lines: what a loaded
machine changes is when that CPU is given, not how much of it there is.

    python benchmarks/streamer_cpu.py [--lines 20000] [--repeat 5] [--recorder] [--repo CHECKOUT]
        [--instructions]

``--recorder`` gives the streamer an ``on_line`` callback as the daemon's does (each line sent
and received handed on), so its cost is counted too. ``--repo`` measures another checkout's
streamer (a before/after).

CPU time still moves with the machine (a core shared with another thread, caches, a VM's host):
``--instructions`` counts the machine instructions instead, under ``valgrind --tool=callgrind``
(about 2 ms a line there): the difference between a 2,500- and a 500-line job, over the 2,000
lines, so start-up and imports cancel out. That figure is the same on a loaded machine.
"""
from __future__ import annotations

import argparse
import asyncio
import re
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

if __name__ == "__main__" and "--repo" in sys.argv:
    sys.path.insert(0, sys.argv[sys.argv.index("--repo") + 1])
else:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from c5xd.link.streamer import Streamer  # noqa: E402
from c5xd.link.transport import Source  # noqa: E402


class _Board:
    """A writer whose every numbered line is answered ``ok N<n> P15 B<free>`` on the next turn."""

    def __init__(self, source: Source, window: int):
        self.source, self.window = source, window
        self.loop = asyncio.get_running_loop()
        self.pending = 0

    def write(self, data: bytes) -> None:
        for line in data.split(b"\n")[:-1]:
            n = line[1:line.index(b" ")] if line[:1] == b"N" else b"0"
            self.pending += 1
            reply = b"ok N%s P15 B%d\n" % (n, self.window - self.pending)
            self.loop.call_soon(self._answer, reply)

    def _answer(self, reply: bytes) -> None:
        self.pending -= 1
        self.source.data_received(reply)

    def close(self) -> None:
        pass


def job(n: int) -> list[tuple[int, str]]:
    return [(i, f"G1 X{100 + (i % 400) * 0.125:.3f} Y{100 + (i % 331) * 0.1:.3f} "
                f"A{(i % 60) * 0.5:.1f} B{(i * 3) % 360:.1f} F6000") for i in range(n)]


async def _one(commands, window: int, recorder: bool) -> tuple[float, int]:
    source = Source()
    seen = []
    streamer = Streamer(source, _Board(source, window), window=window,
                        on_line=(lambda d, t: seen.append(t)) if recorder else None)
    streamer.start()
    try:
        start = time.thread_time()
        result = await streamer.run_job(commands, lambda index, total: None)
        cpu = time.thread_time() - start
    finally:
        await streamer.close()
    if result.state != "done":
        raise SystemExit(f"the job ended {result.state}: {result.reason}")
    return cpu, result.lines


def measure(lines: int = 20000, repeat: int = 5, window: int = 4,
            recorder: bool = False) -> list[float]:
    """Microseconds of the streamer's CPU per line, one figure per run."""
    commands = job(lines)
    out = []
    for _ in range(repeat):
        cpu, n = asyncio.run(_one(commands, window, recorder))
        out.append(1e6 * cpu / n)
    return out


def instructions(repo: str | None = None, short: int = 500, long: int = 2500) -> float | None:
    """Machine instructions per streamed line (callgrind), or None without valgrind."""
    if shutil.which("valgrind") is None:
        return None
    counts = []
    for n in (short, long):
        out = subprocess.run(["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null",
                              sys.executable, __file__, "--lines", str(n), "--repeat", "1"]
                             + (["--repo", repo] if repo else []),
                             capture_output=True, text=True, timeout=900)
        found = re.search(r"Collected : (\d+)", out.stderr)
        if out.returncode != 0 or found is None:
            raise SystemExit(f"callgrind run failed: {out.stderr.strip()[-300:]}")
        counts.append(int(found.group(1)))
    return (counts[1] - counts[0]) / (long - short)


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--lines", type=int, default=20000)
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--in-flight", type=int, default=4)
    p.add_argument("--recorder", action="store_true")
    p.add_argument("--repo", help="the c5xd checkout whose streamer is measured")
    p.add_argument("--instructions", action="store_true",
                   help="count instructions per line under callgrind instead of CPU time")
    a = p.parse_args()
    if a.instructions:
        per_line = instructions(a.repo)
        print("valgrind is not installed" if per_line is None else
              f"streamer instructions per line: {per_line:,.0f} (callgrind, 2,500 - 500 lines)")
        sys.exit(0)
    runs = measure(a.lines, a.repeat, a.in_flight, a.recorder)
    print(f"streamer CPU per line: median {statistics.median(runs):.1f} µs "
          f"(runs {', '.join(f'{r:.1f}' for r in runs)}; {a.lines} lines, {a.in_flight} in flight"
          f"{', recorder on' if a.recorder else ''})")
