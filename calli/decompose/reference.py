"""Known characters: the reference strokes of hanzi-writer-data registered onto the glyph.

When the character is known (a font converter asked for it, or the user said ``--char``), its
stroke count and order are not a guess: :mod:`calli.refdata` has them. This method keeps them and
takes only the geometry from the glyph, in the working canvas of
:mod:`calli.decompose.preprocess`:

1. **Place.** The reference's outline box (hanzi-writer units, y up) is mapped onto the ink's
   bounding box, x and y scaled apart. The medians are resampled every ~2 px.
2. **Global affine.** Iterative closest points against the glyph's skeleton, both ways: each
   reference point pulls toward the nearest skeleton pixel *of a similar direction* (the
   skeleton's local direction from its second moments; four overlapping direction bins,
   ``DIR_TOL_DEG`` either side, each with its own k-d tree), and each skeleton pixel pulls the
   nearest reference point. Pairs farther than ``TRIM_K`` × the median distance are dropped.
   ``GLOBAL_ITERS`` rounds.
3. **Smooth warp, coarse to fine.** The same pairs (the reverse ones direction-aware too, and
   trimmed no tighter than σ) give displacement samples; each point moves by their
   Gaussian-weighted mean (σ in ``WARP_SIGMAS``, ``WARP_ITERS`` rounds each), shrunk toward no
   move where samples are few (``WARP_PRIOR``). This is what lets a component drawn wider or
   lower in another font move on its own while neighbouring strokes move together.
4. **Per stroke.** Each stroke gets its own small affine map (ridge-regularised toward no
   change, ``STROKE_RIDGE``) from its points' direction-aware nearest skeleton pixels within
   ``STROKE_REACH`` stroke widths. ``STROKE_ITERS`` rounds.
5. **Finish.** Each polyline is moved onto the medial axis and continued to the ink's edge
   (:func:`calli.decompose.fit.snap_to_axis`), then all strokes are optimised against the ink
   (:func:`calli.decompose.fit.fit_strokes`). Count and order stay the reference's.
6. **Confidence.** ``ink_covered``: the share of ink pixels the strokes draw (1 px wider);
   ``on_ink_min``: the least share of one stroke's centreline that lies on ink; ``residual_px``:
   the mean distance of the registered reference points to the skeleton (working px, 256 wide);
   ``crowding``: all strokes' drawn area over the area any of them draws. Below
   ``MIN_INK_COVERED`` or ``MIN_ON_INK``, or above ``MAX_RESIDUAL_PX`` or ``MAX_CROWDING``, the
   glyph falls back to the default method (``spec.DEFAULT_METHOD``) and
   ``extra["reference"]["fallback"]`` says why; so does a character the data lacks (``"no
   reference"``), without a warning.

The thresholds were set on 40 ``train_5000`` characters rendered in each of AR PL KaitiM GB,
AR PL UMing, Noto Serif CJK SC and Noto Sans CJK SC, each registered once with its own
reference and once with another character's (never on a benchmark character). Over those 160
right and 160 wrong registrations the right ones had ink covered ≥ 0.91, a stroke on ink
≥ 0.52 and residual ≤ 2.4 px; the thresholds let 1 right one fall back and accept 1–6 % of the
wrong ones. ``crowding`` (all strokes' drawn area over the area any draws; ≤ 1.29 on 96 right
registrations, up to 5.7 on wrong ones) catches a many-stroke reference squeezed onto a simple
glyph. A wrong character that passes draws that character's strokes: ``--char`` is trusted.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from calli.formats import Canvas, Segment, Stroke, Strokes
from calli.geometry import ink_distance

GLOBAL_ITERS = 12
STROKE_ITERS = 6
DIR_TOL_DEG = 35.0
TRIM_K = 3.0
STROKE_REACH = 0.9  # per stroke: pairs within this many stroke widths (at least 4 px)
STROKE_RIDGE = 4.0  # per stroke: weight of "no change", in points
STEP_PX = 2.0
WARP_SIGMAS = (32.0, 16.0, 8.0)  # px
WARP_ITERS = 3
WARP_PRIOR = 2.0
WARP_CELL_PX = 4
MIN_INK_COVERED = 0.88
MIN_ON_INK = 0.40
MAX_RESIDUAL_PX = 2.2
MAX_CROWDING = 1.6
METHOD = "reference+fit"


@dataclass(frozen=True)
class Confidence:
    ink_covered: float  # share of ink pixels drawn by the strokes
    on_ink_min: float  # least share of one stroke's centreline on ink
    residual_px: float  # mean distance of registered reference points to the skeleton
    crowding: float  # drawn area summed over strokes / area drawn by any: > 1 where they overlap

    def problem(self) -> str | None:
        """Why this registration is not trusted, or None."""
        if self.ink_covered < MIN_INK_COVERED:
            return f"ink covered {self.ink_covered:.2f} < {MIN_INK_COVERED}"
        if self.on_ink_min < MIN_ON_INK:
            return f"a stroke only {self.on_ink_min:.2f} on ink < {MIN_ON_INK}"
        if self.residual_px > MAX_RESIDUAL_PX:
            return f"residual {self.residual_px:.1f} px > {MAX_RESIDUAL_PX}"
        if self.crowding > MAX_CROWDING:
            return f"strokes on top of each other ({self.crowding:.2f} > {MAX_CROWDING})"
        return None

    def as_dict(self) -> dict:
        return {
            "ink_covered": round(self.ink_covered, 4),
            "on_ink_min": round(self.on_ink_min, 4),
            "residual_px": round(self.residual_px, 3),
            "crowding": round(self.crowding, 3),
        }


# --------------------------------------------------------------------------- the glyph's axis


@dataclass(frozen=True, eq=False)
class Axis:
    """The glyph's skeleton with nearest-point lookups, all in continuous px."""

    mask: np.ndarray  # (H, W) bool ink
    dt: np.ndarray  # (H, W) distance transform of the ink
    pts: np.ndarray  # (K, 2) skeleton pixel centres
    theta: np.ndarray  # (K,) their line directions, rad in [0, π)
    tree: object  # cKDTree over pts
    trees: tuple  # per direction bin: (cKDTree, its points)
    bins: np.ndarray  # (4,) bin centre angles, rad in [0, π)


