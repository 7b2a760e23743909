"""The warm start's search: the poses it scores are the ones the writer places, and it never
scores below the unrefined writing."""

from __future__ import annotations

import numpy as np
import pytest

from calli.refine.choose import Writing
from calli.refine.glyphs import Glyph, synthetic_glyphs, trim_off_ink
from calli.refine.imitate import knot_actions, residual_poses, search_glyph, states_along
from calli.refine.writer import OBS_DIM, StrokeWriter


@pytest.fixture(scope="module")
def glyphs():
    return [Glyph.from_strokes(s) for s in synthetic_glyphs(3, seed=4)]


@pytest.mark.parametrize("tool", ["brush", "fude", "marker"])
def test_residual_poses_are_the_writers_poses(tool, glyphs):
    rng = np.random.default_rng(0)
    for g in glyphs:
        env = StrokeWriter(tool, [g])
        for k, p in enumerate(g.points):
            acts = rng.uniform(-1.2, 1.2, (len(p), env.act_dim))
            acts[rng.random(acts.shape) < 0.3] = 0.0  # zeros keep the unrefined value exactly
            followed, seen = states_along(env, k, lambda i, o, a=acts: a[i])
            assert seen.shape == (len(p), OBS_DIM)
            it = iter(acts)
            want = trim_off_ink(env.follow(0, k, lambda o, it=it: next(it)).copy(), g.dist)
            np.testing.assert_array_equal(followed, want)
            got = trim_off_ink(residual_poses(env, k, acts), g.dist)
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)


def test_knots_interpolate_along_the_stroke():
    kn = np.array([[0.0, 1.0], [1.0, -1.0], [0.0, 0.0]])
    a = knot_actions(5, kn)
    np.testing.assert_allclose(a[:, 0], [0, 0.5, 1, 0.5, 0])
    np.testing.assert_allclose(a[:, 1], [1, 0, -1, -0.5, 0])
    every = np.arange(6.0)[:, None]
    np.testing.assert_allclose(knot_actions(6, every), every)


@pytest.mark.parametrize("knots", [2, 0])
def test_search_never_scores_below_unrefined(knots, glyphs):
    g = glyphs[0]
    found, before, after = search_glyph("brush", g, {}, knots)
    assert after >= before
    env = StrokeWriter("brush", [g])
    poses = [trim_off_ink(residual_poses(env, k, a), g.dist) for k, a in enumerate(found)]
    assert Writing(env.tool, g.mask, poses).iou == pytest.approx(after)


def test_searches_are_cached_and_read_back(glyphs, tmp_path, monkeypatch):
    from calli.refine import imitate

    first, info = imitate.searched_examples("brush", glyphs[:2], {}, 2, cache=tmp_path)
    assert len(list(tmp_path.glob("brush-k2-*.npz"))) == 2
    monkeypatch.setattr(imitate, "search_glyph", lambda *a, **k: pytest.fail("searched again"))
    again, info2 = imitate.searched_examples("brush", glyphs[:2], {}, 2, cache=tmp_path)
    assert info2 == info
    for a, b in zip(first, again, strict=True):
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x, y)
    # another tool, knot count or env setting is another search
    monkeypatch.undo()
    imitate.searched_examples("brush", glyphs[:1], {"max_offset": 0.02}, 2, cache=tmp_path)
    assert len(list(tmp_path.glob("brush-k2-*.npz"))) == 3
    # and so is another order of the dimensions or another least gain; the defaults are not
    imitate.searched_examples("brush", glyphs[:1], {}, 2, cache=tmp_path, dims=[2, 0, 1])
    imitate.searched_examples("brush", glyphs[:1], {}, 2, cache=tmp_path, min_gain=1e-4)
    imitate.searched_examples("brush", glyphs[:1], {}, 2, cache=tmp_path, dims=None, min_gain=0)
    assert len(list(tmp_path.glob("brush-k2-*.npz"))) == 5


def test_search_moves_only_the_dimensions_asked_and_only_for_enough_gain(glyphs):
    g = glyphs[0]
    found, before, after = search_glyph("fude", g, {}, 3, dims=[2, 3])
    assert after > before
    for a in found:
        assert not a[:, :2].any()  # offsets never searched
    assert any(a[:, 2:].any() for a in found)
    # a least gain above any one move's gain moves nothing
    still, before2, after2 = search_glyph("fude", g, {}, 3, min_gain=1.0)
    assert before2 == before and after2 == before
    assert not any(a.any() for a in still)
    # a small one still moves where that pays, never scoring below unrefined
    _, _, after3 = search_glyph("fude", g, {}, 3, min_gain=1e-4)
    assert before < after3


@pytest.mark.parametrize("tool", ["brush", "fude", "marker"])
def test_writing_that_keeps_its_drawing_scores_the_same(tool, glyphs):
    """keep_drawn (the search's) reuses footprints by pose: every IoU is the same, exactly."""
    rng = np.random.default_rng(1)
    g = glyphs[1]
    env = StrokeWriter(tool, [g])
    zero = [residual_poses(env, k, np.zeros((len(p), env.act_dim))) for k, p in enumerate(g.points)]
    plain, kept = Writing(env.tool, g.mask, zero), Writing(env.tool, g.mask, zero, keep_drawn=True)
    assert plain.cache is None and kept.cache is not None
    for _ in range(3):
        for k, p in enumerate(g.points):
            acts = rng.uniform(-1, 1, (len(p), env.act_dim))
            acts[: len(p) // 2] = 0.0  # half the poses as before: drawn again from the cache
            cand = residual_poses(env, k, acts)
            assert kept.iou_with(k, cand) == plain.iou_with(k, cand)
            assert kept.set(k, cand, True) == plain.set(k, cand, True)
            assert kept.iou == plain.iou
    assert kept.cache


def test_a_first_run_trains_on_the_strokes_a_resumed_run_reads(tmp_path):
    """Training glyphs decomposed now are the ones read back from their cache later, to the
    last bit: else a resumed run finds none of its first run's cached searches."""
    from calli.decompose.methods import make
    from calli.refine.glyphs import training_glyphs
    from calli.refine.imitate import _cache_file

    dec = make("skeleton+fit")
    first = training_glyphs(dec, limit=2, cache=tmp_path)
    again = training_glyphs(dec, limit=2, cache=tmp_path)
    assert len(first) == len(again) > 0
    for a, b in zip(first, again, strict=True):
        ga, gb = Glyph.from_strokes(a), Glyph.from_strokes(b)
        for p, q in zip(ga.points, gb.points, strict=True):
            np.testing.assert_array_equal(p, q)
        assert _cache_file(tmp_path, "fude", ga, {}, 9) == _cache_file(tmp_path, "fude", gb, {}, 9)
