"""The simulated printer first: a real printer's board is a computer of its own, so in a
benchmark the simulator must not wait behind the host being measured, the bench's own ``nice``
or others' work on a shared machine, or its lateness is counted against the host.

    subprocess.Popen([...simulate...], preexec_fn=lambda: prioritise(sched, nice))
    priority(pid)   # what it got, to print beside the figure

``sched="fifo"`` runs it under SCHED_FIFO, which wakes it on time whatever else runs (it sleeps
between lines: a few per cent of a core); that needs root (CAP_SYS_NICE). Without it, or with
``sched="nice"``, it gets niceness ``nice`` where allowed (0: normal priority, whatever the
bench's own), else it stays at the bench's priority.
"""
from __future__ import annotations

import os


def prioritise(sched: str = "fifo", nice: int = 0) -> None:
    if sched == "fifo":
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
            return
        except (OSError, AttributeError):
            pass
    try:
        os.setpriority(os.PRIO_PROCESS, 0, nice)
    except OSError:
        pass


def priority(pid: int) -> str:
    if os.sched_getscheduler(pid) == os.SCHED_FIFO:
        return "SCHED_FIFO"
    return f"nice {os.getpriority(os.PRIO_PROCESS, pid)}"


def add_arguments(p) -> None:
    p.add_argument("--sim-sched", choices=["fifo", "nice"], default="fifo",
                   help="the simulator under SCHED_FIFO (default, needs root) or at --sim-nice")
    p.add_argument("--sim-nice", type=int, default=0,
                   help="the simulator's niceness without SCHED_FIFO (absolute; default 0, "
                        "normal priority, whatever the bench's own)")
