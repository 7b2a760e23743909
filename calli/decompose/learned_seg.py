"""Learned segmentation decisions over the skeleton's pieces, run in NumPy.

The skeleton method makes two kinds of segmentation decision by rule
(:mod:`calli.decompose.skeleton`): at each junction, which branch pairs continue as one stroke
(good continuation up to ``MAX_TURN_DEG``), and at each Douglas–Peucker corner of a chain,
whether a new stroke starts (the hanzi stroke grammar). Here a small MLP scores each decision
from hand-built features (:func:`junction_features`, :func:`corner_features`), the rules' own
decision among them, and the decisions are decoded as the rules decode theirs: pairs greedily
by probability (each branch once), cuts where the probability passes one half.

The labels come from the ground truth (:mod:`calli.decompose.learned_seg_labels`).
"""

from __future__ import annotations

import math
from functools import cache
from pathlib import Path

import numpy as np

from calli.decompose.learned import mlp
from calli.decompose.learned_seg_rows import N_CORNER as N_CORNER  # the rows' widths, re-exported
from calli.decompose.learned_seg_rows import N_JUNCTION as N_JUNCTION
from calli.decompose.learned_seg_rows import ink_grid
from calli.errors import InputError

WEIGHTS_NAME = "seg-v5"
WORK = 256.0
N_SPUR = 17
#: Junction branches to a free end shorter than this many radii are spur candidates.
SPUR_MAX_K = 6.0
#: The spur model's probability above which a candidate is dropped.
SPUR_P = 0.5
#: Branches shorter than this many radii always continue (see :func:`learned_pair`).
STUB_K = 3.0
#: How sure (|logit|) the junction model must be to overrule the rules' decision.
SURE = 1.0
#: How sure the corner model must be (seg-v5, chosen on 4200–4399; seg-v3 and v4: 2; seg-v2 used
#: SURE); PRINT_CORNER_SURE for a print glyph (seg-v4's print member, decoded as seg-v4 did).
CORNER_SURE = 3.0
PRINT_CORNER_SURE = 2.0
#: The finish drops strokes that add fewer own ink px than this (stubs left at junctions); one
#: that continues a kept stroke lengthens it instead (``FinishRecipe.prune_continue``).
PRUNE_PX = 80


# --------------------------------------------------------------------------- features


