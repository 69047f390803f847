"""`c5x pause`: pause the print in progress (the head parks; `c5x resume` goes on)."""
from __future__ import annotations

from clients.commands.resume import printer_action

NAME = "pause"
HELP = "pause the current print"


def add_arguments(p) -> None:
    from clients.http import add_connection_arguments
    add_connection_arguments(p)


def run(args) -> int:
    return printer_action(args, "pause")
