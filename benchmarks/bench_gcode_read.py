"""Time of every G-code reader over one file: the pause/resume state, the streamer's scan,
progress's planned times, the upload check, verify's parse, a base part's extents and the
simulator's word scanner.

    python3 benchmarks/bench_gcode_read.py FILE.gcode [--compact] [--repeat 3]

Run it with PYTHONPATH at one checkout, then another, in the same shell, to compare (the
readers are found under their old flat paths or their new folders). ``--compact`` first writes
a copy of FILE without spaces between words (``G1X10Y20``), which every reader must read the
same. The placement reader is given a copy with the rotary words dropped (a planar file).
Prints one JSON object: CPU seconds per reader (the best of --repeat runs).
"""
from __future__ import annotations

import argparse
import importlib
import json
import re
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _module(*names):
    for name in names:
        try:
            return importlib.import_module(name)
        except ImportError:
            continue
    raise ImportError(names[0])


def _best(fn, repeat: int) -> float:
    """The least CPU seconds of ``repeat`` runs: this process's own time, so the figures of two
    checkouts compare on a machine busy with other work (wall time would count the others)."""
    best = float("inf")
    for _ in range(repeat):
        t = time.process_time()
        fn()
        best = min(best, time.process_time() - t)
    return round(best, 4)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("gcode")
    ap.add_argument("--compact", action="store_true")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    path = Path(args.gcode)
    tmp = Path(tempfile.mkdtemp(prefix="bench-gcode-"))
    if args.compact:
        compact = tmp / "compact.gcode"
        compact.write_text("\n".join(line if line.startswith(";") else line.replace(" ", "")
                                     for line in path.read_text().splitlines()) + "\n")
        path = compact
    text = path.read_text()
    planar = tmp / "planar.gcode"
    planar.write_text(re.sub(r" ?[AB]-?[0-9.]+", "", text))

    gcode = _module("c5xd.printer.gcode", "c5xd.gcode")
    gcode_file = _module("c5xd.printer.gcode_file", "c5xd.gcode_file")
    progress = _module("c5xd.printer.progress", "c5xd.progress")
    check = _module("c5xd.jobs.gcode_check", "c5xd.gcode_check")
    from c5xd.sim.firmware import parse_words
    from kinematics import load_machine
    from kinematics.gcode_parse import parse_gcode
    from kinematics.placement import planar_range_error

    machine = load_machine(REPO / "config" / "e3d-toolchanger.yaml")
    cmds = gcode.commands(text)[0]

    def modal():
        state = gcode.ModalState.for_axes("XYZAB")
        for c in gcode.commands(text)[0]:
            state.update(c)

    def sim():
        for c in cmds:
            parse_words(c)

    out = {"file": str(args.gcode), "compact": args.compact, "lines": text.count("\n"),
           "seconds": {
               "modal_state": _best(modal, args.repeat),
               "stream_scan": _best(lambda: gcode_file.GcodeFile.scan(path), args.repeat),
               "progress": _best(lambda: progress.planned_seconds(path, machine), args.repeat),
               "upload_check": _best(lambda: check.check_gcode(str(path), "b", 1 << 20), args.repeat),
               "verify_parse": _best(lambda: parse_gcode(text, tuple("XYZAB")), args.repeat),
               "placement": _best(lambda: planar_range_error(str(planar), machine), args.repeat),
               "sim_words": _best(sim, args.repeat)}}
    json.dump(out, sys.stdout)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
