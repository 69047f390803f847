"""G-code lines for many moves at once, built as bytes with numpy (no per-line formatting).

    text = format_lines("G1", [("X", x, 3, None), ("E", e, 5, e != 0)])

gives ``G1 X12.345 E0.01234`` lines as one byte string, each line ending in a newline. A field
whose mask is False is left out of that line. Each field is laid out in a fixed-width block of
one character matrix with a keep-mask (unused leading digits, absent signs and words); one
boolean index then packs the matrix into the text, row by row.
"""
from __future__ import annotations

import numpy as np

_POW10 = 10 ** np.arange(19, dtype=np.int64)
# "000" .. "999": digits three at a time by table look-up instead of one division per digit
_TRIPLES = np.array([list(f"{i:03d}".encode()) for i in range(1000)], np.uint8)


def _digits_into(out: np.ndarray, a: np.ndarray, width: int) -> None:
    """Write the ASCII digits of non-negative integers a, zero-padded to width, into out."""
    col = width
    k = 0
    while col > 0:
        take = min(3, col)
        trip = _TRIPLES[(a // _POW10[3 * k]) % 1000]
        out[:, col - take:col] = trip[:, 3 - take:]
        col -= take
        k += 1


def _prepare(letter: bytes, values, decimals: int, mask):
    iv = np.rint(np.asarray(values, float) * 10.0**decimals).astype(np.int64)
    a = np.abs(iv)
    ip = a // _POW10[decimals]
    nd = np.maximum(np.searchsorted(_POW10, ip, side="right"), 1)
    width = int(nd.max()) if len(iv) else 1
    return letter, decimals, mask, iv < 0, a, ip, nd, width


def format_lines(command: str, fields, n: int | None = None, offsets: bool = False):
    """The lines as one byte string; with offsets=True also the (n + 1,) start offsets."""
    n = n if n is not None else len(fields[0][1])
    head = command.encode()
    prepared = [_prepare(L.encode(), v, d, m) for L, v, d, m in fields]
    signed = [bool(p[3].any()) for p in prepared]  # a sign column only where one is needed
    widths = [1 + len(p[0]) + sg + p[7] + (p[1] + 1 if p[1] else 0) for p, sg in zip(prepared, signed)]
    W = len(head) + sum(widths) + 1
    chars = np.empty((n, W), np.uint8)
    keep = np.ones((n, W), bool)
    chars[:, :len(head)] = np.frombuffer(head, np.uint8)
    c = len(head)
    for (letter, d, mask, neg, a, ip, nd, width), fw, sg in zip(prepared, widths, signed):
        lead = 1 + len(letter)
        chars[:, c:c + lead] = np.frombuffer(b" " + letter, np.uint8)
        if sg:
            chars[:, c + lead] = np.where(neg, ord("-"), ord(" "))
            keep[:, c + lead] = neg
        ic = c + lead + sg
        _digits_into(chars[:, ic:ic + width], ip, width)
        keep[:, ic:ic + width] = np.arange(width - 1, -1, -1)[None, :] < nd[:, None]
        if d:
            chars[:, ic + width] = ord(".")
            _digits_into(chars[:, ic + width + 1:ic + width + 1 + d], a % _POW10[d], d)
        if mask is not None:
            keep[:, c:c + fw] &= np.asarray(mask, bool)[:, None]
        c += fw
    chars[:, c] = ord("\n")
    text = chars[keep].tobytes()
    if offsets:
        return text, np.concatenate([[0], np.cumsum(keep.sum(axis=1))])
    return text
