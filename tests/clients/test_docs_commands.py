"""Every ``c5x`` and ``c5xd`` command line in the README and docs/ is one the commands accept.

The lines in the docs' code blocks are parsed with the real parsers (``clients.cli`` and
``c5xd.main``'s ``build_parser``), never run: a line with real arguments must parse as it stands;
a synopsis line (``[--flag VALUE]``, ``a|b``) must name an existing sub-command and only flags
that sub-command has, with every listed choice one the flag accepts. A renamed or dropped
option then fails here, naming the doc and its line, instead of rotting in the docs.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import re
import shlex
from pathlib import Path

import c5xd.main
import clients.cli

from .conftest import REPO

DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
PARSERS = {"c5x": clients.cli.build_parser, "c5xd": c5xd.main.build_parser}
SYNOPSIS = re.compile(r"\[|\]|\w\|\w")


def code_lines(text: str) -> list[tuple[int, str]]:
    """(line number, line) of fenced and indented code blocks, continuation lines joined."""
    lines, fence, indented, prev_blank = [], None, False, True
    for number, line in enumerate(text.splitlines(), 1):
        if fence is None and re.match(r"\s*(```|~~~)", line):
            fence = line.strip()[:3]
            continue
        if fence is not None:
            if line.strip().startswith(fence):
                fence = None
            else:
                lines.append((number, line))
            continue
        indented = line.startswith("    ") and (indented or prev_blank)
        if indented:
            lines.append((number, line))
        prev_blank = not line.strip()
    joined = []
    for number, line in lines:
        if joined and joined[-1][1].endswith("\\") and joined[-1][0] + joined[-1][2] == number:
            start, text_, count = joined.pop()
            joined.append((start, text_[:-1] + " " + line.strip(), count + 1))
        else:
            joined.append((number, line, 1))
    return [(number, line) for number, line, _ in joined]


def commands(line: str) -> list[tuple[str, list[str]]]:
    """The c5x/c5xd commands on a shell line: (program, its arguments), comments dropped."""
    found = []
    for piece in re.split(r";|&&|\|\||\s\|\s", line.split(" #", 1)[0]):
        try:
            words = shlex.split(piece)
        except ValueError:
            continue
        while words and (words[0] in ("$", "sudo", "exec") or re.fullmatch(r"[A-Z_][A-Z0-9_]*=\S*", words[0])):
            words.pop(0)
        if words and re.fullmatch(r"[A-Za-z]+=\S+", words[0]):   # ExecStart=/path/to/c5xd
            words[0] = words[0].split("=", 1)[1]
        if words and Path(words[0]).name in PARSERS:
            found.append((Path(words[0]).name, words[1:]))
    return found


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action.choices
    return {}


def check_synopsis(parser: argparse.ArgumentParser, args: list[str]) -> str | None:
    words = [w.strip("[]()") for w in args]
    words = [w for w in words if w and w != "..."]
    sub = _subparsers(parser)
    if sub:
        if not words or words[0] not in sub:
            return f"no sub-command {words[0] if words else '(none)'!r}; it has {sorted(sub)}"
        parser, words = sub[words[0]], words[1:]
    options = parser._option_string_actions
    for i, word in enumerate(words):
        for flag in (w.split("=", 1)[0] for w in word.split("|") if w.startswith("-")):
            if flag not in options:
                return f"{parser.prog} has no option {flag}"
        if not word.startswith("-") and i and words[i - 1] in options:
            choices = options[words[i - 1]].choices
            wrong = [c for c in word.split("|") if choices and c not in choices]
            if wrong:
                return f"{parser.prog} {words[i - 1]} takes {list(choices)}, not {wrong}"
    return None


def check(program: str, args: list[str]) -> str | None:
    """None if the parser accepts the line, else what it said is wrong."""
    parser = PARSERS[program]()
    for p in (parser, *_subparsers(parser).values()):
        p.allow_abbrev = False   # a doc spells an option in full: an abbreviation breaks when one is added
    if any(SYNOPSIS.search(a) for a in args):
        return check_synopsis(parser, args)
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            parser.parse_args(args)
    except SystemExit as exc:
        return err.getvalue().strip() or f"exit {exc.code}"
    return None


def inline_commands(text: str) -> list[tuple[int, str, str, list[str]]]:
    """(line number, span, program, arguments) of `c5x ...` spans in the prose; `c5x slice/gcode
    --tool` names two sub-commands."""
    prose = re.sub(r"^(```|~~~).*?^\1", lambda m: "\n" * m.group(0).count("\n"), text, flags=re.M | re.S)
    found = []
    for m in re.finditer(r"`(c5xd?)(\s[^`]+)`", prose):
        number, words = prose.count("\n", 0, m.start()) + 1, m.group(2).split()
        heads = words[0].split("/") if words and not words[0].startswith("-") else [None]
        for head in heads:
            found.append((number, " ".join(m.group(0).split()), m.group(1),
                          ([head] if head else []) + words[1 if head else 0:]))
    return found


def doc_commands() -> list[tuple[str, int, str, str, list[str]]]:
    return [(doc.relative_to(REPO).as_posix(), number, line.strip(), program, args)
            for doc in DOCS for number, line in code_lines(doc.read_text())
            for program, args in commands(line)]


def test_every_command_line_in_the_docs_parses():
    found = doc_commands()
    broken = [f"{doc}:{number}: {line}\n    {problem}" for doc, number, line, program, args in found
              if (problem := check(program, args))]
    assert not broken, "command lines the commands do not accept:\n" + "\n".join(broken)
    # the docs hold the whole command reference: far more lines than the README's top two
    assert len(found) >= 30, len(found)
    assert {program for *_, program, _ in found} == {"c5x", "c5xd"}
    subcommands = {args[0] for *_, program, args in found if program == "c5x" and args}
    assert subcommands >= set(_subparsers(clients.cli.build_parser())), \
        f"sub-commands no doc line shows: {set(_subparsers(clients.cli.build_parser())) - subcommands}"


def test_every_command_named_in_the_prose_has_the_options_it_names():
    found = [(doc.relative_to(REPO).as_posix(), *c) for doc in DOCS for c in inline_commands(doc.read_text())]
    broken = [f"{doc}:{number}: {span}\n    {problem}" for doc, number, span, program, args in found
              if (problem := check_synopsis(PARSERS[program](), args))]
    assert not broken, "commands in the prose that do not exist as written:\n" + "\n".join(broken)
    assert len(found) >= 30, len(found)


def test_a_doc_naming_what_does_not_exist_fails():
    text = "\n".join([
        "```sh",
        "c5x slice part.stl --boundary b.json --no-such-flag",         # a flag slice lacks
        "c5x frobnicate part.stl",                                      # no such sub-command
        "c5x slice MESH --boundary B.json [--pattern contour|spiral]",  # a choice it lacks
        "c5x queue [--wait]",                                           # a synopsis flag it lacks
        "sudo c5xd --simulate --sim-speed fast",                        # a value of the wrong type
        "c5x slice part.stl --boundary b.json --layer 3",              # an abbreviation
        "ExecStart=/opt/c5xd/bin/c5xd --no-such-option",
        "c5x status; c5x pause --now   # the second command is checked too",
        "```",
        "",
        "    c5x verify part.stl --machine e3d-toolchanger --gcode part.gcode \\",
        "        --toolpth t.json",
        "",
        "```sh",
        "c5x slice part.stl --boundary b.json --gcode out.gcode   # these are fine",
        "c5x machines | head -n 3",
        "c5xd [--config FILE] [--simulate] [--log-level DEBUG|INFO]",
        "```"])
    results = [(number, program, check(program, args))
               for number, line in code_lines(text) for program, args in commands(line)]
    problems = [(n, p) for n, _, p in results if p]
    assert [n for n, _ in problems] == [2, 3, 4, 5, 6, 7, 8, 9, 12], results
    said = [p for _, p in problems]
    for i, word in enumerate(["--no-such-flag", "frobnicate", "spiral", "--wait", "fast", "--layer",
                              "--no-such-option", "--now", "--toolpth"]):
        assert word in said[i], (word, said[i])
    assert len(results) == 13   # the two lines of the continued one are one command
    prose = ("Slice it with `c5x slice/gcode --tool T1` and `c5x slice --folds trim`, then\n"
             "`c5x verify --strict` or `c5x slice/print --gcode`; `c5x stream`.\n"
             "```sh\nc5x slice --nothing-checked-here-as-prose\n```\n")
    problems = [(n, check_synopsis(PARSERS[p](), a)) for n, _, p, a in inline_commands(prose)]
    assert [n for n, p in problems if p] == [2, 2] and [n for n, p in problems if not p] == [1, 1, 1, 2, 2]
