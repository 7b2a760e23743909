"""Fit strokes to their glyph: move centrelines onto the ink's axis, then optimise the picture.

Ours, not the paper's. A decomposer decides which strokes there are and in which order; where
exactly each one runs and how wide it is can be read off the image itself. Two steps, both
unsupervised (the glyph image is the only input):

``snap_to_axis``
    Each centreline sample moves along its normal to the nearest ridge of the glyph's distance
    transform (the medial axis), the offsets are smoothed along the stroke, samples off the ink
    at either end are dropped, free ends are continued to the ink's edge, and the polyline is
    refitted with widths 2·DT (:func:`calli.decompose.polyline.fit_polylines`, all of a
    glyph's strokes in one call).
``fit_strokes``
    Test-time optimisation: every knot, control point and knot width of the strokes is moved by
    Adam to minimise the squared difference between a soft rendering and the glyph, with a small
    pull toward the start. The rendering is the same variable-width sweep that
    :func:`calli.render.ink` draws, as a signed distance field with a sigmoid edge
    (``SIGMA_PX``), evaluated only in a band of ``BAND_PX`` around each segment's edge: pixels
    deeper inside any stroke are fixed at full ink, and pixels farther out have no gradient.
    The band is found once, at the start, wide enough for the edges' moves over ``ITERS``
    steps (at most Σ lr ≈ 2.8 px), which keeps the cost proportional to the strokes' outline
    rather than their area. (Until December 2026 a 3 px band was found again after 5 steps;
    one 3.5 px band costs half as much and fits held-out training glyphs a hair better: mean
    CD 0.676 → 0.673 px in AR PL KaitiM GB, 0.687 → 0.683 in AR PL UKai, IoU +0.0004, the
    squared CD 1.5 % worse; docs/performance.md.)

The optimisation is plain NumPy in float32 with its gradient written out (no torch: importing
torch alone cost a one-glyph call ~1 s). Between two refreshes each band pixel is tied to one
piece of one segment, so a step is a handful of flat array operations over the band's
(segment, pixel) pairs, summed per pixel with ``bincount`` and per piece with ``reduceat``
(the pairs are kept sorted by piece). The candidate pixels of a refresh are found row by row
(:func:`reach_pairs`), not from each segment's bounding box. It computes what the earlier torch
version computed (the same loss, the same Adam): on the 200 benchmark glyphs the two agree
within 0.04 px (median 2e-5 px: float32 rounding), in a quarter to a third of the time
(docs/performance.md).

On the 200-glyph benchmark (``calli bench``) the fit takes the model's Chamfer distance from
1.05 to 0.80 px (IoU 0.913 → 0.933) and the skeleton's from 1.13 to 0.66 px (IoU 0.906 →
0.944). Strokes keep their number and order.

Coordinates are the mask's continuous px: pixel (i, j) has its centre at (j + 0.5, i + 0.5).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from calli.formats import Segment, Stroke, Strokes
from calli.geometry import sample_stroke, translate

ITERS = 8  # Adam steps
LR_PX = 0.5  # Adam's step size at the start, px
LR_END = 0.2  # ... and at the last iteration (linear in between)
SIGMA_PX = 0.7  # edge softness of the soft rendering, px
BAND_PX = 3.5  # the band around each edge where pixels are evaluated, px
SAMPLES = 5  # points per segment in the soft rendering (the polyline it sweeps)
PULL = 0.0025  # weight of the pull toward the starting points
SNAP_REACH = 1.5  # snap: search the normal this many half-widths (at least 3 px) each way
SNAP_MAX_PX = 8.0  # snap: never farther than this
SNAP_SMOOTH = 5  # snap: moving average of the offsets along the stroke, samples
CHUNK = 16384  # signed_distance: pairs evaluated together (their arrays stay in L2)
COV_MAX = 1 - 1e-4  # a pair's coverage is capped below 1, so ∏(1 − cov) stays invertible

F32 = np.float32
_T = np.linspace(0, 1, SAMPLES, dtype=F32)  # (S,) sample parameters
_B = np.stack([(1 - _T) ** 2, 2 * (1 - _T) * _T, _T**2])  # (3, S) Bézier weights


# --------------------------------------------------------------------------- snap


def snap_to_axis(
    strokes: Sequence[Stroke | np.ndarray], mask: np.ndarray, dt: np.ndarray
) -> list[Stroke | None]:
    """Each stroke moved onto the glyph's medial axis and refitted; None for one that misses
    the ink. The refits are one call (:func:`calli.decompose.polyline.fit_polylines`).

    A stroke may also come as its samples 1 px apart, (N, 3) x, y, width, as
    :func:`calli.geometry.sample_stroke` gives them. ``mask`` (H, W) bool ink, ``dt`` its
    Euclidean distance transform (px).
    """
    from calli.decompose.polyline import fit_polylines

    lines = [_axis_line(st, mask, dt) for st in strokes]
    fitted = iter(fit_polylines([q for q in lines if q is not None], dt))
    return [None if q is None else translate(next(fitted), 0.5, 0.5) for q in lines]


def _axis_line(stroke: Stroke | np.ndarray, mask: np.ndarray, dt: np.ndarray) -> np.ndarray | None:
    """The polyline (pixel indices) of :func:`snap_to_axis` before its fit, or None."""
    from scipy.ndimage import map_coordinates, uniform_filter1d

    from calli.decompose.polyline import extend_to_edge

    xyw = sample_stroke(stroke, step_px=1.0) if isinstance(stroke, Stroke) else stroke
    pts = xyw[:, :2].astype(float) - 0.5  # pixel indices, as the skeleton code works
    if len(pts) < 2:
        return None
    tan = np.gradient(uniform_filter1d(pts, 5, axis=0, mode="nearest"), axis=0)
    tan /= np.maximum(np.linalg.norm(tan, axis=1, keepdims=True), 1e-9)
    nrm = np.stack([-tan[:, 1], tan[:, 0]], 1)  # (N, 2)
    offs = np.arange(-SNAP_MAX_PX, SNAP_MAX_PX + 0.01, 0.5)  # (K,)
    cand = pts[:, None, :] + offs[None, :, None] * nrm[:, None, :]  # (N, K, 2)
    val = map_coordinates(
        dt, [cand[..., 1].ravel(), cand[..., 0].ravel()], order=1, mode="constant"
    ).reshape(cand.shape[:2])  # (N, K)
    reach = np.maximum(np.maximum(xyw[:, 2] / 2, 2.0), 3.0) * SNAP_REACH  # (N,)
    score = np.where(np.abs(offs)[None] <= reach[:, None], val - 0.05 * np.abs(offs), -np.inf)
    best = np.where(val.max(1) > 0, offs[np.argmax(score, 1)], 0.0)
    best = uniform_filter1d(best, SNAP_SMOOTH, mode="nearest")
    q = pts + best[:, None] * nrm
    on = map_coordinates(mask.astype(np.float32), [q[:, 1], q[:, 0]], order=0, mode="constant")
    on = on > 0
    if on.sum() < 2:
        return None
    q = q[int(np.argmax(on)) : len(on) - int(np.argmax(on[::-1]))]
    r0 = float(map_coordinates(dt, [[q[0, 1]], [q[0, 0]]], order=1)[0])
    r1 = float(map_coordinates(dt, [[q[-1, 1]], [q[-1, 0]]], order=1)[0])
    return extend_to_edge(extend_to_edge(q, mask, True, r0), mask, False, r1)


# --------------------------------------------------------------------------- optimise


def sample_segments(
    knots: np.ndarray, ctrl: np.ndarray, radii: np.ndarray, a: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Every segment's ``SAMPLES`` points and radii, segment by segment: (N·S, 2), (N·S,).

    Segment i runs from knot ``a[i]`` through control point ``ctrl[i]`` to knot ``a[i] + 1``;
    radii below 0.5 px count as 0.5 (as the renderer's minimum width does).
    """
    b = a + 1
    pts = (
        _B[0, None, :, None] * knots[a][:, None]
        + _B[1, None, :, None] * ctrl[:, None]
        + _B[2, None, :, None] * knots[b][:, None]
    )  # (N, S, 2)
    r0, r2 = np.maximum(radii[a], 0.5), np.maximum(radii[b], 0.5)  # (N,)
    rad = r0[:, None] + (r2 - r0)[:, None] * _T[None]  # (N, S)
    return pts.reshape(-1, 2), rad.reshape(-1)


