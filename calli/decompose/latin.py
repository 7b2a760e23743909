"""Scripts other than hanzi: the skeleton read as a pen's path, and which script a glyph is in.

The hanzi method (:mod:`calli.decompose.skeleton`) cuts chains at corners no hanzi stroke turns
through and pairs branches at a junction only when they run nearly straight on. A pen writing
Latin cursive does neither: it turns through cusps (the top of an ``n`` arch, the bottom of a
``u``), runs round loops (``l``, ``e``) and crosses its own line. So for ``latin``:

1. the same cleaned mask, dots, skeleton graph, spur pruning and junction merging;
2. at every junction **all** branches are paired, greedily by the smallest turn, so that at
   most one branch (at a node of odd degree) ends there: the strokes are then as few as the
   graph allows (half its odd-degree nodes, per component), which is what a pen that lifts
   only when it must draws;
3. no corner cuts at all: cusps and loops are traversed;
4. each stroke is written from its left end (its top end when it is near vertical), and the
   strokes go left → right by the start of their box; a short stroke (a dot, a t's bar, an
   accent) goes after every longer stroke its box overlaps, as a pen dots an i last.

``other`` (Tamil, Devanagari, a drawing …) keeps the hanzi pairing by good continuation but
never cuts a corner, and orders as ``latin`` does.

:func:`detect` picks the script: from the character when it is known (Unicode block), else from
the image (:func:`image_script`).
"""

from __future__ import annotations

import math
import unicodedata
from functools import cache

import numpy as np

from calli.formats import Stroke

SCRIPTS = ("auto", "hanzi", "latin", "other")
#: A stroke shorter than this share of the longest one is a dot or a bar, written after.
SHORT_SHARE = 0.35
VERTICAL_DEG = 60.0
#: The longest line a pen runs back along, as a share of the ink's height.
RETRACE_SHARE = 0.3


def script_of_char(ch: str) -> str:
    """hanzi for CJK ideographs and radicals (and kana), latin for Latin letters, else other."""
    cp = ord(ch[0])
    if 0x2E80 <= cp <= 0x9FFF or 0xF900 <= cp <= 0xFAFF or 0x20000 <= cp <= 0x3FFFF:
        return "hanzi"
    try:
        name = unicodedata.name(ch[0])
    except ValueError:
        return "other"
    return "latin" if name.startswith("LATIN") else "other"


def image_features(mask: np.ndarray) -> dict[str, float]:
    """What tells a pen or script line from a brush glyph, for a letter or a whole word: width
    spread, ink per box, how far from square (|log aspect|: a hanzi fills its square, a letter
    is tall or a word wide), stroke width per ink height and in pixels, its 90th percentile
    per median, free ends, junctions and pieces of ink (log counts), and the line's length in
    ink heights."""
    import cv2

    from calli.geometry import ink_distance
    from calli.pixels import skeletonize

    m = np.asarray(mask, bool)
    if not m.any():
        return dict.fromkeys(FEATURES, 0.0)
    dt = ink_distance(m)
    sk = skeletonize(m)
    w = dt[sk] if sk.any() else dt[m]
    ys, xs = np.nonzero(m)
    h, wd = np.ptp(ys) + 1, np.ptp(xs) + 1
    kernel = np.ones((3, 3), np.float32)  # a skeleton pixel and its neighbours
    nb = cv2.filter2D(sk.astype(np.uint8), -1, kernel, borderType=cv2.BORDER_CONSTANT) * sk
    pieces = cv2.connectedComponents(m.astype(np.uint8), connectivity=8)[0] - 1
    median = float(np.median(w))
    return {
        "width_cv": float(np.std(w) / max(np.mean(w), 1e-9)),
        "fill": float(m.sum() / (h * wd)),
        "off_square": float(abs(np.log(h / wd))),
        "width_h": 2 * median / h,
        "log_ends": float(np.log1p(np.sum(nb == 2))),
        "log_junctions": float(np.log1p(np.sum(nb >= 4))),
        "log_width": float(np.log(median + 0.5)),
        "width_p90": float(np.percentile(w, 90)) / max(median, 1e-9),
        "log_pieces": float(np.log1p(pieces)),
        "length_h": float(sk.sum()) / h,
    }


