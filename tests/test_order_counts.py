"""The rules' order counts each stroke's points before every candidate line once per glyph."""

import math

import numpy as np

from calli.decompose.order import line_counts
from calli.geometry import resample_polyline


def _by_sorting(dense):
    """line_counts' definition written out: each stroke's coordinates sorted and searched."""
    first, before = [], []
    for axis in (0, 1):
        coords = [np.sort(d[:, axis]) for d in dense]
        f = math.floor(min(c[0] for c in coords))
        grid = np.arange(f + 1.5, math.ceil(max(c[-1] for c in coords)) - 1, 1.0)
        first.append(f)
        before.append(np.array([np.searchsorted(c, grid) for c in coords]).reshape(len(dense), -1))
    return tuple(first), tuple(before)


def test_line_counts_are_each_strokes_sorted_search():
    rng = np.random.default_rng(7)
    for _ in range(50):
        dense = [
            resample_polyline(np.cumsum(rng.normal(0, 6, (5, 2)), 0) + rng.uniform(30, 200, 2), 1.0)
            for _ in range(int(rng.integers(1, 12)))
        ]
        dense.append(np.array([[float(rng.integers(0, 256)), 40.0]]))  # one point, on a whole px
        counts = line_counts(dense)
        first, before = _by_sorting(dense)
        assert counts.first == first
        for got, want in zip(counts.before, before, strict=True):
            assert got.dtype == want.dtype and np.array_equal(got, want)
        assert np.array_equal(counts.total, [len(d) for d in dense])


def test_line_counts_with_no_line_between_the_extremes():
    counts = line_counts([np.array([[10.2, 5.0], [10.4, 5.3]])])
    assert counts.before[0].shape == (1, 0) and counts.before[1].shape == (1, 0)
