"""Polylines: lengths, directions, Douglas–Peucker, orientation, and the Bézier fit of a stroke.

Shared by the skeleton, the shared finish and anything else that turns a centreline polyline
into a calli stroke. Points are (x, y) in pixel indices unless a function says otherwise.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from calli.formats import Segment, Stroke
from calli.geometry import polyline_to_stroke, resample_polyline

DIR_NEAR, DIR_FAR = 0.8, 2.8  # where a branch's direction is measured, in stroke radii
FLAT_DEG = 30.0  # a chord this close to horizontal is written left to right
FIT_TOL_PX = 1.0
WIDTH_TOL_PX = 1.0
_CHUNK = 16  # most points per Bézier segment


def path_length(pts: np.ndarray) -> float:
    """Total length of a polyline."""
    if len(pts) < 2:
        return 0.0
    d = pts[1:] - pts[:-1]
    return float(np.hypot(d[:, 0], d[:, 1]).sum())


def cumulative_length(pts: np.ndarray) -> np.ndarray:
    """Cumulative arc length at each point, starting at 0."""
    out = np.zeros(len(pts))
    if len(pts) > 1:
        d = pts[1:] - pts[:-1]
        np.cumsum(np.hypot(d[:, 0], d[:, 1]), out=out[1:])
    return out


def radius_at(dt: np.ndarray, xy) -> float:
    """The largest distance-transform value in the 3×3 pixels around a point: the ink's radius."""
    h, w = dt.shape
    c, r = round(min(max(xy[0], 0), w - 1)), round(min(max(xy[1], 0), h - 1))
    return float(dt[max(r - 1, 0) : r + 2, max(c - 1, 0) : c + 2].max())


def point_at(pts: np.ndarray, s: float, arc: np.ndarray | None = None) -> np.ndarray:
    """The point at arc length s (clamped to the end); ``arc``: the points' cumulative length,
    when the caller has it."""
    d = cumulative_length(pts) if arc is None else arc
    s = min(s, d[-1])
    return np.array([np.interp(s, d, pts[:, 0]), np.interp(s, d, pts[:, 1])])


def direction(
    pts: np.ndarray, r: float, near_k: float = DIR_NEAR, far_k: float = DIR_FAR
) -> np.ndarray:
    """Unit direction of a polyline from its first point, measured between near_k·r and far_k·r."""
    arc = np.zeros(len(pts))
    total = 0.0
    if len(pts) > 1:  # cumulative_length and path_length, from one set of piece lengths
        d = pts[1:] - pts[:-1]
        piece = np.hypot(d[:, 0], d[:, 1])
        np.cumsum(piece, out=arc[1:])
        total = float(piece.sum())
    near, far = min(near_k * r, 0.3 * total), min(far_k * r + 3.0, total)
    at = np.minimum([far, near], arc[-1])  # point_at at both, in one interpolation per axis
    x, y = np.interp(at, arc, pts[:, 0]), np.interp(at, arc, pts[:, 1])
    v = np.array([x[0] - x[1], y[0] - y[1]])
    n = np.hypot(*v)
    return v / n if n > 1e-9 else np.array([1.0, 0.0])


def douglas_peucker(pts: np.ndarray, eps: float) -> list[int]:
    """Douglas–Peucker vertex indices (first and last included)."""
    p = np.asarray(pts, float)
    xs, ys = p[:, 0], p[:, 1]
    # the chords' ends as Python floats: each split is a few array operations, no 2-vectors
    xl, yl = xs.tolist(), ys.tolist()
    keep = {0, len(p) - 1}
    stack = [(0, len(p) - 1)]
    while stack:
        i, j = stack.pop()
        if j - i < 2:
            continue
        abx, aby = xl[j] - xl[i], yl[j] - yl[i]
        n = np.hypot(abx, aby)
        rx, ry = xs[i + 1 : j] - xl[i], ys[i + 1 : j] - yl[i]
        d = np.abs(abx * ry - aby * rx) / n if n > 1e-9 else np.hypot(rx, ry)
        k = int(np.argmax(d))
        if d[k] > eps:
            keep.add(i + 1 + k)
            stack += [(i, i + 1 + k), (i + 1 + k, j)]
    return sorted(keep)


