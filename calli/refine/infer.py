"""Apply a trained refinement policy to coarse strokes: Strokes → Trajectory.

The shipped actor is a 14 → 64 → 128 → |a| MLP; it runs here in plain numpy (no torch, no
tianshou or gymnasium import), a few microseconds per step, so that refining a glyph costs
milliseconds. Its action is a residual from the unrefined pose (calli.refine.writer), so a
policy that has learnt nothing writes exactly what :func:`unrefined` writes. Before the policy
runs, false breaks are joined (calli.geometry.join_false_breaks): when one stroke ends where the
next begins, the gap between them lies inside the ink and the directions agree, the two are
written as one stroke (the paper's Fig. 6 repair). Joining only ever removes pen lifts.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from calli.errors import InputError, ModelError
from calli.formats import (
    Provenance,
    Strokes,
    Tool,
    Trajectory,
    decode_glyph,
)
from calli.geometry import join_false_breaks
from calli.refine.choose import choose
from calli.refine.glyphs import Glyph, stroke_samples, trim_off_ink
from calli.refine.writer import OBS_VERSION, StrokeWriter
from calli.utensils import get_tool, poses_along

METHOD = "calli.refine.sac"


@dataclass(frozen=True)
class Policy:
    """A deterministic actor with the card that says how its env was configured."""

    tool: str
    card: dict
    path: Path
    hidden: tuple[
        tuple[np.ndarray, np.ndarray], ...
    ]  # (W, b) of the hidden layers, ReLU after each
    mu: tuple[np.ndarray, np.ndarray]

    def act(self, obs: np.ndarray) -> np.ndarray:
        """tanh(μ(s)) for one observation (OBS_DIM,) or a batch (B, OBS_DIM)."""
        h = np.asarray(obs, np.float32)
        for w, b in self.hidden:
            h = np.maximum(h @ w.T + b, 0.0)
        return np.tanh(h @ self.mu[0].T + self.mu[1])


def default_weights(tool: str) -> Path:
    from calli.resources import weights_dir

    return weights_dir() / f"refine-{tool}.safetensors"


def load_policy(tool: str, weights: str | Path | None = None) -> Policy:
    """The policy of ``tool`` from ``weights`` (a .safetensors with its .json card beside it),
    or the shipped one when ``weights`` is None."""
    from safetensors.numpy import load_file

    get_tool(tool)
    path = Path(weights) if weights is not None else default_weights(tool)
    card_path = path.with_suffix(".json")
    if not path.is_file() or not card_path.is_file():
        raise ModelError(f"no refinement policy for the {tool} at {path} (and its .json card)")
    card = json.loads(card_path.read_text())
    if card.get("tool") != tool:
        raise ModelError(f"{path} is a policy for the {card.get('tool')!r}, not the {tool!r}")
    t = load_file(str(path))
    pre = "actor.preprocess.model.model."
    idx = sorted({int(k[len(pre) :].split(".")[0]) for k in t if k.startswith(pre)})
    hidden = tuple((t[f"{pre}{i}.weight"], t[f"{pre}{i}.bias"]) for i in idx)
    mu = (t["actor.mu.model.0.weight"], t["actor.mu.model.0.bias"])
    if card.get("obs_version", 1) != OBS_VERSION:
        raise ModelError(
            f"{path}: a policy for CalliEnv state v{card.get('obs_version', 1)}; "
            f"this calli's is v{OBS_VERSION} (retrain it with calli train refine)"
        )
    if hidden[0][0].shape[1] != card["obs_dim"] or mu[0].shape[0] != card["act_dim"]:
        raise ModelError(f"{path}: the networks do not match the card")
    return Policy(tool, card, path, hidden, mu)


# --------------------------------------------------------------------------- refine


def _glyph_mask(strokes: Strokes) -> np.ndarray:
    if strokes.glyph_png is None:
        raise InputError("the strokes carry no glyph image; refine needs the glyph they came from")
    mask = decode_glyph(strokes.glyph_png)
    h, w = strokes.canvas.height_px, strokes.canvas.width_px
    if mask.shape != (h, w):
        import cv2

        mask = cv2.resize(mask.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0
    return mask


def _rollout(
    policy: Policy,
    strokes: Strokes,
    recorder=None,
    guard: bool = True,
    mask: np.ndarray | None = None,
) -> tuple[tuple[np.ndarray, ...], float, float]:
    """The policy's poses for every stroke, with the IoU of the unrefined writing and of these
    poses (NaN without ``guard``). With ``guard``, a stroke keeps its policy poses only where
    they raise the IoU of the whole writing (calli.refine.choose: on exactly what is written),
    else its unrefined poses, so the result never covers the glyph worse than the unrefined
    writing of the same strokes."""
    cfg = policy.card["env"]
    w = strokes.canvas.width_px
    glyph = Glyph.from_strokes(strokes, cfg["step_frac"] * w, cfg["extend"], mask)
    env = StrokeWriter(
        policy.tool,
        [glyph],
        max_offset=cfg["max_offset"],
        size_offset=cfg.get("size_offset", 0.01),
        dense_iou=cfg["dense_iou"],
        scope="territory",  # no reward is read here: no zero-action context to build
    )
    out, base, n = [], [], 0
    for k in range(len(glyph.points)):
        poses = env.follow(0, k, policy.act)
        for x, y, r, th in poses if recorder is not None else ():
            recorder.set_step("refine_step", n)
            recorder.strips("refine/footprint", [env.tool.polygon(x, y, r, th, w)])
            recorder.scalar("refine/r_px", r)
            n += 1
        base.append(env.base.copy())
        out.append(trim_off_ink(poses.copy(), glyph.dist))
    if not guard:
        return tuple(out), math.nan, math.nan
    chosen, before, after = choose(env.tool, glyph.mask, base, out)
    return tuple(chosen), before, after


def iou(traj: Trajectory | Strokes, mask: np.ndarray) -> float:
    """IoU of a rendering (coverage > 0.5) with the glyph mask."""
    from calli.geometry import mask_iou
    from calli.render import ink

    return mask_iou(ink(traj) > 0.5, mask)


def refine(
    strokes: Strokes,
    tool: str,
    *,
    policy: Policy | None = None,
    finetune_steps: int = 0,
    progress: Callable[[int, int, dict], None] | None = None,
    recorder=None,
    seed: int = 0,
    guard: bool = True,
) -> Trajectory:
    """Refine coarse strokes for ``tool`` with a trained policy (the shipped one by default).

    ``finetune_steps`` > 0 continues SAC on this glyph alone first, as the paper does; the
    fine-tuned result is kept only if its IoU with the glyph is higher. ``progress(step,
    total, scores)`` reports fine-tuning; ``recorder`` (a calli.record.Recorder) receives the
    tool's footprint at every step. ``guard`` keeps, stroke by stroke, the unrefined poses
    where the policy's lower the IoU of the whole writing with the glyph, measured on exactly
    what is written; the result then never scores below :func:`unrefined` on the strokes'
    own glyph image (where joining false breaks would, the unrefined writing is returned).
    """
    policy = policy or load_policy(tool)
    if policy.tool != tool:
        raise ModelError(f"the policy is for the {policy.tool}, not the {tool}")
    if not strokes.strokes:
        raise InputError("there are no strokes to refine")
    mask = _glyph_mask(strokes)
    joined = join_false_breaks(strokes, mask)
    poses, _, best = _rollout(policy, joined, recorder, guard, mask)
    traj = _trajectory(joined, tool, poses, policy)
    if finetune_steps > 0:
        tuned = finetune(policy, joined, finetune_steps, progress=progress, seed=seed)
        tuned_poses, _, score = _rollout(tuned, joined, guard=guard, mask=mask)
        cand = _trajectory(joined, tool, tuned_poses, tuned)
        score = score if guard else iou(cand, mask)
        if score > (best if guard else iou(traj, mask)):
            best = score
            traj = replace(
                cand,
                provenance=replace(
                    cand.provenance, weights=f"{policy.path.name}+finetune{finetune_steps}"
                ),
            )
    if guard and len(joined.strokes) != len(strokes.strokes):
        cfg = policy.card["env"]
        w = strokes.canvas.width_px
        raw = unrefined(strokes, tool, cfg["step_frac"] * w, cfg["extend"])
        if iou(raw, mask) > best:
            why = "the unrefined writing, false breaks kept, covers the glyph better"
            traj = replace(raw, provenance=replace(traj.provenance, fallback=why))
    return traj


def finetune(
    policy: Policy, strokes: Strokes, steps: int, *, progress=None, seed: int = 0
) -> Policy:
    """Continue SAC from ``policy`` on one glyph for ``steps`` env steps; a new Policy."""
    import tempfile

    from calli.refine.sac import SACSettings, train_policy
    from calli.settings import settings_from

    base = settings_from(SACSettings, policy.card["settings"])
    settings = replace(
        base,
        total_steps=int(steps),
        warmup_steps=0,
        actor_delay=0,  # the card's critics are trained already
        n_envs=4,
        batch_size=min(base.batch_size, 256),
        updates_per_step=0.5,
        eval_every=max(int(steps), 1),
        eval_strokes=min(20, 4 * len(strokes.strokes)),
    )
    with tempfile.TemporaryDirectory(prefix="calli-finetune-") as tmp:
        path = train_policy(
            policy.tool, [strokes], settings, seed, tmp, progress=progress, init=policy.path
        )
        return replace(load_policy(policy.tool, path), path=policy.path)


def _trajectory(strokes: Strokes, tool: str, poses, policy: Policy) -> Trajectory:
    t = get_tool(tool)
    return Trajectory(
        canvas=strokes.canvas,
        tool=Tool(tool, t.params()),
        strokes=tuple(np.asarray(p, float) for p in poses),
        glyph_png=strokes.glyph_png,
        provenance=Provenance(
            method=METHOD, weights=policy.path.name, source=strokes.provenance.source
        ),
    )


def unrefined(
    strokes: Strokes, tool: str, step_px: float | None = None, extend: int = 0
) -> Trajectory:
    """The baseline: the coarse strokes written directly with the tool (poses_along), at the
    points the env writes from, so that a policy's zero action gives exactly this."""
    t = get_tool(tool)
    w = strokes.canvas.width_px
    step = step_px if step_px is not None else 4.0 * w / 256
    poses = tuple(poses_along(t, xyw, w) for xyw in stroke_samples(strokes, step, extend))
    return Trajectory(
        canvas=strokes.canvas,
        tool=Tool(tool, t.params()),
        strokes=poses,
        glyph_png=strokes.glyph_png,
        provenance=Provenance(method="calli.refine.unrefined", source=strokes.provenance.source),
    )


def pen_lifts(traj: Trajectory | Strokes) -> int:
    """Pen lifts between strokes: one fewer than the strokes (0 for none)."""
    return max(len(traj.strokes) - 1, 0)
