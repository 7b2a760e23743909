"""A warm start for the actor: residual actions found by search, then behaviour cloning.

SAC from the zero action finds little in a CPU-core budget (the brush policy shipped before
this learnt to write the zero action). Yet searching the action directly, on the exact IoU of
the whole glyph (calli.refine.choose.Writing), finds better writing: scripts/refine_headroom.py.
So, on training glyphs, each stroke's action is searched as a piecewise-linear function of the
progress h that the state holds (``knots`` values per action dimension, evenly spaced in h;
2 knots: a ramp from start to end), stroke after stroke, the others as found so far. The
actor's mean is fitted to those actions (tanh(μ(s)) ≈ a, mean squared error) at the states the
writer passes through.

Cloning only the searched writing's own states teaches a copycat: the state holds the previous
action, and along a searched stroke the action barely changes from one point to the next, so
the cheapest fit repeats the previous action; written by the policy itself, a small error then
feeds back and drifts (the brush policy shipped before this, cloned that way, lowered the IoU
from 0.925 to 0.914 on its own, and to 0.925 with the previous action hidden from it). So the
states are also gathered DAgger-style: ``dagger`` more rounds, each writing every stroke with
the actor as fitted so far and labelling the states it reaches with the searched action at the
same point, then fitting again on all the states so far. Only the actor learns here; SAC then
continues from it, if asked.

What the teacher searches first matters to what a clone can learn of it. Moving the points
along a stroke slides its width profile (each point keeps its size), so searched first, the
along offset takes the gain a size change would give, by a detour no input of the state
explains (docs/performance.md, refine round 6); the fude pen's teacher searches the size first
(``dims``) and moves a knot only for a real gain (``min_gain``), and its clone keeps much more.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from calli.refine.choose import Writing
from calli.refine.glyphs import Glyph, trim_off_ink
from calli.refine.writer import StrokeWriter
from calli.utensils import wrap_deg

LEVELS = (-1.0, -0.6, -0.3, -0.15, 0.0, 0.15, 0.3, 0.6, 1.0)


def residual_poses(env: StrokeWriter, k: int, acts: np.ndarray) -> np.ndarray:
    """The poses (N, 4) stroke k of the env's first glyph is written with when the action at
    point i is ``acts[i]`` (N, |a|): StrokeWriter.place for every point at once, untrimmed."""
    if getattr(env, "k", None) != k or env.g is not env.glyphs[0]:  # else begun already
        env._begin(env.glyphs[0], k)
    base, v = env.base, env.V
    a = np.clip(np.asarray(acts, float), -1.0, 1.0)
    nrm = np.column_stack([-v[:, 1], v[:, 0]])
    xy = base[:, :2] + env.off_px * (a[:, :1] * v + a[:, 1:2] * nrm)
    size, theta, j = base[:, 2].copy(), base[:, 3].copy(), 2
    if env.tool.has_size:
        dr, j = a[:, j], j + 1
        pressed = np.clip(base[:, 2] + dr * env.size_px, 0.5, env.cap)
        size = np.where(dr != 0, pressed, size)
    if env.tool.controls_theta:
        dt = a[:, j]
        theta = np.where(dt != 0, wrap_deg(base[:, 3] + dt * env.tool.residual_turn_deg), theta)
    return np.column_stack([xy, size, theta])


def knot_actions(n: int, knots: np.ndarray) -> np.ndarray:
    """Actions (n, |a|) linear in the progress h = i / (n - 1) between ``knots`` (K, |a|)
    evenly spaced in h."""
    h = np.arange(n) / max(n - 1, 1)
    hk = np.linspace(0.0, 1.0, len(knots))
    return np.column_stack([np.interp(h, hk, knots[:, d]) for d in range(knots.shape[1])])


def states_along(env: StrokeWriter, k: int, act: Callable[[int, np.ndarray], np.ndarray]):
    """Stroke k written with ``act(i, obs)``: the poses (trimmed as refine trims them) and the
    states (N, 14) at each point."""
    seen = []

    def step(obs):
        seen.append(obs)
        return act(len(seen) - 1, obs)

    poses = env.follow(0, k, step)
    return trim_off_ink(poses.copy(), env.glyphs[0].dist), np.array(seen, np.float32)


def search_glyph(
    tool: str,
    glyph: Glyph,
    env_kwargs: dict,
    knots: int = 2,
    passes: int = 1,
    dims: Sequence[int] | None = None,
    min_gain: float = 0.0,
) -> tuple[list[np.ndarray], float, float]:
    """The searched actions of one glyph's strokes, one (N_k, |a|) array per stroke, with the
    IoU of the unrefined writing and of the searched one. ``knots`` 0: one knot at every
    point; ``dims``: the action dimensions searched, in that order (default: all in turn; the
    others stay 0); ``min_gain``: a knot moves only where that raises the glyph IoU by more."""
    env = StrokeWriter(tool, [glyph], **{**env_kwargs, "scope": "territory"})
    dim, dist = env.act_dim, glyph.dist
    n_pts = [len(p) for p in glyph.points]

    def poses(k: int, kn: np.ndarray) -> np.ndarray:
        return trim_off_ink(residual_poses(env, k, knot_actions(n_pts[k], kn)), dist)

    per = [knots if knots > 0 else n for n in n_pts]  # 0: a knot at every point
    writing = Writing(
        env.tool,
        glyph.mask,
        [poses(k, np.zeros((per[k], dim))) for k in range(len(n_pts))],
        keep_drawn=True,
    )
    start, found = writing.iou, []
    for k in range(len(n_pts)):
        best, score = np.zeros((per[k], dim)), writing.iou
        for _ in range(passes):
            for d in range(dim) if dims is None else dims:
                for q in range(per[k]):
                    for v in LEVELS:
                        if v == best[q, d]:
                            continue
                        cand = best.copy()
                        cand[q, d] = v
                        s = writing.iou_with(k, poses(k, cand))
                        if s > score + min_gain:
                            best, score = cand, s
        writing.set(k, poses(k, best))
        found.append(knot_actions(n_pts[k], best))
    return found, start, writing.iou


def searched_examples(
    tool: str,
    glyphs: Sequence[Glyph],
    env_kwargs: dict,
    knots: int = 2,
    progress: Callable[[int, int], None] | None = None,
    cache: str | Path | None = None,
    dims: Sequence[int] | None = None,
    min_gain: float = 0.0,
) -> tuple[list[list[np.ndarray]], dict]:
    """The searched actions of many glyphs (per glyph, per stroke), and what the search reached.

    ``cache``: a folder where each glyph's search is kept (keyed by the tool, the knots, the env
    settings, the search's ``dims`` and ``min_gain`` and the glyph's points and mask), so that a
    resumed or repeated run searches a glyph once. ``dims``, ``min_gain``: see
    :func:`search_glyph`."""
    opts = {} if dims is None and not min_gain else {"dims": dims, "min_gain": min_gain}
    found, before, after = [], [], []
    for i, g in enumerate(glyphs):
        f = _cache_file(cache, tool, g, env_kwargs, knots, opts) if cache is not None else None
        if f is not None and f.is_file():
            with np.load(f) as z:
                a = [z[f"a{k}"] for k in range(len(g.points))]
                b, c = float(z["before"]), float(z["after"])
        else:
            a, b, c = search_glyph(tool, g, env_kwargs, knots, dims=dims, min_gain=min_gain)
            if f is not None:
                f.parent.mkdir(parents=True, exist_ok=True)
                tmp = f.with_suffix(".tmp.npz")
                np.savez(tmp, before=b, after=c, **{f"a{k}": x for k, x in enumerate(a)})
                tmp.replace(f)
        found.append(a)
        before.append(b)
        after.append(c)
        if progress is not None:
            progress(i + 1, len(glyphs))
    info = {
        "glyphs": len(glyphs),
        "knots": knots,
        "iou_unrefined": float(np.mean(before)),
        "iou_searched": float(np.mean(after)),
    }
    return found, info


def _cache_file(
    cache: str | Path, tool: str, g: Glyph, env_kwargs: dict, knots: int, opts: dict | None = None
) -> Path:
    key = [tool, knots, sorted(env_kwargs.items())] + ([sorted(opts.items())] if opts else [])
    h = hashlib.sha1(json.dumps(key).encode())
    for p in g.points:
        h.update(np.ascontiguousarray(p, np.float64).tobytes())
    h.update(np.packbits(g.mask).tobytes())
    return Path(cache) / f"{tool}-k{knots}-{h.hexdigest()[:16]}.npz"


def gather(
    tool: str,
    glyphs: Sequence[Glyph],
    found: list[list[np.ndarray]],
    env_kwargs: dict,
    act: Callable[[np.ndarray], np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, float]:
    """States and labels: every stroke written by ``act`` (None: by its searched actions),
    each state labelled with the searched action at its point; and the mean glyph IoU of
    that writing (exact, calli.refine.choose.Writing)."""
    obs, labels, ious = [], [], []
    for g, acts in zip(glyphs, found, strict=True):
        env = StrokeWriter(tool, [g], **{**env_kwargs, "scope": "territory"})
        written = []
        for k, a in enumerate(acts):
            chosen = (lambda i, o, a=a: a[i]) if act is None else (lambda i, o: act(o))
            poses, seen = states_along(env, k, chosen)
            written.append(poses)
            obs.append(seen)
            labels.append(a[: len(seen)])
        ious.append(Writing(env.tool, g.mask, written).iou)
    return np.concatenate(obs), np.concatenate(labels).astype(np.float32), float(np.mean(ious))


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


def warm_start(
    algo,
    tool: str,
    glyphs: Sequence[Glyph],
    settings,
    seed: int,
    act: Callable[[np.ndarray], np.ndarray],
    cache: str | Path | None = None,
) -> dict:
    """Behaviour cloning of searched actions into a SAC algorithm's actor, before SAC: on
    ``settings.imitate_glyphs`` glyphs drawn (seeded) from ``glyphs``, with
    ``settings.imitate_dagger`` DAgger rounds; ``act(obs)`` is the actor's deterministic
    action as it stands (calli.refine.sac.actor_fn); ``cache``: where the searches are kept
    (see :func:`searched_examples`). What it found and fitted."""
    import time

    t = time.monotonic()
    rng = np.random.default_rng(seed + 20_000)
    n = min(settings.imitate_glyphs, len(glyphs))
    pick = [glyphs[i] for i in sorted(int(i) for i in rng.choice(len(glyphs), n, replace=False))]
    env_kwargs = {"max_offset": settings.max_offset, "size_offset": settings.size_offset}
    dims = list(settings.imitate_dims) or None
    found, info = searched_examples(
        tool,
        pick,
        env_kwargs,
        settings.imitate_knots,
        cache=cache,
        dims=dims,
        min_gain=settings.imitate_min_gain,
    )
    obs, acts, _ = gather(tool, pick, found, env_kwargs)
    info["examples"] = [len(obs)]
    info["mse"] = [clone_into(algo.policy.actor, obs, acts, settings.imitate_steps, seed)]
    info["iou_policy"] = []
    for r in range(settings.imitate_dagger):
        o, a, score = gather(tool, pick, found, env_kwargs, act)
        info["iou_policy"].append(score)
        obs, acts = np.concatenate([obs, o]), np.concatenate([acts, a])
        info["examples"].append(len(obs))
        mse = clone_into(algo.policy.actor, obs, acts, settings.imitate_steps, seed + r + 1)
        info["mse"].append(mse)
    if settings.imitate_dagger:
        info["iou_policy"].append(gather(tool, pick, found, env_kwargs, act)[2])
    info["seconds"] = round(time.monotonic() - t, 1)
    return info
