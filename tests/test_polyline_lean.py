"""The polyline helpers written out for speed give what their plain NumPy forms give, exactly."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from calli.decompose.polyline import (
    cumulative_length,
    direction,
    douglas_peucker,
    douglas_peucker_many,
    path_length,
    point_at,
)
from calli.geometry import resample_polyline


def _resample_plain(pts: np.ndarray, step: float) -> np.ndarray:
    d = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(pts[:, :2], axis=0), axis=1))]
    if d[-1] <= 0:
        return pts[:1].copy()
    n = max(2, int(np.ceil(d[-1] / step)) + 1)
    s = np.linspace(0.0, d[-1], n)
    return np.column_stack([np.interp(s, d, pts[:, k]) for k in range(pts.shape[1])])


polylines = st.lists(
    st.tuples(st.integers(-40, 40), st.integers(-40, 40)), min_size=1, max_size=60
).map(lambda v: np.cumsum(np.array(v, float) / 4.0, axis=0))


@settings(max_examples=150, deadline=None)
@given(st.lists(polylines, min_size=1, max_size=6), st.sampled_from([0.5, 1.5, 3.0]))
def test_batched_douglas_peucker_equals_the_recursion(polys, eps):
    assert douglas_peucker_many(polys, eps) == [douglas_peucker(p, eps) for p in polys]


def test_douglas_peucker_on_a_closed_loop_and_a_corner():
    corner = np.array([[0.0, 0], [5, 0], [10, 0], [10, 5], [10, 10]])
    assert douglas_peucker(corner, 1.0) == [0, 2, 4]
    loop = np.array([[0.0, 0], [4, 0], [4, 4], [0, 4], [0, 0]])
    assert douglas_peucker_many([loop, corner], 1.0) == [douglas_peucker(loop, 1.0), [0, 2, 4]]


@settings(max_examples=150, deadline=None)
@given(polylines, st.sampled_from([0.7, 1.0, 3.0]))
def test_lengths_and_resampling_equal_their_plain_forms(pts, step):
    seg = np.hypot(*np.diff(pts, axis=0).T) if len(pts) > 1 else np.zeros(0)
    assert path_length(pts) == float(seg.sum())
    assert np.array_equal(cumulative_length(pts), np.r_[0.0, np.cumsum(seg)])
    if len(pts) > 1:
        assert np.array_equal(resample_polyline(pts, step), _resample_plain(pts, step))
        total = float(seg.sum())
        arc = np.r_[0.0, np.cumsum(seg)]
        near, far = min(0.8 * 3, 0.3 * total), min(3.0 * 3 + 3.0, total)
        v = point_at(pts, far, arc) - point_at(pts, near, arc)
        n = np.hypot(*v)
        want = v / n if n > 1e-9 else np.array([1.0, 0.0])
        assert np.array_equal(direction(pts, 3.0, 0.8, 3.0), want)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.floats(0.0, 50.0), min_size=1, max_size=40))
def test_stamp_median_is_numpys(values):
    from calli.geometry import _median

    v = np.array(values)
    assert _median(v) == float(np.median(v))


def test_map_stroke_is_the_affine_on_every_point():
    from calli.decompose.preprocess import Affine, map_stroke
    from calli.formats import Segment, Stroke

    t = Affine(1.37, 3.25, -2.5)
    st_ = Stroke((Segment((1.1, 2.2), (3.3, 4.4), (5.5, 6.6), 2.0, 3.0),))
    got = map_stroke(st_, t).segments[0]
    want = t.to_input([(1.1, 2.2), (3.3, 4.4), (5.5, 6.6)])
    assert (got.p0, got.p1, got.p2) == tuple(tuple(map(float, p)) for p in want)
    assert (got.w0, got.w1) == (2.0 * 1.37, 3.0 * 1.37)
