"""Per-character metrics: is each glyph right, stroke for stroke, in order?

Mean figures hide over- and under-segmentation cancelling out; these count glyphs.

Matching rule
    A predicted stroke is its centreline (:func:`calli.geometry.sample_stroke`, every 1 px) on
    the ground truth's canvas (scaled by the ratio of the widths, as :mod:`calli.bench.metrics`
    does); a GT stroke is its median resampled every 1 px. For a pair, ``d(A→B)`` is the mean
    over A's points of the distance to the nearest point of B, and the pair's cost is
    ``max(d(P→G), d(G→P))``: small only when each runs along the other over its whole length
    (a piece of a stroke, or a stroke plus its neighbour, stays far in one direction). A pair
    *matches* when its cost is at most ``MATCH_TOL`` × the canvas' longer side (7.7 px on a
    256 px glyph, under half a Kaiti stroke's width). The one-to-one matching is the assignment
    of least total cost (Hungarian, ``scipy.optimize.linear_sum_assignment``) over the matching
    pairs. Direction is not part of a match; reversed matches are counted apart.

Per glyph
    * **count-exact**: as many predicted strokes as GT strokes;
    * **glyph-exact**: count-exact, every GT stroke matched, and GT stroke i matched to
      predicted stroke i for every i (so τ = 1). A single-stroke glyph counts when its one
      predicted stroke covers the GT stroke (``d(G→P)`` within the tolerance);
    * precision = matched / predicted, recall = matched / GT strokes (F1 from the sums);
    * the **error census**, which names every unmatched stroke once:
      *merged*: GT strokes left unmatched that one predicted stroke covers together with at
      least one other GT stroke (a GT point is covered when it lies within the tolerance of the
      predicted centreline; a stroke is covered when ``COVER_SHARE`` of its points are);
      *split*: unmatched GT strokes not merged whose points are covered ``COVER_SHARE`` by two
      or more unmatched predicted strokes together, each covering at least ``PIECE_SHARE``;
      *missed*: the other unmatched GT strokes; *extra*: unmatched predicted strokes that take
      part in no merge or split; *swaps*: discordant pairs among the matched strokes (GT order
      against predicted order); *reversed*: matched strokes written from the wrong end.

Breakdowns group the glyphs by GT stroke count: 1–3, 4–6, 7–9, 10–12, 13–16, 17+.
"""

from __future__ import annotations

import math

import numpy as np

from calli.formats import Strokes

MATCH_TOL = 0.03
COVER_SHARE = 0.7
PIECE_SHARE = 0.2
BINS = ((1, 3), (4, 6), (7, 9), (10, 12), (13, 16), (17, 10_000))
CENSUS = ("merged", "split", "missed", "extra", "swaps", "reversed")


def _centrelines(pred: Strokes, width: int) -> list[np.ndarray]:
    from calli.geometry import sample_stroke

    k = width / pred.canvas.width_px
    out = []
    for st in pred.strokes:
        xy = sample_stroke(st, 1.0 / k)[:, :2] * k
        out.append(xy if len(xy) else np.zeros((1, 2)))
    return out


def _medians(medians) -> list[np.ndarray]:
    from calli.geometry import resample_polyline

    out = []
    for m in medians:
        m = np.asarray(m, float).reshape(-1, 2)
        out.append(resample_polyline(m, 1.0) if len(m) > 1 else m)
    return out


def _dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """For each point of a, the distance to the nearest point of b."""
    from scipy.spatial import cKDTree

    return cKDTree(b).query(a)[0]


def inversions(seq: list[int]) -> int:
    return sum(1 for i in range(len(seq)) for j in range(i + 1, len(seq)) if seq[i] > seq[j])


def _match(gts: list[np.ndarray], ps: list[np.ndarray], tol: float):
    """The one-to-one matching (GT index, predicted index) and the GT→P distances."""
    from scipy.optimize import linear_sum_assignment

    n_gt, n_pred = len(gts), len(ps)
    d_gp: list[list] = [[None] * n_pred for _ in range(n_gt)]  # GT points to P distances
    cost = np.full((n_gt, n_pred), np.inf)
    for i, g in enumerate(gts):
        for j, p in enumerate(ps):
            dg = _dist(g, p)
            d_gp[i][j] = dg
            cost[i, j] = max(float(dg.mean()), float(_dist(p, g).mean()))
    pairs: list[tuple[int, int]] = []
    if n_gt and n_pred:
        big = np.where(cost <= tol, cost, 1e6)
        rows, cols = linear_sum_assignment(big)
        pairs = [(int(i), int(j)) for i, j in zip(rows, cols, strict=True) if cost[i, j] <= tol]
    return pairs, d_gp


