import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calli import geometry as G
from calli.errors import InputError
from calli.formats import Segment, Stroke
from calli.utensils import Brush, Fude, Marker, get_tool, poses_along, wrap_deg


def test_bezier_ends_and_midpoint():
    p0, p1, p2 = (0, 0), (10, 20), (20, 0)
    pts = G.bezier_points(p0, p1, p2, np.array([0.0, 0.5, 1.0]))
    assert pts.tolist() == [[0, 0], [10, 10], [20, 0]]


def test_arc_length_of_straight_segment():
    assert G.arc_length((0, 0), (5, 0), (10, 0)) == pytest.approx(10.0)


def test_fit_quadratic_recovers_a_quadratic():
    t = np.linspace(0, 1, 40)
    pts = G.bezier_points((0, 0), (30, 50), (60, 5), t)
    # chord-length parameters differ from t, so the fit is close but not exact
    p0, p1, p2, err = G.fit_quadratic(pts)
    assert np.allclose(p0, (0, 0)) and np.allclose(p2, (60, 5))
    assert err < 2.0 and np.linalg.norm(p1 - (30, 50)) < 5


def test_polyline_to_stroke_splits_corners():
    pts = np.array([[0, 0], [50, 0], [50, 50]], float)
    dense = G.resample_polyline(pts, 1.0)
    stroke = G.polyline_to_stroke(dense, np.full(len(dense), 4.0), tol_px=0.5)
    assert len(stroke.segments) >= 2
    assert stroke.segments[0].p0 == (0.0, 0.0) and stroke.segments[-1].p2 == (50.0, 50.0)
    for a, b in zip(stroke.segments, stroke.segments[1:], strict=False):
        assert a.p2 == b.p0  # consecutive, drawn without lifting


def test_sample_stroke_spacing_and_widths():
    stroke = Stroke((Segment((0, 0), (5, 0), (10, 0), 2.0, 6.0),))
    xyw = G.sample_stroke(stroke, 1.0)
    assert np.allclose(np.diff(xyw[:, 0]), 1.0)
    assert xyw[0, 2] == 2.0 and xyw[-1, 2] == 6.0


@settings(max_examples=50, deadline=None)
@given(st.floats(-720, 720), st.floats(-720, 720))
def test_wrap_deg(a, b):
    w = wrap_deg(a)
    assert -180 < w <= 180
    assert math.isclose(math.cos(math.radians(w)), math.cos(math.radians(a)), abs_tol=1e-9)


def _area(poly):
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * abs(np.dot(x, np.roll(y, 1)) - np.dot(y, np.roll(x, 1)))


def test_brush_footprint_is_disc_plus_tip():
    b = Brush()
    r, w = 10.0, 256.0
    poly = b.polygon(100, 100, r, 0.0, w)
    tip = poly[np.argmax(poly[:, 0])]
    assert tip == pytest.approx([100 + b.tip_length_px(r, w), 100])
    assert (
        _area(poly) > math.pi * r * r * 0.97
    )  # the disc is really there (the authors' bug: < 1 px)
    assert np.hypot(*(poly[:-1] - 100).T) == pytest.approx(np.full(len(poly) - 1, r))


def test_brush_tip_trails_the_motion():
    b = Brush()
    theta = b.initial_theta(0.0)  # moving right → tip points left
    assert theta == pytest.approx(180.0)
    for _ in range(30):
        theta = b.next_theta(theta, 90.0)  # now moving down
    assert wrap_deg(theta - (-90.0)) == pytest.approx(0.0, abs=1e-3)


def test_fude_is_an_ellipse():
    poly = Fude().polygon(0, 0, 5, 90.0, 256)
    assert poly[:, 1].max() == pytest.approx(6.0, abs=0.05)  # semi-major 1.2 r along theta
    assert poly[:, 0].max() == pytest.approx(5.0, abs=0.05)


def test_marker_is_fixed_rectangle():
    m = Marker()
    poly = m.polygon(0, 0, 99, 0.0, 1000)
    assert _area(poly) == pytest.approx(85.8 * 19.8)
    assert m.r_for_width(40, 1000) == pytest.approx(9.9)


def test_get_tool():
    assert get_tool("fude", {"aspect": 1.5, "bogus": 3}).aspect == 1.5
    with pytest.raises(InputError, match="unknown tool"):
        get_tool("quill")


def test_every_tool_answers_the_protocol():
    from calli.utensils import TOOLS

    for name, cls in TOOLS.items():
        tool = cls()
        assert tool.name == name
        for method in ("cap_px", "reach_px", "length_ratio", "pose_size", "unrefined_theta"):
            assert callable(getattr(tool, method)), (name, method)
        assert tool.cap_px(256) > 0 and tool.reach_px(tool.cap_px(256), 256) > 1
        assert 0 < tool.length_ratio(tool.cap_px(256), tool.cap_px(256), 256) <= 1.0 + 1e-9


