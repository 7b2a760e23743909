"""Benchmark metrics, defined exactly so that numbers compare across runs.

All images are the glyph's own size (256×256 for kaiti200). The **target** is the glyph image
binarised at mid-grey (ink where grey < 0.5). The **prediction** is the method's strokes drawn by
:func:`calli.render.ink` at the target's width, binarised at coverage >= 0.5.

SNR (stroke number ratio)
    ``n_pred / n_gt`` per glyph, where a stroke is one pen-down run (one entry of
    ``Strokes.strokes``); averaged over glyphs. ``|log SNR|`` is reported beside it because a
    mean of ratios hides over- and under-segmentation cancelling out. A prediction with no
    strokes counts as half a stroke in the log (so it stays finite).

CD (chamfer distance, px)
    A and B are the contour points of the target and the prediction: every point of
    ``cv2.findContours(mask, RETR_LIST, CHAIN_APPROX_NONE)``, outer and hole borders, taken as a
    set of pixels (a pixel visited twice by a thin part counts once). ``CD = mean_a min_b |a−b| +
    mean_b min_a |a−b|``, exact Euclidean distances between pixel centres. ``CD²`` is the same
    with squared distances (Fan et al. 2017). Both empty: 0. One empty: the canvas diagonal
    (squared for CD²). Not directly comparable with the CalliRewrite paper's table, whose exact
    definition is unknown; ratios between methods measured here are.

IoU
    ``|target ∧ pred| / |target ∨ pred|`` of the binarised ink; 1 when both are empty.

Order: τ and coverage
    The footprint of a predicted stroke is that stroke alone drawn by ``calli.render.ink``,
    binarised at 0.5, then dilated by one pixel (3×3). A GT median is resampled every 1 px and
    rounded to pixels; a predicted stroke *covers* a GT stroke when its footprint contains at
    least 50% of those points. For each GT stroke, in GT order, take the index of the first
    predicted stroke that covers it. Coverage = covered GT strokes / GT strokes. τ = Kendall's
    τ-b between GT index and that predicted index over the covered strokes. GT indices never
    tie; several GT strokes first covered by one predicted stroke tie in the predicted index:
    such pairs count as neither concordant nor discordant and τ-b's denominator discounts them
    (so a merge is not punished twice: SNR and coverage see it). τ is undefined (NaN, left out
    of the mean, and counted in ``n_tau``) when fewer than two strokes are covered or all covered
    strokes share one predicted index.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from calli.formats import Canvas, Segment, Stroke, Strokes
from calli.geometry import mask_iou as iou
from calli.geometry import resample_polyline, transform_stroke

COVER_FRACTION = 0.5
FOOTPRINT_DILATE_PX = 1


# --------------------------------------------------------------------------- counts


def snr(n_pred: int, n_gt: int) -> float:
    """Stroke number ratio of one glyph."""
    if n_gt <= 0:
        raise ValueError("a glyph has at least one ground-truth stroke")
    return n_pred / n_gt


def abs_log_snr(n_pred: int, n_gt: int) -> float:
    return abs(math.log(max(n_pred, 0.5) / n_gt))


# --------------------------------------------------------------------------- shapes


def contour_points(mask: np.ndarray) -> np.ndarray:
    """(N, 2) int x, y: the set of contour pixels of a boolean mask (outer and hole borders)."""
    import cv2

    img = np.ascontiguousarray(mask, dtype=np.uint8)
    contours, _ = cv2.findContours(img, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return np.zeros((0, 2), int)
    pts = np.concatenate([c.reshape(-1, 2) for c in contours])
    return np.unique(pts, axis=0)


def _nearest(src: np.ndarray, dst: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Distance from each src point to the nearest dst point (exact, via an EDT of dst)."""
    from scipy.ndimage import distance_transform_edt

    free = np.ones(shape, bool)
    free[dst[:, 1], dst[:, 0]] = False
    return distance_transform_edt(free)[src[:, 1], src[:, 0]]


def cd(target: np.ndarray, pred: np.ndarray) -> tuple[float, float]:
    """Chamfer distance (px) and its squared variant (px²) between two boolean masks."""
    target, pred = np.asarray(target, bool), np.asarray(pred, bool)
    if target.shape != pred.shape:
        raise ValueError(f"masks differ in shape: {target.shape} vs {pred.shape}")
    a, b = contour_points(target), contour_points(pred)
    if len(a) == 0 and len(b) == 0:
        return 0.0, 0.0
    if len(a) == 0 or len(b) == 0:
        diag = math.hypot(*target.shape)
        return diag, diag * diag
    da, db = _nearest(a, b, target.shape), _nearest(b, a, target.shape)
    return float(da.mean() + db.mean()), float((da**2).mean() + (db**2).mean())


# --------------------------------------------------------------------------- order


def kendall_tau(x, y) -> float:
    """Kendall's τ-b of two sequences; NaN when it is undefined (fewer than 2 items, all tied)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    n = len(x)
    if n < 2:
        return math.nan
    i, j = np.triu_indices(n, 1)
    sx, sy = np.sign(x[j] - x[i]), np.sign(y[j] - y[i])
    n0 = len(i)
    n1, n2 = int((sx == 0).sum()), int((sy == 0).sum())
    denom = math.sqrt((n0 - n1) * (n0 - n2))
    return float((sx * sy).sum() / denom) if denom > 0 else math.nan


def median_points(median: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(M, 2) int x, y: a median resampled every 1 px, rounded, clipped to the image."""
    pts = resample_polyline(np.asarray(median, float).reshape(-1, 2), 1.0)
    xy = np.round(pts).astype(int)
    xy[:, 0] = np.clip(xy[:, 0], 0, shape[1] - 1)
    xy[:, 1] = np.clip(xy[:, 1], 0, shape[0] - 1)
    return xy


