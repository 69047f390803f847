"""The boundary self-crossing check: the O(n log n) one (slicing/boundary_check.py) against the
O(n²) all-pairs check it replaced (kept here, vectorised in blocks as it was), on circles of n
points in the plane, same machine, same run.

    nice python3 benchmarks/bench_boundary_check.py
"""
from __future__ import annotations

import time

import numpy as np

from slicing.crossings import first_self_intersection


def all_pairs(path: np.ndarray):
    """The replaced check: every edge against every other, 512 rows at a time."""
    n = len(path)
    a, d = path, np.roll(path, -1, axis=0) - path
    for start in range(0, n, 512):
        i = np.arange(start, min(n, start + 512))[:, None]
        j = np.arange(n)[None, :]
        p, r, q, s = a[i], d[i], a[j], d[j]
        rxs = r[..., 0] * s[..., 1] - r[..., 1] * s[..., 0]
        qp = q - p
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (qp[..., 0] * s[..., 1] - qp[..., 1] * s[..., 0]) / np.where(rxs == 0, np.nan, rxs)
            u = (qp[..., 0] * r[..., 1] - qp[..., 1] * r[..., 0]) / np.where(rxs == 0, np.nan, rxs)
        adjacent = (np.abs(i - j) <= 1) | (np.abs(i - j) == n - 1)
        hit = (t > 1e-9) & (t < 1 - 1e-9) & (u > 1e-9) & (u < 1 - 1e-9) & ~adjacent & (j > i)
        if hit.any():
            return tuple(np.argwhere(hit)[0])
    return None


def timed(fn, *args) -> float:
    t = time.perf_counter()
    fn(*args)
    return time.perf_counter() - t


def main() -> None:
    print(f"{'points':>8} {'all pairs s':>12} {'k-d tree s':>11} {'ratio':>7}")
    for n in (1_000, 5_000, 10_000, 20_000, 40_000, 100_000):
        a = np.linspace(0, 2 * np.pi, n, endpoint=False)
        path = np.c_[15 * np.cos(a), 15 * np.sin(a)]
        new = min(timed(first_self_intersection, path) for _ in range(3))
        old = timed(all_pairs, path) if n <= 40_000 else float("nan")
        print(f"{n:>8} {old:>12.3f} {new:>11.4f} {old / new:>7.0f}")


if __name__ == "__main__":
    main()
