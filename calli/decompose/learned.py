"""A learned writing order over the skeleton's strokes: pairwise "A before B", run in NumPy.

The skeleton method (:mod:`calli.decompose.skeleton`) proposes strokes and orders them by the
hanzi rules (:mod:`calli.decompose.order`). This module re-orders the *finished* strokes with a
small model trained on labelled stroke data (hanzi-writer-data medians of the ``train_5000``
characters, :mod:`calli.bench.train_order`). Each stroke is a token of hand-built features
(:func:`features`: ends, box, directions, its rank under the rules and under simple orders,
its heading, how many strokes it touches, eight points along it); a few self-attention blocks
over all the glyph's tokens (:func:`encode`) give each stroke its context, and an MLP head over
both strokes' encodings and the pair's features (box overlaps, offsets, crossing, containment,
how close each one's ends come to the other, the rules' component cut that separates them, the
same ink cluster) gives ``f(a, b)``; the score ``s(a, b) = f(a, b) − f(b, a)`` is antisymmetric.
Decoding starts from the rules' order and improves it by local search (single moves) on the
summed pairwise log-probabilities, a Kemeny-style objective (:func:`decode`; on validation it
finds the exact optimum of :func:`decode_exact` for every glyph of ≤ 12 strokes). Weights
without attention blocks (``order-v2``) are read as a plain pairwise MLP.

Torch is only for training; inference is a few matrix products here, the weights read from a
safetensors file with its JSON card beside it (``weights/order-v3.*``).
"""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path

import numpy as np

from calli.errors import InputError

WEIGHTS_NAME = "order-v3"
N_STROKE = 16
N_STROKE2 = 13
N_EXTRA2 = 18
N_PAIR = 2 * N_STROKE + 12 + 2 * N_STROKE2 + N_EXTRA2
N_TOKEN = N_STROKE + N_STROKE2 + 16
FEATURES = 3  # bumped whenever a feature changes (the trainer's cached features follow it)


def weights_path(name: str = WEIGHTS_NAME) -> Path:
    from calli.resources import weights_dir

    return weights_dir() / f"{name}.safetensors"


