"""calli.pixels computes what scipy.ndimage and scikit-image compute, to the last bit, without
importing them on the decompose path."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from calli import pixels

masks = st.integers(1, 40).flatmap(
    lambda h: st.integers(1, 40).flatmap(lambda w: arrays(bool, (h, w)))
)


@settings(max_examples=150, deadline=None)
@given(masks)
def test_components_are_scipys_labels_and_boxes(mask):
    from scipy.ndimage import find_objects, label

    want, n = label(mask, structure=np.ones((3, 3)))
    lab, boxes = pixels.components(mask)
    assert lab.dtype == np.int32
    assert np.array_equal(lab, want)
    assert boxes == find_objects(want)
    assert len(boxes) == n


@settings(max_examples=150, deadline=None)
@given(masks, st.sampled_from([4, 8]))
def test_labels_are_scipys_components_with_their_sizes(mask, connectivity):
    from scipy.ndimage import generate_binary_structure, label

    want, n = label(mask, structure=generate_binary_structure(2, 1 if connectivity == 4 else 2))
    lab, size = pixels.labels(mask, connectivity)
    assert len(size) == n + 1 and size[0] == (~mask).sum()
    assert np.array_equal(lab == 0, ~mask)
    pairs = set(zip(lab[mask].tolist(), want[mask].tolist(), strict=True))  # a bijection
    assert len(pairs) == n == len({a for a, _ in pairs}) == len({b for _, b in pairs})
    assert all(size[a] == (want == b).sum() for a, b in pairs)


@settings(max_examples=150, deadline=None)
@given(masks)
def test_neighbour_count_is_the_convolution(mask):
    from scipy.ndimage import convolve

    ring = np.array([[1, 1, 1], [1, 0, 1], [1, 1, 1]])
    want = convolve(mask.astype(np.uint8), ring, mode="constant")
    got = pixels.neighbour_count(mask)
    assert got.dtype == np.uint8
    assert np.array_equal(got, want)


@settings(max_examples=150, deadline=None)
@given(masks)
def test_skeletonize_is_scikit_images(mask):
    from skimage.morphology import skeletonize

    got = pixels.skeletonize(mask)
    assert got.dtype == bool
    assert np.array_equal(got, skeletonize(mask))


def test_skeletonize_on_glyphs_and_the_fallback(monkeypatch):
    from skimage.morphology import skeletonize

    from calli.bench.groundtruth import load_set

    glyphs = [g.image < 128 for g in load_set()[::20]]
    for m in glyphs:
        assert np.array_equal(pixels.skeletonize(m), skeletonize(m))
    assert pixels._thinning() is not None  # this install loads the thinning on its own
    monkeypatch.setattr(pixels, "_thinning", lambda: None)
    assert np.array_equal(pixels.skeletonize(glyphs[0]), skeletonize(glyphs[0]))


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_bilinear_is_map_coordinates(dtype):
    from scipy.ndimage import map_coordinates

    rng = np.random.default_rng(7)
    img = (rng.random((31, 47)) * 20).astype(dtype)
    x = np.r_[rng.uniform(-3, 50, 5000), np.arange(47), [0.5, 46.0, 46.5]]
    y = np.r_[rng.uniform(-3, 34, 5000), np.arange(47) % 31, [0.0, 30.0, 30.5]]
    want = map_coordinates(img, [y, x], order=1, mode="nearest")
    got = pixels.bilinear(img, x, y)
    assert got.dtype == want.dtype
    assert np.array_equal(got, want)


def test_the_decompose_path_imports_no_scipy():
    code = (
        "import sys\n"
        "from calli.bench.groundtruth import load_set\n"
        "from calli.pipeline import decomposer\n"
        "g = load_set()[7]\n"
        "for spec in ('skeleton+fit+learned', 'learned+fit', 'skeleton'):\n"
        "    decomposer(spec)(g.image, char=g.char)\n"
        "bad = [m for m in sys.modules if m.startswith(('scipy', 'skimage.morphology.'))\n"
        "       and m != 'skimage.morphology._skeletonize_various_cy']\n"
        "print(bad)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


#: A small random mask placed somewhere on a larger empty canvas: the ink's window is a part.
placed = st.tuples(
    masks, st.integers(0, 6), st.integers(0, 6), st.integers(0, 6), st.integers(0, 6)
)


@settings(max_examples=150, deadline=None)
@given(placed)
def test_windowed_primitives_equal_the_whole_image_ones(case):
    from scipy.ndimage import convolve, find_objects, label
    from skimage.morphology import skeletonize

    small, top, left, bottom, right = case
    mask = np.pad(small, ((top, bottom), (left, right)))
    want, _ = label(mask, structure=np.ones((3, 3)))
    lab, boxes = pixels.components(mask)
    assert np.array_equal(lab, want) and boxes == find_objects(want)
    ring = np.ones((3, 3), np.uint8)
    ring[1, 1] = 0
    count = convolve(mask.astype(np.uint8), ring, mode="constant")
    assert np.array_equal(pixels.neighbour_count(mask), count)
    assert np.array_equal(pixels.skeletonize(mask), skeletonize(mask))
    win = pixels.window(mask, 1)
    assert (win is None) == (not mask.any())
    if win is not None:
        outside = np.ones(mask.shape, bool)
        outside[win] = False
        assert not (mask & outside).any()
