"""How far above unrefined can a residual action take a glyph's IoU? No policy: a search.

On held-out training glyphs (the tail of ``train_1000`` that ``calli train refine`` keeps for its
evaluations; never benchmark characters), coarse strokes from the default decomposer, joined
as refine joins them. For each tool, the residual action of each stroke is searched directly
on the exact IoU of the whole writing (calli.refine.choose.Writing): first one action for all
strokes of all glyphs (a bias any policy could learn), then, from it, one constant action per
stroke by coordinate search over each action dimension, then the same with the action a
linear ramp along the stroke (start → end values). The table says how far each gets and which
offsets win.

    python scripts/refine_headroom.py [--tools brush,fude] [--glyphs 12] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

LEVELS = (-1.0, -0.6, -0.3, -0.15, 0.0, 0.15, 0.3, 0.6, 1.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tools", default="brush,fude")
    ap.add_argument("--glyphs", type=int, default=12)
    ap.add_argument("--passes", type=int, default=2)
    ap.add_argument("--cache", default="runs/refine/coarse/skeleton+fit")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    from calli.decompose.methods import make
    from calli.geometry import join_false_breaks
    from calli.refine.choose import Writing
    from calli.refine.glyphs import Glyph
    from calli.refine.infer import _glyph_mask, load_policy
    from calli.refine.sac import training_glyphs
    from calli.refine.writer import StrokeWriter

    held_out = load_policy("brush").card["settings"]["held_out"]
    data = training_glyphs(make("skeleton+fit"), "train_1000", cache=args.cache)[-held_out:]
    pick = np.linspace(0, len(data) - 1, args.glyphs).round().astype(int)
    rows = []
    for tool in args.tools.split(","):
        t0 = time.perf_counter()
        cfg = load_policy(tool).card["env"]
        envs, writings = [], []
        for i in pick:
            s = data[i]
            mask = _glyph_mask(s)
            joined = join_false_breaks(s, mask)
            g = Glyph.from_strokes(joined, cfg["step_frac"] * s.canvas.width_px, 0, mask)
            env = StrokeWriter(
                tool, [g], max_offset=cfg["max_offset"], size_offset=cfg["size_offset"]
            )
            envs.append(env)
            base = [_poses(env, k, None) for k in range(len(g.points))]
            writings.append(Writing(env.tool, mask, base))
        dim = envs[0].act_dim
        unrefined = np.mean([w.iou for w in writings])

        def total(action, writings=writings, envs=envs) -> float:
            return float(
                np.mean([_glyph_iou(w, e, action) for w, e in zip(writings, envs, strict=True)])
            )

        # 1. One action for everything.
        best_global, best_a = unrefined, np.zeros(dim)
        for d in range(dim):
            for v in LEVELS:
                a = best_a.copy()
                a[d] = v
                score = total(a)
                if score > best_global:
                    best_global, best_a = score, a
        for w, e in zip(writings, envs, strict=True):
            for k in range(len(w.poses)):
                w.set(k, _poses(e, k, best_a))
        # 2. One action per stroke (coordinate search from the global one), 3. a ramp.
        chosen = []
        for w, e in zip(writings, envs, strict=True):
            for k in range(len(w.poses)):
                a = _search(w, e, k, np.r_[best_a, best_a], args.passes, ramp=False)
                chosen.append(a[:dim])
        const = np.mean([w.iou for w in writings])
        ramps = []
        for w, e in zip(writings, envs, strict=True):
            for k in range(len(w.poses)):
                a0 = chosen[len(ramps)]
                ramps.append(_search(w, e, k, np.r_[a0, a0], args.passes, ramp=True))
        ramp = np.mean([w.iou for w in writings])
        acts = np.array(chosen)
        rows.append(
            {
                "tool": tool,
                "glyphs": len(writings),
                "strokes": len(chosen),
                "iou_unrefined": float(unrefined),
                "iou_one_action": float(best_global),
                "one_action": best_a.round(2).tolist(),
                "iou_per_stroke_constant": float(const),
                "iou_per_stroke_ramp": float(ramp),
                "per_stroke_mean_action": acts.mean(0).round(3).tolist(),
                "per_stroke_mean_abs_action": np.abs(acts).mean(0).round(3).tolist(),
                "seconds": round(time.perf_counter() - t0, 1),
            }
        )
        print(json.dumps(rows[-1]), flush=True)
    names = {"brush": "along, across, size", "fude": "along, across, size, angle"}
    print(
        "\n| tool | glyphs (strokes) | IoU unrefined | one action for all | per stroke, constant "
        "| per stroke, ramp | mean action per stroke (|mean|) |"
    )
    print("| --- | --- | ---: | ---: | ---: | ---: | --- |")
    for r in rows:
        print(
            f"| {r['tool']} | {r['glyphs']} ({r['strokes']}) | {r['iou_unrefined']:.4f} | "
            f"{r['iou_one_action']:.4f} ({r['one_action']}) | {r['iou_per_stroke_constant']:.4f} "
            f"| {r['iou_per_stroke_ramp']:.4f} | {names.get(r['tool'], '')}: "
            f"{r['per_stroke_mean_action']} ({r['per_stroke_mean_abs_action']}) |"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


def _poses(env, k: int, action) -> np.ndarray:
    """Stroke k written with a fixed action (None: zero), or a ramp (2·dim values: start, end)."""
    from calli.refine.glyphs import trim_off_ink

    dim = env.act_dim
    if action is None:
        action = np.zeros(dim)
    action = np.asarray(action, float)
    if len(action) == dim:
        poses = env.follow(0, k, lambda obs: action)
    else:
        a0, a1 = action[:dim], action[dim:]
        poses = env.follow(0, k, lambda obs: a0 + (a1 - a0) * obs[0])  # obs[0] = progress h
    return trim_off_ink(poses.copy(), env.glyphs[0].dist)


def _glyph_iou(w, env, action) -> float:
    """The IoU of a whole glyph with every stroke written with ``action`` (nothing kept)."""
    from calli.refine.choose import Writing

    return Writing(w.tool, w.mask, [_poses(env, k, action) for k in range(len(w.poses))]).iou


def _search(w, env, k: int, start: np.ndarray, passes: int, ramp: bool) -> np.ndarray:
    """Coordinate search of stroke k's action on the glyph's IoU; writes the best into ``w``."""
    dim = env.act_dim
    best = start.copy()
    score = w.iou_with(k, _poses(env, k, best if ramp else best[:dim]))
    for _ in range(passes):
        for d in range(2 * dim if ramp else dim):
            for v in LEVELS:
                a = best.copy()
                if ramp:
                    a[d] = v
                else:
                    a[d] = a[d + dim] = v
                s = w.iou_with(k, _poses(env, k, a if ramp else a[:dim]))
                if s > score:
                    score, best = s, a
    w.set(k, _poses(env, k, best if ramp else best[:dim]))
    return best


if __name__ == "__main__":
    main()