def douglas_peucker_many(polys: Sequence[np.ndarray], eps: float) -> list[list[int]]:
    """:func:`douglas_peucker` of every polyline (faster for many; for one, slower), the pieces
    of one depth of every polyline's recursion at once: each piece splits at the interior point
    farthest from its chord (the first of equals) while that point lies farther than ``eps``."""
    keeps = [{0, len(p) - 1} for p in polys]
    live = [k for k, p in enumerate(polys) if len(p) > 2]
    if live:
        pts = np.concatenate([np.asarray(polys[k], float)[:, :2] for k in live])
        sizes = np.array([len(polys[k]) for k in live])
        base = np.zeros(len(polys), np.int64)
        base[live] = np.cumsum(sizes) - sizes
        owner = np.array(live)
        lo, hi = base[owner], base[owner] + sizes - 1
    else:
        lo = hi = owner = np.zeros(0, np.int64)
    while len(lo):
        span = hi - lo - 1  # interior points of each piece
        many = span > 0
        owner, lo, hi, span = owner[many], lo[many], hi[many], span[many]
        if not len(lo):
            break
        first = np.cumsum(span) - span
        which = np.repeat(np.arange(len(lo)), span)
        idx = lo[which] + 1 + (np.arange(int(span.sum())) - first[which])
        a = pts[lo]
        ab = pts[hi] - a
        n = np.hypot(ab[:, 0], ab[:, 1])
        rel = pts[idx] - a[which]
        line = n > 1e-9
        abw = ab[which]
        d = np.abs(abw[:, 0] * rel[:, 1] - abw[:, 1] * rel[:, 0]) / np.where(line, n, 1.0)[which]
        if not line.all():  # a closed piece: the distance to its end point
            d = np.where(line[which], d, np.hypot(rel[:, 0], rel[:, 1]))
        top = np.maximum.reduceat(d, first)
        hits = np.flatnonzero(d == top[which])
        far = idx[hits[np.searchsorted(hits, first)]]  # the first farthest point of each piece
        split = top > eps
        for o, k in zip(owner[split].tolist(), far[split].tolist(), strict=True):
            keeps[o].add(k - int(base[o]))
        owner = np.concatenate([owner[split], owner[split]])
        lo, hi = np.concatenate([lo[split], far[split]]), np.concatenate([far[split], hi[split]])
    return [sorted(k) for k in keeps]


_CLASSES = [(-40, "R"), (25, "DR"), (70, "D"), (110, "DL"), (165, "L")]


def direction_class(v: np.ndarray) -> str:
    """Compass class of a direction in image axes (y down): R, DR, D, DL, L, UL, U, UR."""
    a = math.degrees(math.atan2(v[1], v[0]))
    if a >= 165 or a < -165:
        return "L"
    if a < -110:
        return "UL"
    if a < -70:
        return "U"
    if a < -40:
        return "UR"
    name = "R"
    for lo, c in _CLASSES:
        if a >= lo:
            name = c
    return name


def orient(pts: np.ndarray) -> np.ndarray:
    """Start at the top end, or at the left end when the chord is near horizontal."""
    d = pts[-1] - pts[0]
    flat = abs(d[1]) <= math.tan(math.radians(FLAT_DEG)) * abs(d[0])
    return pts[::-1] if (d[0] < 0 if flat else d[1] < 0) else pts


def extend_to_edge(pts: np.ndarray, mask: np.ndarray, at_start: bool, r: float) -> np.ndarray:
    """Continue a free end along its direction until it leaves the ink (at most 2 radii)."""
    p = pts[::-1] if not at_start else pts
    d = direction(p, max(r, 1.0) * 0.5)  # points into the stroke
    h, w = mask.shape
    (qx, qy), (dx, dy), step = p[0].tolist(), d.tolist(), 0  # Python floats: a scalar loop
    while step < 2 * r + 2:
        qx, qy = qx - dx, qy - dy
        c, rr = round(qx), round(qy)
        if not (0 <= c < w and 0 <= rr < h) or not mask[rr, c]:
            break
        step += 1
    if step == 0:
        return pts
    tip = p[0] - d * max(step - 1.0, 0.5)  # stay a pixel inside: the disc adds the rest
    return np.vstack([tip, pts]) if at_start else np.vstack([pts, tip])


def _prepare(pts: np.ndarray) -> np.ndarray:
    """A centreline smoothed (3-point mean inside) and resampled every 3 px."""
    if len(pts) >= 5:
        sm = pts.copy()
        sm[1:-1] = (pts[:-2] + pts[1:-1] + pts[2:]) / 3.0
        pts = sm
    return resample_polyline(pts, 3.0)