def _orientation(skel: np.ndarray, rr: np.ndarray, cc: np.ndarray, win: int = 9) -> np.ndarray:
    """The local line direction (rad in [0, π)) at the skeleton pixels (rr, cc), from the
    skeleton's second moments over a ``win``-pixel window."""
    from scipy.ndimage import uniform_filter

    h, w = skel.shape
    yy = np.arange(h, dtype=np.float32)[:, None]
    xx = np.arange(w, dtype=np.float32)[None, :]
    s = skel.astype(np.float32)
    m = lambda a: uniform_filter(a, win, mode="constant")[rr, cc]  # noqa: E731
    m0 = np.maximum(m(s), 1e-6)
    mx, my = m(s * xx) / m0, m(s * yy) / m0
    cxx, cyy = m(s * xx * xx) / m0 - mx**2, m(s * yy * yy) / m0 - my**2
    cxy = m(s * xx * yy) / m0 - mx * my
    return np.mod(0.5 * np.arctan2(2 * cxy, cxx - cyy), np.pi)


def glyph_axis(mask: np.ndarray) -> Axis:
    from scipy.spatial import cKDTree

    from calli.decompose.skeleton_graph import clean_mask
    from calli.pixels import skeletonize

    m = clean_mask(mask)
    if not m.any():
        m = mask
    dt = ink_distance(m)
    skel = skeletonize(m)
    if not skel.any():
        skel = m.copy()
    rr, cc = np.nonzero(skel)
    pts = np.column_stack([cc, rr]).astype(float) + 0.5
    theta = _orientation(skel, rr, cc)
    bins = np.arange(4) * np.pi / 4
    tol = np.radians(DIR_TOL_DEG)
    trees = []
    for b in bins:
        sub = np.abs(np.mod(theta - b + np.pi / 2, np.pi) - np.pi / 2) <= tol
        sub_pts = pts[sub] if sub.any() else pts
        trees.append((cKDTree(sub_pts), sub_pts))
    return Axis(m, dt, pts, theta, cKDTree(pts), tuple(trees), bins)