def detect_terms(x: np.ndarray) -> np.ndarray:
    """The detector's terms of feature rows (..., F): the features, then every product of two
    (squares included): (..., F + F(F+1)/2)."""
    i, j = np.triu_indices(x.shape[-1])
    return np.concatenate([x, x[..., i] * x[..., j]], axis=-1)


def image_script(mask: np.ndarray) -> str:
    """hanzi or latin from the ink alone: a logistic score, quadratic in
    :func:`image_features`.

    A pen line keeps one width, a letter has few ends and a word is wide; a brush glyph varies
    in width, fills its square and a hanzi has many strokes. The weights were fitted by
    ``scripts/script_detect.py --fit`` on training renders only (train_5000 characters in the
    two Kai fonts; letters and words of Hershey faces that are not benchmark faces and of
    Debian's script and italic fonts), never on a benchmark set.
    """
    d = detector()
    f = image_features(mask)
    z = (detect_terms(np.array([f[k] for k in d["features"]])) - d["mean"]) / np.array(d["scale"])
    return "latin" if float(z @ np.array(d["w"]) + d["b"]) > d["margin"] else "hanzi"


FEATURES = (
    "width_cv",
    "fill",
    "off_square",
    "width_h",
    "log_ends",
    "log_junctions",
    "log_width",
    "width_p90",
    "log_pieces",
    "length_h",
)
#: The detector's weights and card (``scripts/script_detect.py --fit`` writes it).
DETECT_WEIGHTS = "script-v1.json"


@cache
def detector() -> dict:
    """The fitted detector: its features, the terms' mean and scale, weights, bias, margin."""
    import json

    from calli.resources import weights_dir

    return json.loads((weights_dir() / DETECT_WEIGHTS).read_text(encoding="utf-8"))


def detect(script: str, mask: np.ndarray, char: str | None) -> str:
    """The script to decompose in: the one asked for, else the character's, else the image's."""
    if script != "auto":
        return script
    if char:
        return script_of_char(char)
    return image_script(mask)


# --------------------------------------------------------------------------- pen paths


def retrace_edges(g, max_len: float) -> int:
    """Double short edges between two odd-degree junctions, shortest first; how many.

    A pen writing ``a``, ``d`` or ``n`` runs back along the line it just drew (the stem after
    the bowl, the arch's left side); the skeleton has the line once, so its two ends are
    junctions of odd degree and the strokes split there. A second copy of that edge makes both
    ends even, and the pairing then runs through it twice, as the pen did.
    """
    from calli.decompose.polyline import path_length
    from calli.decompose.skeleton_graph import _Edge

    deg = g.degrees()
    cands = sorted(
        (path_length(e.pts), i)
        for i, e in enumerate(g.edges)
        if e.alive
        and e.u != e.v
        and g.junction[e.u]
        and g.junction[e.v]
        and deg[e.u] % 2
        and deg[e.v] % 2
    )
    done: set[int] = set()
    n = 0
    for length, i in cands:
        e = g.edges[i]
        if length > max_len or e.u in done or e.v in done:
            continue
        g.edges.append(_Edge(e.u, e.v, e.pts.copy()))
        done |= {e.u, e.v}
        n += 1
    return n


