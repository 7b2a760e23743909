"""Shipped refinement policies: they load, refine to valid trajectories, never add pen lifts."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from calli.formats import Canvas, Provenance, Segment, Stroke, Strokes, encode_glyph, loads, to_dict
from calli.geometry import join_false_breaks
from calli.refine.env import synthetic_glyphs
from calli.refine.infer import (
    default_weights,
    iou,
    load_policy,
    pen_lifts,
    refine,
    unrefined,
)
from calli.render import ink

TOOLS = ("brush", "fude", "marker")


@pytest.fixture(scope="module")
def glyphs():
    return synthetic_glyphs(6, seed=21)


def broken_line() -> Strokes:
    """One straight stroke on the glyph, given as two coarse strokes with a false break."""
    c = Canvas(256, 256)
    true = Stroke((Segment((40.0, 128.0), (128.0, 128.0), (216.0, 128.0), 16.0, 16.0),))
    mask = ink(Strokes(c, (true,))) > 0.5
    a = Stroke((Segment((48.0, 128.0), (80.0, 128.0), (112.0, 128.0), 14.0, 14.0),))
    b = Stroke((Segment((124.0, 128.0), (166.0, 128.0), (208.0, 128.0), 14.0, 14.0),))
    return Strokes(c, (a, b), encode_glyph(mask), Provenance("test"))


@pytest.mark.parametrize("tool", TOOLS)
def test_shipped_policy_loads(tool):
    assert default_weights(tool).is_file()
    p = load_policy(tool)
    assert p.tool == tool and p.card["tool"] == tool
    a = p.act(np.zeros(p.card["obs_dim"], np.float32))
    assert a.shape == (p.card["act_dim"],) and np.all(np.abs(a) <= 1)


@pytest.mark.parametrize("tool", TOOLS)
def test_refine_gives_a_valid_trajectory(tool, glyphs):
    for s in glyphs:
        traj = refine(s, tool)
        doc = to_dict(traj)  # validates against the calli.trajectory v1 schema
        assert doc["format"] == "calli.trajectory" and doc["tool"]["name"] == tool
        assert pen_lifts(traj) <= pen_lifts(s)
        back = loads(__import__("json").dumps(doc))
        assert len(back.strokes) == len(traj.strokes)


@pytest.mark.parametrize("tool", TOOLS)
def test_refine_is_deterministic(tool, glyphs):
    a, b = refine(glyphs[0], tool), refine(glyphs[0], tool)
    for x, y in zip(a.strokes, b.strokes, strict=True):
        np.testing.assert_array_equal(x, y)


def test_false_break_is_joined():
    s = broken_line()
    joined = join_false_breaks(s, _mask(s))
    assert len(joined.strokes) == 1
    traj = refine(s, "brush")
    assert pen_lifts(traj) == 0 < pen_lifts(s)
    assert iou(traj, _mask(s)) > iou(unrefined(s, "brush"), _mask(s))


def test_crossing_strokes_are_not_joined():
    c = Canvas(256, 256)
    h = Stroke((Segment((40.0, 128.0), (128.0, 128.0), (216.0, 128.0), 16.0, 16.0),))
    v = Stroke((Segment((128.0, 40.0), (128.0, 128.0), (128.0, 216.0), 16.0, 16.0),))
    s = Strokes(c, (h, v), encode_glyph(ink(Strokes(c, (h, v))) > 0.5))
    assert len(join_false_breaks(s, _mask(s)).strokes) == 2


def test_unrefined_is_valid(glyphs):
    for tool in TOOLS:
        to_dict(unrefined(glyphs[0], tool))


def test_refine_needs_the_glyph():
    from calli.errors import InputError

    s = broken_line()
    with pytest.raises(InputError):
        refine(Strokes(s.canvas, s.strokes), "brush")


def _mask(s: Strokes) -> np.ndarray:
    from calli.formats import decode_glyph

    return decode_glyph(s.glyph_png)


def test_finetune_never_lowers_iou(glyphs):
    s = glyphs[1]
    m = _mask(s)
    base = refine(s, "brush")
    seen = []
    tuned = refine(s, "brush", finetune_steps=300, progress=lambda *a: seen.append(a[0]))
    to_dict(tuned)
    assert seen and iou(tuned, m) >= iou(base, m)


def test_recorder_logs_footprints(tmp_path, glyphs):
    from calli.record import Recorder

    out = tmp_path / "refine.rrd"
    with Recorder(out, "refine") as rec:
        refine(glyphs[0], "fude", recorder=rec)
    assert out.stat().st_size > 1000


def test_a_policy_for_an_older_state_is_refused(tmp_path):
    """State v3 (residual action) changed what every input means: an older card is refused."""
    import json
    import shutil

    from calli.errors import ModelError

    src = default_weights("fude")
    dst = tmp_path / "refine-fude.safetensors"
    shutil.copyfile(src, dst)
    card = json.loads(src.with_suffix(".json").read_text())
    card["obs_version"] = 2
    dst.with_suffix(".json").write_text(json.dumps(card))
    with pytest.raises(ModelError, match="retrain"):
        load_policy("fude", dst)


@pytest.mark.parametrize("tool", TOOLS)
def test_the_guard_never_writes_worse_than_unrefined(tool, glyphs):
    """On the strokes' own glyph, exactly (no tolerance): refined ≥ unrefined, glyph by glyph;
    and the IoU the guard computes is the written trajectory's, to the last bit."""
    from calli.refine.infer import _rollout

    policy = load_policy(tool)
    for s in [*glyphs, broken_line()]:
        m = _mask(s)
        assert iou(refine(s, tool, policy=policy), m) >= iou(unrefined(s, tool), m)
        joined = join_false_breaks(s, m)
        poses, before, after = _rollout(policy, joined, mask=m)
        raw = unrefined(joined, tool)
        assert after == iou(replace(raw, strokes=tuple(poses)), m)
        assert before == iou(raw, m) and after >= before


@pytest.mark.parametrize("tool", TOOLS)
def test_follow_places_what_stepping_places(tool, glyphs):
    """The guard-free rollout (no stamping) gives the poses start/step would write."""
    from calli.refine.writer import StrokeWriter

    policy = load_policy(tool)
    env = StrokeWriter(tool, glyphs[:2], scope="glyph")
    for gi in range(2):
        for k in range(len(env.glyphs[gi].points)):
            fast = env.follow(gi, k, policy.act).copy()
            obs, done = env.start(gi, k), False
            while not done:
                obs, _, done, _, _ = env.step(policy.act(obs))
            np.testing.assert_array_equal(fast, env.poses)
