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


def recorders(medians_work: list[np.ndarray], r_scale: float, matched: bool = False):
    """(pair, split, rows): rule decisions as usual, each candidate's features and label in rows.

    ``medians_work``: GT medians in the skeleton's pixel-index frame of the working canvas;
    ``matched``: label by the medians' paths over the skeleton graph (:class:`Labeller`).
    """
    from calli.decompose.polyline import radius_at
    from calli.decompose.skeleton import split_by_grammar
    from calli.decompose.skeleton_graph import pair_branches

    lab = Labeller(medians_work, r_scale, matched)
    rows = {"junction": [], "corner": [], "spur": []}

    def pair(g, dt):
        lab.on_graph(g, dt)
        # Spurs first, and those the GT calls overshoots go, as decoding drops them.
        deg = g.degrees()
        ids_at: dict = {}  # node → {half-edge: GT stroke}
        for node, hes, _dirs, r, _rule in junctions(g, dt):
            ids_at[node] = {he: lab.stroke(branch_points(g, he, r), r) for he in hes}
        for he, x in spur_candidates(g, dt):
            e = g.edges[he[0]]
            node = e.u if he[1] == 0 else e.v
            r = max(radius_at(dt, g.centre[node]), r_scale)
            y = spur_label(g, he, lab.dense, r, ids_at[node])
            if not math.isnan(y):
                rows["spur"].append((x, y))
                if y > 0.5 and deg[node] > 2:
                    e.alive = False
                    deg[e.u] -= 1
                    deg[e.v] -= 1
        for node, hes, dirs, r, rule in junctions(g, dt):
            ids = [lab.stroke(branch_points(g, he, r), r) for he in hes]
            for i in range(len(hes)):
                for j in range(i + 1, len(hes)):
                    if ids[i] < 0 or ids[j] < 0:
                        continue
                    x = junction_features(g, dt, node, hes, dirs, r, rule, i, j)
                    rows["junction"].append((x, float(ids[i] == ids[j])))
        return pair_branches(g, dt)

    def split(pts, eps, min_piece, dt=None):
        if len(pts) >= 3:
            vs, arc, rule_cuts, r_med = corner_candidates(pts, eps, min_piece)
            for k in range(1, len(vs) - 1):
                lo, mid, hi = vs[k - 1], vs[k], vs[k + 1]
                cut = max(1, int(r_med))
                before = pts[lo : max(lo + 1, mid - cut)]
                after = pts[min(hi, mid + cut) : hi + 1]
                a, b = lab.stroke(before, r_med), lab.stroke(after, r_med)
                if a < 0 or b < 0:
                    continue
                x = corner_features(pts, vs, k, arc, rule_cuts, r_med, dt)
                rows["corner"].append((x, float(a != b)))
        return split_by_grammar(pts, eps, min_piece)

    return pair, split, rows


def matched_paths(g, dt, medians_work: list[np.ndarray], r_scale: float) -> list[np.ndarray]:
    """Each GT median's path over the skeleton graph ``g``: the cheapest walk along the graph's
    points from near the median's start to near its end, each step costing its length times
    ``1 + (d / σ)²`` (``d`` the point's distance from the median, σ the ink's median radius), so
    the walk hugs its median and cannot jump between pieces the way a nearest-median vote can
    in a crowded glyph. An empty array where no graph point lies near the median."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra
    from scipy.spatial import cKDTree

    from calli.decompose.polyline import radius_at
    from calli.geometry import resample_polyline

    pts, a, b = [], [], []
    anchor: dict[int, int] = {}  # node → index of its centre

    def node_index(n: int) -> int:
        if n not in anchor:
            anchor[n] = len(pts)
            pts.append(np.asarray(g.centre[n], float))
        return anchor[n]

    for e in g.edges:
        if not e.alive or len(e.pts) == 0:
            continue
        iu, iv = node_index(e.u), node_index(e.v)
        base = len(pts)
        pts.extend(np.asarray(e.pts, float))
        k = len(e.pts)
        a.extend([iu, *range(base, base + k - 1), base + k - 1])
        b.extend([base, *range(base + 1, base + k), iv])
    if not pts:
        return [np.zeros((0, 2)) for _ in medians_work]
    P = np.asarray(pts)
    a, b = np.asarray(a), np.asarray(b)
    step = np.linalg.norm(P[a] - P[b], axis=1) + 1e-3
    sigma = max(float(np.median([radius_at(dt, p) for p in P[:: max(1, len(P) // 200)]])), r_scale)
    tree = cKDTree(P)
    n = len(P)
    out = []
    for m in medians_work:
        m = np.asarray(m, float)
        dense = resample_polyline(m, 1.0) if len(m) > 1 else m
        d = cKDTree(dense).query(P)[0]
        c = 1.0 + (d / sigma) ** 2
        w = step * 0.5 * (c[a] + c[b])
        ends = []
        for q in (m[0], m[-1]):
            near = tree.query_ball_point(q, 3.0 * sigma)
            if not near:
                near = [int(tree.query(q)[1])]
            dq = np.linalg.norm(P[near] - q, axis=1)
            ends.append((np.asarray(near), dq + dq**2 / sigma))
        s, t = n, n + 1
        rows = np.concatenate([a, b, np.full(len(ends[0][0]), s), ends[1][0]])
        cols = np.concatenate([b, a, ends[0][0], np.full(len(ends[1][0]), t)])
        data = np.concatenate([w, w, ends[0][1], ends[1][1]])
        mat = coo_matrix((data, (rows, cols)), shape=(n + 2, n + 2)).tocsr()
        dist, pred = dijkstra(mat, indices=s, return_predecessors=True)
        if not np.isfinite(dist[t]):
            out.append(np.zeros((0, 2)))
            continue
        path, k = [], int(pred[t])
        while k != s and k >= 0:
            path.append(k)
            k = int(pred[k])
        out.append(P[path[::-1]])
    return out


class Labeller:
    """Which GT stroke a run of skeleton points follows: by the least mean distance to the GT
    medians (``matched=False``, the labels seg-v1…v4 trained on), or to each median's path
    over the skeleton graph (:func:`matched_paths`), set per glyph by :meth:`on_graph`."""

    def __init__(self, medians_work: list[np.ndarray], r_scale: float, matched: bool = False):
        from scipy.spatial import cKDTree

        from calli.geometry import resample_polyline

        self.medians = medians_work
        self.r_scale = r_scale
        self.matched = matched
        self.dense = [cKDTree(resample_polyline(m, 1.0) if len(m) > 1 else m) for m in medians_work]
        self.trees = self.dense

    def on_graph(self, g, dt) -> None:
        if not self.matched:
            return
        from scipy.spatial import cKDTree

        paths = matched_paths(g, dt, self.medians, self.r_scale)
        self.trees = [cKDTree(p) if len(p) else t for p, t in zip(paths, self.dense, strict=True)]

    def tol(self, r: float) -> float:
        return LABEL_TOL * max(r, self.r_scale)

    def stroke(self, points: np.ndarray, r: float) -> int:
        return which_stroke(points, self.trees, self.tol(r))