def nearest_any(axis: Axis, p: np.ndarray) -> np.ndarray:
    """For points, the nearest skeleton pixel centre."""
    return axis.pts[axis.tree.query(p)[1]]


def _bin_of(angle: np.ndarray, bins: np.ndarray) -> np.ndarray:
    diff = np.abs(np.mod(angle[:, None] - bins[None] + np.pi / 2, np.pi) - np.pi / 2)
    return np.argmin(diff, axis=1)


def reverse_oriented(axis: Axis, p: np.ndarray, tangent_angle: np.ndarray) -> np.ndarray:
    """For each skeleton pixel, the index of the nearest point of a similar direction."""
    from scipy.spatial import cKDTree

    out = np.zeros(len(axis.pts), int)
    pb, sb = _bin_of(tangent_angle, axis.bins), _bin_of(axis.theta, axis.bins)
    for k in range(len(axis.bins)):
        sel, cand = sb == k, np.nonzero(pb == k)[0]
        if not sel.any():
            continue
        if len(cand) == 0:
            cand = np.arange(len(p))
        out[sel] = cand[cKDTree(p[cand]).query(axis.pts[sel])[1]]
    return out


def nearest_oriented(axis: Axis, p: np.ndarray, tangent_angle: np.ndarray) -> np.ndarray:
    """For points with line directions (rad), the nearest skeleton pixel of a similar direction."""
    diff = np.abs(np.mod(tangent_angle[:, None] - axis.bins[None] + np.pi / 2, np.pi) - np.pi / 2)
    which = np.argmin(diff, axis=1)
    out = np.empty_like(p)
    for k, (tree, sub_pts) in enumerate(axis.trees):
        sel = which == k
        if sel.any():
            out[sel] = sub_pts[tree.query(p[sel])[1]]
    return out


# --------------------------------------------------------------------------- registration


def _resample(pts: np.ndarray, step: float) -> np.ndarray:
    from calli.geometry import resample_polyline

    if len(pts) < 2:
        return np.vstack([pts, pts])
    return resample_polyline(pts, step)


def _tangent_angles(strokes: list[np.ndarray]) -> np.ndarray:
    """Each point's line direction (rad in [0, π)): ``np.gradient`` along its own stroke (central
    differences inside, one-sided at the ends; a lone point points along x), all strokes at
    once."""
    n = np.array([len(s) for s in strokes])
    p = np.concatenate(strokes).astype(float)
    g = np.zeros_like(p)
    g[1:-1] = (p[2:] - p[:-2]) / 2.0
    first = np.cumsum(n) - n
    last = first + n - 1
    many = n > 1
    g[first[many]] = p[first[many] + 1] - p[first[many]]
    g[last[many]] = p[last[many]] - p[last[many] - 1]
    g[first[~many]] = (1.0, 0.0)
    return np.mod(np.arctan2(g[:, 1], g[:, 0]), np.pi)


def _affine_fit(src: np.ndarray, dst: np.ndarray, wts: np.ndarray) -> np.ndarray:
    """Weighted least-squares 2×3 affine map src → dst."""
    phi = np.column_stack([src, np.ones(len(src))])  # (N, 3)
    a = phi.T @ (phi * wts[:, None]) + 1e-6 * np.eye(3)
    return np.linalg.solve(a, phi.T @ (dst * wts[:, None])).T  # (2, 3)


def _apply(m: np.ndarray, p: np.ndarray) -> np.ndarray:
    return p @ m[:, :2].T + m[:, 2]


