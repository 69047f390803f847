"""`c5x machines`: the bundled machine configs, one line each (what `--machine` and the daemon's
``machine:`` option take by name)."""
from __future__ import annotations

NAME = "machines"
HELP = "list the bundled machine configs (names for --machine and the daemon's machine: option)"


def add_arguments(p) -> None:
    p.add_argument("--paths", action="store_true", help="also print where each file is")


def run(args) -> int:
    from c5xd.machine import bundled as machines
    from kinematics import load_machine

    for entry in machines.bundled():
        m = load_machine(str(entry.path))
        axes = " ".join(m.kinematics.letters)
        line = (f"{entry.name:<26} {entry.title} ({m.config.kind}, {m.flavour.title}, axes {axes})"
                + (" [default]" if entry.name == machines.DEFAULT else ""))
        print(line + (f"\n{'':<26} {entry.path}" if args.paths else ""))
    return 0
