"""The fit for strokes that turn corners: each straight run fitted as if a stroke of its own.

A 横折, a 竖提 or a 竖弯钩 is one stroke. :func:`calli.decompose.fit.fit_strokes` moves one knot
and one width at a joint shared by the segments on both sides of it, so at a sharp corner (the
heel of a 竖提: a wide 竖 turning into a thin 提) the fitted stroke compromises and leaves the
corner's outside bare, where two strokes, each with its own end, would cover it.
:func:`fit_pieces` cuts each stroke at its sharp joints, fits the pieces together as strokes of
their own, and joins them back in order (a straight bridge where the fitted ends moved apart),
so the count and order stay. The shared finish fits every method's strokes this way.

Found on held-out training characters (train_5000 4200–4299, AR PL KaitiM GB; docs/learned.md):
corners from 20° in a 2-px Douglas–Peucker of the knots; CD 0.6524 → 0.6475 px for the learned
segmentation, 0.6524 → 0.6489 for the rules' (measured at 25°), IoU +0.0005.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from calli.formats import Stroke, Strokes

#: A joint where the curve's direction turns by at least this (degrees) is a corner.
CORNER_DEG = 20.0
#: The Douglas–Peucker tolerance (px) of the knots' polyline in which corners are sought.
EPS_PX = 2.0


def corner_knots(
    stroke: Stroke,
    corner_deg: float = CORNER_DEG,
    eps_px: float | None = None,
    vs: list[int] | None = None,
) -> list[int]:
    """The joints (index k: between segments k - 1 and k) where the stroke turns a corner: the
    vertices of the Douglas–Peucker simplification of its knots (``eps_px``) turning at least
    ``corner_deg`` (a thick corner's skeleton turns over several short segments). ``vs``: that
    simplification's vertices, when the caller has them (:func:`knots` at ``EPS_PX``)."""
    from calli.decompose.polyline import douglas_peucker

    if len(stroke.segments) < 2:
        return []
    pts = knots(stroke)
    if vs is None:
        vs = douglas_peucker(pts, EPS_PX if eps_px is None else eps_px)
    out = []
    for a, k, b in zip(vs, vs[1:], vs[2:], strict=False):
        u, v = pts[k] - pts[a], pts[b] - pts[k]
        nu, nv = float(np.hypot(*u)), float(np.hypot(*v))
        if nu < 1e-9 or nv < 1e-9:
            continue
        c = float(u @ v) / (nu * nv)
        if math.degrees(math.acos(min(max(c, -1.0), 1.0))) >= corner_deg:
            out.append(int(k))
    return out


def knots(stroke: Stroke) -> np.ndarray:
    """The stroke's knots, its segments' ends in order: (N + 1, 2)."""
    segs = stroke.segments
    return np.array([s.p0 for s in segs] + [segs[-1].p2])


def pieces(
    stroke: Stroke, corner_deg: float = CORNER_DEG, vs: list[int] | None = None
) -> list[Stroke]:
    """The stroke cut at its corners (:func:`corner_knots`; ``vs`` as it takes them)."""
    cuts = [0, *corner_knots(stroke, corner_deg, vs=vs), len(stroke.segments)]
    return [Stroke(stroke.segments[i:j]) for i, j in itertools.pairwise(cuts) if j > i]


def fit_pieces(strokes: Strokes, mask, corner_deg: float | None = None, fit=None) -> Strokes:
    """``fit`` (:func:`calli.decompose.fit.fit_strokes`) with each stroke's corners of
    ``corner_deg`` (default ``CORNER_DEG``) fitted as the ends of separate pieces, joined back
    afterwards (count and order kept)."""
    from dataclasses import replace

    from calli.geometry import bridge

    if fit is None:
        from calli.decompose.fit import fit_strokes as fit

    from calli.decompose.polyline import douglas_peucker_many

    deg = CORNER_DEG if corner_deg is None else corner_deg
    bent = [s for s in strokes.strokes if len(s.segments) >= 2]  # the others have no joint
    # every stroke's Douglas–Peucker in one pass (the same vertices as one at a time)
    simple = dict(zip(bent, douglas_peucker_many([knots(s) for s in bent], EPS_PX), strict=True))
    cut = [pieces(s, deg, simple.get(s)) if s.segments else [s] for s in strokes.strokes]
    flat = [p for ps in cut for p in ps]
    fitted = fit(replace(strokes, strokes=tuple(flat)), mask).strokes
    out, at = [], 0
    for ps in cut:
        run = list(fitted[at : at + len(ps)])
        at += len(ps)
        segs = run[0].segments
        for prev, nxt in itertools.pairwise(run):
            segs = segs + bridge(prev, nxt) + nxt.segments
        out.append(Stroke(segs, glyph=run[0].glyph))
    return replace(strokes, strokes=tuple(out))
