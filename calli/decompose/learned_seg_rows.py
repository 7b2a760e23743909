"""The learned segmentation's features for all of a glyph's candidates at once: the decoder's
path.

:mod:`calli.decompose.learned_seg` defines each feature one candidate at a time
(:func:`~calli.decompose.learned_seg.spur_candidates`, ``junction_features``,
``corner_features``), as the training labels call them. Called that way for every candidate
of a glyph, each call measures its branches again (a branch's direction three times, every turn
at a junction once per pair) and the rules' decisions are recomputed from scratch. Here each
branch is measured once per glyph (:class:`Junction`), the turns at a junction once, and the
rules' own decisions (``pair_branches``, ``split_by_grammar``) are read off the same
measurements. The rows are the same numbers, bit for bit, in the same order
(tests/test_learned_seg_rows.py), so the decisions are the same too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

WORK = 256.0  # = learned_seg.WORK

#: The ink around a junction or corner, sampled on a GRID × GRID lattice GRID_STEP radii apart
#: (:func:`ink_grid`), ends the junction and corner rows (seg-v1…v4 read only the columns
#: before it).
GRID = 7
GRID_STEP = 1.25
N_GRID = GRID * GRID
#: A junction pair's and a corner's row: the hand-built features, then the grid.
N_JUNCTION = 17 + N_GRID
N_CORNER = 16 + N_GRID


_GRID_OFFS = np.stack(
    np.meshgrid(np.arange(GRID) - GRID // 2, np.arange(GRID) - GRID // 2), -1
).reshape(-1, 2)


def ink_grid(dt, c, r: float) -> np.ndarray:
    """(N_GRID,): the ink's depth (the distance transform over ``r``, capped at 2, halved) at a
    lattice of points ``GRID_STEP * r`` apart centred on ``c`` (x, y in pixel indices), row by
    row; 0 off the ink and off the canvas. What a box or a crowd of strokes looks like around a
    decision, which the hand-built features cannot say. ``c`` of shape (K, 2): (K, N_GRID)."""
    c = np.asarray(c, float)
    if dt is None:
        return np.zeros((*c.shape[:-1], N_GRID))
    h, w = dt.shape
    q = np.rint(c[..., None, :] + _GRID_OFFS * (GRID_STEP * r)).astype(int)
    ok = (q[..., 0] >= 0) & (q[..., 0] < w) & (q[..., 1] >= 0) & (q[..., 1] < h)
    out = np.zeros(q.shape[:-1])
    out[ok] = np.minimum(dt[q[..., 1][ok], q[..., 0][ok]] / r, 2.0) / 2.0
    return out


@dataclass
class Junction:
    """A node with ≥ 3 alive branches; per branch (in ``g.half_edges()`` order) its half-edge,
    its points from the node, their length and direction, and the node at its far end."""

    node: int
    centre: tuple[float, float]  # the node's x, y / WORK
    r: float  # the ink's radius at the node, at least 1
    hes: list[tuple[int, int]]
    lines: list[np.ndarray]
    lens: list[float]
    dirs: list[np.ndarray]
    far: list[int]
    turn: list[list[float]]  # degrees turned going on from branch i into branch j
    grid: list[float]  # learned_seg.ink_grid around the node

    def alive(self, g) -> Junction | None:
        """This junction less its dead branches; None when fewer than 3 are left."""
        keep = [k for k, he in enumerate(self.hes) if g.edges[he[0]].alive]
        if len(keep) == len(self.hes):
            return self
        if len(keep) < 3:
            return None
        return Junction(
            self.node,
            self.centre,
            self.r,
            [self.hes[k] for k in keep],
            [self.lines[k] for k in keep],
            [self.lens[k] for k in keep],
            [self.dirs[k] for k in keep],
            [self.far[k] for k in keep],
            [[self.turn[a][b] for b in keep] for a in keep],
            self.grid,
        )


def junction_table(g, dt) -> list[Junction]:
    """The graph's junctions, each branch measured once."""
    from calli.decompose.polyline import direction, path_length, radius_at
    from calli.decompose.skeleton_graph import _away

    out = []
    for n, hes in enumerate(g.half_edges()):
        if len(hes) < 3:
            continue
        r = max(radius_at(dt, g.centre[n]), 1.0)
        lines = [_away(g, he) for he in hes]
        dirs = [direction(p, r) for p in lines]
        m = len(hes)
        turn = [[0.0] * m for _ in range(m)]
        for i in range(m):
            for j in range(i + 1, m):
                t = -dirs[i] @ dirs[j]
                turn[i][j] = turn[j][i] = math.degrees(math.acos(min(max(float(t), -1.0), 1.0)))
        far = [g.edges[e].v if end == 0 else g.edges[e].u for e, end in hes]
        lens = [path_length(p) for p in lines]
        centre = (g.centre[n][0] / WORK, g.centre[n][1] / WORK)
        grid = ink_grid(dt, g.centre[n], r).tolist()
        out.append(Junction(n, centre, r, hes, lines, lens, dirs, far, turn, grid))
    return out


