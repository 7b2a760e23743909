"""The skeleton's pixel graph for :mod:`calli.decompose.skeleton`: build, prune, pair, chain.

Steps 2–4 of that module's pipeline: a Zhang skeleton as an 8-connected pixel graph (junction
clusters collapsed), spur pruning and junction merging relative to the local stroke radius, and
pairing of branches at each junction by good continuation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from calli.decompose.polyline import direction, path_length, radius_at

SPUR_K = 1.6
JOIN_K = 1.5
MAX_TURN_DEG = 55.0
MIN_SPECK_PX = 6
_OFFS = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


@dataclass
class _Edge:
    u: int
    v: int
    pts: np.ndarray  # (N, 2) x, y from node u to node v
    alive: bool = True


@dataclass
class _Graph:
    centre: list[np.ndarray] = field(default_factory=list)  # per node, x, y
    junction: list[bool] = field(default_factory=list)
    lone: list[int] = field(default_factory=list)  # nodes that were isolated pixels
    edges: list[_Edge] = field(default_factory=list)

    def degrees(self) -> np.ndarray:
        deg = np.zeros(len(self.centre), int)
        for e in self.edges:
            if e.alive:
                deg[e.u] += 1
                deg[e.v] += 1
        return deg

    def half_edges(self) -> list[list[tuple[int, int]]]:
        """Per node, its half-edges (edge, end); end 0 is the edge's start, 1 its end."""
        out: list[list[tuple[int, int]]] = [[] for _ in self.centre]
        for i, e in enumerate(self.edges):
            if e.alive:
                out[e.u].append((i, 0))
                out[e.v].append((i, 1))
        return out


# --------------------------------------------------------------------------- graph


def clean_mask(mask: np.ndarray) -> np.ndarray:
    """Fill pin holes, smooth the edge, drop specks; a thin drawing (the 3×3 median would
    erase over a tenth of it) keeps its edge as it is.

    Each step looks at most a pixel past the ink, so it runs on the ink's window with a 1-px
    ring of background: the same pixels, when that ring lies inside the image (the ring then
    joins the background around it into one piece too large to be a hole, as the whole image's
    outer background is). A glyph touching the image's edge is cleaned whole."""
    from calli.pixels import window

    mask = np.asarray(mask, bool)
    win = window(mask, 1)
    if win is None:
        return mask.copy()
    (r, c), (h, w) = (win[0], win[1]), mask.shape
    if r.start == 0 or c.start == 0 or r.stop == h or c.stop == w:
        return _clean(mask)
    out = np.zeros(mask.shape, bool)
    out[win] = _clean(mask[win])
    return out


def _clean(mask: np.ndarray) -> np.ndarray:
    import cv2

    m = ~_drop_small(~mask, MIN_SPECK_PX, 4)  # holes: 4-connected background
    smooth = cv2.medianBlur(m.astype(np.uint8) * 255, 3) > 0
    if smooth.sum() >= 0.9 * m.sum():
        m = smooth
    return _drop_small(m, MIN_SPECK_PX, 8)


def _drop_small(m: np.ndarray, max_px: int, connectivity: int) -> np.ndarray:
    """``m`` without its connected components of at most ``max_px`` pixels."""
    from calli.pixels import labels

    lab, size = labels(m, connectivity)
    small = size <= max_px
    small[0] = False  # label 0 is what m is not
    return m & ~small[lab] if small.any() else m