def match(pred: Strokes, medians, shape: tuple[int, int]) -> list[tuple[int, int]]:
    """(GT stroke, predicted stroke) pairs of the one-to-one matching, as :func:`evaluate`'s."""
    h, w = shape
    return _match(_medians(medians), _centrelines(pred, w), MATCH_TOL * max(h, w))[0]


def evaluate(pred: Strokes, medians, shape: tuple[int, int]) -> dict:
    """The per-character figures of one prediction against GT medians (px, y down) on ``shape``."""
    h, w = shape
    tol = MATCH_TOL * max(h, w)
    gts, ps = _medians(medians), _centrelines(pred, w)
    n_gt, n_pred = len(gts), len(ps)
    pairs, d_gp = _match(gts, ps, tol)
    matched_g = {i for i, _ in pairs}
    matched_p = {j for _, j in pairs}
    pairs.sort()
    swaps = inversions([j for _, j in pairs])
    reversed_ = 0
    for i, j in pairs:
        g, p = gts[i], ps[j]
        fwd = np.hypot(*(p[0] - g[0])) + np.hypot(*(p[-1] - g[-1]))
        back = np.hypot(*(p[0] - g[-1])) + np.hypot(*(p[-1] - g[0]))
        reversed_ += bool(back < fwd) and len(g) > 1
    # census of the unmatched
    cov = lambda i, j: float((d_gp[i][j] <= tol).mean())  # noqa: E731
    free_g = [i for i in range(n_gt) if i not in matched_g]
    free_p = [j for j in range(n_pred) if j not in matched_p]
    used_p: set[int] = set()
    merged: set[int] = set()
    for j in range(n_pred):
        covers = [i for i in range(n_gt) if cov(i, j) >= COVER_SHARE]
        if len(covers) >= 2:
            hit = [i for i in covers if i in free_g]
            if hit:
                merged.update(hit)
                used_p.add(j)
    split: set[int] = set()
    for i in free_g:
        if i in merged:
            continue
        pieces = [j for j in free_p if cov(i, j) >= PIECE_SHARE]
        if len(pieces) >= 2:
            near = np.min([d_gp[i][j] for j in pieces], axis=0)
            if float((near <= tol).mean()) >= COVER_SHARE:
                split.add(i)
                used_p.update(pieces)
    missed = len(free_g) - len(merged) - len(split)
    extra = len([j for j in free_p if j not in used_p])
    count_exact = n_pred == n_gt
    if n_gt == 1:
        glyph_exact = n_pred == 1 and float(d_gp[0][0].mean()) <= tol
    else:
        glyph_exact = count_exact and len(pairs) == n_gt and all(i == j for i, j in pairs)
    return {
        "n_gt": n_gt,
        "n_pred": n_pred,
        "count_exact": bool(count_exact),
        "glyph_exact": bool(glyph_exact),
        "matched": len(pairs),
        "merged": len(merged),
        "split": len(split),
        "missed": missed,
        "extra": extra,
        "swaps": swaps,
        "reversed": int(reversed_),
    }


def _summary(rows: list[dict]) -> dict:
    n = len(rows)
    if not n:
        return {"n": 0}
    matched = sum(r["matched"] for r in rows)
    n_pred = sum(r["n_pred"] for r in rows)
    n_gt = sum(r["n_gt"] for r in rows)
    p = matched / n_pred if n_pred else math.nan
    r = matched / n_gt if n_gt else math.nan
    out = {
        "n": n,
        "count_exact": sum(x["count_exact"] for x in rows) / n,
        "glyph_exact": sum(x["glyph_exact"] for x in rows) / n,
        "precision": p,
        "recall": r,
        "f1": 2 * p * r / (p + r) if p + r > 0 else 0.0,
    }
    for k in CENSUS:
        out[k] = sum(x[k] for x in rows)  # totals over the glyphs
    return out


def aggregate(rows: list[dict]) -> dict:
    """Shares of count-exact and glyph-exact glyphs, micro precision/recall/F1, census totals."""
    return _summary(rows)


def by_stroke_count(rows: list[dict]) -> dict[str, dict]:
    """:func:`aggregate` per GT stroke-count bin ("1-3", …, "17+"); empty bins left out."""
    out = {}
    for lo, hi in BINS:
        sel = [r for r in rows if lo <= r["n_gt"] <= hi]
        if sel:
            out[f"{lo}+" if hi >= 10_000 else f"{lo}-{hi}"] = _summary(sel)
    return out