def test_poses_along_caps_radius():
    xyw = np.column_stack([np.arange(10.0), np.zeros(10), np.full(10, 100.0)])
    poses = poses_along(Brush(), xyw, 256)
    assert poses.shape == (10, 4)
    assert (poses[:, 2] <= Brush().r_max * 256 + 1e-9).all()


def test_sample_straight_is_sample_stroke_of_its_segments():
    from calli.formats import Segment, Stroke

    rng = np.random.default_rng(3)
    pts = np.cumsum(rng.normal(0, 3, (9, 2)), axis=0) + 50
    mids = (pts[:-1] + pts[1:]) / 2
    stroke = Stroke(
        tuple(
            Segment(tuple(a), tuple(m), tuple(b), 4.5, 4.5)
            for a, m, b in zip(pts[:-1], mids, pts[1:], strict=True)
        )
    )
    assert np.array_equal(G.sample_straight(pts, 4.5), G.sample_stroke(stroke, 1.0))


def test_ink_distance_is_the_exact_distance_whatever_opencv_threads():
    import cv2
    from scipy.ndimage import distance_transform_edt

    rng = np.random.default_rng(7)
    mask = cv2.GaussianBlur(rng.random((160, 200)), (0, 0), 4) > 0.5
    threads = cv2.getNumThreads()
    try:
        cv2.setNumThreads(4)
        many = G.ink_distance(mask)
        cv2.setNumThreads(1)
        one = G.ink_distance(mask)
    finally:
        cv2.setNumThreads(threads)
    assert np.array_equal(many, one)
    assert np.array_equal(one, distance_transform_edt(mask))


def test_stroke_masks_are_each_stroke_stamped_alone_cut_to_its_box():
    from calli.formats import Canvas, Strokes

    rng = np.random.default_rng(3)
    strokes = []
    for _ in range(12):  # some run off the canvas, one has no segments
        pts = rng.uniform(-20, 140, (4, 2))
        strokes.append(G.polyline_to_stroke(pts, np.full(4, rng.uniform(1, 30))))
    strokes.insert(5, Stroke(()))
    doc = Strokes(Canvas(120, 100), tuple(strokes))
    crops = G.stroke_masks(doc)
    assert len(crops) == len(strokes) and crops[5][1].size == 0
    for (box, crop), one in zip(crops, strokes, strict=True):
        alone = np.zeros((100, 120), bool)
        alone[box] = crop
        assert np.array_equal(alone, G.strokes_mask(Strokes(doc.canvas, (one,))))
    union = np.zeros((100, 120), bool)
    for box, crop in crops:
        union[box] |= crop
    assert np.array_equal(union, G.strokes_mask(doc)) and union.any()


def test_stroke_pixels_stamp_each_stroke_once_and_give_what_the_functions_give():
    from calli.formats import Canvas, Strokes

    rng = np.random.default_rng(4)
    strokes = [
        G.polyline_to_stroke(rng.uniform(-20, 140, (4, 2)), np.full(4, rng.uniform(1, 30)))
        for _ in range(8)
    ]
    pixels = G.StrokePixels((100, 120))
    first = pixels.crops(strokes[:5])
    again = pixels.crops([strokes[4], *strokes])  # four known, three new, one twice
    assert again[0][1] is first[4][1] and again[1][1] is first[0][1]  # not stamped again
    for (box, crop), (box2, crop2) in zip(
        again[1:], G.stroke_masks(Strokes(Canvas(120, 100), tuple(strokes))), strict=True
    ):
        assert box == box2 and np.array_equal(crop, crop2)
    assert np.array_equal(
        pixels.mask(strokes[2:]), G.strokes_mask(Strokes(Canvas(120, 100), tuple(strokes[2:])))
    )
    extra = G.polyline_to_stroke(rng.uniform(0, 99, (3, 2)), np.full(3, 9.0))  # not known
    mixed = [*strokes[2:], extra]
    want = G.strokes_mask(Strokes(Canvas(120, 100), tuple(mixed)))
    got = pixels.mask(mixed)
    assert np.array_equal(got, want)
    got[:] = False  # a fresh array each time: the remembered union stays as it was
    assert np.array_equal(pixels.mask(mixed), want)
    assert not pixels.mask([]).any()


def test_sample_strokes_is_sample_stroke_of_each_bit_for_bit():
    rng = np.random.default_rng(5)
    strokes = [G.polyline_to_stroke(rng.uniform(0, 99, (k, 2)), np.full(k, 6.0)) for k in (2, 5, 9)]
    strokes.insert(1, Stroke(()))
    for step in (1.0, 2.5):
        both = G.sample_strokes(strokes, step)
        assert len(both) == len(strokes) and both[1].shape == (0, 3)
        for got, one in zip(both, strokes, strict=True):
            assert np.array_equal(got, G.sample_stroke(one, step))
    assert [p.shape for p in G.sample_strokes([Stroke(())])] == [(0, 3)]
