"""The benchmark metrics on hand-made cases whose answers are known exactly."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from calli.bench import metrics as M
from calli.formats import Canvas, Segment, Stroke, Strokes


def square(size: int = 128, x0: int = 30, y0: int = 30, side: int = 40) -> np.ndarray:
    m = np.zeros((size, size), bool)
    m[y0 : y0 + side, x0 : x0 + side] = True
    return m


def line_stroke(p0, p2, width: float = 5.0) -> Stroke:
    mid = ((p0[0] + p2[0]) / 2, (p0[1] + p2[1]) / 2)
    return Stroke((Segment(tuple(p0), mid, tuple(p2), width, width),))


# --------------------------------------------------------------------------- CD


def test_identical_images_have_zero_cd():
    a = square()
    assert M.cd(a, a) == (0.0, 0.0)


def test_contour_points_of_a_square_are_its_perimeter():
    pts = M.contour_points(square(side=40))
    assert len(pts) == 4 * (40 - 1)


@pytest.mark.parametrize("k", [1, 3, 5, 9])
def test_shifted_square_has_its_known_cd(k):
    """A side-L square against itself shifted k px right (k ≤ (L−1)/2), contour pixels only.

    From A: a top/bottom row pixel left of B's left side is 1..k px from B's corner, the rest
    lie on B's rows (0); the left side's L−2 inner pixels are k from B's left side; the right
    side's inner pixel at depth d is min(d, L−1−d, k) from B. The sum is 2k(L−1) over 4(L−1)
    pixels: a mean of k/2 each way, so CD = k exactly. Squared: per direction
    [2·S(k) + k²(L−2) + 2·S(k−1) + k²(L−2k)] / (4(L−1)) with S(n) = n(n+1)(2n+1)/6.
    """
    side = 40
    a = square(side=side)
    b = square(x0=30 + k, side=side)
    c, c2 = M.cd(a, b)
    assert c == pytest.approx(k, abs=1e-12)

    def s(n: int) -> float:
        return n * (n + 1) * (2 * n + 1) / 6

    one_way = (2 * s(k) + k * k * (side - 2) + 2 * s(k - 1) + k * k * (side - 2 * k)) / (
        4 * (side - 1)
    )
    assert c2 == pytest.approx(2 * one_way, abs=1e-9)


def test_cd_is_symmetric_and_counts_holes():
    ring = square(side=40)
    ring[45:55, 45:55] = False  # a hole adds contour points
    full = square(side=40)
    assert M.cd(ring, full) == M.cd(full, ring)
    assert M.cd(ring, full)[0] > 0


def test_cd_of_empty_masks():
    empty = np.zeros((100, 60), bool)
    assert M.cd(empty, empty) == (0.0, 0.0)
    some = empty.copy()
    some[10:20, 10:20] = True
    diag = math.hypot(100, 60)
    assert M.cd(empty, some) == pytest.approx((diag, diag**2))


def test_cd_rejects_different_shapes():
    with pytest.raises(ValueError):
        M.cd(np.zeros((10, 10), bool), np.zeros((10, 11), bool))


# --------------------------------------------------------------------------- IoU, SNR


def test_iou_cases():
    a = np.zeros((10, 10), bool)
    a[:, :5] = True
    b = np.zeros((10, 10), bool)
    b[:, 5:] = True
    assert M.iou(a, a) == 1.0
    assert M.iou(a, b) == 0.0
    c = np.zeros((10, 10), bool)
    c[:, 2:7] = True  # 30 shared of 70
    assert M.iou(a, c) == pytest.approx(30 / 70)
    assert M.iou(np.zeros((4, 4), bool), np.zeros((4, 4), bool)) == 1.0


def test_snr_and_its_log():
    assert M.snr(6, 6) == 1.0
    assert M.snr(3, 6) == 0.5
    assert M.abs_log_snr(12, 6) == pytest.approx(math.log(2))
    assert M.abs_log_snr(3, 6) == pytest.approx(math.log(2))
    assert math.isfinite(M.abs_log_snr(0, 6))
    with pytest.raises(ValueError):
        M.snr(1, 0)


# --------------------------------------------------------------------------- order


def test_kendall_tau_identity_reversed_and_ties():
    assert M.kendall_tau([0, 1, 2, 3], [0, 1, 2, 3]) == 1.0
    assert M.kendall_tau([0, 1, 2, 3], [3, 2, 1, 0]) == -1.0
    # One tied pair in y: tau-b = (5 - 0) / sqrt(6 * 5).
    assert M.kendall_tau([0, 1, 2, 3], [0, 1, 1, 2]) == pytest.approx(5 / math.sqrt(30))
    assert math.isnan(M.kendall_tau([0], [0]))
    assert math.isnan(M.kendall_tau([0, 1, 2], [4, 4, 4]))


def _bars(n: int = 4) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """n horizontal GT medians and, for each, a footprint covering exactly it."""
    medians, fps = [], []
    for i in range(n):
        y = 20 + 25 * i
        medians.append(np.array([[20.0, y], [100.0, y]]))
        fp = np.zeros((128, 128), bool)
        fp[y - 3 : y + 4, 15:106] = True
        fps.append(fp)
    return medians, fps


def test_order_identity_and_reversed():
    medians, fps = _bars()
    assert M.order(medians, fps) == (1.0, 1.0)
    tau, cov = M.order(medians, fps[::-1])
    assert tau == -1.0 and cov == 1.0


def test_order_coverage_and_first_covering_stroke():
    medians, fps = _bars()
    tau, cov = M.order(medians, [fps[0], fps[2], fps[3]])  # GT stroke 1 is never drawn
    assert cov == 0.75 and tau == 1.0
    half = fps[1].copy()
    half[:, 60:] = False  # covers under 50% of median 1
    assert M.first_covering(medians, [fps[0], half]) == [0, None, None, None]
    whole = np.logical_or.reduce(fps)  # one stroke covering everything: all tied
    tau, cov = M.order(medians, [whole])
    assert math.isnan(tau) and cov == 1.0


def test_footprint_uses_the_renderer_and_one_pixel_of_dilation():
    st = Strokes(Canvas(64, 64), (line_stroke((10, 32), (50, 32), 4.0),))
    fp = M.footprints(st, (64, 64))[0]
    rows = np.nonzero(fp[:, 30])[0]
    # Width 4 drawn around y = 32 covers rows 30..33 at 0.5; one pixel of dilation each side.
    assert rows.min() == 29 and rows.max() == 34
    assert fp[32, 8] and not fp[32, 3]


def test_evaluate_on_a_hand_made_glyph():
    class G:  # the fields evaluate needs
        char, codepoint = "x", "U+0078"
        ink = np.zeros((64, 64), bool)
        medians = (np.array([[10.0, 20.0], [50.0, 20.0]]), np.array([[10.0, 40.0], [50.0, 40.0]]))
        n_strokes = 2

    G.ink[18:23, 10:51] = True
    G.ink[38:43, 10:51] = True
    pred = Strokes(
        Canvas(128, 128),  # twice the target's size: rendered at the target's width
        (line_stroke((20, 80), (100, 80), 10.0), line_stroke((20, 40), (100, 40), 10.0)),
    )
    r = M.evaluate(pred, G)
    assert r["snr"] == 1.0 and r["abs_log_snr"] == 0.0
    assert r["tau"] == -1.0 and r["coverage"] == 1.0
    assert r["iou"] > 0.7 and r["cd"] < 2.0  # round caps overshoot the square ends
    agg = M.aggregate([r, {**r, "tau": math.nan}])
    assert agg["n"] == 2 and agg["n_tau"] == 1 and agg["tau"] == -1.0
    json.dumps(r, allow_nan=False)
