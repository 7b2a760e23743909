"""The shared finish: what every decompose method does to the strokes it proposes.

A method only *proposes* strokes, in the square working canvas of
:mod:`calli.decompose.preprocess`. Everything after that lives here, once, in this order:

1. **snap** (``FinishRecipe.snap``): each stroke moved onto the glyph's medial axis with the
   glyph's widths (:func:`calli.decompose.fit.snap_to_axis`); strokes that miss the ink go;
2. **prune** (``prune_px``): strokes that add fewer glyph pixels of their own than this go,
   smallest first (retouches cost a stroke and add nothing to the picture); with
   ``prune_continue`` a pruned stroke that continues a kept one lengthens it instead;
3. **join** (``join``): consecutive strokes whose gap lies in the ink and whose directions agree
   become one (:func:`calli.geometry.join_false_breaks`);
4. **ink guarantee** (always): ink that no stroke covers, in pieces of at least
   ``GUARANTEE_PX`` px that reach farther from every drawn pixel than ``GUARANTEE_REACH_PX``
   and than ``GUARANTEE_RATIO`` × the ink's own radius there (a stroke left out, not the
   fringe of a brush head or a corner that a stroke's discs leave bare),
   gets strokes from the skeleton of that ink, each inserted where the writing rules put it
   among the others. No method returns a drawing that misses part of the
   glyph; the provenance says how much of the ink the strokes cover;
5. **fit** (``DecomposeSpec.fit``): the geometry optimised against the glyph
   (:func:`calli.decompose.fit.fit_strokes`), each stroke's sharp corners fitted as the ends of
   separate pieces (``fit_corners``: :func:`calli.decompose.fit_corners.fit_pieces`; not for
   a pen's letters, whose cusps it rounds worse, on Hershey faces outside the benchmark:
   ``scripts/fit_corners_latin.py``); count and order stay;
6. **order**: with ``DecomposeSpec.order == "rules"`` the strokes are put in the writing rules'
   order (:func:`calli.decompose.order.order_strokes`);
7. **map back** to the input image's pixels, with the binarised glyph and the provenance.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from calli.decompose.preprocess import Prepared, map_strokes_back
from calli.decompose.spec import DecomposeSpec
from calli.formats import Canvas, Provenance, Stroke, Strokes, encode_glyph
from calli.geometry import (
    StrokePixels,
    bridge,
    end_direction,
    ink_distance,
    join_false_breaks,
    sample_stroke,
    sample_strokes,
)

#: Uncovered ink in connected pieces at least this large (working px, after a 1-px opening that
#: drops the slivers anti-aliasing leaves along every edge) gets strokes of its own.
GUARANTEE_PX = 24
#: ... and that reach at least this far (working px) from every pixel the strokes draw,
GUARANTEE_REACH_PX = 4.0
#: ... and this many times the ink's radius there. Measured on 60 training-set-style glyphs:
#: the skeleton's bare brush heads and corners reach at most 1.8 radii (unfitted) and 1.6
#: (fitted); a stroke left out reaches its own length.
GUARANTEE_RATIO = 2.0


@dataclass(frozen=True)
class FinishRecipe:
    """The method-specific steps of the finish (the rest is the same for every method)."""

    snap: bool = False  # move strokes onto the medial axis first
    prune_px: int = 0  # drop strokes adding fewer own glyph px than this (0: keep all)
    prune_continue: bool = False  # ... but a pruned stroke that continues a kept one joins it
    join: bool = False  # join consecutive strokes across a gap inside the ink
    add_strokes: bool = True  # the ink guarantee may add strokes (False: only lengthen them)
    fitted: bool = False  # the method fitted its strokes itself: the finish does not again
    fit_corners: bool = True  # fit sharp corners as piece ends (hanzi; a pen's cusps: False)


def ink_coverage(strokes: Strokes, mask: np.ndarray, pixels: StrokePixels | None = None) -> float:
    """Share of the glyph's ink pixels that the strokes draw (``pixels``: the strokes' pixels
    stamped so far, on the mask's shape, to reuse)."""
    n = int(mask.sum())
    drawn = (pixels or StrokePixels(mask.shape)).mask(strokes.strokes)
    return float((drawn & mask).sum() / n) if n else 1.0


