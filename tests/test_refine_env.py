"""CalliEnv: gymnasium's checker, registration, seeded determinism and the reward bookkeeping."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from calli.refine.env import ENV_ID, OBS_DIM, CalliEnv, synthetic_glyphs

TOOLS = ("brush", "fude", "marker")


@pytest.fixture(scope="module")
def glyphs():
    return synthetic_glyphs(4, seed=5)


@pytest.mark.parametrize("tool", TOOLS)
def test_env_checker_passes(tool, glyphs):
    check_env(CalliEnv(tool, glyphs), skip_render_check=True)


def test_registered_and_makeable():
    env = gym.make(ENV_ID, tool="fude", n_synthetic=2)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (OBS_DIM,)
    assert env.action_space.shape == (3,)
    assert gym.make(ENV_ID, tool="brush", n_synthetic=2).action_space.shape == (2,)


def test_env_module_does_not_import_tianshou():
    import subprocess
    import sys

    code = "import sys, calli.refine.env; print('tianshou' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def rollout(env: CalliEnv, seed: int, n: int = 300):
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    trace = [obs]
    for _ in range(n):
        obs, r, term, _trunc, _ = env.step(
            rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        )
        trace += [obs, np.array([r])]
        if term:
            obs, _ = env.reset()
            trace.append(obs)
    return np.concatenate(trace)


@pytest.mark.parametrize("tool", TOOLS)
def test_seeded_rollout_is_deterministic(tool, glyphs):
    a = rollout(CalliEnv(tool, glyphs), 11)
    b = rollout(CalliEnv(tool, glyphs), 11)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, rollout(CalliEnv(tool, glyphs), 12))


def test_observations_stay_in_bounds(glyphs):
    env = CalliEnv("brush", glyphs)
    tr = rollout(env, 3, 500)
    assert np.all(np.abs(tr[np.isfinite(tr)]) < 200)
    obs, _ = env.reset(seed=1)
    assert env.observation_space.contains(obs)


def test_dense_iou_sums_to_the_terminal_reward(glyphs):
    """The dense IoU increments add up to exactly what the paper's terminal 80·IoU pays."""
    returns = []
    for dense in (True, False):
        env = CalliEnv("fude", glyphs, dense_iou=dense)
        env.reset(seed=0, options={"glyph": 1, "stroke": 0})
        rng = np.random.default_rng(0)
        total, done, info = 0.0, False, {}
        while not done:
            _, r, done, _, info = env.step(rng.uniform(-1, 1, 3).astype(np.float32))
            total += r
        returns.append(total)
        assert 0.0 <= info["iou"] <= 1.0
    assert returns[0] == pytest.approx(returns[1], abs=1e-9)


def test_r_is_capped_contour_distance(glyphs):
    env = CalliEnv("brush", glyphs)
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.zeros(2, np.float32))
    x, y, r, _ = env.poses[2]
    assert 0.5 <= r <= env.tool.r_max * 256 + 1e-9
    assert r <= env.g.dist[round(y), round(x)] + 1.5