def _place(ref, mask: np.ndarray) -> list[np.ndarray]:
    """The reference medians, y down, mapped box to box onto the ink (continuous px)."""
    from calli.refdata import ASCENDER

    ys, xs = np.nonzero(mask)
    gx0, gx1, gy0, gy1 = xs.min(), xs.max() + 1.0, ys.min(), ys.max() + 1.0
    bx0, by0, bx1, by1 = ref.bbox
    rx0, rx1, ry0, ry1 = bx0, bx1, ASCENDER - by1, ASCENDER - by0  # y down
    sx, sy = (gx1 - gx0) / max(rx1 - rx0, 1.0), (gy1 - gy0) / max(ry1 - ry0, 1.0)
    out = []
    for m in ref.medians:
        p = np.column_stack([gx0 + (m[:, 0] - rx0) * sx, gy0 + (ASCENDER - m[:, 1] - ry0) * sy])
        out.append(_resample(p, STEP_PX))
    return out


def _global_icp(axis: Axis, strokes: list[np.ndarray]) -> list[np.ndarray]:
    from scipy.spatial import cKDTree

    base = np.vstack(strokes)
    angles0 = _tangent_angles(strokes)
    m = np.array([[1.0, 0, 0], [0, 1.0, 0]])
    sizes = np.cumsum([len(s) for s in strokes])[:-1]
    last = None
    for _ in range(GLOBAL_ITERS):
        p = _apply(m, base)
        tan = np.column_stack([np.cos(angles0), np.sin(angles0)]) @ m[:, :2].T  # (N, 2)
        ang = np.mod(np.arctan2(tan[:, 1], tan[:, 0]), np.pi)
        q = nearest_oriented(axis, p, ang)
        d = np.hypot(*(q - p).T)
        keep = d <= max(TRIM_K * np.median(d), 2.0)
        _, j = cKDTree(p).query(axis.pts)  # each skeleton pixel's nearest reference point
        e = np.hypot(*(axis.pts - p[j]).T)
        keep_r = e <= max(TRIM_K * np.median(e), 2.0)
        pairs = (q, keep, j, keep_r)
        if last is not None and all(np.array_equal(a, b) for a, b in zip(pairs, last, strict=True)):
            break  # the same pairs give the same map: every later round would repeat this one
        last = pairs
        src = np.vstack([base[keep], base[j[keep_r]]])
        dst = np.vstack([q[keep], axis.pts[keep_r]])
        wts = np.concatenate(
            [np.ones(keep.sum()), np.full(keep_r.sum(), len(base) / max(len(e), 1))]
        )
        if len(src) < 6:
            break
        m = _affine_fit(src, dst, wts)
    return np.split(_apply(m, base), sizes)


def _warp(axis: Axis, strokes: list[np.ndarray]) -> list[np.ndarray]:
    """A smooth deformation of all strokes together, coarse to fine (step 3 of the module).

    Each round, the direction-aware nearest skeleton pixel of every point and the nearest point
    of every skeleton pixel give displacement samples (trimmed as in the global step); the
    displacement applied at a point is their Gaussian-weighted mean (width σ), shrunk toward
    zero where samples are few (``WARP_PRIOR`` samples' worth of "no move").
    """
    sizes = np.cumsum([len(s) for s in strokes])[:-1]
    p = np.vstack(strokes)
    for sigma in WARP_SIGMAS:
        for _ in range(WARP_ITERS):
            ang = _tangent_angles(np.split(p, sizes))
            q = nearest_oriented(axis, p, ang)
            d = np.hypot(*(q - p).T)
            keep = d <= max(TRIM_K * np.median(d), sigma)
            j = reverse_oriented(axis, p, ang)
            e = axis.pts - p[j]
            keep_r = np.hypot(*e.T) <= max(TRIM_K * np.median(np.hypot(*e.T)), sigma)
            at = np.vstack([p[keep], p[j[keep_r]]])  # where each sample acts
            disp = np.vstack([(q - p)[keep], e[keep_r]])
            wts = np.concatenate([np.ones(keep.sum()), np.full(keep_r.sum(), 0.5)])
            p = p + _smooth_field(at, disp, wts, p, sigma, axis.mask.shape)
    return np.split(p, sizes)


