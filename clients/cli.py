"""The `c5x` command: discovers its sub-commands in ``clients.commands``.

Errors a user can fix (bad files, bad options, unreachable poses) are printed as one line on
stderr with a non-zero exit status; a traceback is shown only with ``C5X_DEBUG=1``.
"""
from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import sys

from clients import commands


class CliError(Exception):
    """A user-facing error: its message is printed as is."""


def _command_modules():
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda i: i.name):
        if not info.name.startswith("_"):
            yield importlib.import_module(f"{commands.__name__}.{info.name}")


class OneLineParser(argparse.ArgumentParser):
    """Usage mistakes are one line on stderr (exit 2), like every other error of c5x."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="c5x", description="c5x: conformal 5-axis layers")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True,
                                parser_class=OneLineParser)
    for module in _command_modules():
        p = sub.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        print("c5x: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader stopped early (c5x machines | head): no error, and nothing more to flush
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except Exception as exc:  # the one place that turns errors into one line
        if os.environ.get("C5X_DEBUG"):
            raise
        print(f"c5x {args.command}: {_describe(exc)}", file=sys.stderr)
        return 2 if isinstance(exc, (ValueError, OSError, CliError)) else 3


def _describe(exc: BaseException) -> str:
    if isinstance(exc, FileNotFoundError):
        return f"file not found: {exc.filename}"
    if isinstance(exc, (ValueError, OSError, CliError)):
        return " ".join(str(exc).split()) or type(exc).__name__
    return f"internal error ({type(exc).__name__}): {' '.join(str(exc).split())}"


if __name__ == "__main__":
    sys.exit(main())
