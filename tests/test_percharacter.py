"""Per-character metrics on hand-made strokes whose right answers are known."""

from __future__ import annotations

import numpy as np

from calli.bench import percharacter as pc
from calli.formats import Canvas, Segment, Stroke, Strokes

SHAPE = (256, 256)


def line(p0, p2, width: float = 12.0) -> Stroke:
    mid = ((p0[0] + p2[0]) / 2, (p0[1] + p2[1]) / 2)
    return Stroke((Segment(tuple(p0), mid, tuple(p2), width, width),))


def strokes(*lines) -> Strokes:
    return Strokes(Canvas(256, 256), tuple(line(a, b) for a, b in lines))


# 十 with a third stroke: 横, 竖, then a short 横 below
H = ((40.0, 100.0), (216.0, 100.0))
V = ((128.0, 30.0), (128.0, 230.0))
LOW = ((60.0, 200.0), (110.0, 200.0))
GT = [np.array(H), np.array(V), np.array(LOW)]


def test_the_gt_itself_is_glyph_exact():
    r = pc.evaluate(strokes(H, V, LOW), GT, SHAPE)
    assert r["count_exact"] and r["glyph_exact"]
    assert r["matched"] == 3
    assert all(r[k] == 0 for k in pc.CENSUS)


def test_a_small_offset_still_matches_and_a_large_one_does_not():
    near = ((40.0, 104.0), (216.0, 104.0))
    far = ((40.0, 125.0), (216.0, 125.0))
    assert pc.evaluate(strokes(near, V, LOW), GT, SHAPE)["glyph_exact"]
    r = pc.evaluate(strokes(far, V, LOW), GT, SHAPE)
    assert r["count_exact"] and not r["glyph_exact"]
    assert r["matched"] == 2 and r["missed"] == 1 and r["extra"] == 1


def test_swapped_order_counts_a_swap_not_glyph_exact():
    r = pc.evaluate(strokes(V, H, LOW), GT, SHAPE)
    assert r["count_exact"] and not r["glyph_exact"]
    assert r["matched"] == 3 and r["swaps"] == 1


def test_a_reversed_stroke_matches_and_is_counted():
    r = pc.evaluate(strokes((H[1], H[0]), V, LOW), GT, SHAPE)
    assert r["glyph_exact"] and r["reversed"] == 1


def test_split_and_merged_strokes_are_named():
    left, right = ((40.0, 100.0), (128.0, 100.0)), ((128.0, 100.0), (216.0, 100.0))
    r = pc.evaluate(strokes(left, right, V, LOW), GT, SHAPE)
    assert not r["count_exact"] and r["split"] == 1 and r["extra"] == 0 and r["matched"] == 2
    # one predicted stroke running along the 横 and on down the 竖 merges two GT strokes
    gt = [np.array(H), np.array([(216.0, 100.0), (216.0, 230.0)])]
    merged = Strokes(
        Canvas(256, 256),
        (
            Stroke(
                (
                    Segment((40, 100), (128, 100), (216, 100), 12, 12),
                    Segment((216, 100), (216, 165), (216, 230), 12, 12),
                )
            ),
        ),
    )
    r = pc.evaluate(merged, gt, SHAPE)
    assert r["merged"] == 2 and r["matched"] == 0 and r["extra"] == 0 and r["missed"] == 0


def test_missing_stroke_and_single_stroke_glyphs():
    r = pc.evaluate(strokes(H, V), GT, SHAPE)
    assert r["missed"] == 1 and not r["count_exact"]
    one = [np.array(V)]
    assert pc.evaluate(strokes(V), one, SHAPE)["glyph_exact"]
    assert not pc.evaluate(strokes(H), one, SHAPE)["glyph_exact"]
    assert not pc.evaluate(Strokes(Canvas(256, 256), ()), one, SHAPE)["glyph_exact"]


def test_scaled_canvas_is_compared_on_the_gt_canvas():
    half = Strokes(
        Canvas(128, 128),
        tuple(line((a[0] / 2, a[1] / 2), (b[0] / 2, b[1] / 2), 6.0) for a, b in (H, V, LOW)),
    )
    assert pc.evaluate(half, GT, SHAPE)["glyph_exact"]


def test_aggregate_and_breakdown():
    rows = [
        pc.evaluate(strokes(H, V, LOW), GT, SHAPE),
        pc.evaluate(strokes(V, H, LOW), GT, SHAPE),
        pc.evaluate(strokes(V), [np.array(V)], SHAPE),
    ]
    a = pc.aggregate(rows)
    assert a["n"] == 3 and a["count_exact"] == 1.0
    assert abs(a["glyph_exact"] - 2 / 3) < 1e-9
    assert a["precision"] == 1.0 and a["recall"] == 1.0 and a["swaps"] == 1
    b = pc.by_stroke_count(rows)
    assert set(b) == {"1-3"} and b["1-3"]["n"] == 3
    assert pc.inversions([0, 2, 1, 3]) == 1 and pc.inversions([2, 1, 0]) == 3
