"""G-code lines for many moves at once, built as bytes with numpy (no per-line formatting).

    text = format_lines("G1", [("X", x, 3, None), ("E", e, 5, e != 0)])

gives ``G1 X12.345 E0.01234`` lines as one byte string, each line ending in a newline. A field
whose mask is False is left out of that line. Each field is laid out in a fixed-width block of
a character matrix with a keep-mask (unused leading digits, absent signs and words); one boolean
index then packs the matrix into the text, row by row.
"""
from __future__ import annotations

import numpy as np

_POW10 = 10 ** np.arange(19, dtype=np.int64)
# "000" .. "999": digits three at a time by table look-up instead of one division per digit
_TRIPLES = np.array([list(f"{i:03d}".encode()) for i in range(1000)], np.uint8)


def _digit_matrix(a: np.ndarray, width: int) -> np.ndarray:
    """(n, width) ASCII digits of non-negative integers, zero-padded on the left."""
    chunks = -(-width // 3)
    cols = [_TRIPLES[(a // _POW10[3 * k]) % 1000] for k in range(chunks - 1, -1, -1)]
    return np.hstack(cols)[:, 3 * chunks - width:]


def _block(letter: bytes, values, decimals: int, mask):
    iv = np.rint(np.asarray(values, float) * 10.0**decimals).astype(np.int64)
    n = len(iv)
    neg = iv < 0
    a = np.abs(iv)
    ip = a // _POW10[decimals]
    nd = np.maximum(np.searchsorted(_POW10, ip, side="right"), 1)
    width = int(nd.max()) if n else 1
    int_digits = _digit_matrix(ip, width)
    int_keep = np.arange(width - 1, -1, -1)[None, :] < nd[:, None]
    parts = [np.broadcast_to(np.frombuffer(b" " + letter, np.uint8), (n, len(letter) + 1)),
             np.where(neg, ord("-"), ord(" ")).astype(np.uint8)[:, None], int_digits]
    keeps = [np.ones((n, len(letter) + 1), bool), neg[:, None], int_keep]
    if decimals:
        fp = a % _POW10[decimals]
        frac = _digit_matrix(fp, decimals)
        parts += [np.full((n, 1), ord("."), np.uint8), frac]
        keeps += [np.ones((n, decimals + 1), bool)]
    chars, keep = np.hstack(parts), np.hstack(keeps)
    if mask is not None:
        keep &= np.asarray(mask, bool)[:, None]
    return chars, keep


def format_lines(command: str, fields, n: int | None = None, offsets: bool = False):
    """The lines as one byte string; with offsets=True also the (n + 1,) start offsets."""
    n = n if n is not None else len(fields[0][1])
    head = np.frombuffer(command.encode(), np.uint8)
    chars = [np.broadcast_to(head, (n, len(head)))]
    keeps = [np.ones((n, len(head)), bool)]
    for letter, values, decimals, mask in fields:
        c, k = _block(letter.encode(), values, decimals, mask)
        chars.append(c)
        keeps.append(k)
    chars.append(np.full((n, 1), ord("\n"), np.uint8))
    keeps.append(np.ones((n, 1), bool))
    keep = np.hstack(keeps)
    text = np.hstack(chars)[keep].tobytes()
    if offsets:
        return text, np.concatenate([[0], np.cumsum(keep.sum(axis=1))])
    return text
