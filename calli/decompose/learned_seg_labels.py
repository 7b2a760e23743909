"""Labels for the learned segmentation (:mod:`calli.decompose.learned_seg`) from GT medians.

Every piece of the skeleton (a branch near its junction, the run of a chain between two corners)
is assigned the GT median it runs along (least mean distance, within ``LABEL_TOL`` radii): a
pair continues when both branches follow the same GT stroke, a corner is a cut when its two sides
follow different ones, a spur candidate is an overshoot by :func:`spur_label`. Used by
``calli train seg`` (:mod:`calli.bench.train_seg`) and ``scripts/seg_errors.py``'s oracle.
"""

from __future__ import annotations

import math

import numpy as np

from calli.decompose.learned_seg import (
    away_points,
    branch_points,
    corner_candidates,
    corner_features,
    junction_features,
    junctions,
    spur_candidates,
)

LABEL_TOL = 1.6


def spur_label(g, he, dense, r: float, ids: dict) -> float:
    """1 for an overshoot: the branch's free tip lies far from every GT median, or the GT stroke
    it follows also runs along two other branches of its junction (the shoulder of a 横折: the
    stroke comes in, overshoots and turns); 0 for a stroke or a stroke's end (its tip on a
    median, its GT stroke on at most one other branch); nan in between (not trained on).
    ``ids``: the GT stroke of each half-edge at the junction (-1: none)."""
    from calli.decompose.polyline import path_length

    pts = away_points(g, he)
    d_tip = min(float(t.query(pts[-1])[0]) for t in dense)
    length = path_length(pts)
    shared = sum(1 for h, k in ids.items() if h != he and k == ids[he] and k >= 0)
    if d_tip > max(1.5 * r, 0.5 * length) or (ids[he] >= 0 and shared >= 2):
        return 1.0
    if ids[he] >= 0 and d_tip < max(1.0 * r, 0.25 * length):
        return 0.0
    return math.nan


def which_stroke(points: np.ndarray, trees: list, tol: float) -> int:
    """The GT stroke a run of points follows (least mean distance), or -1 when none is near."""
    if len(points) == 0:
        return -1
    means = [float(t.query(points)[0].mean()) for t in trees]
    arg = int(np.argmin(means))
    return arg if means[arg] <= tol else -1


def recorders(medians_work: list[np.ndarray], r_scale: float):
    """(pair, split, rows): rule decisions as usual, each candidate's features and label in rows.

    ``medians_work``: GT medians in the skeleton's pixel-index frame of the working canvas.
    """
    from scipy.spatial import cKDTree

    from calli.decompose.polyline import radius_at
    from calli.decompose.skeleton import split_by_grammar
    from calli.decompose.skeleton_graph import pair_branches
    from calli.geometry import resample_polyline

    dense = [cKDTree(resample_polyline(m, 1.0) if len(m) > 1 else m) for m in medians_work]
    rows = {"junction": [], "corner": [], "spur": []}

    def pair(g, dt):
        # Spurs first, and those the GT calls overshoots go, as decoding drops them.
        deg = g.degrees()
        ids_at: dict = {}  # node → {half-edge: GT stroke}
        for node, hes, _dirs, r, _rule in junctions(g, dt):
            tol = LABEL_TOL * max(r, r_scale)
            ids_at[node] = {he: which_stroke(branch_points(g, he, r), dense, tol) for he in hes}
        for he, x in spur_candidates(g, dt):
            e = g.edges[he[0]]
            node = e.u if he[1] == 0 else e.v
            r = max(radius_at(dt, g.centre[node]), r_scale)
            y = spur_label(g, he, dense, r, ids_at[node])
            if not math.isnan(y):
                rows["spur"].append((x, y))
                if y > 0.5 and deg[node] > 2:
                    e.alive = False
                    deg[e.u] -= 1
                    deg[e.v] -= 1
        for node, hes, dirs, r, rule in junctions(g, dt):
            tol = LABEL_TOL * max(r, r_scale)
            ids = [which_stroke(branch_points(g, he, r), dense, tol) for he in hes]
            for i in range(len(hes)):
                for j in range(i + 1, len(hes)):
                    if ids[i] < 0 or ids[j] < 0:
                        continue
                    x = junction_features(g, dt, node, hes, dirs, r, rule, i, j)
                    rows["junction"].append((x, float(ids[i] == ids[j])))
        return pair_branches(g, dt)

    def split(pts, eps, min_piece):
        if len(pts) >= 3:
            vs, arc, rule_cuts, r_med = corner_candidates(pts, eps, min_piece)
            tol = LABEL_TOL * max(r_med, r_scale)
            for k in range(1, len(vs) - 1):
                lo, mid, hi = vs[k - 1], vs[k], vs[k + 1]
                cut = max(1, int(r_med))
                before = pts[lo : max(lo + 1, mid - cut)]
                after = pts[min(hi, mid + cut) : hi + 1]
                a, b = which_stroke(before, dense, tol), which_stroke(after, dense, tol)
                if a < 0 or b < 0:
                    continue
                x = corner_features(pts, vs, k, arc, rule_cuts, r_med)
                rows["corner"].append((x, float(a != b)))
        return split_by_grammar(pts, eps, min_piece)

    return pair, split, rows
