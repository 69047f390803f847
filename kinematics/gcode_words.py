"""G-code text into commands and words: the one grammar every host-side reader of G-code uses
(the upload check, the streamer and the pause/resume state, progress and estimates, base-part
extents, verify). Standard library only; the grammar is in ``kinematics/README.md``.

The simulator (:mod:`c5xd.sim.firmware`) keeps a small scanner of its own on purpose: a test
double that shared this one could not catch its bugs. ``tests/gcode/spellings.py`` holds both
to the same spellings.

Speed matters: progress, estimates, extents and the upload check scan files of millions of
lines. So a line is cleaned by plain string methods, its words found by one precompiled regular
expression over the rest of the line (no character loop in Python), and a command word's
canonical spelling looked up in a cache.
"""
from __future__ import annotations

import re

# -- the grammar's pieces (regular-expression source, shared by the str and bytes patterns) ----
NUMBER = r"[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)"      # 5  -5  +5  5.  .5  5.25; no exponent
LINE_NUMBER = r"[Nn][0-9]+[ \t]*"
# Klipper's extended commands: a name of two or more, not a letter and a number (SET_PIN, PRINT_START)
EXTENDED = r"(?![A-Za-z][ \t]*[-+.0-9])[A-Za-z_][A-Za-z0-9_]+"

#: Commands whose argument is text, not words (Marlin's and RepRapFirmware's string commands):
#: ``M117 X marks the spot`` moves nothing, ``M23 x10.gcode`` has no X word.
STRING_COMMANDS = frozenset({"M16", "M23", "M28", "M30", "M32", "M33", "M117", "M118", "M928"})

#: One line is one line. A line ends at ``\n`` (``\r\n`` too); a lone ``\r`` inside it is a
#: line end to Marlin and RepRapFirmware, so what follows would reach the firmware as a line of
#: its own, unchecked, and a checksum computed over both would land on the wrong one.
LONE_CR = r"\r(?!\n|\Z)"
#: Control characters no G-code holds (a tab is a blank; NUL and the rest are not text).
CONTROL = r"[\x00-\x08\x0b\x0c\x0e-\x1f\x7f]"
_STRAY = re.compile(LONE_CR + "|" + CONTROL)

_PAREN = re.compile(r"\([^)]*\)?")                         # ( ... ), or ( to the end of the line
_LINE_NUMBER = re.compile(LINE_NUMBER)
_CLASSIC = re.compile(r"([A-Za-z])[ \t]*(" + NUMBER + ")")   # G1  g01  G38.2  T-1  M 104
_EXTENDED = re.compile(EXTENDED)
_WORD = re.compile(r"([A-Z])[ \t]*(" + NUMBER + ")")
_LETTER = re.compile(r"[A-Z]")
_FEED = re.compile(r"[Ff][ \t]*(" + NUMBER + ")")
_PARAM = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)=(\"[^\"]*\"|'[^']*'|\S*)")   # X=0 too
_heads: dict[str, str] = {}


def clean(raw: str) -> str:
    """A line's command text, its case kept: no comment (``;`` to the end of the line, ``( … )``),
    no line number (``N12``), no checksum (``*71``), no surrounding blanks; '' for nothing to
    send. A lone ``%`` (a tape's start or end) is nothing too."""
    # plain string methods, no regular expression: the streamer cleans every line it sends
    if "(" in raw:
        raw = _PAREN.sub("", raw.split(";", 1)[0])
    if ";" in raw:
        raw = raw.split(";", 1)[0]
    if "*" in raw:
        raw = raw.split("*", 1)[0]
    text = raw.strip()
    if text[:1] in "Nn" and text[1:2].isdigit():
        text = text[_LINE_NUMBER.match(text).end():]
    return "" if text == "%" else text


def command(text: str) -> str:
    """The command word of a cleaned line, canonical: upper case, no leading zeros, no ``+``
    (``g01`` -> ``G1``, ``G38.2``, ``T-1``, ``SET_PIN``); '' for none."""
    m = _CLASSIC.match(text)
    if m is not None:
        raw = m.group(0)
        head = _heads.get(raw)
        return head if head is not None else _canonical(raw, m.group(1), m.group(2))
    m = _EXTENDED.match(text)
    return m.group(0).upper() if m is not None else ""


def _canonical(raw: str, letter: str, number: str) -> str:
    sign = "-" if number[0] == "-" else ""
    whole, _, frac = number.lstrip("+-").partition(".")
    frac = frac.rstrip("0")
    head = f"{letter.upper()}{sign}{int(whole or 0)}" + (f".{frac}" if frac else "")
    if len(_heads) < 4096:     # a file of odd spellings cannot grow it without bound
        _heads[raw] = head
    return head