def stroke_features(lines: list[np.ndarray], size: float) -> np.ndarray:
    """Per stroke (N_STROKE): start, end, box, length, start/end directions, rules' rank."""
    n = len(lines)
    out = np.zeros((n, N_STROKE))
    for k, p in enumerate(lines):
        q = p / size
        seg = np.hypot(*(q[1:] - q[:-1]).T) if len(q) > 1 else np.zeros(0)
        length = float(seg.sum())
        a = q[min(len(q) - 1, max(1, len(q) * 2 // 5))] - q[0]
        b = q[-1] - q[max(0, len(q) - 1 - max(1, len(q) * 2 // 5))]
        na, nb = np.hypot(*a) + 1e-9, np.hypot(*b) + 1e-9
        out[k] = [
            *q[0],
            *q[-1],
            q[:, 0].min(),
            q[:, 1].min(),
            q[:, 0].max(),
            q[:, 1].max(),
            length,
            *(a / na),
            *(b / nb),
            k / max(n - 1, 1),
            n / 30.0,
            float(q[:, 1].mean()),
        ]
    return out


def _cut_paths(lines: list[np.ndarray], size: float) -> list[list[tuple[int, int, int]]]:
    """Each stroke's path down the rules' component cuts (:func:`calli.decompose.order`):
    one (axis, side, group size) per cut, axis 1 a horizontal line (top/bottom), 0 a vertical
    one (left/right), side 0 the group written first."""
    from calli.decompose.order import CUT_TOL, _cut, line_counts
    from calli.geometry import resample_polyline

    counts = line_counts([resample_polyline(p, 1.0) if len(p) > 1 else p for p in lines])
    paths: list[list[tuple[int, int, int]]] = [[] for _ in lines]
    tol = CUT_TOL * size

    def rec(items: list[int]) -> None:
        if len(items) <= 1:
            return
        cost_h, by_y = _cut(items, counts, 1, tol)
        cost_v, by_x = _cut(items, counts, 0, tol)
        if not (np.isfinite(cost_h) or np.isfinite(cost_v)):
            return
        axis, groups = (1, by_y) if cost_h <= cost_v else (0, by_x)
        for side, grp in enumerate(groups):
            for i in grp:
                paths[i].append((axis, side, len(grp)))
            rec(grp)

    rec(list(range(len(lines))))
    return paths


def _context(
    lines: list[np.ndarray], simple: list[np.ndarray], size: float
) -> tuple[np.ndarray, np.ndarray]:
    """Per stroke (N_STROKE2) and per pair (n, n, N_EXTRA2) context of the whole glyph: heading,
    corners, ranks under simple orders, crossings; attachments between strokes, the rules'
    component cuts that separate them, ink clusters. ``simple``: the strokes simplified."""
    from calli.decompose.order import _heading

    n = len(lines)
    q = [p / size for p in lines]
    heads = [_heading(p) if len(p) > 1 else "." for p in lines]
    corners = [max(len(p) - 2, 0) for p in simple]
    start = np.array([p[0] for p in q])
    cen = np.array([p.mean(0) for p in q])
    top = np.array([p[:, 1].min() for p in q])
    keys = [start[:, 1], start[:, 0], cen[:, 1], cen[:, 0], top, cen[:, 0] - cen[:, 1]]
    ranks = np.column_stack([np.argsort(np.argsort(k, kind="stable")) for k in keys])
    ranks = ranks / max(n - 1, 1)
    ends = np.array([[p[0], p[-1]] for p in q])  # (n, 2, 2)
    pts = np.vstack(q)
    first = np.cumsum([0] + [len(p) for p in q[:-1]])
    e = ends.reshape(-1, 2)  # (2n, 2)
    d2 = e[:, :1] - pts[None, :, 0]  # (2n, all points): squared distances, made in place
    dy = e[:, 1:] - pts[None, :, 1]
    d2 *= d2
    dy *= dy
    d2 += dy
    near = np.sqrt(np.minimum.reduceat(d2, first, axis=1)).reshape(n, 2, n).transpose(0, 2, 1)
    # near[i, j]: distance from i's start / end to stroke j
    gap = np.minimum(near[..., 0], near[..., 1])
    touch = (gap < 0.03) | (gap.T < 0.03)
    np.fill_diagonal(touch, False)
    cluster = np.arange(n)  # ink clusters: strokes joined by touching, by label spreading
    for _ in range(n):
        nxt = np.where(touch, cluster[None, :], n).min(1)
        nxt = np.minimum(nxt, cluster)
        if (nxt == cluster).all():
            break
        cluster = nxt
    paths = _cut_paths(lines, size)
    depth = max(1, max(len(p) for p in paths))
    path = np.full((n, depth, 3), -1.0)  # per level: axis, side, group size
    for i, p in enumerate(paths):
        if p:
            path[i, : len(p)] = p
    axis, side, grp = path[..., 0], path[..., 1], path[..., 2]
    differ = (side[:, None] != side[None, :]) & (side[:, None] >= 0) & (side[None, :] >= 0)
    d = differ.argmax(2)  # (n, n): the level of the cut that separates i and j
    full = lambda a: np.broadcast_to(a[:, None, :], (n, n, depth))  # noqa: E731
    pick = lambda a: np.take_along_axis(full(a), d[..., None], 2)[..., 0]  # noqa: E731
    ax, si = pick(axis), pick(side)  # d is symmetric: j's side at that level is si.T
    sj = si.T
    cut = np.stack([ax == 1, ax == 0, np.where(si < sj, 1.0, -1.0), d / 4, pick(grp) / n], axis=2)
    cut = np.where(differ.any(2)[..., None], cut, 0.0)
    # horizontal cut, vertical cut, i's side first, depth, i's group share
    per = np.column_stack(
        [
            np.array([[h == c for c in ("R", "D", "DL", "DR")] for h in heads], float),
            np.minimum(corners, 4) / 4,
            ranks,
            touch.sum(1) / max(n - 1, 1),
            np.bincount(cluster)[cluster] / n,
        ]
    )
    rank_diff = ranks[:, None, :] - ranks[None, :, :]
    pair = np.concatenate(
        [
            np.minimum(near, 0.5),  # i's start / end to j
            np.minimum(near.transpose(1, 0, 2), 0.5),  # j's start / end to i
            cut,
            rank_diff,
            (cluster[:, None] == cluster[None, :])[..., None].astype(float),
            (cen[:, None, :] - cen[None, :, :]),
        ],
        axis=2,
    )
    return per, pair


def features(lines: list[np.ndarray], size: float):
    """Per stroke (N_TOKEN: :func:`stroke_features`, the context of :func:`_context`, eight
    points along it) and per ordered pair (i ≠ j): (tokens, i, j, an (M, N_PAIR) array).

    Pair columns: both strokes' features, box overlaps, start offsets, rank and length
    differences,
    then the distance between the starts, from a's end to b's start and from b's end to a's
    start, whether they cross (away from their ends), and whether either box holds the other;
    then the glyph context of :func:`_context`, both strokes' and the pair's.
    """
    tok, ii, jj, (f, per, extra, pair) = _parts(lines, size)
    return tok, ii, jj, np.hstack([f[ii], f[jj], extra, per[ii], per[jj], pair])


def _parts(lines: list[np.ndarray], size: float):
    """:func:`features` with the pair rows unassembled: tokens, i, j and (per-stroke
    features, per-stroke context, the pair's own columns, the pair context)."""
    from calli.decompose.polyline import douglas_peucker_many

    f = stroke_features(lines, size)
    n = len(f)
    ii, jj = np.nonzero(~np.eye(n, dtype=bool))
    a, b = f[ii], f[jj]
    ox = np.minimum(a[:, 6], b[:, 6]) - np.maximum(a[:, 4], b[:, 4])  # x overlap of boxes
    oy = np.minimum(a[:, 7], b[:, 7]) - np.maximum(a[:, 5], b[:, 5])
    simple = [
        p[v] if len(p) > 2 else p
        for p, v in zip(lines, douglas_peucker_many(lines, 1.5), strict=True)
    ]
    cross = _crossings(simple, 0.04 * size).astype(float)
    inside = lambda p, q: (  # noqa: E731
        (p[:, 4] <= q[:, 4]) & (p[:, 5] <= q[:, 5]) & (p[:, 6] >= q[:, 6]) & (p[:, 7] >= q[:, 7])
    )
    extra = np.column_stack(
        [
            ox,
            oy,
            a[:, 0] - b[:, 0],
            a[:, 1] - b[:, 1],
            a[:, 13] - b[:, 13],  # rules' rank difference
            (a[:, 8] - b[:, 8]),
            np.hypot(a[:, 0] - b[:, 0], a[:, 1] - b[:, 1]),
            np.hypot(a[:, 2] - b[:, 0], a[:, 3] - b[:, 1]),
            np.hypot(b[:, 2] - a[:, 0], b[:, 3] - a[:, 1]),
            cross[ii, jj],
            inside(a, b).astype(float),
            inside(b, a).astype(float),
        ]
    )
    per, pair = _context(lines, simple, size)
    return np.hstack([f, per, _shape(lines, size)]), ii, jj, (f, per, extra, pair[ii, jj])


def _crossings(polys: list[np.ndarray], margin: float) -> np.ndarray:
    """(n, n) bool: whether polylines i and j cross at a point at least ``margin`` from all four
    ends; :func:`calli.decompose.order._crossing` for every pair at once."""
    n = len(polys)
    out = np.zeros((n, n), dtype=bool)
    segs = [(k, p) for k, p in enumerate(polys) if len(p) > 1]
    if len(segs) < 2:
        return out
    own = np.concatenate([np.full(len(p) - 1, k) for k, p in segs])
    p0 = np.vstack([p[:-1] for _, p in segs])
    r = np.vstack([np.diff(p, axis=0) for _, p in segs])
    seg_len = np.hypot(r[:, 0], r[:, 1])
    arc0 = np.concatenate(
        [np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))[:-1]]) for _, p in segs]
    )
    total = np.concatenate(
        [np.full(len(p) - 1, np.hypot(*np.diff(p, axis=0).T).sum()) for _, p in segs]
    )
    a, b = np.nonzero(own[:, None] < own[None, :])
    den = r[a, 0] * r[b, 1] - r[a, 1] * r[b, 0]
    qp = p0[b] - p0[a]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (qp[:, 0] * r[b, 1] - qp[:, 1] * r[b, 0]) / den
        u = (qp[:, 0] * r[a, 1] - qp[:, 1] * r[a, 0]) / den
    sa, sb = arc0[a] + t * seg_len[a], arc0[b] + u * seg_len[b]
    hit = (np.abs(den) > 1e-9) & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
    hit &= (sa >= margin) & (sa <= total[a] - margin) & (sb >= margin) & (sb <= total[b] - margin)
    out[own[a[hit]], own[b[hit]]] = True
    return out | out.T


def _shape(lines: list[np.ndarray], size: float) -> np.ndarray:
    """Eight points evenly along each stroke, on the unit canvas: (n, 16)."""
    from calli.decompose.polyline import cumulative_length

    out = np.zeros((len(lines), 16))
    for k, p in enumerate(lines):
        c = cumulative_length(p) if len(p) > 1 else np.zeros(1)
        t = np.linspace(0.0, c[-1], 8)
        out[k] = np.column_stack([np.interp(t, c, p[:, 0]), np.interp(t, c, p[:, 1])]).ravel()
    return out / size


def mlp(x: np.ndarray, w: dict[str, np.ndarray], prefix: str = "") -> np.ndarray:
    """The logit of an MLP exported by :func:`calli.bench.mlp.fit_mlp` (arrays ``mean``,
    ``scale``, ``w0``, ``b0``, …, each name after ``prefix``), in NumPy."""
    mean, scale = w[f"{prefix}mean"], w[f"{prefix}scale"]
    h = (x[:, : len(mean)] - mean) / scale  # weights trained on fewer columns use the first ones
    k = 0
    while f"{prefix}w{k}" in w:
        h = h @ w[f"{prefix}w{k}"].T + w[f"{prefix}b{k}"]
        if f"{prefix}w{k + 1}" in w:
            h = np.maximum(h, 0.0)
        k += 1
    return h[:, 0]


def pair_logits(w: dict[str, np.ndarray], lines: list[np.ndarray], size: float) -> np.ndarray:
    """(n, n) antisymmetric logits: entry (i, j) > 0 means i before j."""
    n = len(lines)
    s = np.zeros((n, n))
    if n < 2:
        return s
    raw = np.zeros((n, n))
    if "in_w" not in w:  # a pairwise MLP (order-v2)
        _, ii, jj, x = features(lines, size)
        raw[ii, jj] = mlp(x, w)
        return raw - raw.T
    tok, ii, jj, parts = _parts(lines, size)
    raw[ii, jj] = _head(w, encode(w, tok), ii, jj, *parts)
    return raw - raw.T


def _head(w, h, ii, jj, f, per, extra, pair) -> np.ndarray:
    """The head MLP on the rows [h_i, h_j, the pair's features] (as :func:`mlp` would take
    them), with its first layer split by where the columns come from: the columns of i or of j
    alone go through it once per stroke, not once per pair (the same sums, in another order)."""
    d = h.shape[1]
    mean, scale, w0 = w["head_mean"], w["head_scale"], w["head_w0"]
    if len(mean) != 2 * d + N_PAIR:  # weights trained on fewer columns
        x = np.hstack([f[ii], f[jj], extra, per[ii], per[jj], pair])
        return mlp(np.hstack([h[ii], h[jj], x]), w, "head_")
    cols = np.arange(2 * d + N_PAIR)
    x0 = 2 * d  # where the pair's columns start: f_i, f_j, extra, per_i, per_j, pair
    ends = np.cumsum([N_STROKE, N_STROKE, 12, N_STROKE2, N_STROKE2, N_EXTRA2]) + x0
    side = np.split(cols[x0:], ends[:-1] - x0)
    own_i = np.r_[cols[:d], side[0], side[3]]
    own_j = np.r_[cols[d:x0], side[1], side[4]]
    shared = np.r_[side[2], side[5]]

    def layer(cols: np.ndarray, x: np.ndarray) -> np.ndarray:
        return ((x - mean[cols]) / scale[cols]) @ w0[:, cols].T

    stroke = np.hstack([h, f, per])
    z = layer(own_i, stroke)[ii] + layer(own_j, stroke)[jj]
    z += layer(shared, np.hstack([extra, pair]))
    z += w["head_b0"]
    k = 1
    while f"head_w{k}" in w:
        z = np.maximum(z, 0.0) @ w[f"head_w{k}"].T + w[f"head_b{k}"]
        k += 1
    return z[:, 0]


def _layer_norm(x: np.ndarray, g: np.ndarray, b: np.ndarray) -> np.ndarray:
    m = x.mean(-1, keepdims=True)
    v = ((x - m) ** 2).mean(-1, keepdims=True)
    return (x - m) / np.sqrt(v + 1e-5) * g + b


def encode(w: dict[str, np.ndarray], tok: np.ndarray) -> np.ndarray:
    """The set encoder of :class:`calli.bench.train_order.SetOrder` in NumPy: each stroke's
    token, after pre-norm self-attention blocks over all the glyph's strokes, (n, d)."""
    h = (tok - w["tok_mean"]) / w["tok_scale"] @ w["in_w"].T + w["in_b"]
    heads = int(w["heads"][0])
    n, d = h.shape
    k = 0
    while f"l{k}_qkv_w" in w:
        x = _layer_norm(h, w[f"l{k}_ln1_g"], w[f"l{k}_ln1_b"])
        q, kk, v = np.split(x @ w[f"l{k}_qkv_w"].T + w[f"l{k}_qkv_b"], 3, axis=1)
        q, kk, v = (a.reshape(n, heads, d // heads).transpose(1, 0, 2) for a in (q, kk, v))
        att = q @ kk.transpose(0, 2, 1) / np.sqrt(d // heads)
        att = np.exp(att - att.max(-1, keepdims=True))
        att /= att.sum(-1, keepdims=True)
        o = (att @ v).transpose(1, 0, 2).reshape(n, d)
        h = h + o @ w[f"l{k}_o_w"].T + w[f"l{k}_o_b"]
        x = _layer_norm(h, w[f"l{k}_ln2_g"], w[f"l{k}_ln2_b"])
        x = np.maximum(x @ w[f"l{k}_f1_w"].T + w[f"l{k}_f1_b"], 0.0)
        h = h + x @ w[f"l{k}_f2_w"].T + w[f"l{k}_f2_b"]
        k += 1
    return _layer_norm(h, w["ln_g"], w["ln_b"])


def _log_sigmoid(x: np.ndarray) -> np.ndarray:
    return -np.logaddexp(0.0, -x)


def decode(s: np.ndarray, start: list[int] | None = None, rounds: int = 4) -> list[int]:
    """An order maximising sum over i before j of log σ(s[i, j]), by local search from ``start``.

    Moves: take one stroke out and put it back where the objective gains most (adjacent swaps
    are the special case), until no move gains or ``rounds`` passes are done.
    """
    n = len(s)
    order = list(range(n)) if start is None else list(start)
    if n < 2:
        return order
    ls = _log_sigmoid(s)  # ls[i, j]: log P(i before j)
    for _ in range(rounds):
        improved = False
        for k in range(n):
            x = order[k]
            rest = order[:k] + order[k + 1 :]
            # Gain of x at position p relative to position 0 in `rest`:
            # putting x after rest[:p] means those pairs are (r before x).
            gain = np.concatenate([[0.0], np.cumsum(ls[rest, x] - ls[x, rest])])
            p = int(np.argmax(gain))
            if gain[p] > gain[k] + 1e-9:
                order = rest[:p] + [x] + rest[p:]
                improved = True
        if not improved:
            break
    return order


@cache
def load(path: str | None = None) -> dict[str, np.ndarray]:
    """The order model's arrays (read once), checked against its card."""
    from safetensors.numpy import load_file

    p = Path(path) if path else weights_path()
    if not p.is_file():
        raise InputError(f"{p}: no order-model weights (train them with `calli train order`)")
    card = p.with_suffix(".json")
    if card.is_file():
        meta = json.loads(card.read_text(encoding="utf-8"))
        if meta.get("format") != "calli.order-model" or meta.get("version") != 1:
            raise InputError(f"{card}: not a calli.order-model v1 card")
    return load_file(str(p))


def reorder(strokes, path: str | None = None):
    """The same Strokes in the learned order (starting from their own order)."""
    from dataclasses import replace

    from calli.geometry import sample_strokes

    n = len(strokes.strokes)
    if n < 2:
        return strokes
    w = load(path)
    size = float(max(strokes.canvas.width_px, strokes.canvas.height_px))
    lines = [
        xy[:, :2] if len(xy) else np.zeros((1, 2)) for xy in sample_strokes(strokes.strokes, 1.0)
    ]
    order = decode(pair_logits(w, lines, size))
    return replace(strokes, strokes=tuple(strokes.strokes[i] for i in order))


def decode_exact(s: np.ndarray) -> list[int]:
    """The order maximising sum over i before j of log σ(s[i, j]) exactly, by dynamic
    programming over the sets of strokes already written (2ⁿ states: for small n only)."""
    n = len(s)
    if n < 2:
        return list(range(n))
    ls = _log_sigmoid(s)
    full = 1 << n
    bits = (np.arange(full)[:, None] >> np.arange(n)) & 1  # (2ⁿ, n) membership
    gain = bits @ ls  # gain[S, x]: sum over i in S of log P(i before x)
    best = np.full(full, -np.inf)
    best[0] = 0.0
    back = np.zeros(full, dtype=np.int64)
    count = bits.sum(1)
    for k in range(n):
        layer = np.nonzero(count == k)[0]
        for x in range(n):
            free = layer[bits[layer, x] == 0]
            nxt = free | (1 << x)
            val = best[free] + gain[free, x]
            better = val > best[nxt]
            best[nxt[better]] = val[better]
            back[nxt[better]] = x
    order, state = [], full - 1
    while state:
        x = int(back[state])
        order.append(x)
        state ^= 1 << x
    return order[::-1]