def _smooth_field(at, disp, wts, where, sigma: float, shape) -> np.ndarray:
    """Gaussian-weighted mean of displacement samples, evaluated at ``where`` (N, 2).

    Splatted onto a grid of ``WARP_CELL_PX`` cells and blurred there: the same as the sum over
    samples to within a cell, at a cost that does not grow with the number of points.
    """
    from scipy.ndimage import gaussian_filter, map_coordinates

    h, w = shape
    gh, gw = h // WARP_CELL_PX + 1, w // WARP_CELL_PX + 1
    r = np.clip((at[:, 1] / WARP_CELL_PX).astype(int), 0, gh - 1)
    c = np.clip((at[:, 0] / WARP_CELL_PX).astype(int), 0, gw - 1)
    acc = np.zeros((3, gh, gw))
    for k, v in enumerate((wts * disp[:, 0], wts * disp[:, 1], wts)):
        np.add.at(acc[k], (r, c), v)
    s = sigma / WARP_CELL_PX
    acc = np.stack([gaussian_filter(a, s, mode="constant", truncate=3.0) for a in acc])
    gy, gx = where[:, 1] / WARP_CELL_PX - 0.5, where[:, 0] / WARP_CELL_PX - 0.5
    val = [map_coordinates(a, [gy, gx], order=1, mode="nearest") for a in acc]
    # the grid's weights are densities per cell; the prior is in samples, spread like a kernel
    norm = val[2] + WARP_PRIOR / (2 * np.pi * s * s)
    return np.column_stack([val[0] / norm, val[1] / norm])


def _stroke_adjust(
    axis: Axis, strokes: list[np.ndarray], widths_px: list[float]
) -> list[np.ndarray]:
    """Step 4: one ridge-regularised affine displacement per stroke, all strokes per round."""
    sizes = np.cumsum([len(s) for s in strokes])[:-1]
    ridge = np.diag([STROKE_RIDGE, STROKE_RIDGE, STROKE_RIDGE / 4])
    phis = []
    for p in strokes:
        ext = max(float(np.ptp(p, axis=0).max()), 1.0)
        phis.append(np.column_stack([(p - p.mean(0)) / ext, np.ones(len(p))]))  # (N, 3)
    reach = [max(4.0, STROKE_REACH * w) for w in widths_px]
    thetas = [np.zeros((3, 2)) for _ in strokes]  # per normalised x, y and a shift, px
    done = [False] * len(strokes)
    last = None
    for _ in range(STROKE_ITERS):
        cur = [p + phi @ th for p, phi, th in zip(strokes, phis, thetas, strict=True)]
        near = nearest_oriented(axis, np.vstack(cur), _tangent_angles(cur))
        if last is not None and np.array_equal(near, last):
            break  # the same targets give the same maps: every later round would repeat this
        last = near
        qs = np.split(near, sizes)
        for k, (p, phi, q, c) in enumerate(zip(strokes, phis, qs, cur, strict=True)):
            if done[k]:
                continue
            wts = (np.hypot(*(q - c).T) <= reach[k]).astype(float)
            if wts.sum() < 2:
                done[k] = True
                continue
            a = phi.T @ (phi * wts[:, None]) + ridge
            thetas[k] = np.linalg.solve(a, phi.T @ ((q - p) * wts[:, None]))
    return [p + phi @ th for p, phi, th in zip(strokes, phis, thetas, strict=True)]


@dataclass(frozen=True, eq=False)
class Registration:
    polylines: list[np.ndarray]  # per stroke (N, 2), continuous px, reference order
    widths_px: list[float]  # per stroke, the reference's mean width at this scale
    axis: Axis
    residual_px: float  # mean distance of the points to the skeleton


