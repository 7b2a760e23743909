"""SAC on a tiny CalliEnv: it learns a correction the zero action lacks, fast and reproducibly."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("tianshou")

from calli.formats import Canvas, Provenance, Segment, Stroke, Strokes, encode_glyph
from calli.refine.env import OBS_DIM
from calli.refine.sac import SACSettings, evaluate, make_env, prepare_glyphs, train_policy
from calli.render import ink


def shifted_glyph(shift_px: float = 5.0) -> Strokes:
    """One straight thick stroke whose coarse centreline lies ``shift_px`` to its left."""
    c = Canvas(128, 128)
    true = Stroke((Segment((20.0, 60.0), (64.0, 62.0), (108.0, 64.0), 14.0, 14.0),))
    mask = ink(Strokes(c, (true,))) > 0.5
    d = np.array([88.0, 4.0]) / np.hypot(88.0, 4.0)
    n = np.array([-d[1], d[0]]) * shift_px  # the stroke frame's +across direction
    seg = true.segments[0]
    moved = Segment(*(tuple(np.add(p, -n)) for p in (seg.p0, seg.p1, seg.p2)), 14.0, 14.0)
    return Strokes(c, (Stroke((moved,)),), encode_glyph(mask), Provenance("test"))


def tiny_settings(**kw) -> SACSettings:
    base = {
        "batch_size": 128,
        "buffer_size": 20_000,
        "n_envs": 4,
        "warmup_steps": 500,
        "collect_steps": 32,
        "updates_per_step": 0.5,
        "actor_lr": 1e-3,
        "critic_lr": 1e-3,
        "total_steps": 3000,
        "eval_every": 10_000,
        "eval_strokes": 4,
        "step_frac": 4.0 / 128,
        "max_offset": 0.06,
        # the plain SAC start: a random actor, uniform warm-up, α = 1, no critic-only phase
        "zero_init_mean": False,
        "init_log_sigma": None,
        "init_log_alpha": 0.0,
        "actor_delay": 0,
    }
    base.update(kw)
    return SACSettings(**base)


def test_sac_learns_the_offset(tmp_path):
    s = tiny_settings()
    path = train_policy("brush", [shifted_glyph()], s, seed=1, out_dir=tmp_path)
    card = json.loads(path.with_suffix(".json").read_text())
    zero, final = card["scores"][0]["zero_action"], card["scores"][-1]
    assert final["iou"] > zero["iou"] + 0.05, (zero, final)


def test_fixed_seed_is_deterministic(tmp_path):
    from safetensors.numpy import load_file

    s = tiny_settings(total_steps=800, warmup_steps=200)
    a = load_file(str(train_policy("fude", [shifted_glyph()], s, seed=3, out_dir=tmp_path / "a")))
    b = load_file(str(train_policy("fude", [shifted_glyph()], s, seed=3, out_dir=tmp_path / "b")))
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])


def test_resume_continues_from_checkpoint(tmp_path):
    s = tiny_settings(total_steps=700, warmup_steps=200)
    train_policy("marker", [shifted_glyph()], s, seed=0, out_dir=tmp_path)
    first = json.loads((tmp_path / "checkpoint.json").read_text())["env_steps"]
    s2 = tiny_settings(total_steps=1400, warmup_steps=200)
    path = train_policy("marker", [shifted_glyph()], s2, seed=0, out_dir=tmp_path)
    card = json.loads(path.with_suffix(".json").read_text())
    assert first >= 700 and card["env_steps"] >= 1400


def test_zero_action_baseline_is_worse_on_shifted_glyph():
    s = tiny_settings()
    env = make_env("brush", prepare_glyphs([shifted_glyph()], s), s)
    zero = evaluate(lambda o: np.zeros(3, np.float32), env, [(0, 0)])
    left = evaluate(lambda o: np.array([0.0, 5.0 / (0.06 * 128), 0.0], np.float32), env, [(0, 0)])
    assert left["iou"] > zero["iou"] + 0.05


def test_actor_delay_keeps_the_initial_policy(tmp_path):
    """While only the critics learn, the zero-initialised actor still writes the coarse points."""
    from calli.refine.infer import load_policy

    s = tiny_settings(total_steps=1500, zero_init_mean=True, init_log_sigma=-1.6, actor_delay=10**6)
    policy = load_policy("brush", train_policy("brush", [shifted_glyph()], s, 1, tmp_path))
    card = policy.card
    assert card["grad_steps"] > 0
    obs = np.random.default_rng(0).uniform(-1, 1, (16, OBS_DIM)).astype(np.float32)
    assert np.abs(policy.act(obs)).max() == 0.0
    assert card["scores"][-1]["iou"] == pytest.approx(card["scores"][0]["zero_action"]["iou"])


def test_imitation_warm_start_finds_the_offset(tmp_path):
    """Searched actions cloned into the actor: before any SAC update of the actor, the policy
    already moves the stroke onto the glyph."""
    s = tiny_settings(
        total_steps=600,
        warmup_steps=200,
        zero_init_mean=True,
        init_log_sigma=-1.6,
        actor_delay=10**6,
        imitate_glyphs=1,
        imitate_steps=400,
    )
    path = train_policy("brush", [shifted_glyph()], s, seed=0, out_dir=tmp_path)
    card = json.loads(path.with_suffix(".json").read_text())
    found = card["data"]["imitation"]
    assert found["iou_searched"] > found["iou_unrefined"] + 0.05
    first = card["scores"][0]
    assert first["iou"] > first["zero_action"]["iou"] + 0.03, first


def test_train_refine_defaults_to_the_shipped_recipe():
    """calli train refine --tool T, without --config, trains with the shipped card's settings."""
    from dataclasses import asdict

    from calli.refine.infer import default_weights
    from calli.refine.sac import shipped_settings

    for tool in ("brush", "fude", "marker"):
        card = json.loads(default_weights(tool).with_suffix(".json").read_text())
        got = asdict(shipped_settings(tool))
        for k, v in card["settings"].items():
            assert got[k] == (tuple(v) if isinstance(got[k], tuple) else v), (tool, k)


def test_dagger_rounds_write_the_searched_offset(tmp_path):
    """Knots and DAgger rounds: the cloned actor, writing the glyph itself, beats the zero
    action there, and every round is recorded on the card."""
    s = tiny_settings(
        total_steps=300,
        warmup_steps=100,
        zero_init_mean=True,
        init_log_sigma=-1.6,
        actor_delay=10**6,
        imitate_glyphs=1,
        imitate_steps=300,
        imitate_knots=3,
        imitate_dagger=2,
    )
    path = train_policy("brush", [shifted_glyph()], s, seed=0, out_dir=tmp_path)
    found = json.loads(path.with_suffix(".json").read_text())["data"]["imitation"]
    assert found["knots"] == 3
    assert len(found["examples"]) == len(found["mse"]) == 3
    assert len(found["iou_policy"]) == 3
    assert found["iou_policy"][-1] > found["iou_unrefined"] + 0.03, found