def split(text: str) -> tuple[str, str]:
    """(command word as :func:`command` spells it, the rest of the line as written)."""
    m = _CLASSIC.match(text) or _EXTENDED.match(text)
    if m is None:
        return "", text
    return command(text), text[m.end():].strip()


def words(text: str) -> dict[str, float]:
    """The letter words after the command word of a cleaned line: ``G1X10 y+20 E.5`` ->
    ``{'X': 10.0, 'Y': 20.0, 'E': 0.5}``; the last of a repeated letter wins. A string command's
    text and an extended command's ``KEY=VALUE`` are not words (``{}``; see :func:`params`)."""
    return parse(text)[1]


def feed(text: str) -> float | None:
    """The F word of a cleaned move line, as :func:`words` would give it (the last one), read
    without the other words: the host follows the feed of every line it streams."""
    if "F" not in text and "f" not in text:
        return None
    m = _CLASSIC.match(text)
    found = _FEED.findall(text, m.end() if m is not None else 0)
    return float(found[-1]) if found else None


def parse(text: str) -> tuple[str, dict[str, float]]:
    """(command word, words) of a cleaned line: :func:`command` and :func:`words` in one go."""
    m = _CLASSIC.match(text)
    if m is None:
        return command(text), {}
    head = _heads.get(m.group(0)) or _canonical(m.group(0), m.group(1), m.group(2))
    if head in STRING_COMMANDS:
        return head, {}
    return head, {k: float(v) for k, v in _WORD.findall(text[m.end():].upper())}


def read(raw: str) -> tuple[str, dict[str, float]]:
    """(command word, words) of a raw line (:func:`clean`, then :func:`parse`); ('', {}) for a
    comment or a blank line."""
    return parse(clean(raw))


def letters(text: str) -> str:
    """Every letter named after the command word, with a number or without (``G28 X Y`` -> "XY"):
    for the commands where a bare letter means something."""
    m = _CLASSIC.match(text)
    if m is None or command(text) in STRING_COMMANDS:
        return ""
    return "".join(_LETTER.findall(text[m.end():].upper()))


def params(text: str) -> dict[str, str]:
    """An extended (Klipper) command's ``KEY=VALUE`` parameters, keys upper-cased, values as
    written (quotes removed): ``SET_FAN_SPEED FAN=part SPEED=0.5``."""
    return {k.upper(): v[1:-1] if v[:1] in "\"'" and len(v) > 1 else v
            for k, v in _PARAM.findall(split(text)[1])}


def lines(text: str):
    """(line number, line) of a text, split where the firmware splits it: at ``\n``, a
    ``\r`` before it dropped (``str.splitlines`` would also split at ``\r``, ``\x0b``,
    ``\x1c`` …, hiding them). ValueError names the first line holding a lone ``\r`` or a
    control character."""
    for number, raw in enumerate(text.split("\n"), 1):
        raw = raw[:-1] if raw.endswith("\r") else raw
        if (m := _STRAY.search(raw)) is not None:
            what = "a carriage return" if m.group(0) == "\r" else f"the control character {m.group(0)!r}"
            raise ValueError(f"line {number} holds {what} inside it, which the firmware would "
                             f"not read as part of the line (it reads {raw[:60]!r})")
        yield number, raw


def is_command(raw: str) -> bool:
    """A G, M or T command with its number, after cleaning (``G1``, ``m104``, ``T0``)."""
    m = _CLASSIC.match(clean(raw))
    return m is not None and m.group(1) in "GMTgmt"


# -- the upload check's line shapes: the same pieces, as bytes patterns over whole chunks ------
def line_patterns(extended: bool) -> tuple[re.Pattern, re.Pattern]:
    """(a line start that is no command, comment, blank nor ``%``; a line start that is a G, M
    or T command) as multi-line bytes patterns: the upload check finds a chunk's first bad line
    with one search, no loop over lines. ``extended``: Klipper's commands count as commands."""
    command_ = r"[GMTgmt][ \t]*" + NUMBER
    ok = command_ + r"|[;(%]|\r?$"
    if extended:   # a name, then a blank, a comment, a checksum or the end of the line
        ok += r"|" + EXTENDED + r"(?=[ \t;*(]|\r?$)"
    start = r"[ \t\r]*(?:" + LINE_NUMBER + r")?"     # inside the look-ahead: no backtracking
    return (re.compile((r"^(?!" + start + r"(?:" + ok + r"))").encode(), re.M),
            re.compile((r"^" + start + r"(?:" + command_ + r")").encode(), re.M))
