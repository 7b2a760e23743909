"""Preprocessing: any image kind, size, polarity and margin in; one working mask out."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from calli.decompose.preprocess import Affine, map_strokes_back, prepare, to_grey
from calli.errors import InputError
from calli.formats import Canvas, Segment, Stroke, Strokes


def glyph(h: int = 200, w: int = 200, at=(50, 40), size=(90, 110), thick: int = 14) -> np.ndarray:
    """Float grey, black 'T' on white, in a box of ``size`` (w, h) at ``at`` (x, y)."""
    img = np.full((h, w), 255, np.uint8)
    x, y = at
    bw, bh = size
    cv2.line(img, (x, y), (x + bw, y), 0, thick)
    cv2.line(img, (x + bw // 2, y), (x + bw // 2, y + bh), 0, thick)
    return img.astype(np.float32) / 255.0


def ink_of(g: np.ndarray) -> np.ndarray:
    return g < 0.5


def check_maps_back(prep, ink: np.ndarray) -> None:
    """Working ink pixels land on input ink (within a pixel) through the transform."""
    ys, xs = np.nonzero(prep.mask)
    back = prep.transform.to_input(np.column_stack([xs, ys]) + 0.5)  # pixel centres
    c = np.clip(np.floor(back[:, 0]).astype(int), 0, ink.shape[1] - 1)
    r = np.clip(np.floor(back[:, 1]).astype(int), 0, ink.shape[0] - 1)
    grown = cv2.dilate(ink.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    assert grown[r, c].mean() > 0.99


def test_grey_glyph_fills_the_working_square_with_a_margin():
    g = glyph()
    p = prepare(g, size=128)
    assert p.mask.shape == (128, 128) and p.dark_ink
    assert p.canvas == Canvas(200, 200)
    ys, xs = np.nonzero(p.mask)
    span = max(xs.max() - xs.min(), ys.max() - ys.min())
    assert 100 <= span <= 120  # about 1 / (1 + 2·margin) of the side
    assert xs.min() > 0 and ys.min() > 0 and xs.max() < 127 and ys.max() < 127
    check_maps_back(p, ink_of(g))
    assert np.array_equal(p.ink, ink_of(g))


def test_rgb_and_rgba_inputs():
    g = glyph()
    rgb = np.repeat((g * 255).astype(np.uint8)[:, :, None], 3, axis=2)
    rgb[..., 0] = np.maximum(rgb[..., 0], 40)  # a tinted ink still reads as ink
    assert np.array_equal(prepare(rgb).mask, prepare(g).mask)
    rgba = np.zeros((200, 200, 4), np.uint8)  # black ink on a transparent ground
    rgba[..., 3] = ((1 - g) * 255).astype(np.uint8)
    assert np.abs(to_grey(rgba) - g).max() < 0.01
    assert np.array_equal(prepare(rgba).mask, prepare(g).mask)


def test_light_on_dark_is_detected_by_the_border():
    g = glyph()
    p, q = prepare(1.0 - g), prepare(g)
    assert not p.dark_ink and q.dark_ink
    assert np.array_equal(p.mask, q.mask)


def test_glyph_touching_the_edges_falls_back_to_the_majority():
    img = np.full((100, 100), 1.0, np.float32)
    img[:, 45:55] = 0.0  # a bar through the top and bottom edges
    img[:50, :3] = 0.0  # and along half the left edge
    p = prepare(img)
    assert p.dark_ink and p.ink.sum() == 100 * 10 + 50 * 3


def test_margins_and_odd_sizes_map_back():
    g = glyph(h=177, w=301, at=(200, 100), size=(60, 50), thick=6)
    p = prepare(g, size=256)
    assert p.canvas == Canvas(301, 177)
    check_maps_back(p, ink_of(g))
    assert p.transform.scale < 1  # a small glyph is enlarged
    big = cv2.resize(glyph(), (1001, 999), interpolation=cv2.INTER_AREA)
    q = prepare(big)
    assert q.transform.scale > 1
    check_maps_back(q, ink_of(big))


def test_uint8_and_bool_inputs():
    g = glyph()
    assert np.array_equal(prepare((g * 255).astype(np.uint8)).mask, prepare(g).mask)
    assert np.array_equal(prepare(ink_of(g)).mask, prepare(ink_of(g).astype(float) * -1 + 1).mask)


@pytest.mark.parametrize(
    ("image", "words"),
    [
        (np.ones((64, 64), np.float32), "blank"),
        (np.zeros((64, 64), np.float32), "all ink"),
        (np.full((64, 64), 0.3, np.float32), "all ink"),
        (np.full((64, 64), 0.7, np.float32), "blank"),
        (np.pad(np.zeros((1, 1)), 31, constant_values=1.0), "blank"),
        (np.zeros((64, 64, 2)), "grey, RGB or RGBA"),
        (np.zeros((1, 64)), "too small"),
    ],
)
def test_refuses_nothing_to_decompose(image, words):
    with pytest.raises(InputError, match=words):
        prepare(image)


def test_map_strokes_back_scales_points_and_widths():
    t = Affine(2.0, 10.0, -4.0)
    st = Strokes(Canvas(256, 256), (Stroke((Segment((0, 0), (5, 5), (10, 0), 3.0, 1.0),)),))
    out = map_strokes_back(st, t, Canvas(600, 400))
    seg = out.strokes[0].segments[0]
    assert out.canvas == Canvas(600, 400)
    assert seg.p0 == (10.0, -4.0) and seg.p1 == (20.0, 6.0) and seg.p2 == (30.0, -4.0)
    assert (seg.w0, seg.w1) == (6.0, 2.0)
    assert np.allclose(t.to_work(t.to_input([[3.0, 7.0]])), [[3.0, 7.0]])
