"""Quadratic Bézier maths shared by every stage: sampling, arc length, polylines, fitting.

Arrays of segments are (N, 8): x0, y0, x1, y1, x2, y2, w0, w1 (px, full widths).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace as dc_replace

import numpy as np

from calli.formats import Canvas, Segment, Stroke, Strokes


def quad_bezier(p0, p1, p2, t):
    """(1−t)²·p0 + 2(1−t)t·p1 + t²·p2, broadcast as given: numpy arrays or torch tensors.

    The one place calli evaluates a quadratic Bézier; callers shape ``t`` for broadcasting.
    """
    u = 1.0 - t
    return u * u * p0 + 2.0 * u * t * p1 + t * t * p2


def bezier_points(p0, p1, p2, t: np.ndarray) -> np.ndarray:
    """Points of the quadratic Bézier at parameters t. p* are (..., 2); returns (..., len(t), 2)."""
    p0, p1, p2 = (np.asarray(p, dtype=float)[..., None, :] for p in (p0, p1, p2))
    return quad_bezier(p0, p1, p2, np.asarray(t, dtype=float)[:, None])


def arc_length(p0, p1, p2, n: int = 32) -> float:
    pts = bezier_points(p0, p1, p2, np.linspace(0.0, 1.0, n + 1))
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())


def segment_array(stroke: Stroke) -> np.ndarray:
    """(N, 8) array of a stroke's segments."""
    return np.array([[*s.p0, *s.p1, *s.p2, s.w0, s.w1] for s in stroke.segments], dtype=float)


def _sample_segments(a: np.ndarray, step: np.ndarray, opens: np.ndarray) -> np.ndarray:
    """Points along segments (N, 8) about ``step`` (N,) apart: (M, 3) of x, y, full width.

    A segment that does not open a stroke (``opens`` False) skips its first point, the joint
    it shares with the one before.
    """
    return _sample_owned(a, step, opens)[0]


