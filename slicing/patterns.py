"""Flat fill patterns (contour-parallel, zig-zag) with the neighbourhood data compensation needs.

A pattern is a list of curves in the plane plus the printed paths made of them. Curve 0..L-1 are
the region's own loops (kind "boundary", never printed). Each later curve names its neighbours:
earlier curves whose beads lie beside it, which the width compensation measures against.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import clip
from .errors import SliceInputError
from .polyline import SegmentSet

TAIL_CLEARANCE = 0.4   # of w: a tail stops this close to another line's centreline


@dataclass
class Curve:
    points: np.ndarray            # (N, 2) in the projection plane
    closed: bool
    kind: str                     # boundary | perimeter | infill | connector
    neighbours: list[int] = field(default_factory=list)


@dataclass
class Pattern:
    curves: list[Curve]
    paths: list[tuple[str, list[int]]]   # (tool-path kind, curve indices joined end to end)

    def add(self, curve: Curve) -> int:
        self.curves.append(curve)
        return len(self.curves) - 1


def _rings(pattern: Pattern, region: list[np.ndarray], width: float, levels: int | None) -> list[int]:
    """Offset the region inwards by w/2, 3w/2, ...; each ring is a closed perimeter path.

    Returns the curve indices of the last level produced (the innermost rings)."""
    previous = list(range(len(region)))
    k = 0
    while levels is None or k < levels:
        loops = [loop for island in clip.islands(clip.offset_tree(region, -(k + 0.5) * width)) for loop in island]
        loops = [p for p in loops if len(p) >= 3]
        if not loops:
            break
        current = []
        for loop in loops:
            idx = pattern.add(Curve(loop, True, "perimeter", list(previous)))
            pattern.paths.append(("perimeter", [idx]))
            current.append(idx)
        previous = current
        k += 1
    return previous


def contour(region: list[np.ndarray], width: float) -> Pattern:
    pattern = Pattern([Curve(p, True, "boundary") for p in region], [])
    _rings(pattern, region, width, None)
    if len(pattern.curves) == len(region):
        raise SliceInputError(_too_small(region, width))
    return pattern


def zigzag(region: list[np.ndarray], width: float, angle_deg: float, perimeters: int = 1) -> Pattern:
    """N perimeter rings, then scan-lines at `angle_deg` joined alternately at their ends.

    Scan-line centres end on C, the region shrunk by N·w + w/2: the locus where a bead exactly
    abuts the last perimeter. Connectors run along C between the ends of neighbouring lines, so
    they stay inside the region and touch the perimeter instead of crossing it.
    """
    pattern = Pattern([Curve(p, True, "boundary") for p in region], [])
    last = _rings(pattern, region, width, perimeters) if perimeters else list(range(len(region)))
    # C, grown by a hair so a scan-line lying exactly on a straight stretch of C is kept
    core = clip.offset(region, -(perimeters + 0.5) * width + 1e-4)
    core = [p for p in core if len(p) >= 3 and abs(clip.area(p)) > 1e-12]
    if not core:
        if len(pattern.curves) == len(region):
            raise SliceInputError(_too_small(region, width))
        return pattern
    theta = np.radians(angle_deg)
    u = np.array([np.cos(theta), np.sin(theta)])
    v = np.array([-np.sin(theta), np.cos(theta)])
    # lines a width apart, centred on the band the infill must cover (the region shrunk by N·w)
    allpts = np.vstack(core)
    vs, ts = allpts @ v, allpts @ u
    band = (vs.max() - vs.min()) + width
    n_lines = max(1, int(np.rint(band / width)))
    v_mid = 0.5 * (vs.max() + vs.min())
    v_lines = v_mid + (np.arange(n_lines) - (n_lines - 1) / 2.0) * width
    t0, t1 = ts.min() - width, ts.max() + width
    lines = [np.array([t0 * u + vl * v, t1 * u + vl * v]) for vl in v_lines]
    pieces = [p for p in clip.clip_lines(lines, core) if np.linalg.norm(p[-1] - p[0]) > 1e-6]
    if not pieces:
        return pattern
    # orient every piece along +u and sort by (line, position)
    pieces = [p if (p[-1] - p[0]) @ u >= 0 else p[::-1] for p in pieces]
    line_of = np.array([int(np.rint((p[0] @ v - v_lines[0]) / width)) for p in pieces])
    start_t = np.array([p[0] @ u for p in pieces])
    order = np.lexsort((start_t, line_of))
    pieces = [pieces[i] for i in order]
    line_of = line_of[order]
    piece_ids = []
    by_line: dict[int, list[int]] = {}
    for p, j in zip(pieces, line_of):
        nb = list(last) + by_line.get(j - 1, [])
        idx = pattern.add(Curve(p, False, "infill", nb))
        piece_ids.append(idx)
        by_line.setdefault(j, []).append(idx)
    links = connectors(pieces, line_of, core, width)
    chain(pattern, pieces, piece_ids, line_of, links, last)
    return pattern


def connectors(pieces, line_of, core, width):
    """Which piece ends can be joined along C: {(piece, end): [(piece, end, polyline), ...]}.

    Two ends are joinable when they lie on the same loop of C, next to each other along it (no
    other line ends between), on neighbouring scan-lines, and the walk along C is short."""
    ends = np.array([[p[0], p[-1]] for p in pieces]).reshape(-1, pieces[0].shape[1])  # row 2i start, 2i+1 end
    loop_id, param, seg_len = _locate_on_loops(ends, core)
    links = {}
    for lid, loop in enumerate(core):
        rows = np.flatnonzero(loop_id == lid)
        if len(rows) < 2:
            continue
        rows = rows[np.argsort(param[rows])]
        perimeter = seg_len[lid].sum()
        for a, b in zip(rows, np.roll(rows, -1)):
            pa, pb = a // 2, b // 2
            if a % 2 != b % 2 or abs(int(line_of[pa]) - int(line_of[pb])) != 1:
                continue
            walk = (param[b] - param[a]) % perimeter
            chord = np.linalg.norm(ends[a] - ends[b])
            if walk > 1.5 * chord + 1e-9 or walk > 10 * width:
                continue
            poly = _walk(loop, seg_len[lid], param[a], param[b])
            links.setdefault((pa, a % 2), []).append((pb, b % 2, poly))
            links.setdefault((pb, b % 2), []).append((pa, a % 2, poly[::-1]))
    return links


def _locate_on_loops(points, loops):
    """Nearest loop, and arc-length parameter along it, for each point."""
    best = np.full(len(points), np.inf)
    loop_id = np.zeros(len(points), dtype=int)
    param = np.zeros(len(points))
    seg_lens = []
    for lid, loop in enumerate(loops):
        a, b = loop, np.roll(loop, -1, axis=0)
        d = b - a
        L = np.linalg.norm(d, axis=1)
        seg_lens.append(L)
        cum = np.concatenate([[0.0], np.cumsum(L)[:-1]])
        t = np.einsum("pk,sk->ps", points, d) - np.einsum("sk,sk->s", a, d)[None, :]
        t = np.clip(t / np.maximum(L ** 2, 1e-300)[None, :], 0.0, 1.0)
        proj = a[None] + t[..., None] * d[None]
        dist = np.linalg.norm(proj - points[:, None, :], axis=2)
        s = dist.argmin(axis=1)
        dmin = dist[np.arange(len(points)), s]
        better = dmin < best
        best[better] = dmin[better]
        loop_id[better] = lid
        param[better] = cum[s[better]] + t[np.arange(len(points)), s][better] * L[s[better]]
    return loop_id, param, seg_lens


def _walk(loop, seg_len, s0, s1):
    """The polyline along a closed loop from arc parameter s0 forward to s1."""
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    perimeter = cum[-1]
    if s1 < s0:
        s1 += perimeter
    inner = cum[(cum > s0) & (cum < s1)]
    inner = np.concatenate([inner, cum[1:][(cum[1:] + perimeter > s0) & (cum[1:] + perimeter < s1)] + perimeter])
    ss = np.concatenate([[s0], np.sort(inner), [s1]])
    closed = np.vstack([loop, loop[:1]])
    ring = np.concatenate([cum, cum[1:] + perimeter])
    pts = np.vstack([closed, closed[1:]])
    return np.stack([np.interp(ss, ring, pts[:, k]) for k in range(pts.shape[1])], 1)


def chain(pattern, pieces, piece_ids, line_of, links, last, tails: bool = False, width: float = 0.0):
    """Join pieces into zig-zag paths: leave a piece at one end, cross to the next line.

    With `tails`, a path's free end (where its first or last line stops short of the neighbouring
    line, which turned the other way) runs on along the core's edge towards that line's end,
    stopping w/2 short of it: the wedge between the two lines and the perimeter, which no line or
    connector reaches, gets a bead."""
    used = np.zeros(len(pieces), dtype=bool)
    joined = set()
    paths = []
    for first in range(len(pieces)):
        if used[first]:
            continue
        curves, cur, exit_end, step = [], first, 1, 0
        if (first, 0) in links and (first, 1) not in links:
            exit_end = 0  # begin at the free end so the chain runs as far as it can
        start = (first, 1 - exit_end)
        while True:
            used[cur] = True
            pid = piece_ids[cur]
            if exit_end == 1:
                curves.append(pid)
            else:
                curves.append(-pid - 1)  # negative: traverse reversed
            options = [o for o in links.get((cur, exit_end), []) if not used[o[0]]]
            if step:  # keep marching the same way across the lines
                options = [o for o in options if line_of[o[0]] - line_of[cur] == step] or options
            if not options:
                break
            other, entry_end, poly = options[0]
            step = int(line_of[other] - line_of[cur])
            cidx = pattern.add(Curve(poly, False, "connector", list(last)))
            curves.append(cidx)
            joined.update({(cur, exit_end), (other, entry_end)})
            cur, exit_end = other, 1 - entry_end
        paths.append((curves, start, (cur, exit_end)))
    for curves, start, end in paths:
        if tails:
            head = _trim_tail(_tail(links, joined, start, width), pieces, start, width)
            if head is not None:
                curves.insert(0, pattern.add(Curve(head[::-1], False, "connector", list(last))))
            foot = _trim_tail(_tail(links, joined, end, width), pieces, end, width)
            if foot is not None and end != start:
                curves.append(pattern.add(Curve(foot, False, "connector", list(last))))
        pattern.paths.append(("infill", curves))


def _trim_tail(tail, pieces, end, width):
    """A tail cut where it comes within TAIL_CLEARANCE·w of another line: where the core's
    edge runs at a glancing angle to the lines, the wedge between it and the line it
    approaches is thinner than any bead, and a tail running on into it only doubles that line."""
    if tail is None:
        return None
    others = [p for i, p in enumerate(pieces) if i != end[0]]
    if not others:
        return tail
    d, _ = SegmentSet(others).nearest(tail)
    close = np.flatnonzero(d < TAIL_CLEARANCE * width)
    if not len(close):
        return tail
    k = int(close[0])
    return tail[:k] if k >= 2 else None


def _tail(links, joined, end, width):
    """The walk along the core from a free piece end towards the nearest joined end of a
    neighbouring line, cut w/2 short of it; None when there is none or it is too short."""
    if end in joined:
        return None
    options = [(poly, _polyline_length(poly)) for other, other_end, poly in links.get(end, [])
               if (other, other_end) in joined]
    if not options:
        return None
    poly, length = min(options, key=lambda o: o[1])
    keep = length - 0.5 * width
    if keep < 0.5 * width:
        return None
    seg = np.linalg.norm(np.diff(poly, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    k = int(np.searchsorted(s, keep))
    t = (keep - s[k - 1]) / max(seg[k - 1], 1e-12)
    return np.vstack([poly[:k], poly[k - 1] + t * (poly[k] - poly[k - 1])])


def _polyline_length(p) -> float:
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def _too_small(region, width) -> str:
    return (f"region too small for one bead: no loop of width {width} mm fits inside the boundary "
            f"(flattened area {abs(clip.total_area(region)):.3g} mm²)")