def register(mask: np.ndarray, ref) -> Registration:
    """The reference's medians laid onto the ink ``mask`` (steps 1–4 of the module)."""
    axis = glyph_axis(mask)
    strokes = _place(ref, axis.mask)
    strokes = _global_icp(axis, strokes)
    strokes = _warp(axis, strokes)
    ys = np.nonzero(axis.mask.any(axis=1))[0]
    xs = np.nonzero(axis.mask.any(axis=0))[0]
    bx0, by0, bx1, by1 = ref.bbox
    k = np.sqrt(
        ((xs[-1] - xs[0] + 1) / max(bx1 - bx0, 1)) * ((ys[-1] - ys[0] + 1) / max(by1 - by0, 1))
    )
    widths = [float(w * k) for w in ref.widths]
    strokes = _stroke_adjust(axis, strokes, widths)
    allp = np.vstack(strokes)
    d = np.hypot(*(nearest_any(axis, allp) - allp).T)
    return Registration(strokes, widths, axis, float(d.mean()))


# --------------------------------------------------------------------------- strokes


def _two_points(poly: np.ndarray) -> np.ndarray:
    """A registered polyline, a lone point made a half-pixel line."""
    return poly if len(poly) > 1 else np.vstack([poly, poly + [0.5, 0.0]])


def _straight(pts: np.ndarray, width_px: float) -> Stroke:
    """A registered polyline (of two points or more) as straight pieces of one width."""
    return Stroke(
        tuple(
            Segment(tuple(a), tuple((a + b) / 2), tuple(b), width_px, width_px)
            for a, b in itertools.pairwise(pts)
        )
    )


def confidence(strokes: Strokes, mask: np.ndarray, residual_px: float) -> Confidence:
    """Step 6 of the module. The strokes are drawn as discs along their centrelines, one pixel
    wider all round (a cheap stand-in for the renderer, which costs more than the rest)."""
    import cv2

    from calli.geometry import sample_stroke

    h, w = mask.shape
    drawn = np.zeros((h, w), np.uint16)  # how many strokes draw each pixel
    one = np.zeros((h, w), np.uint8)
    near = cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    on = []
    for st in strokes.strokes:
        xyw = sample_stroke(st, 1.0)
        one[:] = 0
        for x, y, wd in zip(*xyw[:, :3].T.tolist(), strict=True):
            cv2.circle(one, (int(x), int(y)), round(wd / 2 + 1), 1, -1)
        drawn += one
        r = np.clip(xyw[:, 1].astype(int), 0, h - 1)
        c = np.clip(xyw[:, 0].astype(int), 0, w - 1)
        on.append(float(near[r, c].mean()) if len(xyw) else 0.0)
    covered = float(((drawn > 0) & mask).sum() / max(mask.sum(), 1))
    crowding = float(drawn.sum() / max((drawn > 0).sum(), 1))
    return Confidence(covered, min(on) if on else 0.0, residual_px, crowding)


def decompose_reference(prep, ref, fit: bool = True) -> tuple[Strokes, Confidence]:
    """Working-canvas strokes of a prepared glyph registered from ``ref``, and their confidence."""
    reg = register(prep.mask, ref)
    h, w = prep.mask.shape
    from calli.decompose.fit import snap_to_axis

    # onto the medial axis and fitted; straight pieces where the snap finds no ink under one
    from calli.geometry import sample_straight

    pieces = [_two_points(p) for p in reg.polylines]
    samples = [sample_straight(p, wd) for p, wd in zip(pieces, reg.widths_px, strict=True)]
    snapped = snap_to_axis(samples, reg.axis.mask, reg.axis.dt)
    strokes = tuple(
        s if s is not None else _straight(p, wd)
        for s, p, wd in zip(snapped, pieces, reg.widths_px, strict=True)
    )
    work = Strokes(Canvas(w, h), strokes)
    if fit:
        from calli.decompose.fit import fit_strokes

        work = fit_strokes(work, prep.mask)
    return work, confidence(work, prep.mask, reg.residual_px)
