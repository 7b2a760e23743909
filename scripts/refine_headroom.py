"""How far above unrefined can a residual action take a glyph's IoU? No policy: a search.

On held-out training glyphs (the tail of ``train_1000`` that ``calli train refine`` keeps for its
evaluations; never benchmark characters), coarse strokes from the default decomposer, joined
as refine joins them. For each tool, the residual action of each stroke is searched directly
on the exact IoU of the whole writing (calli.refine.choose.Writing), stroke after stroke, the
others as found so far (calli.refine.imitate.search_glyph): first one action for all strokes of
all glyphs (a bias any policy could learn), then per stroke a piecewise-linear action in the
progress along the stroke with K knots per action dimension (K = 1: a constant, 2: a ramp from
start to end, ..., "every point": a knot at every sampled point), then with K = 5 one action
dimension at a time, which says what kind of offset wins.

    python scripts/refine_headroom.py [--tools brush,fude] [--glyphs 8] [--knots 1,2,3,5,9,0]
        [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from refine_quality import add_coarse_options, coarse_training_glyphs

DIMS = {
    "brush": ("along", "across", "size"),
    "fude": ("along", "across", "size", "angle"),
    "marker": ("along", "across", "angle"),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tools", default="brush,fude")
    ap.add_argument("--glyphs", type=int, default=8)
    ap.add_argument("--knots", default="1,2,3,5,9,0", help="K per stroke; 0: every point")
    add_coarse_options(ap)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    from calli.geometry import join_false_breaks
    from calli.refine.choose import Writing
    from calli.refine.glyphs import Glyph, trim_off_ink
    from calli.refine.imitate import LEVELS, residual_poses
    from calli.refine.infer import _glyph_mask, load_policy
    from calli.refine.writer import StrokeWriter

    held_out = load_policy("brush").card["settings"]["held_out"]
    data = coarse_training_glyphs(args)[-held_out:]
    pick = np.linspace(0, len(data) - 1, args.glyphs).round().astype(int)
    knots = [int(k) for k in args.knots.split(",")]
    rows = []
    for tool in args.tools.split(","):
        t0 = time.perf_counter()
        cfg = load_policy(tool).card["env"]
        kw = {"max_offset": cfg["max_offset"], "size_offset": cfg["size_offset"]}
        glyphs = []
        for i in pick:
            s = data[i]
            mask = _glyph_mask(s)
            joined = join_false_breaks(s, mask)
            glyphs.append(Glyph.from_strokes(joined, cfg["step_frac"] * s.canvas.width_px, 0, mask))
        envs = [StrokeWriter(tool, [g], **kw) for g in glyphs]
        dim = envs[0].act_dim

        def total(action, envs=envs) -> float:
            """Mean IoU with every stroke of every glyph written with one action."""
            out = []
            for e in envs:
                g = e.glyphs[0]
                poses = [
                    trim_off_ink(residual_poses(e, k, np.tile(action, (len(p), 1))), g.dist)
                    for k, p in enumerate(g.points)
                ]
                out.append(Writing(e.tool, g.mask, poses).iou)
            return float(np.mean(out))

        row = {"tool": tool, "glyphs": len(glyphs), "strokes": sum(len(g.points) for g in glyphs)}
        row["unrefined"] = total(np.zeros(dim))
        best, best_a = row["unrefined"], np.zeros(dim)
        for d in range(dim):
            for v in LEVELS:
                a = best_a.copy()
                a[d] = v
                score = total(a)
                if score > best:
                    best, best_a = score, a
        row["one action for all"] = best
        row["one_action"] = best_a.round(2).tolist()
        for k in knots:
            name = "every point" if k == 0 else f"K={k}"
            row[name] = _mean_search(tool, glyphs, kw, k, None)
            print(tool, name, round(row[name], 4), round(time.perf_counter() - t0), flush=True)
        for d, name in enumerate(DIMS[tool]):
            row[f"K=5, {name} only"] = _mean_search(tool, glyphs, kw, 5, [d])
        row["seconds"] = round(time.perf_counter() - t0, 1)
        rows.append(row)
        print(json.dumps(row), flush=True)
    for r in rows:
        print(f"\n{r['tool']}: {r['glyphs']} held-out glyphs, {r['strokes']} strokes\n")
        print("| residual searched | IoU | gain over unrefined |")
        print("| --- | ---: | ---: |")
        for k, v in r.items():
            if isinstance(v, float) and k != "seconds":
                extra = f" {r['one_action']}" if k == "one action for all" else ""
                print(f"| {k}{extra} | {v:.4f} | {v - r['unrefined']:+.4f} |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


def _mean_search(tool, glyphs, kw, knots, dims) -> float:
    from calli.refine.imitate import search_glyph

    return float(np.mean([search_glyph(tool, g, kw, knots, dims=dims)[2] for g in glyphs]))


if __name__ == "__main__":
    main()
