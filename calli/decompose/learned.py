"""A learned writing order over the skeleton's strokes: pairwise "A before B", run in NumPy.

The skeleton method (:mod:`calli.decompose.skeleton`) proposes strokes and orders them by the
hanzi rules (:mod:`calli.decompose.order`). This module re-orders the *finished* strokes with a
small model trained on labelled stroke data (hanzi-writer-data medians of the ``train_5000``
characters, :mod:`calli.bench.train_order`): for each pair of strokes an MLP over
hand-built features (:func:`pair_features`) gives a score, made antisymmetric
(``s(a, b) = f(a, b) − f(b, a)``), that a comes before b. Decoding starts from the rules' order
and improves it by local search (adjacent swaps and single moves) on the summed pairwise
log-probabilities, a Kemeny-style objective; so where the model has no opinion the rules stand.

Torch is only for training; inference is a few matrix products here, the weights read from a
safetensors file with its JSON card beside it (``weights/order-v2.*``).
"""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path

import numpy as np

from calli.errors import InputError

WEIGHTS_NAME = "order-v2"
N_STROKE = 16
N_PAIR = 2 * N_STROKE + 12


def weights_path(name: str = WEIGHTS_NAME) -> Path:
    from calli.resources import weights_dir

    return weights_dir() / f"{name}.safetensors"


def stroke_features(lines: list[np.ndarray], size: float) -> np.ndarray:
    """Per stroke (N_STROKE): start, end, box, length, start/end directions, rules' rank."""
    n = len(lines)
    out = np.zeros((n, N_STROKE))
    for k, p in enumerate(lines):
        q = p / size
        seg = np.hypot(*np.diff(q, axis=0).T) if len(q) > 1 else np.zeros(0)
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


def pair_features(f: np.ndarray, lines: list[np.ndarray], size: float):
    """Features of every ordered pair (i ≠ j): (i, j) index arrays and an (M, N_PAIR) array.

    Columns: both strokes' features, box overlaps, start offsets, rank and length differences,
    then the distance between the starts, from a's end to b's start and from b's end to a's
    start, whether they cross (away from their ends), and whether either box holds the other.
    """
    from calli.decompose.order import _crossing
    from calli.decompose.polyline import douglas_peucker

    n = len(f)
    ii, jj = np.nonzero(~np.eye(n, dtype=bool))
    a, b = f[ii], f[jj]
    ox = np.minimum(a[:, 6], b[:, 6]) - np.maximum(a[:, 4], b[:, 4])  # x overlap of boxes
    oy = np.minimum(a[:, 7], b[:, 7]) - np.maximum(a[:, 5], b[:, 5])
    simple = [p[douglas_peucker(p, 1.5)] if len(p) > 2 else p for p in lines]
    cross = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1, n):
            if len(simple[i]) > 1 and len(simple[j]) > 1:
                cross[i, j] = cross[j, i] = _crossing(simple[i], simple[j], 0.04 * size)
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
    return ii, jj, np.hstack([a, b, extra])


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
    ii, jj, x = pair_features(stroke_features(lines, size), lines, size)
    raw = np.zeros((n, n))
    raw[ii, jj] = mlp(x, w)
    s = raw - raw.T
    return s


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

    from calli.geometry import sample_stroke

    n = len(strokes.strokes)
    if n < 2:
        return strokes
    w = load(path)
    size = float(max(strokes.canvas.width_px, strokes.canvas.height_px))
    lines = []
    for st in strokes.strokes:
        xy = sample_stroke(st, 1.0)[:, :2]
        lines.append(xy if len(xy) else np.zeros((1, 2)))
    order = decode(pair_logits(w, lines, size))
    return replace(strokes, strokes=tuple(strokes.strokes[i] for i in order))
