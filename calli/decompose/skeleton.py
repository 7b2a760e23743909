"""The classical baseline: strokes from the skeleton of the ink, a peer for the learned model.

Pipeline (all in the square working canvas of :mod:`calli.decompose.preprocess`):

1. **Clean** the mask: fill pin holes, smooth the edge (a 3×3 median, unless that would erase a
   thin drawing), drop specks, so that the skeleton grows no branches from anti-aliasing noise.
   Round components (dots, :func:`blobs`) become one short stroke along their long axis.
2. **Skeletonise** (scikit-image's Zhang thinning, :func:`calli.pixels.skeletonize`) and build
   a pixel graph with 8-connectivity: end pixels (1 neighbour), junction pixels (3+) collapsed
   into one node per 8-connected cluster, edges traced through the 2-neighbour pixels; a ring
   gets one anchor.
3. **Prune spurs**: an edge from an end to a junction shorter than ``SPUR_K`` × the stroke radius
   at the junction (the distance transform there) is a corner or a brush head, not a stroke.
   The shortest go first, and a junction left with two edges stops being one. Then junctions
   joined by an edge shorter than ``JOIN_K`` radii merge (a crossing skeletonises as two Ys).
4. **Pair at junctions by good continuation**: branch directions are measured between
   ``DIR_NEAR`` and ``DIR_FAR`` radii from the node (the skeleton bends within about one radius
   of a junction, so the first pixels lie); pairs are taken greedily by the smallest turning
   angle, up to ``MAX_TURN_DEG``. A node with two branches always joins them.
5. **Split chains by a stroke grammar**: after Douglas–Peucker (short pieces at thick corners
   collapsed), a corner sharper than ``CORNER_DEG`` starts a new stroke when the new direction
   is not one a single hanzi stroke turns into (横折 →↓, 竖提 ↓↗ and 撇点 ↙↘ are; going up or
   left is not), except for a short head or tail (a hook). A ring is opened at its top-left
   point and run clockwise, so 口 becomes 横折, the bottom 横 and the 竖.
6. **Direction**: each stroke is written from its top end, or from its left end when its chord
   lies within ``FLAT_DEG`` of horizontal. Free ends are extended along their direction to the
   edge of the ink (the skeleton stops about one radius short of a tip).
7. **Order**, hanzi style (:func:`order_strokes`): components top → bottom, else left → right,
   by recursive cuts along lines that no stroke crosses by more than ``CUT_TOL``·height; inside
   a component, bands of start points ``BAND``·height tall, top → bottom, left → right within a
   band; then two rules: a 竖 comes after every 横 that crosses it (十, 木, 中), and a 竖 that
   starts where a 横 starts goes first (口).
8. **Fit** quadratic Béziers through each polyline (1 px), full widths 2·DT at the points,
   split until the widths are linear within ``WIDTH_TOL_PX`` too.

The thresholds in capitals were tuned on the kaiti200 benchmark, the set this baseline is
measured on: acceptable for a baseline, and said here so nobody mistakes it for held-out
numbers. Speed on kaiti200, in process on one core of a shared 2-core machine: 36–64 ms a
256² glyph with the shared finish (docs/performance.md), most of it Python over small arrays.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from calli.decompose.order import order_strokes
from calli.decompose.polyline import (
    cumulative_length,
    direction_class,
    douglas_peucker,
    douglas_peucker_many,
    extend_to_edge,
    fit_polylines,
    orient,
    radius_at,
)
from calli.decompose.skeleton_graph import (
    chains,
    clean_mask,
    merge_junctions,
    pair_branches,
    pixel_graph,
    prune_spurs,
)
from calli.formats import Stroke
from calli.geometry import ink_distance, translate

CORNER_DEG = 40.0
HOOK_FRAC, HOOK_PX = 0.35, 14.0
BLOB_ELONGATION = 1.3


# --------------------------------------------------------------------------- strokes


#: The hanzi stroke grammar: the direction classes one stroke may turn into from each one
#: (横折 →↓, 竖提 ↓↗, 撇点 ↙↘); any other turn at a sharp corner starts a new stroke.
TURNS = {
    "R": {"D", "DL", "DR"},
    "D": {"R", "UR", "DL", "DR"},
    "DL": {"R", "UR", "DR", "D"},
    "DR": {"R", "UR", "D"},
}


def corners(
    pts: np.ndarray, eps: float, min_piece: float, vs: list[int] | None = None
) -> list[int]:
    """Douglas–Peucker vertices, with interior pieces shorter than ``min_piece`` collapsed.

    A thick corner's skeleton cuts it with a short diagonal; collapsing that piece into one
    vertex at its middle gives back the corner. ``vs``: the Douglas–Peucker vertices, when the
    caller has them.
    """
    vs = douglas_peucker(pts, eps) if vs is None else vs
    arc = cumulative_length(pts)
    while len(vs) > 3:
        lens = np.diff(arc[vs])
        short = [k for k in range(1, len(lens) - 1) if lens[k] < min_piece]
        if not short:
            break
        k = min(short, key=lambda k: lens[k])
        mid = int(np.searchsorted(arc, (arc[vs[k]] + arc[vs[k + 1]]) / 2))
        vs = [*vs[:k], mid, *vs[k + 2 :]]
    return vs


def split_by_grammar(
    pts: np.ndarray, eps: float, min_piece: float, vs: list[int] | None = None
) -> list[np.ndarray]:
    """Cut an oriented polyline at corners no single hanzi stroke turns through.

    A short first or last piece (a brush head, a hook) never causes a cut. ``vs``: its
    Douglas–Peucker vertices, when the caller has them.
    """
    if len(pts) < 3:
        return [pts]
    vs = corners(pts, eps, min_piece, vs)
    arc = cumulative_length(pts)
    cuts = [0]
    for k in range(1, len(vs) - 1):
        a, b = pts[vs[k]] - pts[vs[k - 1]], pts[vs[k + 1]] - pts[vs[k]]
        na, nb = np.hypot(*a), np.hypot(*b)
        if na < 1e-9 or nb < 1e-9:
            continue
        turn = math.degrees(math.acos(min(max(float(a @ b / (na * nb)), -1.0), 1.0)))
        if turn < CORNER_DEG:
            continue
        head, tail = arc[vs[k]] - arc[cuts[-1]], arc[-1] - arc[vs[k]]
        if head <= max(HOOK_PX, HOOK_FRAC * tail) or tail <= max(HOOK_PX, HOOK_FRAC * head):
            continue  # a brush head, a hook or a tail
        if direction_class(b) not in TURNS.get(direction_class(a), set()):
            cuts.append(vs[k])
    cuts.append(len(pts) - 1)
    return [pts[i : j + 1] for i, j in itertools.pairwise(cuts) if j > i]


def open_ring(pts: np.ndarray) -> np.ndarray:
    """A closed polyline opened at its top-left point, run so that it first heads right."""
    ring = pts[:-1] if np.allclose(pts[0], pts[-1]) else pts
    k = int(np.argmin(ring[:, 0] + ring[:, 1]))
    ring = np.roll(ring, -k, axis=0)
    fwd = np.vstack([ring, ring[:1]])
    back = np.vstack([ring[:1], ring[::-1]])
    ahead = max(2, min(len(ring) // 4, 12))
    score = lambda p: (p[ahead, 0] - p[0, 0]) - (p[ahead, 1] - p[0, 1])  # noqa: E731
    return fwd if score(fwd) >= score(back) else back


def blobs(m: np.ndarray, dt: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
    """Round components (dots) as one short stroke each along their long axis, and the rest.

    The skeleton of a round blob is a star of spurs that says nothing; a component whose long
    axis (4·σ of its pixels) is at most ``BLOB_ELONGATION`` × its widest width is a dot.
    """
    from calli.pixels import components

    lab, boxes = components(m)
    polys, rest = [], m.copy()
    for k in _maybe_round(lab, len(boxes), float(dt.max()) if len(boxes) else 0.0):
        box = boxes[k - 1]
        rr, cc = np.nonzero(lab[box] == k)  # the component's pixels, row by row, in its box
        rr, cc = rr + box[0].start, cc + box[1].start
        r_max = float(dt[rr, cc].max())
        xy = np.column_stack([cc, rr]).astype(float)
        centre = xy.mean(axis=0)
        evals, evecs = np.linalg.eigh(np.cov(xy.T) if len(xy) > 2 else np.eye(2))
        major = 4.0 * math.sqrt(max(evals[-1], 0.0))
        if major > BLOB_ELONGATION * 2.0 * r_max:
            continue
        half = max(major / 2.0 - r_max, 0.5)
        axis = evecs[:, -1]
        polys.append(orient(np.array([centre - half * axis, centre + half * axis])))
        rest[rr, cc] = False
    return polys, rest


def _maybe_round(lab: np.ndarray, n: int, r_cap: float) -> list[int]:
    """The labels (1…n) that :func:`blobs` must look at: a component is long for certain when
    its spread along x or y alone (its long axis spreads at least as far) passes the dot's
    bound with the largest radius of the glyph, ``r_cap`` (0.1 % spared for rounding)."""
    ys, xs = np.nonzero(lab)
    k = lab[ys, xs]
    cnt = np.bincount(k, minlength=n + 1)[1:].astype(float)
    spread = np.zeros(n)
    for v in (xs, ys):
        v = v.astype(float)
        mean = np.bincount(k, v, n + 1)[1:] / np.maximum(cnt, 1)
        var = np.bincount(k, v * v, n + 1)[1:] / np.maximum(cnt, 1) - mean * mean
        spread = np.maximum(spread, var * cnt / np.maximum(cnt - 1, 1))  # as np.cov divides
    long = (cnt > 2) & (4.0 * np.sqrt(np.maximum(spread, 0)) > 1.001 * BLOB_ELONGATION * 2 * r_cap)
    return (np.flatnonzero(~long) + 1).tolist()


def skeleton_graph_of(mask: np.ndarray):
    """Steps 1–3 of the module: the cleaned mask, its distance transform, the dots' strokes, the
    skeleton and its pruned pixel graph; None when nothing is left of the ink."""
    from calli.pixels import skeletonize, window

    m = clean_mask(mask)
    win = window(m, 1)  # the distance to the background never looks past the ink's 1-px ring
    if win is None:
        return None
    dt = np.zeros(m.shape)
    dt[win] = ink_distance(m[win])
    polys, m_rest = blobs(m, dt)
    skel = skeletonize(m_rest)
    g = pixel_graph(skel)
    prune_spurs(g, dt)
    merge_junctions(g, dt)
    prune_spurs(g, dt)
    return m, dt, polys, skel, g


def decompose_skeleton(mask: np.ndarray, *, pair=None, split=None) -> tuple[Stroke, ...]:
    """Ordered strokes of a boolean ink mask, in its continuous px (pixel (i, j) has its
    centre at (j + 0.5, i + 0.5), as calli's renderer draws).

    ``pair(g, dt)`` and ``split(pts, eps, min_piece, dt)`` replace steps 4 and 5 (default: the
    rules, :func:`pair_branches` and :func:`split_by_grammar`); :mod:`calli.decompose.learned_seg`
    passes learned ones."""
    pair = pair or pair_branches
    traced = skeleton_graph_of(mask)
    if traced is None:
        return ()
    m, dt, polys, skel, g = traced
    link = pair(g, dt)
    r_med = float(np.median(dt[skel])) if skel.any() else 1.0
    eps, min_piece = max(2.0, 0.5 * r_med), max(8.0, 2.0 * r_med)
    lines = []
    for pts, closed in chains(g, link):
        if closed:
            pts = open_ring(pts)
        elif len(pts) > 1:
            r0, r1 = radius_at(dt, pts[0]), radius_at(dt, pts[-1])
            pts = extend_to_edge(extend_to_edge(pts, m, True, r0), m, False, r1)
        lines.append(pts if closed else orient(pts))
    if split is None:  # the rules: every chain's Douglas–Peucker in one pass
        for pts, vs in zip(lines, douglas_peucker_many(lines, eps), strict=True):
            polys.extend(orient(piece) for piece in split_by_grammar(pts, eps, min_piece, vs))
    else:
        for pts in lines:
            polys.extend(orient(piece) for piece in split(pts, eps, min_piece, dt))
    for n in g.lone:  # a lone skeleton pixel: a dot
        c = g.centre[n]
        r = radius_at(dt, c)
        polys.append(np.array([c - [r / 2, 0], c + [r / 2, 0]]))
    ys = np.nonzero(m.any(axis=1))[0]
    polys = order_strokes(polys, float(ys[-1] - ys[0] + 1))
    # Everything above works in pixel indices; the strokes live in continuous px.
    return tuple(translate(s, 0.5, 0.5) for s in fit_polylines(polys, dt))