def _sample_owned(
    a: np.ndarray, step: np.ndarray, opens: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_sample_segments`, and the (M,) segment each point lies on."""
    p0, p1, p2 = a[:, None, 0:2], a[:, None, 2:4], a[:, None, 4:6]  # (N, 1, 2)
    tt = np.linspace(0.0, 1.0, 17)[None, :, None]  # arc length from 16 chords, as arc_length
    pts = quad_bezier(p0, p1, p2, tt)  # (N, 17, 2)
    length = np.linalg.norm(np.diff(pts, axis=1), axis=2).sum(1)  # (N,)
    n = np.maximum(2, np.ceil(length / np.maximum(step, 1e-3)).astype(int) + 1)  # (N,)
    seg = np.repeat(np.arange(len(n)), n)  # (M0,)
    first = np.cumsum(n) - n
    t = (np.arange(len(seg)) - first[seg]) / (n[seg] - 1)  # (M0,) 0..1 within each segment
    keep = opens[seg] | (t > 0)
    seg, t = seg[keep], t[keep][:, None]
    xy = quad_bezier(a[seg, 0:2], a[seg, 2:4], a[seg, 4:6], t)
    w = a[seg, 6:7] + (a[seg, 7:8] - a[seg, 6:7]) * t
    return np.column_stack([xy, w]), seg


def _segment_rows(strokes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every segment of a sequence of strokes as one (N, 8) array (:func:`segment_array`'s
    rows), how many each stroke has, and which of them opens a stroke: (N, 8), (S,), (N,)."""
    n = np.array([len(st.segments) for st in strokes], dtype=np.int64)
    a = np.array([[*g.p0, *g.p1, *g.p2, g.w0, g.w1] for st in strokes for g in st.segments], float)
    opens = np.zeros(len(a), bool)
    opens[(np.cumsum(n) - n)[n > 0]] = True
    return a.reshape(-1, 8), n, opens


def sample_straight(pts: np.ndarray, width: float, step_px: float = 1.0) -> np.ndarray:
    """What :func:`sample_stroke` gives for a polyline (M ≥ 2, 2) drawn as straight segments
    of one full width (each segment's control point at its middle), without building them."""
    p = np.asarray(pts, dtype=float)[:, :2]
    a, b = p[:-1], p[1:]
    w = np.full((len(a), 1), float(width))
    seg = np.hstack([a, (a + b) / 2, b, w, w])
    opens = np.zeros(len(seg), bool)
    opens[0] = True
    return _sample_segments(seg, np.full(len(seg), float(step_px)), opens)


def sample_strokes(strokes: tuple[Stroke, ...] | list[Stroke], step_px: float = 1.0) -> list:
    """:func:`sample_stroke` of each stroke, all in one pass: the same points, bit for bit."""
    a, n, opens = _segment_rows(strokes)
    if not len(a):
        return [np.zeros((0, 3)) for _ in strokes]
    pts, seg = _sample_owned(a, np.full(len(a), float(step_px)), opens)
    owner = np.repeat(np.arange(len(n)), n)[seg]
    return np.split(pts, np.searchsorted(owner, np.arange(1, len(n))))


def sample_stroke(stroke: Stroke, step_px: float = 1.0) -> np.ndarray:
    """Points along a stroke about ``step_px`` apart: (M, 3) of x, y, full width (px).

    Widths vary linearly in t within a segment. Consecutive segments share their joint once.
    All segments at once: a stroke from the decomposer has one short segment per model step.
    """
    if not stroke.segments:
        return np.zeros((0, 3))
    a = segment_array(stroke)  # (N, 8)
    opens = np.zeros(len(a), bool)
    opens[0] = True
    return _sample_segments(a, np.full(len(a), float(step_px)), opens)


def ink_distance(mask: np.ndarray) -> np.ndarray:
    """Each ink pixel's exact Euclidean distance to the nearest background pixel of the mask,
    0 off the ink: (H, W) float64, equal to scipy's ``distance_transform_edt`` in about a fifth
    of its time. OpenCV's exact transform is right only to float32 rounding, and which rounding
    depends on how many threads OpenCV runs; the squared distance between pixel centres is a
    whole number, so rounding it gives the same exact distance whatever the thread count."""
    import cv2

    m = np.asarray(mask).astype(np.uint8)
    d = cv2.distanceTransform(m, cv2.DIST_L2, cv2.DIST_MASK_PRECISE).astype(np.float64)
    return np.sqrt(np.rint(d * d, out=d), out=d)


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two boolean masks (1 when both are empty)."""
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else 1.0


def resample_polyline(pts: np.ndarray, step_px: float) -> np.ndarray:
    """Resample a polyline (M, D ≥ 2) at equal arc length; extra columns are interpolated."""
    pts = np.asarray(pts, dtype=float)
    if len(pts) < 2:
        return pts.copy()
    # np.linalg.norm(np.diff(...), axis=1), np.r_[0, cumsum] and np.linspace(0, d[-1], n),
    # written out: the same arithmetic without their overhead (this runs for every stroke)
    step = pts[1:, :2] - pts[:-1, :2]
    d = np.empty(len(pts))
    d[0] = 0.0
    np.cumsum(np.sqrt(np.add.reduce(step * step, axis=1)), out=d[1:])
    total = float(d[-1])
    if total <= 0:
        return pts[:1].copy()
    n = max(2, math.ceil(total / step_px) + 1)
    s = np.arange(n, dtype=float)
    s *= total / (n - 1)
    s[-1] = total
    return np.stack([np.interp(s, d, pts[:, k]) for k in range(pts.shape[1])], axis=1)


def _solve_control(pts: np.ndarray, t: np.ndarray, p0: np.ndarray, p2: np.ndarray) -> np.ndarray:
    u = 1 - t
    a = 2 * u * t
    rhs = pts - (u * u)[:, None] * p0 - (t * t)[:, None] * p2
    denom = float(a @ a)
    return (a @ rhs) / denom if denom > 1e-12 else (p0 + p2) / 2


def fit_quadratic(
    pts: np.ndarray, iterations: int = 2
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Least-squares quadratic Bézier through a polyline (M, 2) with fixed end points.

    Starts from chord-length parameters and re-projects each point onto the curve a few times
    (the usual alternating fit). Returns p0, p1, p2 and the largest distance from a polyline
    point to the curve.
    """
    pts = np.asarray(pts, dtype=float)[:, :2]
    p0, p2 = pts[0], pts[-1]
    if len(pts) < 3:
        return p0, (p0 + p2) / 2, p2, 0.0
    d = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))]
    t = d / d[-1] if d[-1] > 0 else np.linspace(0, 1, len(pts))
    dense_t = np.linspace(0.0, 1.0, min(4 * len(pts) + 16, 192))
    for _ in range(iterations + 1):
        p1 = _solve_control(pts, t, p0, p2)
        curve = bezier_points(p0, p1, p2, dense_t)
        dist = np.linalg.norm(pts[:, None, :] - curve[None, :, :], axis=2)  # (M, K)
        t = dense_t[np.argmin(dist, axis=1)]
    return p0, p1, p2, float(dist.min(axis=1).max())


def polyline_to_stroke(pts: np.ndarray, widths: np.ndarray, tol_px: float = 1.0) -> Stroke:
    """Fit a polyline with per-point full widths by consecutive quadratic Béziers.

    Splits recursively at the worst point until every piece fits within ``tol_px``.
    """
    pts = np.asarray(pts, dtype=float)
    widths = np.asarray(widths, dtype=float)
    if len(pts) == 1:
        pts = np.vstack([pts, pts + [0.5, 0.0]])
        widths = np.r_[widths, widths]
    segs: list[Segment] = []

    def rec(i: int, j: int) -> None:
        p0, p1, p2, err = fit_quadratic(pts[i : j + 1])
        if err <= tol_px or j - i < 4:
            segs.append(
                Segment(tuple(p0), tuple(p1), tuple(p2), float(widths[i]), float(widths[j]))
            )
            return
        # Split at the point farthest from the chord: corners end up as segment joints.
        chord = pts[j] - pts[i]
        rel = pts[i + 1 : j] - pts[i]
        nrm = np.hypot(*chord)
        dist = (
            np.abs(chord[0] * rel[:, 1] - chord[1] * rel[:, 0]) / nrm
            if nrm > 0
            else np.hypot(rel[:, 0], rel[:, 1])
        )
        k = i + 1 + int(np.argmax(dist))
        rec(i, k)
        rec(k, j)

    rec(0, len(pts) - 1)
    return Stroke(tuple(segs))


def transform_stroke(
    stroke: Stroke, scale: float = 1.0, dx: float = 0.0, dy: float = 0.0
) -> Stroke:
    """A stroke scaled about the origin, then moved by (dx, dy); widths scale with it."""

    def mv(p):
        return (p[0] * scale + dx, p[1] * scale + dy)

    return Stroke(
        tuple(
            dc_replace(s, p0=mv(s.p0), p1=mv(s.p1), p2=mv(s.p2), w0=s.w0 * scale, w1=s.w1 * scale)
            for s in stroke.segments
        )
    )


def translate(stroke: Stroke, dx: float, dy: float) -> Stroke:
    """A stroke moved by (dx, dy) px."""
    return transform_stroke(stroke, 1.0, dx, dy)


STAMP_SHIFT = 4  # fractional bits of the disc centres and radii cv2 draws (1/16 px)


def stamp_discs(img: np.ndarray, xyw: np.ndarray, scale: float = 1.0, value=1) -> None:
    """Fill a disc of full width w at every (x, y, w) of ``xyw`` (px, pixel centres at i + 0.5)
    onto ``img``, scaled by ``scale``: the one place calli stamps a centreline's discs."""
    import cv2

    one = 1 << STAMP_SHIFT
    colour = value if isinstance(value, tuple) else (value,) * 3
    for x, y, w in np.asarray(xyw, float)[:, :3]:
        r = max(w * scale / 2.0, 0.5)
        centre = (round((x * scale - 0.5) * one), round((y * scale - 0.5) * one))
        cv2.circle(img, centre, round(r * one), colour, -1, cv2.LINE_8, STAMP_SHIFT)


def _stamps(strokes: Strokes) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The discs :func:`strokes_mask` stamps, in cv2's fixed point (``STAMP_SHIFT`` bits):
    centre x, y, radius, and the index in ``strokes.strokes`` of each one's stroke: 4 × (M,)."""
    a, n, opens = _segment_rows(strokes.strokes)
    if not len(a):
        return tuple(np.zeros(0, np.int64) for _ in range(4))
    one = 1 << STAMP_SHIFT
    # every stroke's samples at once, each stroke at its own step
    first = np.cumsum(n) - n
    widths = [a[f : f + k, 6] for f, k in zip(first, n, strict=True)]
    step = np.repeat([max(1.0, 0.2 * _median(w)) if len(w) else 1.0 for w in widths], n)
    xyw, seg = _sample_owned(a, step, opens)
    owner = np.repeat(np.arange(len(n)), n)[seg]
    cx = np.round((xyw[:, 0] - 0.5) * one).astype(np.int64)
    cy = np.round((xyw[:, 1] - 0.5) * one).astype(np.int64)
    rr = np.round(np.maximum(xyw[:, 2] / 2.0, 0.5) * one).astype(np.int64)
    return cx, cy, rr, owner


def _median(v: np.ndarray) -> float:
    """``np.median`` of a 1-D array, without its overhead (the same middle, the same mean)."""
    s = np.sort(v)
    k = len(s) // 2
    return float(s[k]) if len(s) % 2 else float((s[k - 1] + s[k]) / 2.0)


def _stamp(img: np.ndarray, cx, cy, rr) -> None:
    import cv2

    for x, y, r in zip(cx.tolist(), cy.tolist(), rr.tolist(), strict=True):
        cv2.circle(img, (x, y), r, 1, -1, cv2.LINE_8, STAMP_SHIFT)


def strokes_mask(strokes: Strokes, shape: tuple[int, int] | None = None) -> np.ndarray:
    """The pixels whose centres lie inside the strokes' discs: (H, W) bool at the canvas size.

    A fast 1× twin of ``calli.render.ink(strokes) > 0.5`` (no supersampling), for decisions made
    inside the decomposer: the discs are stamped ``0.4`` radii apart along each stroke (their
    union's edge then wavers by 2 % of a radius), with the pixel maths done in numpy.
    """
    h, w = shape or (strokes.canvas.height_px, strokes.canvas.width_px)
    img = np.zeros((h, w), np.uint8)
    cx, cy, rr, _ = _stamps(strokes)
    _stamp(img, cx, cy, rr)
    return img > 0


def stroke_masks(
    strokes: Strokes, shape: tuple[int, int] | None = None
) -> list[tuple[tuple[slice, slice], np.ndarray]]:
    """Each stroke's own :func:`strokes_mask`, cut to the box of pixels it can reach: per stroke
    ((rows, columns), bool crop), the crop empty for a stroke with no segments. The same
    pixels as stamping each stroke alone on the whole canvas, a fraction of the work."""
    h, w = shape or (strokes.canvas.height_px, strokes.canvas.width_px)
    cx, cy, rr, owner = _stamps(strokes)
    out = []
    for i in range(len(strokes.strokes)):
        on = owner == i
        if not on.any():
            out.append(((slice(0, 0), slice(0, 0)), np.zeros((0, 0), bool)))
            continue
        x, y, r = cx[on], cy[on], rr[on]
        x0 = min(max(int(((x - r) >> STAMP_SHIFT).min()) - 1, 0), w)
        y0 = min(max(int(((y - r) >> STAMP_SHIFT).min()) - 1, 0), h)
        x1 = max(min(int(((x + r) >> STAMP_SHIFT).max()) + 2, w), x0)
        y1 = max(min(int(((y + r) >> STAMP_SHIFT).max()) + 2, h), y0)
        crop = np.zeros((y1 - y0, x1 - x0), np.uint8)
        _stamp(crop, x - (x0 << STAMP_SHIFT), y - (y0 << STAMP_SHIFT), r)
        out.append(((slice(y0, y1), slice(x0, x1)), crop > 0))
    return out


class StrokePixels:
    """:func:`stroke_masks` and :func:`strokes_mask` remembered, for one canvas shape.

    The finish asks for the pixels of mostly the same strokes several times over (prune, the ink
    guarantee, the coverage): each stroke's crop is stamped once, the first time it is asked for,
    and the union of the same strokes is stamped once. Strokes are known by identity, as the
    finish hands the same objects from step to step (hashing a stroke's floats would cost a
    tenth of stamping it); one rebuilt equal elsewhere is stamped again, to the same pixels (a
    stroke's discs depend on it alone, not on the strokes stamped with it). Each stroke seen
    is kept, so that its id stays its own.
    """

    def __init__(self, shape: tuple[int, int]) -> None:
        self.shape = shape
        self._crops: dict[int, tuple[Stroke, tuple[slice, slice], np.ndarray]] = {}
        self._unions: dict[tuple[int, ...], tuple[tuple[Stroke, ...], np.ndarray]] = {}

    def crops(self, strokes: Sequence[Stroke]) -> list[tuple[tuple[slice, slice], np.ndarray]]:
        """:func:`stroke_masks` of ``strokes`` on this shape: per stroke ((rows, columns), crop)."""
        new = list({id(s): s for s in strokes if id(s) not in self._crops}.values())
        if new:
            h, w = self.shape
            done = stroke_masks(Strokes(Canvas(w, h), tuple(new)), self.shape)
            for s, (box, crop) in zip(new, done, strict=True):
                self._crops[id(s)] = (s, box, crop)
        return [self._crops[id(s)][1:] for s in strokes]

    def mask(self, strokes: Sequence[Stroke]) -> np.ndarray:
        """:func:`strokes_mask` of ``strokes`` on this shape, a fresh array: the known strokes'
        crops, and the others stamped together on the whole canvas (cheaper than a crop each)."""
        key = tuple(id(s) for s in strokes)
        if key in self._unions:
            return self._unions[key][1].copy()
        new = tuple(s for s in strokes if id(s) not in self._crops)
        h, w = self.shape
        out = (
            strokes_mask(Strokes(Canvas(w, h), new), self.shape)
            if new
            else np.zeros(self.shape, bool)
        )
        for s in strokes:
            if id(s) in self._crops:
                _, box, crop = self._crops[id(s)]
                out[box] |= crop
        self._unions[key] = (tuple(strokes), out)
        return out.copy()


def strokes_bbox(strokes: Strokes) -> tuple[float, float, float, float]:
    """x0, y0, x1, y1 of all control points, widened by half the widths."""
    arrs = [segment_array(s) for s in strokes.strokes if s.segments]
    if not arrs:
        return (0.0, 0.0, 0.0, 0.0)
    a = np.concatenate(arrs)
    xs, ys = a[:, [0, 2, 4]], a[:, [1, 3, 5]]
    h = a[:, 6:8].max() / 2
    return (xs.min() - h, ys.min() - h, xs.max() + h, ys.max() + h)


#: Longest false break joined, as a fraction of the canvas width.
MAX_GAP = 0.12
#: Least cosine between the stroke's end direction, the gap and the next stroke's start.
MIN_COS = 0.6


def end_direction(xy: np.ndarray, at_end: bool, span: int = 6) -> np.ndarray:
    """Unit direction of a polyline at its end (heading out) or its start (heading in)."""
    d = xy[-1] - xy[max(0, len(xy) - 1 - span)] if at_end else xy[min(span, len(xy) - 1)] - xy[0]
    return d / max(float(np.hypot(*d)), 1e-9)


def bridge(a: Stroke, b: Stroke) -> tuple[Segment, ...]:
    """The straight segment from the end of ``a`` to the start of ``b`` (none if they touch)."""
    s, t = a.segments[-1], b.segments[0]
    if math.hypot(s.p2[0] - t.p0[0], s.p2[1] - t.p0[1]) <= 1e-6:
        return ()
    mid = ((s.p2[0] + t.p0[0]) / 2, (s.p2[1] + t.p0[1]) / 2)
    return (Segment(s.p2, mid, t.p0, s.w1, t.w0),)


def join_false_breaks(strokes: Strokes, mask: np.ndarray) -> Strokes:
    """Merge consecutive strokes whose gap lies in the ink and whose directions agree."""
    if len(strokes.strokes) < 2:
        return strokes
    import cv2

    dist = cv2.distanceTransform(mask.astype(np.uint8), cv2.DIST_L2, 5)
    w = strokes.canvas.width_px
    out = [strokes.strokes[0]]
    for nxt in strokes.strokes[1:]:
        a, b = sample_stroke(out[-1], 1.0), sample_stroke(nxt, 1.0)
        p, q = a[-1, :2], b[0, :2]
        gap = q - p
        n = float(np.hypot(*gap))
        da, db = end_direction(a[:, :2], True), end_direction(b[:, :2], False)
        if n <= MAX_GAP * w:
            g = gap / n if n > 1e-6 else da
            ok_dir = (da @ g) >= MIN_COS and (g @ db) >= MIN_COS if n > 2 else (da @ db) >= MIN_COS
            t = np.linspace(0, 1, max(2, int(n) + 1))[:, None]
            line = p + t * gap
            xi = np.clip(np.round(line[:, 0]).astype(int), 0, mask.shape[1] - 1)
            yi = np.clip(np.round(line[:, 1]).astype(int), 0, mask.shape[0] - 1)
            if ok_dir and bool((dist[yi, xi] >= 1.0).all()):
                segs = out[-1].segments + bridge(out[-1], nxt) + nxt.segments
                out[-1] = Stroke(segs)
                continue
        out.append(nxt)
    return dc_replace(strokes, strokes=tuple(out))
