"""Fitting strokes to their glyph: snapping onto the axis and the test-time optimisation."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
from scipy.ndimage import distance_transform_edt

from calli.bench.metrics import iou
from calli.decompose import fit
from calli.decompose.fit import fit_strokes, reach_pairs, signed_distance, snap_to_axis
from calli.formats import Canvas, Segment, Stroke, Strokes
from calli.render import ink


def _bar(h: int = 64, y0: int = 26, y1: int = 38, x0: int = 10, x1: int = 54) -> np.ndarray:
    m = np.zeros((h, h), bool)
    m[y0:y1, x0:x1] = True
    return m


def _line(y: float, x0: float, x1: float, w: float) -> Stroke:
    return Stroke((Segment((x0, y), ((x0 + x1) / 2, y), (x1, y), w, w),))


def _curvy() -> Strokes:
    """Two strokes, one of two curved segments, roughly on the bar."""
    s1 = Stroke(
        (
            Segment((14.0, 30.0), (22.0, 27.0), (30.0, 31.0), 7.0, 9.0),
            Segment((30.0, 31.0), (38.0, 35.0), (47.0, 33.0), 9.0, 6.0),
        )
    )
    s2 = Stroke((Segment((33.0, 20.0), (34.0, 30.0), (33.5, 41.0), 5.0, 4.0),))
    return Strokes(Canvas(64, 64), (s1, s2))


def test_snap_moves_an_offset_stroke_onto_the_axis_and_to_the_ends():
    mask = _bar()  # rows 26..37: the axis is y = 32 in continuous px
    (s,) = snap_to_axis([_line(29.0, 20.0, 44.0, 4.0)], mask, distance_transform_edt(mask))
    assert s is not None
    pts = np.array([p for g in s.segments for p in (g.p0, g.p2)])
    assert np.abs(pts[:, 1] - 32.0).max() < 0.75
    assert pts[:, 0].min() < 16 and pts[:, 0].max() > 48  # continued toward the bar's ends
    assert max(g.w0 for g in s.segments) > 10  # widths from the glyph (12 px tall)


def test_snap_drops_a_stroke_off_the_ink():
    mask = _bar()
    off, on = snap_to_axis(
        [_line(5.0, 20.0, 44.0, 2.0), _line(29.0, 20.0, 44.0, 4.0)],
        mask,
        distance_transform_edt(mask),
    )
    assert off is None and on is not None  # one miss does not shift the others


def test_signed_distance_of_a_straight_segment():
    pts = np.array([[10.0, 10.0], [12.5, 10.0], [15.0, 10.0], [17.5, 10.0], [20.0, 10.0]])
    rad = np.full(5, 2.0)
    # pixel centres (15, 10), (15, 13), (25, 10), (10, 7), (13, 10.5)
    x, y = np.array([14.5, 14.5, 24.5, 9.5, 12.5]), np.array([9.5, 12.5, 9.5, 6.5, 10.0])
    sd, piece = signed_distance(pts, rad, np.array([5]), x, y)
    assert np.allclose(sd, [2.0, -1.0, -3.0, -1.0, 1.5], atol=1e-4)
    assert piece[2] == 3 and piece[3] == 0  # beyond the end: the last piece; at the start: first


def test_reach_pairs_hold_every_pixel_near_a_segment_once():
    strokes = _curvy()
    knots, widths, ctrl, seg_a = fit._flatten(strokes)
    pts, rad = fit.sample_segments(
        np.array(knots), np.array(ctrl), np.array(widths) / 2, np.array(seg_a)
    )
    seg, x, y, counts = reach_pairs(pts, rad, 64, 64, margin=3.0)
    assert counts.sum() == len(seg) and (np.diff(seg) >= 0).all()  # segment by segment
    got = set(zip(seg.tolist(), x.tolist(), y.tolist(), strict=True))
    assert len(got) == len(seg)  # no pair twice
    # every pixel of the image whose signed distance to a segment is ≥ −3 is listed with it
    yy, xx = np.mgrid[0:64, 0:64]
    for i in range(len(counts)):
        one = slice(i * fit.SAMPLES, (i + 1) * fit.SAMPLES)
        sd, _ = signed_distance(pts[one], rad[one], np.array([64 * 64]), xx.ravel(), yy.ravel())
        hit = sd >= -3
        xs, ys = xx.ravel()[hit].tolist(), yy.ravel()[hit].tolist()
        near = {(i, a, b) for a, b in zip(xs, ys, strict=True)}
        assert near <= got


def test_the_gradient_matches_finite_differences():
    strokes, mask = _curvy(), _bar()
    knots, widths, ctrl, seg_a = fit._flatten(strokes)
    kk, cc, a = np.array(knots, float), np.array(ctrl, float), np.array(seg_a)
    rr = np.array(widths, float) / 2
    band = fit._band(*fit.sample_segments(kk, cc, rr, a), mask)  # the band stays fixed
    start = (kk + 0.3, cc - 0.2)  # so that the pull has a gradient too
    _, grads = fit.objective(kk, cc, rr, a, band, mask.size, start)
    rng = np.random.default_rng(0)
    for _ in range(3):
        d = [rng.normal(size=p.shape) for p in (kk, rr, cc)]
        eps = 1e-5

        def at(s, d=d):
            k, r, c = (p + s * dp for p, dp in zip((kk, rr, cc), d, strict=True))
            return fit.objective(k, c, r, a, band, mask.size, start)[0]

        numeric = (at(eps) - at(-eps)) / (2 * eps)
        analytic = sum(float((g * dp).sum()) for g, dp in zip(grads, d, strict=True))
        assert abs(numeric - analytic) <= 1e-4 * abs(analytic) + 1e-9, (numeric, analytic)


def test_fit_improves_a_misplaced_thin_stroke_and_keeps_the_strokes():
    mask = _bar()
    start = Strokes(Canvas(64, 64), (_line(30.0, 16.0, 48.0, 6.0), _line(33.0, 30.0, 40.0, 5.0)))
    before = iou(mask, ink(start) >= 0.5)
    out = fit_strokes(start, mask, iters=40)
    after = iou(mask, ink(out) >= 0.5)
    assert after > before + 0.1 and after > 0.8
    assert [len(s.segments) for s in out.strokes] == [1, 1]


def test_fit_keeps_multi_segment_strokes_joined_and_lowers_the_loss():
    mask = _bar()
    start = _curvy()
    out = fit_strokes(start, mask)
    for s in out.strokes:
        for p, q in zip(s.segments, s.segments[1:], strict=False):
            assert p.p2 == q.p0 and p.w1 == q.w0
    assert iou(mask, ink(out) >= 0.5) > iou(mask, ink(start) >= 0.5)


def test_fit_copes_with_a_dot_a_stroke_off_the_image_and_one_covering_it():
    mask = _bar()
    dot = Stroke((Segment((32.0, 32.0), (32.0, 32.0), (32.0, 32.0), 4.0, 4.0),))
    off = Stroke((Segment((100.0, 100.0), (110.0, 100.0), (120.0, 100.0), 3.0, 3.0),))
    cover = Stroke((Segment((10.0, 32.0), (32.0, 32.0), (54.0, 32.0), 200.0, 200.0),))
    for strokes in [(dot, off), (off,), (cover,)]:
        out = fit_strokes(Strokes(Canvas(64, 64), strokes), mask)
        for s in out.strokes:
            assert np.isfinite([c for g in s.segments for p in (g.p0, g.p1, g.p2) for c in p]).all()
        if strokes == (off,):  # no band at all: nothing moves
            assert out.strokes == strokes


def test_fit_with_no_strokes_or_no_iterations_is_the_identity():
    mask = _bar()
    empty = Strokes(Canvas(64, 64), ())
    assert fit_strokes(empty, mask) is empty
    one = Strokes(Canvas(64, 64), (_line(30.0, 16.0, 48.0, 6.0),))
    assert fit_strokes(one, mask, iters=0) is one


def test_a_one_glyph_decompose_never_imports_torch(tmp_path):
    """The default method (skeleton + fit) runs without torch: it costs ~1 s to import."""
    from calli.resources import data_dir

    glyph = sorted((data_dir() / "examples").glob("*.png"))[0]
    code = (
        "import sys\n"
        "from calli.cli import main\n"
        f"sys.argv = ['calli', 'decompose', {str(glyph)!r}, '-o', {str(tmp_path / 's.json')!r}]\n"
        "try:\n    main()\nexcept SystemExit as e:\n    assert not e.code, e.code\n"
        "assert 'torch' not in sys.modules, 'torch was imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
    assert (tmp_path / "s.json").exists()
