"""The shared finish: the ink guarantee, the order insertion, pruning and the provenance."""

from __future__ import annotations

import cv2
import numpy as np

from calli.decompose.finish import FinishRecipe, finish, guarantee_ink, insert_by_rules, prune
from calli.decompose.preprocess import prepare
from calli.decompose.spec import DecomposeSpec
from calli.formats import Canvas, Segment, Stroke, Strokes


def line(x0, y0, x1, y1, w=6.0) -> Stroke:
    return Stroke((Segment((x0, y0), ((x0 + x1) / 2, (y0 + y1) / 2), (x1, y1), w, w),))


def three_bars() -> np.ndarray:
    """三 drawn with a 6-px pen: three horizontal bars, top to bottom (dark ink on white)."""
    img = np.full((256, 256), 255, np.uint8)
    for y in (60, 128, 196):
        cv2.line(img, (40, y), (216, y), 0, 6)
    return img.astype(np.float32) / 255


def test_a_method_that_drops_a_stroke_gets_it_back_in_writing_order():
    prep = prepare(three_bars())
    full = guarantee_ink(Strokes(Canvas(256, 256), ()), prep.mask)
    assert len(full.strokes) == 3  # from nothing: the skeleton's three bars
    top, bottom = full.strokes[0], full.strokes[2]
    # a method that proposed only the top and bottom bars: the middle one comes back between
    partial = Strokes(Canvas(256, 256), (top, bottom))
    out = guarantee_ink(partial, prep.mask)
    assert len(out.strokes) == 3
    assert out.strokes[0] == top and out.strokes[2] == bottom
    ys = [np.mean([s.p0[1] for s in st.segments]) for st in out.strokes]
    assert ys[0] < ys[1] < ys[2]


def test_covered_ink_gets_nothing_added():
    prep = prepare(three_bars())
    full = guarantee_ink(Strokes(Canvas(256, 256), ()), prep.mask)
    assert guarantee_ink(full, prep.mask) == full


def test_a_piece_that_continues_a_stroke_lengthens_it():
    prep = prepare(three_bars())
    full = guarantee_ink(Strokes(Canvas(256, 256), ()), prep.mask)
    top = full.strokes[0]
    a, z = top.segments[0].p0, top.segments[-1].p2
    w = max(max(s.w0, s.w1) for s in top.segments)
    half = line(a[0], a[1], (a[0] + z[0]) / 2, (a[1] + z[1]) / 2, w)  # the bar's left half
    out = guarantee_ink(Strokes(Canvas(256, 256), (half, *full.strokes[1:])), prep.mask)
    assert len(out.strokes) == 3  # the rest of the top bar joined the half, no fourth stroke


def test_insert_keeps_the_given_order():
    a, b, c = line(10, 10, 100, 10), line(10, 50, 100, 50), line(10, 90, 100, 90)
    # the given order is bottom, top (against the rules); the added middle goes after the top
    assert insert_by_rules([c, a], [b]) == [c, a, b]
    assert insert_by_rules([b], [a]) == [a, b]  # before everything the rules put after it


def test_prune_drops_a_retouch_not_a_stroke():
    mask = np.zeros((128, 128), bool)
    mask[60:68, 10:118] = True
    bar = line(12, 64, 116, 64, 8)
    retouch = line(50, 64, 54, 64, 8)
    assert prune([bar, retouch], mask, 20) == [bar]


def test_finish_records_coverage_and_the_spec():
    grey = three_bars()
    prep = prepare(grey)
    out = finish([], prep, DecomposeSpec("skeleton", fit=False), FinishRecipe(), source="t")
    assert len(out.strokes) == 3 and out.provenance.method == "skeleton"
    assert out.provenance.ink_coverage > 0.97 and out.provenance.source == "t"
    assert out.canvas == Canvas(256, 256)
