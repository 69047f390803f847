"""Numbers JSON can spell: finding a NaN or an infinity in a document, and nulling them.

Python's ``json`` writes ``NaN`` and ``Infinity`` by default, which no ``JSON.parse`` accepts:
a client that got one would fail on every later answer holding the same value.
"""
from __future__ import annotations

import json
import math
from typing import Any


def non_finite(value: Any, path: str = "") -> str | None:
    """Where the first NaN or infinity in a parsed document sits ('offsets.c_A[0]'), or None
    (iterative: a request's document may be deep)."""
    stack = [(value, path)]
    while stack:
        node, where = stack.pop()
        if isinstance(node, float) and not math.isfinite(node):
            return where or "the value"
        if isinstance(node, dict):
            stack.extend((v, f"{where}.{k}" if where else str(k)) for k, v in node.items())
        elif isinstance(node, (list, tuple)):
            stack.extend((v, f"{where}[{i}]") for i, v in enumerate(node))
    return None


def finite_dumps(value: Any) -> str:
    """``json.dumps`` that never writes NaN or Infinity: the pushed events (SSE, websockets)
    are JSON a client parses, one bad number would end its stream. The usual document costs
    one ``dumps``; one that holds such a number is written again with it as null."""
    try:
        return json.dumps(value, allow_nan=False)
    except ValueError:
        return json.dumps(nulled(value), allow_nan=False)


def nulled(value: Any) -> Any:
    """The document with every NaN and infinity replaced by null (what OctoPrint answers for a
    value it does not know)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: nulled(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [nulled(v) for v in value]
    return value
