"""CalliEnv: gymnasium's checker, registration, seeded determinism and the reward bookkeeping."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from calli.refine.env import ENV_ID, OBS_DIM, CalliEnv, synthetic_glyphs
from calli.refine.glyphs import bilinear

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
    assert env.action_space.shape == (4,)  # along, across, size, angle
    assert gym.make(ENV_ID, tool="brush", n_synthetic=2).action_space.shape == (3,)
    assert gym.make(ENV_ID, tool="marker", n_synthetic=2).action_space.shape == (3,)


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
            _, r, done, _, info = env.step(rng.uniform(-1, 1, 4).astype(np.float32))
            total += r
        returns.append(total)
        assert 0.0 <= info["iou"] <= 1.0
    assert returns[0] == pytest.approx(returns[1], abs=1e-9)


def test_r_is_capped_contour_distance(glyphs):
    env = CalliEnv("brush", glyphs)
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.ones(3, np.float32))
    assert 0.0 <= env.r <= env.tool.r_max * 256 + 1e-9  # the state's r
    x, y, _, _ = env.poses[2]
    assert env.r == pytest.approx(min(bilinear(env.g.dist, x, y), env.tool.r_max * 256))


@pytest.mark.parametrize("tool", TOOLS)
def test_env_ink_is_the_rendered_ink(tool, glyphs):
    """The reward must score what calli.render will draw: the same poses give the same pixels
    (a plain 1× fill marks ~5% more ink, which taught policies to write thin)."""
    from calli.formats import Tool, Trajectory
    from calli.render import ink

    env = CalliEnv(tool, glyphs)
    rng = np.random.default_rng(3)
    for k in range(len(env.glyphs[0].points)):
        env.reset(options={"glyph": 0, "stroke": k})
        done = False
        while not done:
            _, _, done, _, _ = env.step(rng.uniform(-1, 1, env.action_space.shape))
        traj = Trajectory(
            canvas=glyphs[0].canvas,
            tool=Tool(tool, env.tool.params()),
            strokes=(env.poses.copy(),),
            glyph_png=glyphs[0].glyph_png,
        )
        drawn = ink(traj) > 0.5
        window = drawn[env.y0 : env.y0 + env.ink.shape[0], env.x0 : env.x0 + env.ink.shape[1]]
        assert drawn.sum() == window.sum()  # every stamped pixel lies in the env's window
        assert np.array_equal(window, env.ink)


def test_curvature_is_signed_toward_the_across_axis():
    """ρ > 0 where the stroke turns toward +δ_across, so a policy can tell a corner's outside."""
    from calli.refine.env import directions

    xy = np.array([[0.0, 0.0], [4.0, 0.0], [8.0, 0.0], [8.0, 4.0], [8.0, 8.0]])
    v, rho = directions(xy)
    assert rho[0] == rho[-1] == 0.0
    corner = 2
    across = np.array([-v[1, 1], v[1, 0]])  # the across axis on the way into the corner
    turn = xy[corner + 1] - xy[corner]
    assert np.sign(rho[corner]) == np.sign(turn @ across) != 0
    _, mirrored = directions(xy * [1.0, -1.0])
    assert mirrored[corner] == pytest.approx(-rho[corner])


def test_glyph_scope_scores_the_whole_glyph_in_the_window(glyphs):
    """With scope="glyph" the other strokes are already written (zero action): a stroke's zero-
    action episode ends at the window IoU of the whole zero-action glyph."""
    env = CalliEnv("fude", glyphs, scope="glyph")
    gi = max(range(len(env.glyphs)), key=lambda i: len(env.glyphs[i].points))
    g = env.glyphs[gi]
    assert len(g.points) >= 2
    count, _ = g.context[env.ctx_key]
    for k in range(len(g.points)):
        env.reset(options={"glyph": gi, "stroke": k})
        start = env.iou
        done = False
        while not done:
            _, _, done, _, info = env.step(np.zeros(env.action_space.shape, np.float32))
        win = (slice(env.y0, env.y0 + env.G.shape[0]), slice(env.x0, env.x0 + env.G.shape[1]))
        drawn, glyph = count[win] > 0, g.mask[win]
        assert info["iou"] == pytest.approx((drawn & glyph).sum() / (drawn | glyph).sum())
        assert info["iou"] >= start


def test_unknown_scope_is_refused(glyphs):
    with pytest.raises(ValueError, match="scope"):
        CalliEnv("brush", glyphs, scope="page")


@pytest.mark.parametrize("tool", TOOLS)
def test_zero_action_writes_the_unrefined_trajectory(tool, glyphs):
    """The action is a residual from the unrefined pose, θ included: with no action every
    stroke's poses are exactly those calli.refine.infer.unrefined writes."""
    from calli.refine.infer import unrefined

    env = CalliEnv(tool, glyphs)
    for gi, s in enumerate(glyphs):
        base = unrefined(s, tool).strokes
        assert len(base) == len(env.glyphs[gi].points)
        for k in range(len(base)):
            env.reset(options={"glyph": gi, "stroke": k})
            done = False
            while not done:
                _, _, done, _, _ = env.step(np.zeros(env.action_space.shape, np.float32))
            np.testing.assert_array_equal(env.poses, base[k])


@pytest.mark.parametrize("tool", TOOLS)
def test_each_action_moves_its_own_part_of_the_pose(tool, glyphs):
    env = CalliEnv(tool, glyphs)
    env.reset(options={"glyph": 0, "stroke": 0})
    zero = np.zeros(env.action_space.shape)
    base = env.place(zero)
    for dim in range(env.action_space.shape[0]):
        a = zero.copy()
        a[dim] = 1.0
        moved = env.place(a)[:4] != base[:4]
        assert moved.any(), (tool, dim)
        if dim < 2:
            assert moved[:2].any() and not moved[2:].any()
        else:
            assert not moved[:2].any()


def test_marker_nib_matches_the_stroke_width():
    from calli.utensils import Marker

    m = Marker()
    w = 256
    thin, wide = m.thickness * w, np.hypot(m.length * w, m.thickness * w)
    assert m.nib_angle(thin / 2, w) == 0.0
    assert m.nib_angle(wide * 2, w) == pytest.approx(np.degrees(np.arctan2(m.length, m.thickness)))
    for width in (8.0, 12.0, 18.0):
        phi = np.radians(m.nib_angle(width, w))
        trace = m.length * w * np.sin(phi) + m.thickness * w * np.cos(phi)
        assert trace == pytest.approx(width)
    # of the two angles with that trace, the one nearer the present angle
    assert m.unrefined_theta(30.0, 0.0, 12.0, w) > 0 > m.unrefined_theta(-30.0, 0.0, 12.0, w)


@pytest.mark.parametrize("scope", ["glyph", "territory"])
def test_zero_action_iou_is_what_the_unrefined_poses_score(scope, glyphs):
    """zero_action_iou (the env's score of the unrefined poses) in glyph scope reads the
    context instead of writing the stroke again."""
    env = CalliEnv("marker", glyphs, scope=scope)
    for gi in range(len(glyphs)):
        for k in range(len(env.glyphs[gi].points)):
            env.reset(options={"glyph": gi, "stroke": k})
            fast = env.zero_action_iou()
            base = env.base.copy()
            assert fast == pytest.approx(env.replay(gi, k, base), abs=1e-12)


def test_inference_does_not_import_gymnasium():
    import subprocess
    import sys

    code = "import sys, calli.refine.infer; print('gymnasium' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