def pixel_graph(skel: np.ndarray) -> _Graph:
    """Nodes (ends, junction clusters, ring anchors) and edges traced between them.

    The tracing walks pixel by pixel in plain Python, so it works on flat indices into Python
    lists (the padded image's row-major order), not on numpy scalars.
    """
    from calli.pixels import components, neighbour_count

    sk = np.pad(np.asarray(skel, bool), 1)
    w = sk.shape[1]
    nb = neighbour_count(sk) * sk
    g = _Graph()
    lab, boxes = components(sk & (nb >= 3))
    n_j = len(boxes)
    node: dict[int, int] = {}  # flat pixel → its node (skeleton pixels only)
    members: list[list[int]] = [[] for _ in range(n_j)]
    for f, k in zip(
        np.flatnonzero(lab).tolist(), lab.ravel()[lab.ravel() > 0].tolist(), strict=True
    ):
        members[k - 1].append(f)
        node[f] = k - 1
    for pix in members:  # the cluster's mean pixel (exact sums of ints, as the mean's)
        g.centre.append(
            np.array(
                [sum(f % w for f in pix) / len(pix) - 1, sum(f // w for f in pix) / len(pix) - 1]
            )
        )
        g.junction.append(True)
    flat_nb = nb.ravel()
    for f in np.flatnonzero(sk.ravel() & (flat_nb <= 1)).tolist():
        if flat_nb[f] == 0:
            g.lone.append(len(members))
        node[f] = len(members)
        members.append([f])
        g.centre.append(np.array([f % w - 1.0, f // w - 1.0]))
        g.junction.append(False)
    flat_on = np.flatnonzero(sk)
    on = set(flat_on.tolist())  # the skeleton's pixels
    seen: set[int] = set()
    offs = [dr * w + dc for dr, dc in _OFFS]
    # each skeleton pixel's 8 neighbours in the order of _OFFS, -1 where the skeleton is not
    # (the image is padded, so no neighbour falls off it)
    around = flat_on[:, None] + np.array(offs)[None, :]
    around = np.where(sk.ravel()[around], around, -1)
    nbrs = dict(zip(flat_on.tolist(), around.tolist(), strict=True))
    pixel_pairs: set[tuple[int, int]] = set()
    node_pairs: set[tuple[int, int]] = set()

    def add_node(f: int) -> int:
        node[f] = len(g.centre)
        g.centre.append(np.array([f % w - 1.0, f // w - 1.0]))
        g.junction.append(False)
        return node[f]

    def walk(n: int, p: int, q: int) -> None:
        path, prev, cur = [p, q], p, q
        while cur not in node:
            seen.add(cur)
            nxt = [t for t in nbrs[cur] if t >= 0 and t != prev and (t not in seen or t in node)]
            if not nxt:
                break
            # Prefer a node pixel: it closes the edge where a staircase offers two ways on.
            prev, cur = (
                cur,
                nxt[0] if len(nxt) == 1 else next((t for t in nxt if t in node), nxt[0]),
            )
            path.append(cur)
        end = node[cur] if cur in node else add_node(cur)
        g.edges.append(_Edge(n, end, _xy(path, w, g, n, end)))

    for n, pix in enumerate(members):
        for p in pix:
            for q in nbrs[p]:
                if q < 0 or node.get(q) == n:
                    continue
                if q in node:
                    key = (min(p, q), max(p, q))
                    if key not in pixel_pairs and (node[q], n) not in node_pairs:
                        pixel_pairs.add(key)
                        node_pairs.add((n, node[q]))
                        g.edges.append(_Edge(n, node[q], _xy([p, q], w, g, n, node[q])))
                elif q not in seen:
                    walk(n, p, q)
    # Rings with no node at all: anchor each at its first pixel.
    for f in sorted(on - seen - node.keys()):
        if f in seen:
            continue
        a = add_node(f)
        q = next(t for t in nbrs[f] if t >= 0)
        seen.add(f)
        walk(a, f, q)
    return g


def _xy(path: list[int], w: int, g: _Graph, u: int, v: int) -> np.ndarray:
    flat = np.array(path)
    pts = np.stack([flat % w - 1.0, flat // w - 1.0], axis=1)
    if g.junction[u]:
        pts[0] = g.centre[u]
    if g.junction[v]:
        pts[-1] = g.centre[v]
    return pts


def prune_spurs(g: _Graph, dt: np.ndarray) -> None:
    """Drop end-to-junction edges shorter than SPUR_K radii, shortest first, iterating."""
    changed = True
    while changed:
        changed = False
        deg = g.degrees()
        cands = []
        for i, e in enumerate(g.edges):
            if not e.alive or e.u == e.v:
                continue
            for end, other in ((e.u, e.v), (e.v, e.u)):
                if not g.junction[end] and deg[end] == 1 and deg[other] >= 3:
                    cands.append((path_length(e.pts), i, end, other))
        for length, i, end, other in sorted(cands):
            e = g.edges[i]
            if e.alive and deg[other] >= 3 and length < SPUR_K * radius_at(dt, g.centre[other]):
                e.alive = False
                deg[end] -= 1
                deg[other] -= 1
                changed = True
        # Tiny loops between one junction and itself are junction noise.
        for e in g.edges:
            if (
                e.alive
                and e.u == e.v
                and g.junction[e.u]
                and path_length(e.pts) < 4 * radius_at(dt, g.centre[e.u])
            ):
                e.alive = False
                changed = True


def merge_junctions(g: _Graph, dt: np.ndarray) -> None:
    """Contract short edges between junctions: two strokes crossing often skeletonise as two
    Y-junctions a few px apart, and only the merged node sees all four branches."""
    parent = list(range(len(g.centre)))

    def root(n: int) -> int:
        while parent[n] != n:
            parent[n] = parent[parent[n]]
            n = parent[n]
        return n

    for e in sorted((e for e in g.edges if e.alive), key=lambda e: path_length(e.pts)):
        if e.u == e.v or not (g.junction[e.u] and g.junction[e.v]):
            continue
        ru, rv = root(e.u), root(e.v)
        reach = JOIN_K * max(radius_at(dt, g.centre[e.u]), radius_at(dt, g.centre[e.v]))
        if ru != rv and path_length(e.pts) <= reach:
            parent[rv] = ru
            e.alive = False
    groups: dict[int, list[int]] = {}
    for n in range(len(g.centre)):
        groups.setdefault(root(n), []).append(n)
    for r, ns in groups.items():
        if len(ns) > 1:
            g.centre[r] = np.mean([g.centre[n] for n in ns], axis=0)
    for e in g.edges:
        if not e.alive:
            continue
        e.u, e.v = root(e.u), root(e.v)
        e.pts = e.pts.copy()
        e.pts[0], e.pts[-1] = (
            (g.centre[e.u] if g.junction[e.u] else e.pts[0]),
            (g.centre[e.v] if g.junction[e.v] else e.pts[-1]),
        )


def _away(g: _Graph, he: tuple[int, int]) -> np.ndarray:
    """The polyline of a half-edge, starting at its node."""
    e = g.edges[he[0]]
    return e.pts if he[1] == 0 else e.pts[::-1]


def pair_branches(g: _Graph, dt: np.ndarray, max_turn: float | None = MAX_TURN_DEG) -> dict:
    """Half-edge → half-edge it continues into, at every node: pairs by the smallest turn, up
    to ``max_turn`` degrees (None: every branch is paired, as a pen's path is)."""
    link: dict = {}
    for n, hes in enumerate(g.half_edges()):
        if len(hes) == 2:
            link[hes[0]], link[hes[1]] = hes[1], hes[0]
            continue
        if len(hes) < 3:
            continue
        r = max(radius_at(dt, g.centre[n]), 1.0)
        dirs = [direction(_away(g, he), r) for he in hes]
        cands = []
        for i in range(len(hes)):
            for j in range(i + 1, len(hes)):
                # Straight on: the two branches leave the node in opposite directions.
                turn = math.degrees(math.acos(min(max(float(-dirs[i] @ dirs[j]), -1.0), 1.0)))
                cands.append((turn, i, j))
        used: set[int] = set()
        for turn, i, j in sorted(cands):
            if (max_turn is None or turn <= max_turn) and i not in used and j not in used:
                used |= {i, j}
                link[hes[i]], link[hes[j]] = hes[j], hes[i]
    return link


def chains(g: _Graph, link: dict) -> list[tuple[np.ndarray, bool]]:
    """Polylines following the pairings; (points, closed)."""
    used: set[int] = set()
    out = []

    def follow(he) -> np.ndarray:
        parts, cur = [], he
        while True:
            used.add(cur[0])
            parts.append(_away(g, cur) if not parts else _away(g, cur)[1:])
            nxt = link.get((cur[0], 1 - cur[1]))
            if nxt is None or nxt[0] in used:
                return np.vstack(parts)
            cur = nxt

    alive = [i for i, e in enumerate(g.edges) if e.alive]
    for i in alive:
        for end in (0, 1):
            if i not in used and (i, end) not in link:
                out.append((follow((i, end)), False))
    for i in alive:
        if i not in used:
            out.append((follow((i, 0)), True))
    return out
