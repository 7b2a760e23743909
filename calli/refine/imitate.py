"""A warm start for the actor: residual actions found by search, then behaviour cloning.

SAC from the zero action finds little in a CPU-core budget (the brush policy shipped before
this learnt to write the zero action). Yet searching the action directly, on the exact IoU of
the whole glyph (calli.refine.choose.Writing), finds better writing: scripts/refine_headroom.py.
So, on training glyphs, each stroke's action is searched as a ramp along the stroke (a start
and an end value per action dimension, linear in the progress h that the state holds), stroke
after stroke, the others as found so far; the states the writer passes through and the actions
taken there are the examples, and the actor's mean is fitted to them (tanh(μ(s)) ≈ a, mean
squared error). Only the actor learns here; SAC then continues from it, if asked.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from calli.refine.choose import Writing
from calli.refine.glyphs import Glyph, trim_off_ink
from calli.refine.writer import StrokeWriter

LEVELS = (-1.0, -0.6, -0.3, -0.15, 0.0, 0.15, 0.3, 0.6, 1.0)


def ramp_poses(env: StrokeWriter, k: int, ramp: np.ndarray) -> tuple[np.ndarray, list, list]:
    """Stroke k written with the ramp (start values, end values): poses (trimmed as refine
    trims them), and the states and actions along the way."""
    dim = env.act_dim
    a0, a1 = ramp[:dim], ramp[dim:]
    seen_obs, seen_act = [], []

    def act(obs):
        a = a0 + (a1 - a0) * obs[0]  # obs[0]: the progress h of the point being written
        seen_obs.append(obs)
        seen_act.append(a)
        return a

    poses = env.follow(0, k, act)
    return trim_off_ink(poses.copy(), env.glyphs[0].dist), seen_obs, seen_act


def search_glyph(
    tool: str, glyph: Glyph, env_kwargs: dict, passes: int = 1
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """The searched ramps of one glyph's strokes: (states (M, 14), actions (M, |a|), IoU of
    the unrefined writing, IoU of the searched one)."""
    env = StrokeWriter(tool, [glyph], **{**env_kwargs, "scope": "territory"})
    dim = env.act_dim
    zero = np.zeros(2 * dim)
    writing = Writing(
        env.tool, glyph.mask, [ramp_poses(env, k, zero)[0] for k in range(len(glyph.points))]
    )
    start = writing.iou
    obs, acts = [], []
    for k in range(len(glyph.points)):
        best, score = zero.copy(), writing.iou
        for _ in range(passes):
            for d in range(2 * dim):
                for v in LEVELS:
                    if v == best[d]:
                        continue
                    cand = best.copy()
                    cand[d] = v
                    s = writing.iou_with(k, ramp_poses(env, k, cand)[0])
                    if s > score:
                        best, score = cand, s
        poses, o, a = ramp_poses(env, k, best)
        writing.set(k, poses)
        obs += o
        acts += a
    return np.array(obs, np.float32), np.array(acts, np.float32), start, writing.iou


def searched_examples(
    tool: str,
    glyphs: Sequence[Glyph],
    env_kwargs: dict,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """States and searched actions over many glyphs, and what the search reached."""
    obs, acts, before, after = [], [], [], []
    for i, g in enumerate(glyphs):
        o, a, b, c = search_glyph(tool, g, env_kwargs)
        obs.append(o)
        acts.append(a)
        before.append(b)
        after.append(c)
        if progress is not None:
            progress(i + 1, len(glyphs))
    info = {
        "glyphs": len(glyphs),
        "examples": int(sum(len(o) for o in obs)),
        "iou_unrefined": float(np.mean(before)),
        "iou_searched": float(np.mean(after)),
    }
    return np.concatenate(obs), np.concatenate(acts), info


def clone_into(actor, obs: np.ndarray, acts: np.ndarray, steps: int, seed: int = 0) -> float:
    """Fit a tianshou probabilistic actor's mean so that tanh(μ(s)) ≈ the actions (its σ head
    is left as it is). Returns the last mean squared error."""
    import torch

    gen = torch.Generator().manual_seed(seed)
    x = torch.as_tensor(obs, dtype=torch.float32)
    y = torch.as_tensor(np.clip(acts, -0.999, 0.999), dtype=torch.float32)
    params = [*actor.preprocess.parameters(), *actor.mu.parameters()]
    opt = torch.optim.Adam(params, lr=1e-3)
    loss = torch.zeros(())
    for _ in range(steps):
        idx = torch.randint(len(x), (min(512, len(x)),), generator=gen)
        (mu, _), _ = actor(x[idx])
        loss = ((torch.tanh(mu) - y[idx]) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    return float(loss.detach())


def warm_start(algo, tool: str, glyphs: Sequence[Glyph], settings, seed: int) -> dict:
    """Behaviour cloning of searched actions into a SAC algorithm's actor, before SAC: on
    ``settings.imitate_glyphs`` glyphs drawn (seeded) from ``glyphs``. What it found and fitted."""
    import time

    t = time.monotonic()
    rng = np.random.default_rng(seed + 20_000)
    n = min(settings.imitate_glyphs, len(glyphs))
    pick = sorted(int(i) for i in rng.choice(len(glyphs), n, replace=False))
    env_kwargs = {"max_offset": settings.max_offset, "size_offset": settings.size_offset}
    obs, acts, info = searched_examples(tool, [glyphs[i] for i in pick], env_kwargs)
    info["mse"] = clone_into(algo.policy.actor, obs, acts, settings.imitate_steps, seed)
    info["seconds"] = round(time.monotonic() - t, 1)
    return info