def reach_pairs(
    pts: np.ndarray, rad: np.ndarray, h: int, w: int, margin: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every (segment, pixel) pair whose pixel centre may lie within a segment's radius plus
    ``margin`` of its centreline: segment, x, y (M,) listed segment by segment, row by row,
    and the number of pairs of each segment (N,).

    A superset, found row by row: a point within r + margin of a piece is within
    √((r + margin)² + (piece/2)²) of one of the piece's samples, so each row of a segment takes
    the pixels between the leftmost and rightmost of its samples' discs of that radius. About
    30% fewer pairs than the segment's bounding box, for the same pairs in the band.
    """
    p = pts.reshape(-1, SAMPLES, 2)  # (N, S, 2)
    rs = rad.reshape(-1, SAMPLES)
    n = len(p)
    piece = np.sqrt(((p[:, 1:] - p[:, :-1]) ** 2).sum(-1)).max(1)  # (N,) longest piece
    reach = np.sqrt((rs.max(1) + margin) ** 2 + (piece / 2) ** 2) + 0.5  # (N,)
    y0 = np.maximum(np.floor(p[:, :, 1].min(1) - reach), 0).astype(np.int32)
    y1 = np.minimum(np.ceil(p[:, :, 1].max(1) + reach), h - 1).astype(np.int32)
    nrow = np.maximum(y1 - y0 + 1, 0)  # (N,) rows of each segment (0: off the image)
    of = np.repeat(np.arange(n, dtype=np.int32), nrow)  # (R,) each (segment, row)'s segment
    yy = y0[of] + (np.arange(len(of), dtype=np.int32) - (np.cumsum(nrow) - nrow)[of])  # (R,)
    ps = p[of]  # (R, S, 2)
    dy = (yy + 0.5)[:, None] - ps[:, :, 1]  # (R, S)
    half2 = reach[of, None] ** 2 - dy * dy
    half = np.sqrt(np.maximum(half2, 0))
    xs = ps[:, :, 0]
    lo = np.where(half2 >= 0, xs - half, np.inf).min(1)  # (R,) leftmost reach, continuous px
    hi = np.where(half2 >= 0, xs + half, -np.inf).max(1)
    xlo = np.maximum(np.ceil(lo - 0.5), 0)  # the first pixel whose centre is right of lo
    xhi = np.minimum(np.floor(hi - 0.5), w - 1)
    live = xhi >= xlo
    cnt = np.where(live, xhi - xlo + 1, 0).astype(np.int32)  # (R,) pixels per row
    m = int(cnt.sum())
    # pair k of a row starting at pair f of the list is pixel xlo + (k − f)
    shift = np.where(live, xlo, 0).astype(np.int32) - (np.cumsum(cnt, dtype=np.int32) - cnt)
    x = np.repeat(shift, cnt)
    x += np.arange(m, dtype=np.int32)
    return np.repeat(of, cnt), x, np.repeat(yy, cnt), np.bincount(of, cnt, n).astype(np.int64)


def signed_distance(
    pts: np.ndarray, rad: np.ndarray, counts: np.ndarray, x: np.ndarray, y: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Radius − distance to a segment's swept centreline for pixels listed segment by segment
    (``counts`` per segment, as :func:`reach_pairs` lists them), and which of its S-1 pieces
    is nearest: (M,), (M,). Positive inside the stroke; pixel centres are (x + ½, y + ½)."""
    p = pts.reshape(-1, SAMPLES, 2)  # (N, S, 2)
    rs = rad.reshape(-1, SAMPLES)
    a, ab = p[:, :-1], p[:, 1:] - p[:, :-1]  # (N, S-1, 2)
    inv = 1 / np.maximum((ab * ab).sum(-1), 1e-6)
    per_piece = np.stack(
        [a[..., 0], a[..., 1], ab[..., 0], ab[..., 1], inv, rs[:, :-1], rs[:, 1:] - rs[:, :-1]]
    ).astype(pts.dtype)  # (7, N, S-1)
    cx = (x + 0.5).astype(pts.dtype)
    cy = (y + 0.5).astype(pts.dtype)
    best = np.full(len(x), -np.inf, pts.dtype)
    piece = np.zeros(len(x), np.intp)
    ends = np.cumsum(counts)
    s0 = m0 = 0
    while s0 < len(counts):  # whole segments, about CHUNK pairs at a time: they stay in cache
        s1 = max(int(np.searchsorted(ends, m0 + CHUNK, side="right")), s0 + 1)
        m1 = int(ends[s1 - 1])
        part = slice(m0, m1)
        _nearest_piece(
            per_piece[:, s0:s1], counts[s0:s1], cx[part], cy[part], best[part], piece[part]
        )
        s0, m0 = s1, m1
    return best, piece


def _nearest_piece(
    per_piece: np.ndarray,
    counts: np.ndarray,
    cx: np.ndarray,
    cy: np.ndarray,
    best: np.ndarray,
    piece: np.ndarray,
) -> None:
    """:func:`signed_distance` for one run of whole segments, into ``best`` and ``piece``."""
    for k in range(SAMPLES - 1):
        ax, ay, abx, aby, iv, ra, dr = np.repeat(per_piece[:, :, k], counts, axis=1)  # 7 × (m,)
        apx = cx - ax
        apy = cy - ay
        u = apx * abx  # in place from here
        u += apy * aby
        u *= iv
        np.clip(u, 0, 1, out=u)
        apx -= u * abx
        apy -= u * aby
        apx *= apx
        apy *= apy
        apx += apy
        apx += 1e-8
        dist = np.sqrt(apx, out=apx)
        u *= dr
        u += ra
        u -= dist  # (m,) radius − distance to piece k
        nearer = u > best  # strictly: the first of equal pieces wins, as argmax does
        piece[nearer] = k
        np.maximum(best, u, out=best)


@dataclass(frozen=True)
class _Band:
    """The pairs a refresh keeps, sorted by piece: what every step until the next one uses."""

    px: np.ndarray  # (M,) pixel centre x, px
    py: np.ndarray  # (M,) ... and y
    pixel: np.ndarray  # (M,) which band pixel (index into target)
    target: np.ndarray  # (P,) the glyph at each band pixel, 0 or 1
    piece: np.ndarray  # (Q,) the pieces in the band, as the sample index of their start
    starts: np.ndarray  # (Q,) where each piece's pairs start
    counts: np.ndarray  # (Q,) how many pairs it has
    const: int  # the loss's constant part: solid pixels off the glyph, glyph pixels left out


def _band(pts: np.ndarray, rad: np.ndarray, mask: np.ndarray) -> _Band:
    h, w = mask.shape
    seg, x, y, counts = reach_pairs(pts, rad, h, w, BAND_PX)
    sd, piece = signed_distance(pts, rad, counts, x, y)
    flat = y * w + x
    solid = np.zeros(h * w, bool)
    solid[flat[sd > BAND_PX]] = True
    kept = np.flatnonzero((np.abs(sd) <= BAND_PX) & ~solid[flat])
    q = seg[kept] * SAMPLES + piece[kept]
    # stable, so pairs keep their order within a piece; 16-bit keys sort by radix
    order = np.argsort(q.astype(np.int16) if q.size and q.max() < 2**15 else q, kind="stable")
    kept = kept[order]
    q, flat = q[order], flat[kept]
    starts = np.flatnonzero(np.r_[True, q[1:] != q[:-1]])[: len(q)]  # none for an empty band
    in_band = np.zeros(h * w, bool)
    in_band[flat] = True
    pix = np.flatnonzero(in_band)  # the band's pixels, each once
    lookup = np.zeros(h * w, np.int64)
    lookup[pix] = np.arange(len(pix))
    pixel = lookup[flat]
    ink = mask.reshape(-1)
    const = int((solid & ~ink).sum() + (ink & ~solid).sum() - ink[pix].sum())
    return _Band(
        px=(x[kept] + 0.5).astype(pts.dtype),
        py=(y[kept] + 0.5).astype(pts.dtype),
        pixel=pixel,
        target=ink[pix].astype(pts.dtype),
        piece=q[starts],
        starts=starts,
        counts=np.diff(np.r_[starts, len(q)]),
        const=const,
    )


def _loss_grad(
    pts: np.ndarray, rad: np.ndarray, band: _Band, size: int, want_loss: bool = True
) -> tuple[float, np.ndarray, np.ndarray]:
    """The picture term of the loss, Σ(union − glyph)² / size, and its gradient with respect to
    the samples' points and radii: (N·S, 2), (N·S,).

    ``union`` is 1 − ∏(1 − cov) over a pixel's pairs, ``cov`` the sigmoid of the signed
    distance to the pair's piece over ``SIGMA_PX``; solid pixels are 1 and match the glyph's
    ink or not whatever the strokes do (a constant), pixels outside the band are 0. Without
    ``want_loss`` the loss comes back as NaN (the fit's steps need only the gradient).
    """
    q, cnt = band.piece, band.counts
    if not len(q):  # no stroke edge near the image: nothing to move
        return band.const / size, np.zeros_like(pts), np.zeros_like(rad)
    pa, pb, ra_q = pts[q], pts[q + 1], rad[q]  # (Q, 2), (Q, 2), (Q,)
    ab_q = pb - pa
    len2 = (ab_q * ab_q).sum(1)
    per_piece_values = np.stack(
        [
            pa[:, 0],
            pa[:, 1],
            ab_q[:, 0],
            ab_q[:, 1],
            np.maximum(len2, 1e-6),
            ra_q,
            rad[q + 1] - ra_q,
        ]
    )
    ax, ay, abx, aby, den, ra, dr = np.repeat(per_piece_values, cnt, axis=1)  # 7 × (M,)
    # Every (M,) array below is made in place where it can be, with the operations in the order
    # the formulas in the comments give (the same rounding): allocation is a good part of a step.
    tmp = np.empty_like(ax)
    apx, apy = band.px - ax, band.py - ay
    t = apx * abx  # t = (apx·abx + apy·aby) / den: the projection on the piece, unclamped
    t += np.multiply(apy, aby, out=tmp)
    t /= den
    u = np.clip(t, 0, 1)
    dx = np.subtract(apx, np.multiply(u, abx, out=ax), out=ax)  # dx = apx − u·abx
    dy = np.subtract(apy, np.multiply(u, aby, out=ay), out=ay)
    dist = dx * dx  # dist = √(dx² + dy² + 1e-8)
    dist += np.multiply(dy, dy, out=tmp)
    dist += 1e-8
    np.sqrt(dist, out=dist)
    cov = dist - ra  # cov = 1 / (1 + exp((dist − ra − u·dr) / σ)): sigmoid(sd / σ)
    cov -= np.multiply(u, dr, out=tmp)
    cov /= SIGMA_PX
    np.exp(cov, out=cov)
    cov += 1
    np.divide(1, cov, out=cov)
    c = np.minimum(cov, COV_MAX)
    one_minus_c = np.subtract(1, c, out=c)
    free = np.exp(np.bincount(band.pixel, np.log(one_minus_c))).astype(pts.dtype)  # ∏(1 − c)
    err = 1 - free - band.target
    loss = float((err * err).sum()) + band.const if want_loss else math.nan
    # d loss / d c = 2·err · ∏_{other pairs}(1 − c) = 2·err·free / (1 − c); 0 where capped
    g_sd = (err * free)[band.pixel]  # g_sd = (2/size)·that / (1 − c) · cov·(1 − cov) / σ
    g_sd *= 2 / size
    g_sd /= one_minus_c
    g_sd *= cov
    g_sd *= np.subtract(1, cov, out=tmp)
    g_sd /= SIGMA_PX
    g_sd *= cov <= COV_MAX  # 0 where capped
    nx, ny = np.divide(dx, dist, out=dx), np.divide(dy, dist, out=dy)
    # sd = ra + u·dr − |ap − u·ab|, u the projection clamped to the piece. Through u: the
    # radius term, and n·ab (zero in exact arithmetic, kept to round as autograd did)
    g_t = np.multiply(nx, abx, out=ra)  # g_t = g_sd·(dr + nx·abx + ny·aby)·[u = t] / den
    g_t += dr
    g_t += np.multiply(ny, aby, out=tmp)
    g_t *= g_sd
    g_t *= u == t  # 0 where the clamp holds u
    g_t /= den
    g_su = g_sd * u
    g_abx = g_su * nx  # g_abx = g_sd·u·nx + g_t·(apx − 2·t·abx)
    step = np.multiply(2, t, out=tmp)
    step *= abx
    g_abx += np.multiply(g_t, np.subtract(apx, step, out=step), out=step)
    g_aby = g_su * ny
    step = np.multiply(2, t, out=tmp)
    step *= aby
    g_aby += np.multiply(g_t, np.subtract(apy, step, out=step), out=step)
    if (len2 < 1e-6).any():  # a degenerate piece: its length no longer enters the projection
        flat_piece = np.repeat(len2 < 1e-6, cnt)
        g_abx = np.where(flat_piece, g_su * nx + g_t * apx, g_abx)
        g_aby = np.where(flat_piece, g_su * ny + g_t * apy, g_aby)
    g_apx = np.multiply(g_t, abx, out=apx)  # g_apx = g_t·abx − g_sd·nx
    g_apx -= np.multiply(g_sd, nx, out=tmp)
    g_apy = np.multiply(g_t, aby, out=apy)
    g_apy -= np.multiply(g_sd, ny, out=tmp)

    def per_piece(v: np.ndarray) -> np.ndarray:
        return np.add.reduceat(v, band.starts)  # (Q,)

    gbx, gby, grb = per_piece(g_abx), per_piece(g_aby), per_piece(g_su)
    # a piece is listed once, so q and q + 1 are each without repeats: plain indexing adds
    g_pts = np.zeros_like(pts)
    g_rad = np.zeros_like(rad)
    g_pts[q] = -np.stack([per_piece(g_apx) + gbx, per_piece(g_apy) + gby], 1)
    g_pts[q + 1] += np.stack([gbx, gby], 1)
    g_rad[q] = per_piece(g_sd) - grb
    g_rad[q + 1] += grb
    return loss / size, g_pts, g_rad


def _flatten(strokes: Strokes) -> tuple[list, list, list, list]:
    """Knots (shared by consecutive segments of a stroke), their widths, control points, and
    each segment's first knot."""
    knots, widths, ctrl, seg_a = [], [], [], []
    for st in strokes.strokes:
        knots.append(st.segments[0].p0)
        widths.append(st.segments[0].w0)
        for g in st.segments:
            seg_a.append(len(knots) - 1)
            ctrl.append(g.p1)
            knots.append(g.p2)
            widths.append(g.w1)
    return knots, widths, ctrl, seg_a


def objective(
    knots: np.ndarray,
    ctrl: np.ndarray,
    radii: np.ndarray,
    a: np.ndarray,
    band: _Band,
    size: int,
    start: tuple[np.ndarray, np.ndarray],
    want_loss: bool = True,
) -> tuple[float, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The fit's loss and its gradient with respect to knots (K, 2), radii (K,) and control
    points (N, 2): the picture term plus ``PULL`` × the mean squared move from ``start``
    (knots, control points); without ``want_loss``, NaN for the loss."""
    pts, rad = sample_segments(knots, ctrl, radii, a)
    loss, g_pts, g_rad = _loss_grad(pts, rad, band, size, want_loss)
    g_pts = g_pts.reshape(-1, SAMPLES, 2)  # (N, S, 2)
    g_rad = g_rad.reshape(-1, SAMPLES)
    b = a + 1  # a segment's knots: a and b are each without repeats, so indexing adds
    g_knots = np.zeros_like(knots)
    g_knots[a] = np.einsum("s,nsd->nd", _B[0], g_pts)
    g_knots[b] += np.einsum("s,nsd->nd", _B[2], g_pts)
    g_ctrl = np.einsum("s,nsd->nd", _B[1], g_pts)
    g_radii = np.zeros_like(radii)  # the 0.5 px floor passes no gradient below it
    g_radii[a] = (g_rad * (1 - _T)).sum(1) * (radii[a] >= 0.5)
    g_radii[b] += (g_rad * _T).sum(1) * (radii[b] >= 0.5)
    k0, c0 = start
    if want_loss:
        loss += PULL * (float(((knots - k0) ** 2).mean()) + float(((ctrl - c0) ** 2).mean()))
    g_knots += PULL * 2 * (knots - k0) / knots.size
    g_ctrl += PULL * 2 * (ctrl - c0) / ctrl.size
    return loss, (g_knots, g_radii, g_ctrl)


def _adam_step(params, grads, moments, step: int, lr: float, b1=0.9, b2=0.999, eps=1e-8) -> None:
    """One Adam update in place (Kingma & Ba)."""
    for p, g, (m, v) in zip(params, grads, moments, strict=True):
        m *= b1
        m += (1 - b1) * g
        v *= b2
        v += (1 - b2) * g * g
        p -= (lr / (1 - b1**step)) * m / (np.sqrt(v / (1 - b2**step)) + eps)


def fit_strokes(strokes: Strokes, mask: np.ndarray, iters: int = ITERS) -> Strokes:
    """The strokes' geometry optimised against the boolean ink ``mask`` (H, W) in their px.

    A segment's start is taken to be the previous segment's end within a stroke (calli's
    strokes are continuous), so strokes stay unbroken. Number and order are kept. One thread,
    NumPy only.
    """
    knots, widths, ctrl, seg_a = _flatten(strokes)
    if not ctrl or iters <= 0:
        return strokes
    mask = np.asarray(mask, bool)
    start = np.array(knots, F32), np.array(ctrl, F32)  # (K, 2), (N, 2)
    kk, cc = start[0].copy(), start[1].copy()
    rr = np.array(widths, F32) / 2  # (K,) radii
    a = np.array(seg_a)
    params = [kk, rr, cc]
    moments = [(np.zeros_like(p), np.zeros_like(p)) for p in params]
    for it in range(iters):
        if it % ITERS == 0:  # once in the default 8 steps; a longer fit finds it again
            band = _band(*sample_segments(kk, cc, rr, a), mask)
        _, grads = objective(kk, cc, rr, a, band, mask.size, start, want_loss=False)
        lr = LR_PX + (LR_END - LR_PX) * it / max(iters - 1, 1)
        _adam_step(params, grads, moments, it + 1, lr)
    rn = np.maximum(rr, 0.5)
    out, i = [], 0
    for st in strokes.strokes:
        segs = []
        for _ in st.segments:
            ia, ib = int(a[i]), int(a[i]) + 1
            segs.append(
                Segment(
                    (float(kk[ia, 0]), float(kk[ia, 1])),
                    (float(cc[i, 0]), float(cc[i, 1])),
                    (float(kk[ib, 0]), float(kk[ib, 1])),
                    float(2 * rn[ia]),
                    float(2 * rn[ib]),
                )
            )
            i += 1
        out.append(Stroke(tuple(segs)))
    return replace(strokes, strokes=tuple(out))