def splice_rings(
    paths: list[tuple[np.ndarray, bool]], tol: float = 1.5
) -> list[tuple[np.ndarray, bool]]:
    """Each closed chain that touches another chain at a node, run inside that chain.

    Pairing at a junction can close a loop on itself (the bowl of an ``a``, the ring of an
    ``o`` with its tail): the pen still draws it in passing, so the ring is cut open where it
    meets the other chain and inserted there, one stroke instead of two.
    """
    out = [(p, c) for p, c in paths]
    changed = True
    while changed:
        changed = False
        for k, (ring, closed) in enumerate(out):
            if not closed or len(ring) < 3:
                continue
            loop = ring[:-1] if np.allclose(ring[0], ring[-1]) else ring
            best = None
            for j, (other, _) in enumerate(out):
                if j == k:
                    continue
                d = np.hypot(*(loop[:, None, :] - other[None, :, :]).transpose(2, 0, 1))
                i, t = np.unravel_index(int(np.argmin(d)), d.shape)
                if d[i, t] <= tol and (best is None or d[i, t] < best[0]):
                    best = (d[i, t], j, int(i), int(t))
            if best is None:
                continue
            _, j, i, t = best
            other, other_closed = out[j]
            rolled = np.roll(loop, -i, axis=0)
            merged = np.vstack([other[: t + 1], rolled, rolled[:1], other[t + 1 :]])
            out[j] = (merged, other_closed)
            del out[k]
            changed = True
            break
    return out


def orient_pen(pts: np.ndarray) -> np.ndarray:
    """From the left end, or from the top end when the chord is near vertical."""
    d = pts[-1] - pts[0]
    if np.hypot(*d) < 1e-9:
        return pts
    steep = math.degrees(math.atan2(abs(d[1]), abs(d[0]))) > VERTICAL_DEG
    flip = d[1] < 0 if steep else d[0] < 0
    return pts[::-1] if flip else pts


def order_pen(polys: list[np.ndarray]) -> list[np.ndarray]:
    """Left → right by box start; short strokes after the longer ones they overlap."""
    from calli.decompose.polyline import path_length

    if len(polys) <= 1:
        return list(polys)
    lens = [path_length(p) if len(p) > 1 else 0.0 for p in polys]
    longest = max(lens)
    boxes = [(p[:, 0].min(), p[:, 0].max()) for p in polys]
    order = sorted(range(len(polys)), key=lambda i: (boxes[i][0], polys[i][0, 1]))
    short = [i for i in order if lens[i] < SHORT_SHARE * longest]
    out = [i for i in order if i not in short]
    for i in short:
        lo, hi = boxes[i]
        after = [k for k, j in enumerate(out) if boxes[j][0] <= hi and boxes[j][1] >= lo]
        out.insert(max(after) + 1 if after else _by_x(out, boxes, lo), i)
    return [polys[i] for i in out]


def _by_x(out: list[int], boxes, x: float) -> int:
    return next((k for k, j in enumerate(out) if boxes[j][0] > x), len(out))


def decompose_pen(mask: np.ndarray, script: str = "latin") -> tuple[Stroke, ...]:
    """Ordered strokes of a boolean ink mask read as a pen's path (see the module)."""
    from calli.decompose.polyline import extend_to_edge, fit_polylines, radius_at
    from calli.decompose.skeleton import skeleton_graph_of
    from calli.decompose.skeleton_graph import MAX_TURN_DEG, chains, pair_branches
    from calli.geometry import translate

    traced = skeleton_graph_of(mask)
    if traced is None:
        return ()
    m, dt, polys, _, g = traced
    if script == "latin":
        ys = np.nonzero(m.any(axis=1))[0]
        retrace_edges(g, RETRACE_SHARE * float(ys[-1] - ys[0] + 1))
    link = pair_branches(g, dt, None if script == "latin" else MAX_TURN_DEG)
    paths = chains(g, link)
    if script == "latin":
        paths = splice_rings(paths)
    for pts, closed in paths:
        if not closed and len(pts) > 1:
            r0, r1 = radius_at(dt, pts[0]), radius_at(dt, pts[-1])
            pts = extend_to_edge(extend_to_edge(pts, m, True, r0), m, False, r1)
        polys.append(pts if closed else orient_pen(pts))
    for n in g.lone:
        c = g.centre[n]
        r = radius_at(dt, c)
        polys.append(np.array([c - [r / 2, 0], c + [r / 2, 0]]))
    polys = order_pen(polys)
    return tuple(translate(s, 0.5, 0.5) for s in fit_polylines(polys, dt))