def spur_rows(table: list[Junction], dt, deg, max_k: float):
    """(half-edges, rows) of the spur candidates (``learned_seg.spur_candidates``)."""
    from calli.decompose.polyline import radius_at

    hes, rows = [], []
    for J in table:
        n = len(J.hes)
        for i, he in enumerate(J.hes):
            if deg[J.far[i]] != 1 or J.lens[i] >= max_k * J.r:
                continue
            others = [k for k in range(n) if k != i]
            turn_to = [J.turn[i][k] for k in others]
            through = min(J.turn[a][b] for a in others for b in others if a < b)
            pts = J.lines[i]
            widths = np.array([radius_at(dt, p) for p in pts[:: max(1, len(pts) // 6)]])
            tip = radius_at(dt, pts[-1])
            r, length = J.r, J.lens[i]
            hes.append(he)
            rows.append(
                [
                    length / r / max_k,
                    length / WORK,
                    r / 10.0,
                    n / 4.0,
                    tip / r,
                    float(widths.mean()) / r,
                    float(widths.min()) / r,
                    min(turn_to) / 180.0,
                    max(turn_to) / 180.0,
                    through / 180.0,
                    *J.dirs[i],
                    float(np.hypot(*(pts[-1] - pts[0]))) / max(length, 1e-6),
                    min(min(J.lens[k] for k in others), 200.0) / WORK,
                    float(sum(deg[J.far[k]] == 1 for k in others)),
                    *J.centre,
                ]
            )
    return hes, rows


def rule_pairs(J: Junction, max_turn: float) -> dict[int, int]:
    """Branch → branch the rules continue it into (``skeleton_graph.pair_branches``)."""
    cands = sorted(
        (J.turn[i][j], i, j) for i in range(len(J.hes)) for j in range(i + 1, len(J.hes))
    )
    out: dict[int, int] = {}
    for turn, i, j in cands:
        if turn <= max_turn and i not in out and j not in out:
            out[i], out[j] = j, i
    return out


def junction_rows(J: Junction, deg, rule: dict[int, int]):
    """(pairs i < j, rows) of a junction's continuation candidates
    (``learned_seg.junction_features``)."""
    n = len(J.hes)
    cand = [(i, j) for i in range(n) for j in range(i + 1, n)]
    turns = sorted(J.turn[i][j] for i, j in cand)
    best = [min(J.turn[i][k] for k in range(n) if k != i) for i in range(n)]
    free = [deg[f] == 1 for f in J.far]
    rows = []
    for i, j in cand:
        turn = J.turn[i][j]
        low = J.dirs[i][1] <= J.dirs[j][1]
        a, b = (J.dirs[i], J.dirs[j]) if low else (J.dirs[j], J.dirs[i])
        la, lb = (J.lens[i], J.lens[j]) if low else (J.lens[j], J.lens[i])
        rows.append(
            [
                turn / 180.0,
                turns.index(turn) / max(len(turns) - 1, 1),
                n / 4.0,
                J.r / 10.0,
                *a,
                *b,
                min(la, 200.0) / WORK,
                min(lb, 200.0) / WORK,
                float(free[i]) + float(free[j]),
                float(rule.get(i) == j),
                (best[i] + best[j]) / 360.0,
                abs(best[i] - best[j]) / 180.0,
                *J.centre,
                float(J.hes[i][0] == J.hes[j][0]),
                *J.grid,
            ]
        )
    return cand, rows


def corner_rows(pts: np.ndarray, eps: float, min_piece: float, dt=None):
    """(corners, rows (C, N_CORNER), the rules' cut at each) of a chain of ≥ 3 points:
    ``learned_seg.corner_candidates`` and ``corner_features`` for all its corners at once,
    the rules' cuts (``skeleton.split_by_grammar``) from the same corners."""
    from calli.decompose.polyline import cumulative_length, direction_class
    from calli.decompose.skeleton import CORNER_DEG, HOOK_FRAC, HOOK_PX, TURNS, corners

    vs = corners(pts, eps, min_piece)
    if len(vs) < 3:
        return vs, np.zeros((0, N_CORNER)), []
    arc = cumulative_length(pts)
    d = pts[vs[1:]] - pts[vs[:-1]]  # (V - 1, 2): the pieces between corners
    norm = np.hypot(d[:, 0], d[:, 1])
    cls = [direction_class(v) for v in d.tolist()]
    a, b, na, nb = d[:-1], d[1:], norm[:-1], norm[1:]  # per corner: the pieces in and out
    dot = a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]
    # The rules' cuts, as split_by_grammar makes them (a hook is measured from the last cut);
    # in Python floats, the same doubles as numpy's scalars, at a fraction of their cost.
    arc_at = arc.tolist()
    na_l, nb_l, dot_l = na.tolist(), nb.tolist(), dot.tolist()
    cuts = [0]
    for c, k in enumerate(range(1, len(vs) - 1)):
        if na_l[c] < 1e-9 or nb_l[c] < 1e-9:
            continue
        if math.degrees(math.acos(_clip(dot_l[c] / (na_l[c] * nb_l[c])))) < CORNER_DEG:
            continue
        head, tail = arc_at[vs[k]] - arc_at[cuts[-1]], arc_at[-1] - arc_at[vs[k]]
        if head <= max(HOOK_PX, HOOK_FRAC * tail) or tail <= max(HOOK_PX, HOOK_FRAC * head):
            continue  # a brush head, a hook or a tail
        if cls[c + 1] not in TURNS.get(cls[c], set()):
            cuts.append(vs[k])
    rule = [v in cuts[1:] for v in vs[1:-1]]
    na, nb = na + 1e-9, nb + 1e-9
    turn = [math.degrees(math.acos(_clip(t))) for t in (dot / (na * nb)).tolist()]
    at = np.array(vs[1:-1])
    classes = ("R", "D", "DL", "DR")
    x = np.column_stack(
        [
            np.array(turn) / 180.0,
            (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]) / (na * nb),
            a / na[:, None],
            b / nb[:, None],
            na / WORK,
            nb / WORK,
            arc[at] / WORK,
            (arc[-1] - arc[at]) / WORK,
            np.full(len(at), min_piece / 2.0 / 10.0),
            np.array(rule, float),
            np.array([c in classes for c in cls[:-1]], float),
            np.array([c in classes for c in cls[1:]], float),
            pts[at] / WORK,
            ink_grid(dt, pts[at], min_piece / 2.0),
        ]
    )
    return vs, x, rule


def _clip(t) -> float:
    return min(max(float(t), -1.0), 1.0)