def prune(
    strokes: list[Stroke],
    mask: np.ndarray,
    min_px: int,
    join: bool = False,
    pixels: StrokePixels | None = None,
) -> list[Stroke]:
    """Drop strokes that add fewer than ``min_px`` glyph pixels no other stroke draws.

    Smallest contribution first, one at a time, so two overlapping strokes never both go.
    With ``join``, a dropped stroke that continues a kept one (:func:`_continue`) lengthens it.
    ``pixels``: the strokes' pixels stamped so far, on the mask's shape (it learns these).
    """
    crops = (pixels or StrokePixels(mask.shape)).crops(strokes)
    ink = [(box, crop & mask[box]) for box, crop in crops]
    count = np.zeros(mask.shape, np.int32)
    for box, m in ink:
        count[box] += m
    keep = list(range(len(strokes)))
    while len(keep) > 1:
        own = [(int((ink[i][1] & (count[ink[i][0]] == 1)).sum()), i) for i in keep]
        px, worst = min(own)
        if px >= min_px:
            break
        keep.remove(worst)
        box, m = ink[worst]
        count[box] -= m
    kept = [strokes[i] for i in keep]
    if join:
        for i in range(len(strokes)):
            if i not in keep:
                _continue(kept, strokes[i])
    return kept


def _label_max(values: np.ndarray, lab: np.ndarray, index: np.ndarray) -> np.ndarray:
    """The largest of ``values`` over each labelled piece in ``index``."""
    flat = lab.ravel()
    on = flat > 0
    top = np.full(int(flat.max()) + 1, -np.inf, np.float64)
    np.maximum.at(top, flat[on], values.ravel()[on])
    return top[index]


