"""The skeleton baseline on synthetic shapes with known strokes, and on committed glyphs."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from calli.decompose.methods import make
from calli.decompose.order import order_strokes
from calli.decompose.polyline import direction_class
from calli.decompose.skeleton import decompose_skeleton
from calli.formats import Canvas, decode_glyph, dumps, loads
from calli.render import ink

decompose = make("skeleton")


def canvas() -> np.ndarray:
    return np.zeros((256, 256), np.uint8)


def plus() -> np.ndarray:
    m = canvas()
    cv2.line(m, (40, 128), (216, 128), 255, 18)
    cv2.line(m, (128, 40), (128, 216), 255, 18)
    return m > 0


def ell() -> np.ndarray:
    m = canvas()
    cv2.line(m, (60, 40), (60, 200), 255, 18)
    cv2.line(m, (60, 200), (200, 200), 255, 18)
    return m > 0


def dot() -> np.ndarray:
    m = canvas()
    cv2.circle(m, (128, 128), 12, 255, -1)
    return m > 0


def ring() -> np.ndarray:
    m = canvas()
    cv2.circle(m, (128, 128), 70, 255, 16)
    return m > 0


def kou() -> np.ndarray:
    m = canvas()
    cv2.rectangle(m, (60, 60), (196, 196), 255, 16)
    return m > 0


def ends(st) -> tuple[np.ndarray, np.ndarray]:
    return np.array(st.segments[0].p0), np.array(st.segments[-1].p2)


def test_plus_is_two_strokes_horizontal_first():
    strokes = decompose_skeleton(plus())
    assert len(strokes) == 2
    (a0, a1), (b0, b1) = ends(strokes[0]), ends(strokes[1])
    assert abs(a0[1] - a1[1]) < 4 and a0[0] < a1[0]  # 横, left → right, crossed so first
    assert abs(b0[0] - b1[0]) < 4 and b0[1] < b1[1]  # 竖, top → bottom


def test_ell_is_one_stroke_written_down_then_right():
    (st,) = decompose_skeleton(ell())
    p0, p2 = ends(st)
    assert p0[1] < 50 and abs(p0[0] - 60) < 4  # starts at the top
    assert p2[0] > 190 and abs(p2[1] - 200) < 4  # ends at the right


def test_dot_is_one_short_stroke():
    (st,) = decompose_skeleton(dot())
    p0, p2 = ends(st)
    assert np.hypot(*(p2 - p0)) < 12
    assert max(s.w0 for s in st.segments) > 15


def test_ring_is_one_closed_stroke():
    (st,) = decompose_skeleton(ring())
    p0, p2 = ends(st)
    assert np.hypot(*(p2 - p0)) < 3


def test_kou_is_vertical_then_corner_then_bottom():
    strokes = decompose_skeleton(kou())
    assert len(strokes) == 3
    kinds = [direction_class(ends(s)[1] - ends(s)[0]) for s in strokes]
    assert kinds == ["D", "DR", "R"]  # 竖, 横折 (its chord runs down-right), 横


def test_empty_mask_gives_no_strokes():
    assert decompose_skeleton(np.zeros((32, 32), bool)) == ()


def test_a_speck_whose_skeleton_is_a_tiny_ring_gives_no_strokes_and_no_error():
    # a 46-px speck of missing ink the ink guarantee once passed here: its skeleton is a
    # 6-pixel ring with no chain to trace, so there was nothing for the rules to order
    rows = [
        "....#......",
        "...###.....",
        "...####....",
        "..#######..",
        ".########..",
        "########...",
        "#######....",
        "#####......",
        ".###.......",
    ]
    mask = np.zeros((64, 64), bool)
    mask[20:29, 20:31] = [[c == "#" for c in r] for r in rows]
    assert decompose_skeleton(mask) == ()


def test_strokes_cover_the_ink():
    m = plus()
    from calli.formats import Strokes

    drawn = ink(Strokes(Canvas(256, 256), decompose_skeleton(m))) >= 0.5
    assert (drawn & m).sum() / (drawn | m).sum() > 0.85


def test_decompose_maps_back_to_the_input_and_embeds_the_glyph():
    img = np.full((180, 300), 255, np.uint8)  # odd size, glyph off-centre
    cv2.line(img, (150, 40), (260, 40), 0, 9)
    cv2.line(img, (205, 40), (205, 150), 0, 9)
    out = decompose(img.astype(np.float32) / 255, source="t.png")
    assert out.canvas == Canvas(300, 180)
    assert out.provenance.method == "skeleton" and out.provenance.source == "t.png"
    assert np.array_equal(decode_glyph(out.glyph_png), img < 128)
    pts = np.array([p for s in out.strokes for g in s.segments for p in (g.p0, g.p2)])
    assert pts[:, 0].min() > 140 and pts[:, 0].max() < 270 and pts[:, 1].max() < 160
    assert max(g.w0 for s in out.strokes for g in s.segments) < 14  # widths scaled back too
    assert len(loads(dumps(out)).strokes) == len(out.strokes)  # a valid calli.strokes file


def test_inverted_input_gives_the_same_strokes():
    img = (~plus()).astype(np.float32)
    a, b = decompose(img), decompose(1.0 - img)
    assert len(a.strokes) == len(b.strokes) == 2


def test_order_rule_bands_then_left_to_right():
    h = 200.0
    polys = [
        np.array([[120.0, 100.0], [180.0, 100.0]]),  # lower band, right
        np.array([[20.0, 102.0], [80.0, 102.0]]),  # lower band, left (start 2 px lower)
        np.array([[100.0, 20.0], [100.0, 60.0]]),  # top
    ]
    order = order_strokes(polys, h)
    assert [p[0, 0] for p in order] == [100.0, 20.0, 120.0]


@pytest.mark.parametrize(("char", "n"), [("一", 1), ("三", 3), ("十", 2), ("人", 2), ("古", 5)])
def test_committed_glyphs(char, n):
    from calli.bench.groundtruth import load_set

    (g,) = [g for g in load_set() if g.char == char]
    out = decompose(g.image)
    assert len(out.strokes) == n
    if char == "三":  # top → bottom
        ys = [s.segments[0].p0[1] for s in out.strokes]
        assert ys == sorted(ys)


def test_thin_diagonal_line_survives_cleaning():
    (st,) = decompose_skeleton(np.eye(64, dtype=bool))
    p0, p2 = ends(st)
    assert np.hypot(*(p2 - p0)) > 60


def test_blobs_skip_only_components_that_cannot_be_dots(monkeypatch):
    """The dot finder looks only at components whose spread allows a dot; looking at every
    one gives the same dots and the same rest."""
    from calli.decompose import skeleton
    from calli.geometry import ink_distance

    rng = np.random.default_rng(3)
    for _ in range(12):
        m = np.zeros((96, 96), np.uint8)
        for _ in range(6):  # dots, bars and blobs of random sizes
            x, y = (int(v) for v in rng.integers(8, 88, 2))
            if rng.random() < 0.5:
                cv2.circle(m, (x, y), int(rng.integers(1, 8)), 1, -1)
            else:
                w, h = (int(v) for v in rng.integers(2, 30, 2))
                cv2.ellipse(m, (x, y), (w, h), float(rng.integers(0, 180)), 0, 360, 1, -1)
        mask = m > 0
        dt = ink_distance(mask)
        fast = skeleton.blobs(mask, dt)
        with monkeypatch.context() as mp:
            mp.setattr(skeleton, "_maybe_round", lambda lab, n, r: list(range(1, n + 1)))
            every = skeleton.blobs(mask, dt)
        assert np.array_equal(fast[1], every[1])
        assert len(fast[0]) == len(every[0])
        assert all(np.array_equal(a, b) for a, b in zip(fast[0], every[0], strict=True))


@settings(max_examples=200, deadline=None)
@given(
    arrays(bool, st.tuples(st.integers(3, 40), st.integers(3, 40))),
    st.tuples(*[st.integers(0, 4)] * 4),
)
def test_clean_mask_on_the_window_equals_cleaning_the_whole_image(small, pad):
    from calli.decompose import skeleton_graph

    top, bottom, left, right = pad
    mask = np.pad(small, ((top, bottom), (left, right)))
    assert np.array_equal(skeleton_graph.clean_mask(mask), skeleton_graph._clean(mask))