def branch_points(g, he, r: float) -> np.ndarray:
    from calli.decompose.polyline import cumulative_length
    from calli.decompose.skeleton_graph import _away

    pts = _away(g, he)
    arc = cumulative_length(pts)
    sel = (arc >= 0.8 * r) & (arc <= max(4.0 * r, 10.0))
    return pts[sel] if sel.sum() >= 2 else pts[len(pts) // 3 :]


def junctions(g, dt):
    """Per node with ≥ 3 branches: (node, half-edges, directions, radius, rule links)."""
    from calli.decompose.polyline import direction, radius_at
    from calli.decompose.skeleton_graph import pair_branches

    rule = pair_branches(g, dt)
    out = []
    for n, hes in enumerate(g.half_edges()):
        if len(hes) < 3:
            continue
        r = max(radius_at(dt, g.centre[n]), 1.0)
        dirs = [direction(away_points(g, he), r) for he in hes]
        out.append((n, hes, dirs, r, rule))
    return out


def away_points(g, he):
    from calli.decompose.skeleton_graph import _away

    return _away(g, he)


def junction_features(g, dt, node, hes, dirs, r, rule, i, j) -> np.ndarray:
    """Features of continuing branch i into branch j at a junction (order-free)."""
    from calli.decompose.polyline import path_length

    deg = g.degrees()
    turn = math.degrees(math.acos(float(np.clip(-dirs[i] @ dirs[j], -1, 1))))
    turns = sorted(
        math.degrees(math.acos(float(np.clip(-dirs[a] @ dirs[b], -1, 1))))
        for a in range(len(hes))
        for b in range(a + 1, len(hes))
    )
    rank = turns.index(turn) / max(len(turns) - 1, 1)
    best_i = min(
        math.degrees(math.acos(float(np.clip(-dirs[i] @ dirs[k], -1, 1))))
        for k in range(len(hes))
        if k != i
    )
    best_j = min(
        math.degrees(math.acos(float(np.clip(-dirs[j] @ dirs[k], -1, 1))))
        for k in range(len(hes))
        if k != j
    )
    li, lj = (path_length(away_points(g, hes[k])) for k in (i, j))
    ei, ej = (g.edges[hes[k][0]] for k in (i, j))
    free_i = deg[ei.v if hes[i][1] == 0 else ei.u] == 1
    free_j = deg[ej.v if hes[j][1] == 0 else ej.u] == 1
    a, b = (dirs[i], dirs[j]) if dirs[i][1] <= dirs[j][1] else (dirs[j], dirs[i])
    la, lb = (li, lj) if dirs[i][1] <= dirs[j][1] else (lj, li)
    return np.array(
        [
            turn / 180.0,
            rank,
            len(hes) / 4.0,
            r / 10.0,
            *a,
            *b,
            min(la, 200.0) / WORK,
            min(lb, 200.0) / WORK,
            float(free_i) + float(free_j),
            float(rule.get(hes[i]) == hes[j]),
            (best_i + best_j) / 360.0,
            abs(best_i - best_j) / 180.0,
            g.centre[node][0] / WORK,
            g.centre[node][1] / WORK,
            float(hes[i][0] == hes[j][0]),  # both ends of one edge (a loop)
            *ink_grid(dt, g.centre[node], r),
        ]
    )


def corner_features(pts, vs, k, arc, rule_cuts, r_med, dt=None) -> np.ndarray:
    """Features of cutting the chain ``pts`` at its Douglas–Peucker vertex ``vs[k]``."""
    from calli.decompose.polyline import direction_class

    a, b = pts[vs[k]] - pts[vs[k - 1]], pts[vs[k + 1]] - pts[vs[k]]
    na, nb = np.hypot(*a) + 1e-9, np.hypot(*b) + 1e-9
    # the products summed by hand, not ``a @ b``: a BLAS dot may fuse them (FMA) on one CPU and
    # not on another, and the batched rows must equal these bit for bit
    turn = math.degrees(math.acos(float(np.clip((a[0] * b[0] + a[1] * b[1]) / (na * nb), -1, 1))))
    cross = float(a[0] * b[1] - a[1] * b[0]) / (na * nb)
    classes = ("R", "D", "DL", "DR")
    ca, cb = direction_class(a), direction_class(b)
    return np.array(
        [
            turn / 180.0,
            cross,
            *(a / na),
            *(b / nb),
            na / WORK,
            nb / WORK,
            arc[vs[k]] / WORK,
            (arc[-1] - arc[vs[k]]) / WORK,
            r_med / 10.0,
            float(vs[k] in rule_cuts),
            float(ca in classes),
            float(cb in classes),
            pts[vs[k]][0] / WORK,
            pts[vs[k]][1] / WORK,
            *ink_grid(dt, pts[vs[k]], r_med),
        ]
    )


def _rule_cut_indices(pts, eps, min_piece) -> set[int]:
    from calli.decompose.skeleton import split_by_grammar

    pieces = split_by_grammar(pts, eps, min_piece)
    out, at = set(), 0
    for p in pieces[:-1]:
        at += len(p) - 1
        out.add(at)
    return out


def corner_candidates(pts, eps, min_piece):
    """(vertices, arc, rule cuts, r_med) of a chain: what corner_features needs."""
    from calli.decompose.polyline import cumulative_length
    from calli.decompose.skeleton import corners

    vs = corners(pts, eps, min_piece) if len(pts) >= 3 else [0, len(pts) - 1]
    return vs, cumulative_length(pts), _rule_cut_indices(pts, eps, min_piece), min_piece / 2.0


def spur_candidates(g, dt) -> list[tuple[tuple[int, int], np.ndarray]]:
    """Per branch from a junction (≥ 3 branches) to a free end, shorter than ``SPUR_MAX_K``
    radii: (half-edge at the junction, its features). Such a branch is a stroke (a 点, the
    start of a 竖) or an overshoot the spur pruning left (the shoulder of a 横折, a brush head
    at a corner)."""
    from calli.decompose.polyline import direction, path_length, radius_at

    deg = g.degrees()
    out = []
    for n, hes in enumerate(g.half_edges()):
        if len(hes) < 3:
            continue
        r = max(radius_at(dt, g.centre[n]), 1.0)
        lines = [away_points(g, he) for he in hes]
        lens = [path_length(p) for p in lines]
        dirs = [direction(p, r) for p in lines]
        far = [g.edges[he[0]].v if he[1] == 0 else g.edges[he[0]].u for he in hes]
        for i, he in enumerate(hes):
            if deg[far[i]] != 1 or lens[i] >= SPUR_MAX_K * r:
                continue
            others = [k for k in range(len(hes)) if k != i]
            turn_to = [_turn(dirs[i], dirs[k]) for k in others]
            through = min(_turn(dirs[a], dirs[b]) for a in others for b in others if a < b)
            pts = lines[i]
            widths = np.array([radius_at(dt, p) for p in pts[:: max(1, len(pts) // 6)]])
            tip = radius_at(dt, pts[-1])
            x = [
                lens[i] / r / SPUR_MAX_K,
                lens[i] / WORK,
                r / 10.0,
                len(hes) / 4.0,
                tip / r,
                float(widths.mean()) / r,
                float(widths.min()) / r,
                min(turn_to) / 180.0,
                max(turn_to) / 180.0,
                through / 180.0,
                *dirs[i],
                float(np.hypot(*(pts[-1] - pts[0]))) / max(lens[i], 1e-6),
                min(min(lens[k] for k in others), 200.0) / WORK,
                float(sum(deg[far[k]] == 1 for k in others)),
                g.centre[n][0] / WORK,
                g.centre[n][1] / WORK,
            ]
            out.append((he, np.array(x)))
    return out


def _turn(a: np.ndarray, b: np.ndarray) -> float:
    """Degrees turned going from a branch with direction ``a`` on into one with ``b``."""
    return math.degrees(math.acos(float(np.clip(-a @ b, -1, 1))))


def drop_spurs(
    g, dt, w, spur_p: float = SPUR_P, table: list | None = None
) -> dict[tuple[float, float], np.ndarray]:
    """Kill the junction branches the spur model calls overshoots (p > ``spur_p``), at most
    all but two of a junction's branches, surest first (none for weights with no spur model).
    ``table``: the graph's :func:`~calli.decompose.learned_seg_rows.junction_table`, when the
    caller has it.

    The dropped spurs' ink is not lost: they are returned, {node point: the longest dropped
    spur's points from the node to its tip}, for the stroke through the node to draw
    (:func:`splice`), so a 竖提's heel or a 横折's shoulder is drawn with the spur's own widths.
    """
    from calli.decompose import learned_seg_rows as rows

    if "spur.w0" not in w and "m0.spur.w0" not in w:
        return {}
    table = rows.junction_table(g, dt) if table is None else table
    deg = g.degrees()
    hes, x = rows.spur_rows(table, dt, deg, SPUR_MAX_K)
    if not hes:
        return {}
    p = 1.0 / (1.0 + np.exp(-logit(np.array(x), w, "spur")))
    length = {he: J.lens[i] for J in table for i, he in enumerate(J.hes)}
    line = {he: J.lines[i] for J in table for i, he in enumerate(J.hes)}
    spurs: dict[int, tuple[np.ndarray, float]] = {}  # node → the longest dropped spur
    for k in np.argsort(-p):
        e = g.edges[hes[k][0]]
        node = e.u if hes[k][1] == 0 else e.v
        if p[k] > spur_p and deg[node] > 2:
            e.alive = False
            deg[e.u] -= 1
            deg[e.v] -= 1
            if node not in spurs or length[hes[k]] > spurs[node][1]:
                spurs[node] = (line[hes[k]], length[hes[k]])
    return {tuple(g.centre[node].tolist()): pts for node, (pts, _) in spurs.items()}


def splice(pieces: list[np.ndarray], detours: dict) -> list[np.ndarray]:
    """The pieces of a chain with each dropped spur drawn by the piece through its node: out
    to the tip and back where the node is inside a piece, on to the tip where a piece ends
    there (of two, the one the spur continues straightest)."""
    if not detours:
        return pieces
    out = list(pieces)
    for c, spur in detours.items():
        if len(spur) < 2:
            continue
        at = np.asarray(c)
        hits = [(k, np.flatnonzero((np.abs(p - at) < 1e-6).all(axis=1))) for k, p in enumerate(out)]
        inner = [(k, int(i[0])) for k, i in hits if len(i) and 0 < i[0] < len(out[k]) - 1]
        if inner:
            k, i = inner[0]
            p = out[k]
            out[k] = np.vstack([p[: i + 1], spur[1:], spur[-2::-1], p[i + 1 :]])
            continue
        ends = [(k, int(i[0])) for k, i in hits if len(i)]
        if not ends:
            continue
        k, i = max(ends, key=lambda ki: _ahead(out[ki[0]], ki[1], spur))
        out[k] = np.vstack([spur[:0:-1], out[k]]) if i == 0 else np.vstack([out[k], spur[1:]])
    return out


# --------------------------------------------------------------------------- model


def weights_path(name: str = WEIGHTS_NAME) -> Path:
    from calli.resources import weights_dir

    return weights_dir() / f"{name}.safetensors"


@cache
def load(path: str | None = None) -> dict[str, np.ndarray]:
    from safetensors.numpy import load_file

    p = Path(path) if path else weights_path()
    if not p.is_file():
        raise InputError(f"{p}: no segmentation weights (train them with `calli train seg`)")
    return load_file(str(p))


def face_features(mask: np.ndarray) -> np.ndarray:
    """What tells a print face (Song, Hei, Ming) from a brush face (Kai) in a glyph's working
    mask (N_FACE,): the edges' direction histogram (36 bins of 5°, weighted by the gradient:
    print faces put their edges at 0° and 90°, a brush's 横 rise to the right), the log median
    ink depth, its spread over its mean and the ink's share of the canvas."""
    import cv2

    h, w = mask.shape
    # at half size (a quarter of the pixels): the area mean is the blur the gradient needs
    soft = cv2.resize(mask.astype(np.float32), (w // 2, h // 2), interpolation=cv2.INTER_AREA)
    gx = cv2.Sobel(soft, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(soft, cv2.CV_32F, 0, 1, ksize=3)
    mag = np.hypot(gx, gy)
    edge = mag > 0.2
    angle = np.degrees(np.arctan2(gy[edge], gx[edge])) % 180
    hist = np.histogram(angle, bins=36, range=(0, 180), weights=mag[edge])[0]
    hist = hist / max(float(hist.sum()), 1e-9)
    depth = 2 * cv2.distanceTransform((soft >= 0.5).astype(np.uint8), cv2.DIST_L2, 5)
    inner = depth[depth > 0]
    if not len(inner):
        return np.r_[hist, 0.0, 0.0, 0.0]
    spread = float(inner.std() / max(float(inner.mean()), 1e-9))
    return np.r_[hist, np.log(np.median(inner) + 1), spread, mask.mean()]


N_FACE = 39


def is_print(w: dict[str, np.ndarray], mask: np.ndarray) -> bool:
    """The face gate's verdict (logistic over :func:`face_features`): a print face?"""
    z = (face_features(mask) - w["gate.mu"]) / w["gate.sd"]
    return float(z @ w["gate.w"] + w["gate.b"][0]) > 0


def for_face(w: dict[str, np.ndarray], mask: np.ndarray) -> dict[str, np.ndarray]:
    """The members that decide this glyph: weights with a face gate (seg-v4) hold a brush
    ensemble (``m0.…``, ``m1.…``, trained on the Kai faces) and a print member (``print.…``,
    trained on print faces too); the gate picks one. Other weights decide every glyph."""
    if "gate.w" not in w or not is_print(w, mask):
        return w
    return {k.removeprefix("print."): v for k, v in w.items() if k.startswith("print.")}


def logit(x: np.ndarray, w: dict[str, np.ndarray], kind: str) -> np.ndarray:
    """The ``kind`` model's logits (spur, junction, corner); for an ensemble (seg-v3: arrays
    ``m0.…``, ``m1.…``, one set per member), the mean of its members' logits."""
    return scorer(w, kind)(x)


def scorer(w: dict[str, np.ndarray], kind: str):
    """:func:`logit` as a function of the rows, the ensemble's members looked up once."""
    members = sorted({k.split(".")[0] for k in w if k.startswith("m") and k[1].isdigit()})
    if not members:
        return lambda x: mlp(x, w, f"{kind}.")
    prefixes = [f"{m}.{kind}." for m in members]
    return lambda x: np.mean([mlp(x, w, p) for p in prefixes], axis=0)


def _ahead(p: np.ndarray, i: int, spur: np.ndarray) -> float:
    """How straight ``spur`` (from p[i], an end of p) continues the piece p: the cosine."""
    v, d = p[i] - p[1 if i == 0 else -2], spur[-1] - spur[0]
    return float(v @ d) / (np.hypot(*v) * np.hypot(*d) + 1e-9)


def learned_pair(w, sure: float = SURE, spur_p: float = SPUR_P, detours: dict | None = None):
    """A ``pair(g, dt)`` for :func:`decompose_skeleton`: drop the spurs, then at each junction
    the most likely pairing under the model, the rules' pairs favoured by ``sure`` (log-odds).
    ``detours``, when given, receives the dropped spurs that the split hook splices in."""
    from calli.decompose import learned_seg_rows as rows
    from calli.decompose.skeleton_graph import MAX_TURN_DEG

    junction = scorer(w, "junction")

    def pair(g, dt) -> dict:
        table = rows.junction_table(g, dt)
        dropped = drop_spurs(g, dt, w, spur_p, table)
        if detours is not None:
            detours.clear()
            detours.update(dropped)
        link: dict = {}
        for hes in g.half_edges():
            if len(hes) == 2:
                link[hes[0]], link[hes[1]] = hes[1], hes[0]
        deg = g.degrees()
        js = [J for J in (J.alive(g) for J in table) if J is not None]
        # every junction's candidates in one call of the model
        cands, x, rules = [], [], []
        for J in js:
            rule = rows.rule_pairs(J, MAX_TURN_DEG)
            cand, xs = rows.junction_rows(J, deg, rule)
            cands.append(cand)
            x += xs
            rules.append(rule)
        p = junction(np.array(x)) if x else np.zeros(0)
        at = 0
        for J, cand, rule in zip(js, cands, rules, strict=True):
            hes, dirs = J.hes, J.dirs
            # The rules' pairs are favoured by ``sure``, the others held back by as much: a
            # pair goes against the rules only where the model is that sure.
            gain = {
                (i, j): float(s) + (sure if rule.get(i) == j else -sure)
                for s, (i, j) in zip(p[at : at + len(cand)], cand, strict=True)
            }
            at += len(cand)
            used: set[int] = set()
            for i, j in best_matching(len(hes), gain):
                used |= {i, j}
                link[hes[i]], link[hes[j]] = hes[j], hes[i]
            # A branch shorter than STUB_K radii is no stroke of its own: it continues into
            # the free branch it turns least into, whatever the model said.
            for i in range(len(hes)):
                if i in used or J.lens[i] >= STUB_K * J.r:
                    continue
                free = [j for j in range(len(hes)) if j != i and j not in used]
                if free:
                    j = min(free, key=lambda j: float(dirs[i] @ dirs[j]))
                    used |= {i, j}
                    link[hes[i]], link[hes[j]] = hes[j], hes[i]
        return link

    return pair


def best_matching(n: int, gain: dict[tuple[int, int], float]) -> list[tuple[int, int]]:
    """The pairs (i < j) of ``n`` branches, each branch in at most one, of greatest total gain,
    taking only pairs of positive gain (the most likely pairing when ``gain`` are log-odds)."""

    def best(free: tuple[int, ...]) -> tuple[float, list]:
        if len(free) < 2:
            return 0.0, []
        i, rest = free[0], free[1:]
        top = best(rest)  # i left alone
        for k, j in enumerate(rest):
            g = gain.get((i, j), 0.0)
            if g > 0:
                sub = best(rest[:k] + rest[k + 1 :])
                if g + sub[0] > top[0]:
                    top = (g + sub[0], [(i, j), *sub[1]])
        return top

    if n > 8:  # a rare knot: greedy
        out, used = [], set()
        for (i, j), g in sorted(gain.items(), key=lambda t: -t[1]):
            if g > 0 and i not in used and j not in used:
                used |= {i, j}
                out.append((i, j))
        return out
    return best(tuple(range(n)))[1]


def learned_split(w, sure: float = CORNER_SURE, detours: dict | None = None):
    """A ``split(pts, eps, min_piece)`` for :func:`decompose_skeleton`: cut where the model
    says (the rules' cuts favoured by ``sure``), then :func:`splice` in the ``detours``."""
    import itertools

    from calli.decompose.learned_seg_rows import corner_rows

    corner = scorer(w, "corner")

    def split(pts, eps, min_piece, dt=None):
        return splice(cut(pts, eps, min_piece, dt), detours or {})

    def cut(pts, eps, min_piece, dt):
        if len(pts) < 3:
            return [pts]
        vs, x, rule = corner_rows(pts, eps, min_piece, dt)
        if len(vs) < 3:
            return [pts]
        p = corner(x)
        keep = [(s > -sure) if r else (s > sure) for s, r in zip(p, rule, strict=True)]
        cuts = [0] + [vs[k + 1] for k, c in enumerate(keep) if c] + [len(pts) - 1]
        return [pts[i : j + 1] for i, j in itertools.pairwise(cuts) if j > i]

    return split


def decompose(
    mask: np.ndarray,
    path: str | None = None,
    sure: float = SURE,
    spur_p: float = SPUR_P,
    corner_sure: float | None = None,
):
    """:func:`decompose_skeleton` with the learned spurs, pairing and cuts (``sure``: how sure
    the junction model must be to overrule the rules; ``corner_sure`` the corner model, by
    default CORNER_SURE, or PRINT_CORNER_SURE where the face gate sends the glyph to the print
    member)."""
    from calli.decompose.skeleton import decompose_skeleton

    base = load(path)
    w = for_face(base, mask)
    if corner_sure is None:
        corner_sure = CORNER_SURE if w is base else PRINT_CORNER_SURE
    detours: dict = {}
    pair = learned_pair(w, sure, spur_p, detours)
    split = learned_split(w, corner_sure, detours)
    return decompose_skeleton(mask, pair=pair, split=split)
