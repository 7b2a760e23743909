"""Fitting strokes to their glyph: snapping onto the axis and the test-time optimisation."""

from __future__ import annotations

import numpy as np
import torch
from scipy.ndimage import distance_transform_edt

from calli.bench.metrics import iou
from calli.decompose.fit import _pairs, fit_strokes, signed_distance, snap_to_axis
from calli.formats import Canvas, Segment, Stroke, Strokes
from calli.render import ink


def _bar(h: int = 64, y0: int = 26, y1: int = 38, x0: int = 10, x1: int = 54) -> np.ndarray:
    m = np.zeros((h, h), bool)
    m[y0:y1, x0:x1] = True
    return m


def _line(y: float, x0: float, x1: float, w: float) -> Stroke:
    return Stroke((Segment((x0, y), ((x0 + x1) / 2, y), (x1, y), w, w),))


def test_snap_moves_an_offset_stroke_onto_the_axis_and_to_the_ends():
    mask = _bar()  # rows 26..37: the axis is y = 32 in continuous px
    s = snap_to_axis(_line(29.0, 20.0, 44.0, 4.0), mask, distance_transform_edt(mask))
    assert s is not None
    pts = np.array([p for g in s.segments for p in (g.p0, g.p2)])
    assert np.abs(pts[:, 1] - 32.0).max() < 0.75
    assert pts[:, 0].min() < 16 and pts[:, 0].max() > 48  # continued toward the bar's ends
    assert max(g.w0 for g in s.segments) > 10  # widths from the glyph (12 px tall)


def test_snap_drops_a_stroke_off_the_ink():
    mask = _bar()
    assert snap_to_axis(_line(5.0, 20.0, 44.0, 2.0), mask, distance_transform_edt(mask)) is None


def test_signed_distance_of_a_straight_segment():
    pts = torch.tensor([[[10.0, 10.0], [15.0, 10.0], [20.0, 10.0]]])  # (1, S=3, 2)
    rad = torch.full((1, 3), 2.0)
    px = torch.tensor([15.0, 15.0, 25.0, 10.0])
    py = torch.tensor([10.0, 13.0, 10.0, 7.0])
    sd = signed_distance(pts, rad, torch.zeros(4, dtype=torch.long), px, py)
    assert torch.allclose(sd, torch.tensor([2.0, -1.0, -3.0, -1.0]), atol=1e-4)


def test_pairs_cover_each_box_once():
    pts = torch.tensor([[[5.0, 5.0], [9.0, 5.0]], [[30.0, 30.0], [30.0, 40.0]]])
    rad = torch.tensor([[1.0, 1.0], [2.0, 2.0]])
    seg, x, y = _pairs(pts, rad, 64, 64, margin=1.0)
    for i in range(2):
        xs, ys = x[seg == i], y[seg == i]
        n = (xs.max() - xs.min() + 1) * (ys.max() - ys.min() + 1)
        assert len(xs) == n and len(set(zip(xs.tolist(), ys.tolist(), strict=True))) == n


def test_fit_improves_a_misplaced_thin_stroke_and_keeps_the_strokes():
    mask = _bar()
    start = Strokes(Canvas(64, 64), (_line(30.0, 16.0, 48.0, 6.0), _line(33.0, 30.0, 40.0, 5.0)))
    before = iou(mask, ink(start) >= 0.5)
    out = fit_strokes(start, mask, iters=40)
    after = iou(mask, ink(out) >= 0.5)
    assert after > before + 0.1 and after > 0.8
    assert [len(s.segments) for s in out.strokes] == [1, 1]
    for s in out.strokes:  # segments of a stroke stay joined
        for a, b in zip(s.segments, s.segments[1:], strict=False):
            assert a.p2 == b.p0


def test_fit_with_no_strokes_or_no_iterations_is_the_identity():
    mask = _bar()
    empty = Strokes(Canvas(64, 64), ())
    assert fit_strokes(empty, mask) is empty
    one = Strokes(Canvas(64, 64), (_line(30.0, 16.0, 48.0, 6.0),))
    assert fit_strokes(one, mask, iters=0) is one
