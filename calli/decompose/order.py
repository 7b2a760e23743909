"""The writing-order rules for hanzi: components, bands, and two stroke-pair rules.

:func:`order_strokes` takes oriented polylines (pixel indices) and returns them in writing order:
components top → bottom, else left → right, by recursive cuts along lines that no stroke crosses
by more than ``CUT_TOL``·height; inside a component, bands of start points ``BAND``·height tall,
top → bottom, left → right within a band; then a 竖 comes after every 横 that crosses it (十, 木,
中), and a 竖 that starts where a 横 starts goes first (口). Any method may use it to order the
strokes it proposes; the shared finish uses it to place strokes the ink guarantee adds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from calli.decompose.polyline import (
    cumulative_length,
    direction_class,
    douglas_peucker_many,
    path_length,
    point_at,
)
from calli.geometry import resample_polyline

BAND = 0.07
CUT_TOL = 0.12
NEAR = 0.04


@dataclass(frozen=True)
class LineCounts:
    """How many of each stroke's points (1 px apart) lie before each half-pixel line, per axis:
    what every cut of :func:`_cut` reads, counted once per glyph instead of once per cut."""

    first: tuple[int, int]  # per axis: the first line sits at first + 1.5
    before: tuple[np.ndarray, np.ndarray]  # per axis (n, L): points before each line
    lo: tuple[np.ndarray, np.ndarray]  # per axis (n,): each stroke's lowest coordinate
    hi: tuple[np.ndarray, np.ndarray]  # ... and highest
    total: np.ndarray  # (n,) points per stroke


def line_counts(dense: list[np.ndarray]) -> LineCounts:
    """:class:`LineCounts` of strokes given as their points 1 px apart (each with a point).

    All strokes at once: a point lies before the lines from the first one past it on (the
    first line above its coordinate), so a stroke's counts are the running sum of how many of
    its points have their first line at each line (whole numbers: the same counts as sorting
    each stroke's coordinates and searching the lines in them)."""
    total = np.array([len(d) for d in dense])
    owner = np.repeat(np.arange(len(dense)), total)  # (P,) each point's stroke
    start = np.cumsum(total) - total
    every = np.concatenate(dense)
    first, before, lo, hi = [], [], [], []
    for axis in (0, 1):
        c = every[:, axis]
        lo.append(np.minimum.reduceat(c, start))
        hi.append(np.maximum.reduceat(c, start))
        f = math.floor(lo[-1].min())
        grid = np.arange(f + 1.5, math.ceil(hi[-1].max()) - 1, 1.0)
        first.append(f)
        past = np.searchsorted(grid, c, side="right")  # (P,) the first line above each point
        hits = np.bincount(owner * (len(grid) + 1) + past, minlength=len(dense) * (len(grid) + 1))
        before.append(np.cumsum(hits.reshape(len(dense), -1)[:, :-1], axis=1))
    return LineCounts(tuple(first), tuple(before), tuple(lo), tuple(hi), total)


def _cut(
    items: list[int], counts: LineCounts, axis: int, tol: float
) -> tuple[float, list[list[int]]]:
    """The best line across ``axis`` (0: a vertical line, 1: a horizontal one) splitting strokes.

    Each stroke goes to the side holding most of its length; a line is allowed when no stroke
    has more than ``tol`` px of its length on its other side. The best allowed line leaves the
    least such length. Returns (cost, [before, after]) or (inf, [items]). The candidate lines
    lie every pixel between the items' extremes (:func:`line_counts` counts the points).
    """
    idx = np.array(items)
    lo = math.floor(float(counts.lo[axis][idx].min()))
    # the lines lo + 1.5, lo + 2.5, … below ceil(hi) − 1: np.arange's count, in whole numbers
    n_lines = max(0, math.ceil(float(counts.hi[axis][idx].max())) - lo - 2)
    if n_lines == 0:
        return math.inf, [items]
    s = lo - counts.first[axis]
    before = counts.before[axis][idx, s : s + n_lines]  # (n, L) points before each line
    total = counts.total[idx][:, None]
    minority = np.minimum(before, total - before)  # (n, L), in px: points are 1 px apart
    ahead = before > total / 2  # (n, L): the stroke goes before the line
    ok = (minority.max(axis=0) <= tol) & ahead.any(axis=0) & ~ahead.all(axis=0)
    if not ok.any():
        return math.inf, [items]
    cost = np.where(ok, minority.sum(axis=0), np.inf)
    k = int(np.argmin(cost))
    side = ahead[:, k].tolist()
    first = [i for i, a in zip(items, side, strict=True) if a]
    return float(cost[k]), [first, [i for i, a in zip(items, side, strict=True) if not a]]


def _bands(items: list[int], polys: list[np.ndarray], height: float) -> list[int]:
    """Top → bottom in bands of BAND·height by start y, left → right within a band."""
    idx = sorted(items, key=lambda i: (polys[i][0, 1], polys[i][0, 0]))
    bands: list[list[int]] = []
    top = -math.inf
    for i in idx:
        y = polys[i][0, 1]
        if y - top > BAND * height:
            bands.append([])
            top = y
        bands[-1].append(i)
    return [i for band in bands for i in sorted(band, key=lambda i: polys[i][0, 0])]


def _crossing(a: np.ndarray, b: np.ndarray, margin: float) -> bool:
    """Whether polylines a and b cross at a point at least ``margin`` from all four ends."""
    p, r = a[:-1], np.diff(a, axis=0)  # (n, 2)
    q, s = b[:-1], np.diff(b, axis=0)  # (m, 2)
    den = r[:, None, 0] * s[None, :, 1] - r[:, None, 1] * s[None, :, 0]  # (n, m)
    qp = q[None, :, :] - p[:, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (qp[..., 0] * s[None, :, 1] - qp[..., 1] * s[None, :, 0]) / den
        u = (qp[..., 0] * r[:, None, 1] - qp[..., 1] * r[:, None, 0]) / den
    hit = (np.abs(den) > 1e-9) & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
    if not hit.any():
        return False
    la, lb = cumulative_length(a), cumulative_length(b)
    for i, j in zip(*np.nonzero(hit), strict=True):
        sa = la[i] + t[i, j] * (la[i + 1] - la[i])
        sb = lb[j] + u[i, j] * (lb[j + 1] - lb[j])
        if margin <= sa <= la[-1] - margin and margin <= sb <= lb[-1] - margin:
            return True
    return False


def _cross_first(order: list[int], polys: list[np.ndarray], margin: float) -> list[int]:
    """Move each vertical stroke after the horizontal strokes that cross it (十, 中, 木)."""
    kept = douglas_peucker_many([polys[i] for i in order], 1.5)
    simple = {i: polys[i][v] for i, v in zip(order, kept, strict=True)}
    kind = {i: _heading(polys[i]) for i in order}  # 横折 counts as 横
    out = list(order)
    for v in [i for i in order if kind[i] == "D"]:
        crossers = [
            h for h in out if h != v and kind[h] == "R" and _crossing(simple[v], simple[h], margin)
        ]
        if not crossers:
            continue
        last = max(out.index(h) for h in crossers)
        if out.index(v) < last:
            out.remove(v)
            out.insert(last, v)
    return out


def _heading(pts: np.ndarray) -> str:
    """Compass class over the first 40% of a stroke: past the brush head, before a turn."""
    return direction_class(point_at(pts, 0.4 * path_length(pts)) - pts[0])


def _vertical_first(order: list[int], polys: list[np.ndarray], near: float) -> list[int]:
    """Where a 横 and a 竖 start together, the 竖 goes first (口, 日: 竖, then 横折)."""
    out = list(order)
    for k in range(len(out) - 1):
        a, b = polys[out[k]], polys[out[k + 1]]
        if np.hypot(*(a[0] - b[0])) <= near and _heading(a) == "R" and _heading(b) == "D":
            out[k], out[k + 1] = out[k + 1], out[k]
    return out


def order_strokes(polys: list[np.ndarray], height: float) -> list[np.ndarray]:
    """Hanzi order: components top → bottom, then left → right, then bands within each.

    Components come from recursive cuts: a horizontal line no stroke crosses (tolerating
    ``CUT_TOL``·height of overlap) splits top from bottom, else a vertical one left from right;
    strokes that no line separates are ordered by :func:`_bands`.
    """
    if len(polys) < 2:  # nothing to order (and no lines to count)
        return list(polys)
    tol = CUT_TOL * height
    counts = line_counts([resample_polyline(p, 1.0) for p in polys])

    def rec(items: list[int]) -> list[int]:
        if len(items) <= 1:
            return items
        cost_h, by_y = _cut(items, counts, 1, tol)
        cost_v, by_x = _cut(items, counts, 0, tol)
        if math.isfinite(cost_h) or math.isfinite(cost_v):
            groups = by_y if cost_h <= cost_v else by_x
            return [i for grp in groups for i in rec(grp)]
        order = _bands(items, polys, height)
        order = _vertical_first(order, polys, NEAR * height)
        return _cross_first(order, polys, NEAR * height)

    return [polys[i] for i in rec(list(range(len(polys))))]