def missing_ink(
    strokes: Strokes,
    mask: np.ndarray,
    min_px: int = GUARANTEE_PX,
    reach_px: float = GUARANTEE_REACH_PX,
    ratio: float = GUARANTEE_RATIO,
    pixels: StrokePixels | None = None,
) -> np.ndarray:
    """Glyph ink no stroke covers, in connected pieces of at least ``min_px`` that reach
    farther than ``reach_px`` and ``ratio`` × the ink's radius from the drawn pixels:
    (H, W) bool. ``pixels``: the strokes' pixels stamped so far, on the mask's shape."""
    import cv2

    from calli.pixels import labels

    drawn = (pixels or StrokePixels(mask.shape)).mask(strokes.strokes)
    missing = (mask & ~drawn).astype(np.uint8)
    core = cv2.morphologyEx(missing, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    lab, size = labels(core, 8)
    big = np.flatnonzero(size >= min_px)
    big = big[big > 0]
    if len(big) == 0:
        return np.zeros_like(mask)
    # Distances only now, and with OpenCV's 5×5 metric: most glyphs stop above.
    away = (
        cv2.distanceTransform((~drawn).astype(np.uint8), cv2.DIST_L2, 5)
        if drawn.any()
        else np.full(mask.shape, np.inf, np.float32)
    )
    radius = cv2.distanceTransform(mask.astype(np.uint8), cv2.DIST_L2, 5)
    reach, rad = _label_max(away, lab, big), _label_max(radius, lab, big)
    ok = big[reach >= np.maximum(reach_px, ratio * rad)]
    if len(ok) == 0:
        return np.zeros_like(mask)
    keep = np.isin(lab, ok).astype(np.uint8)
    # Give the skeleton the whole uncovered piece, not only its opened core.
    grown = cv2.dilate(keep, np.ones((3, 3), np.uint8), iterations=2) > 0
    return missing.astype(bool) & grown


def rules_order(strokes: Sequence[Stroke]) -> list[int]:
    """Indices of ``strokes`` in the writing rules' order (:mod:`calli.decompose.order`)."""
    from calli.decompose.order import order_strokes

    polys = [sample_stroke(s, 1.0)[:, :2] for s in strokes]
    where = {id(p): i for i, p in enumerate(polys)}
    ys = np.concatenate([p[:, 1] for p in polys if len(p)])
    return [where[id(p)] for p in order_strokes(polys, float(ys.max() - ys.min() + 1))]


def insert_by_rules(strokes: list[Stroke], added: list[Stroke]) -> list[Stroke]:
    """``strokes`` in their order, each of ``added`` placed where the writing rules put it.

    The rules order all the strokes together; an added stroke goes right after the stroke of
    ``strokes`` that comes last before it in that order (first, if none does). The order of
    ``strokes`` itself never changes.
    """
    if not added:
        return list(strokes)
    every = [*strokes, *added]
    ranked = rules_order(every)
    n = len(strokes)
    after: dict[int, list[int]] = {}  # index in strokes (-1: the front) → added, in rule order
    last = -1
    for i in ranked:
        if i < n:
            last = i
        else:
            after.setdefault(last, []).append(i)
    out = [every[i] for i in after.get(-1, [])]
    for k, s in enumerate(strokes):
        out.append(s)
        out.extend(every[i] for i in after.get(k, []))
    return out


def _reversed(stroke: Stroke) -> Stroke:
    return Stroke(
        tuple(replace(g, p0=g.p2, p2=g.p0, w0=g.w1, w1=g.w0) for g in reversed(stroke.segments))
    )


def _continue(strokes: list[Stroke], piece: Stroke) -> bool:
    """Extend the stroke of ``strokes`` that ``piece`` continues (an end within a width of
    one of its ends, heading on the same way), in place; False when none does."""
    b, *samples = sample_strokes([piece, *strokes], 1.0)  # each sample_stroke's, in one pass
    for k, (s, a) in enumerate(zip(strokes, samples, strict=True)):
        if len(a) < 2 or len(b) < 2:
            continue
        reach = max(4.0, float(max(a[:, 2].max(), b[:, 2].max())))
        da_end, da_start = end_direction(a[:, :2], True), end_direction(a[:, :2], False)
        for rev in (False, True):
            q = b[::-1] if rev else b
            dq = end_direction(q[:, :2], False)
            if np.hypot(*(q[0, :2] - a[-1, :2])) <= reach and da_end @ dq >= 0.5:
                p = _reversed(piece) if rev else piece
                strokes[k] = Stroke(s.segments + bridge(s, p) + p.segments)
                return True
            de = end_direction(q[:, :2], True)
            if np.hypot(*(q[-1, :2] - a[0, :2])) <= reach and de @ da_start >= 0.5:
                p = _reversed(piece) if rev else piece
                strokes[k] = Stroke(p.segments + bridge(p, s) + s.segments)
                return True
    return False


def guarantee_ink(
    work: Strokes,
    mask: np.ndarray,
    min_px: int = GUARANTEE_PX,
    add: bool = True,
    pixels: StrokePixels | None = None,
) -> Strokes:
    """``work`` plus skeleton strokes for every piece of ink it leaves uncovered (see module).

    A piece that continues one of the strokes (from one of its ends, the same way) lengthens
    that stroke; the others become strokes of their own, placed by the writing rules (unless
    ``add`` is False: a method whose stroke count is known keeps it). ``pixels``: the strokes'
    pixels stamped so far, on the mask's shape.
    """
    from calli.decompose.skeleton import decompose_skeleton

    missing = missing_ink(work, mask, min_px, pixels=pixels)
    if not missing.any():
        return work
    pieces = [s for s in decompose_skeleton(missing) if s.segments]
    strokes = list(work.strokes)
    added = [p for p in pieces if not _continue(strokes, p)]
    return replace(work, strokes=tuple(insert_by_rules(strokes, added if add else [])))


def by_rules(work: Strokes) -> Strokes:
    """The strokes in the writing rules' order."""
    if len(work.strokes) < 2:
        return work
    return replace(work, strokes=tuple(work.strokes[i] for i in rules_order(work.strokes)))


def finish(
    proposed: Sequence[Stroke],
    prep: Prepared,
    spec: DecomposeSpec,
    recipe: FinishRecipe = FinishRecipe(),
    *,
    weights_id: str | None = None,
    source: str | None = None,
    extra: dict | None = None,
) -> Strokes:
    """Proposed strokes (working px) → the finished strokes in the input's px (see module)."""
    from calli.decompose.fit import fit_strokes, snap_to_axis
    from calli.decompose.fit_corners import fit_pieces

    mask = prep.mask
    pixels = StrokePixels(mask.shape)  # prune, the guarantee and the coverage share stamps
    strokes = list(proposed)
    if recipe.snap and strokes:
        dt = ink_distance(mask)
        strokes = [t for t in snap_to_axis(strokes, mask, dt) if t is not None]
    if recipe.prune_px and strokes:
        strokes = prune(strokes, mask, recipe.prune_px, recipe.prune_continue, pixels)
    work = Strokes(Canvas(mask.shape[1], mask.shape[0]), tuple(strokes))
    if recipe.join:
        work = join_false_breaks(work, mask)
    work = guarantee_ink(work, mask, add=recipe.add_strokes, pixels=pixels)
    if spec.fit and not recipe.fitted:
        work = fit_pieces(work, mask) if recipe.fit_corners else fit_strokes(work, mask)
    if spec.order == "rules":
        work = by_rules(work)
    coverage = ink_coverage(work, mask, pixels)
    out = map_strokes_back(work, prep.transform, prep.canvas)
    return replace(
        out,
        glyph_png=encode_glyph(prep.ink),
        provenance=Provenance(
            method=spec.name, weights=weights_id, source=source, ink_coverage=round(coverage, 4)
        ),
        extra=dict(extra or {}),
    )