def _ranges(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The indices lo[k]..hi[k] (inclusive) of every piece, concatenated, and each one's piece."""
    n = hi - lo + 1
    piece = np.repeat(np.arange(len(lo)), n)
    first = np.cumsum(n) - n
    return lo[piece] + (np.arange(int(n.sum())) - first[piece]), piece


def fit_polylines(polys: list[np.ndarray], dt: np.ndarray) -> list[Stroke]:
    """Quadratic Béziers through each polyline, full widths 2·DT along it.

    Pieces of at most ``_CHUNK`` points are split at their worst point until each fits within
    ``FIT_TOL_PX`` and its widths vary linearly within ``WIDTH_TOL_PX`` (a dot is fat in the
    middle). Each piece's control point is the closed-form least-squares one at chord-length
    parameters (ends fixed), and its error the distance of each point to the curve at its own
    parameter: an upper bound of the true distance, cheap, and safe for deciding where to
    split. The general fitter in geometry re-projects and costs about 50× more, too much for a
    baseline meant to be fast. All the pieces of all the polylines are fitted together, one
    round of splitting at a time.
    """
    from calli.pixels import bilinear

    rs = [_prepare(np.asarray(p, dtype=float)) for p in polys]
    out: list[Stroke | None] = [None] * len(rs)
    sizes = np.array([len(r) for r in rs], dtype=np.int64)
    if len(rs) == 0 or sizes.sum() == 0:
        return [Stroke(()) for _ in rs]
    pts = np.concatenate([r for r in rs if len(r)]).reshape(-1, 2)
    widths = 2.0 * bilinear(dt, pts[:, 0], pts[:, 1])
    widths = np.maximum(widths, 1.5)
    start = np.cumsum(sizes) - sizes
    for k in np.flatnonzero(sizes < 2):  # a point (or nothing): the general fitter's answer
        sl = slice(start[k], start[k] + sizes[k])
        out[k] = polyline_to_stroke(pts[sl], widths[sl], tol_px=1.0)
    step = np.diff(pts, axis=0)
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(step[:, 0], step[:, 1]))])
    many = sizes >= 2
    lo, hi = start[many], (start + sizes - 1)[many]
    owner = np.flatnonzero(many)
    done: list[tuple[int, int, int, np.ndarray]] = []  # (stroke, first point, last, p1)
    while len(lo):
        idx, piece = _ranges(lo, hi)
        p0, p2 = pts[lo], pts[hi]
        span = arc[hi] - arc[lo]
        pos = (idx - lo[piece]).astype(float)
        t = np.where(
            span[piece] > 0,
            (arc[idx] - arc[lo][piece]) / np.where(span > 0, span, 1.0)[piece],
            pos / np.maximum(hi - lo, 1)[piece],
        )
        u = 1.0 - t
        a = 2.0 * u * t
        rhs = pts[idx] - (u * u)[:, None] * p0[piece] - (t * t)[:, None] * p2[piece]
        den = np.bincount(piece, a * a, len(lo))
        num = np.column_stack(
            [np.bincount(piece, a * rhs[:, 0], len(lo)), np.bincount(piece, a * rhs[:, 1], len(lo))]
        )
        ok = (den > 1e-12) & (hi - lo >= 2)
        p1 = np.where(ok[:, None], num / np.where(ok, den, 1.0)[:, None], (p0 + p2) / 2)
        res = a[:, None] * p1[piece] - rhs
        err = np.where((hi - lo >= 2)[piece], np.sqrt(np.einsum("ij,ij->i", res, res)), 0.0)
        w0, w1 = widths[lo][piece], widths[hi][piece]
        lerp = w0 + (w1 - w0) * (pos / np.maximum(hi - lo, 1)[piece])
        bad = np.maximum(
            err * (1.0 / FIT_TOL_PX), np.abs(widths[idx] - lerp) * (1.0 / WIDTH_TOL_PX)
        )
        first = np.cumsum(hi - lo + 1) - (hi - lo + 1)
        worst = np.maximum.reduceat(bad, first)
        accept = (hi - lo <= 1) | ((worst <= 1.0) & (hi - lo <= _CHUNK))
        done += zip(
            owner[accept].tolist(),
            lo[accept].tolist(),
            hi[accept].tolist(),
            p1[accept].tolist(),
            strict=True,
        )
        # split the others at their worst interior point (the first of equals), or halve them
        inner = np.where((idx > lo[piece]) & (idx < hi[piece]), bad, -1.0)
        at = np.maximum.reduceat(inner, first)
        hit = np.flatnonzero(inner == at[piece])
        on = piece[hit]  # sorted, every piece at least once (its maximum is a hit)
        one = np.flatnonzero(np.r_[True, on[1:] != on[:-1]])  # each piece's first hit
        worst_at = idx[hit[one]]
        k = np.where(worst > 1.0, worst_at, (lo + hi) // 2)
        split = ~accept
        lo, hi, owner = (
            np.concatenate([lo[split], k[split]]),
            np.concatenate([k[split], hi[split]]),
            np.concatenate([owner[split], owner[split]]),
        )
    done.sort(key=lambda d: (d[0], d[1]))
    segs: dict[int, list[Segment]] = {}
    xy, wl = pts.tolist(), widths.tolist()  # Python floats: one conversion, not one per number
    for o, i, j, q in done:
        segs.setdefault(o, []).append(Segment(tuple(xy[i]), tuple(q), tuple(xy[j]), wl[i], wl[j]))
    for o, sg in segs.items():
        out[o] = Stroke(tuple(sg))
    return [s if s is not None else Stroke(()) for s in out]