def first_covering(
    medians, footprints: list[np.ndarray], fraction: float = COVER_FRACTION
) -> list[int | None]:
    """For each GT median, the index of the first footprint holding >= ``fraction`` of it."""
    out: list[int | None] = []
    for m in medians:
        if not footprints:
            out.append(None)
            continue
        xy = median_points(m, footprints[0].shape)
        hit = None
        for k, fp in enumerate(footprints):
            if fp[xy[:, 1], xy[:, 0]].mean() >= fraction:
                hit = k
                break
        out.append(hit)
    return out


def order(medians, footprints: list[np.ndarray]) -> tuple[float, float]:
    """(τ, coverage) of predicted stroke footprints against GT medians in GT order."""
    idx = first_covering(medians, footprints)
    covered = [(i, k) for i, k in enumerate(idx) if k is not None]
    coverage = len(covered) / len(idx) if idx else 0.0
    if len(covered) < 2:
        return math.nan, coverage
    gi, pk = zip(*covered, strict=True)
    return kendall_tau(gi, pk), coverage


# --------------------------------------------------------------------------- strokes


def _scaled(strokes: Strokes, shape: tuple[int, int]) -> Strokes:
    """The same strokes on a canvas of ``shape``, scaled by the ratio of the widths."""
    h, w = shape
    k = w / strokes.canvas.width_px
    if k == 1 and strokes.canvas.height_px == h:
        return strokes
    return replace(
        strokes,
        canvas=Canvas(w, h),
        strokes=tuple(transform_stroke(st, k) for st in strokes.strokes),
    )


def rasterise(strokes: Strokes, shape: tuple[int, int]) -> np.ndarray:
    """Coverage of ``strokes`` drawn at the width of ``shape``, cropped or padded to it."""
    from calli.render import ink

    h, w = shape
    strokes = _scaled(strokes, shape)
    return ink(strokes) if strokes.strokes else np.zeros((h, w), np.float32)


def _stroke_ink(strokes: Strokes, i: int) -> np.ndarray:
    """``calli.render.ink`` of stroke i alone, drawn on a crop around it and pasted back.

    The crop is offset by whole pixels, so the result is the full-canvas rendering's, faster.
    """
    from calli.geometry import strokes_bbox
    from calli.render import ink

    h, w = strokes.canvas.height_px, strokes.canvas.width_px
    one = replace(strokes, strokes=(strokes.strokes[i],))
    bx0, by0, bx1, by1 = strokes_bbox(one)
    x0, y0 = max(math.floor(bx0) - 2, 0), max(math.floor(by0) - 2, 0)
    x1, y1 = min(math.ceil(bx1) + 3, w), min(math.ceil(by1) + 3, h)
    out = np.zeros((h, w), np.float32)
    if x1 <= x0 or y1 <= y0:
        return out
    moved = tuple(
        Segment(
            (a.p0[0] - x0, a.p0[1] - y0),
            (a.p1[0] - x0, a.p1[1] - y0),
            (a.p2[0] - x0, a.p2[1] - y0),
            a.w0,
            a.w1,
        )
        for a in one.strokes[0].segments
    )
    out[y0:y1, x0:x1] = ink(replace(one, canvas=Canvas(x1 - x0, y1 - y0), strokes=(Stroke(moved),)))
    return out


def footprints(
    strokes: Strokes, shape: tuple[int, int], dilate_px: int = FOOTPRINT_DILATE_PX
) -> list[np.ndarray]:
    """Each stroke alone, rendered, binarised at 0.5 and dilated by ``dilate_px``."""
    import cv2

    strokes = _scaled(strokes, shape)
    kernel = np.ones((2 * dilate_px + 1,) * 2, np.uint8)
    out = []
    for i in range(len(strokes.strokes)):
        fp = (_stroke_ink(strokes, i) >= 0.5).astype(np.uint8)
        out.append(cv2.dilate(fp, kernel) > 0 if dilate_px > 0 else fp > 0)
    return out


def evaluate(pred: Strokes, glyph) -> dict:
    """Every per-glyph metric of a prediction against a :class:`calli.bench.groundtruth.Glyph`."""
    target = glyph.ink
    mask = rasterise(pred, target.shape) >= 0.5
    n_pred, n_gt = len(pred.strokes), glyph.n_strokes
    c, c2 = cd(target, mask)
    tau, cov = order(glyph.medians, footprints(pred, target.shape))
    return {
        "char": glyph.char,
        "codepoint": glyph.codepoint,
        "n_gt": n_gt,
        "n_pred": n_pred,
        "snr": snr(n_pred, n_gt),
        "abs_log_snr": abs_log_snr(n_pred, n_gt),
        "cd": c,
        "cd2": c2,
        "iou": iou(target, mask),
        "tau": tau,
        "coverage": cov,
    }


METRIC_KEYS = ("snr", "abs_log_snr", "cd", "cd2", "iou", "tau", "coverage")


def aggregate(results: list[dict]) -> dict:
    """Means over glyphs; τ over the glyphs where it is defined (their number is ``n_tau``)."""
    out: dict = {"n": len(results)}
    for key in METRIC_KEYS:
        vals = np.array([r[key] for r in results], float)
        ok = vals[np.isfinite(vals)]
        out[key] = float(ok.mean()) if len(ok) else math.nan
    out["n_tau"] = int(sum(math.isfinite(r["tau"]) for r in results))
    return out
