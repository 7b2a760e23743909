"""A candidate refinement policy against the shipped one, on held-out validation glyphs.

The glyphs are the tail of ``train_1000`` that ``calli train refine`` holds out for its
evaluations (never benchmark characters), coarse strokes from the default decomposer. For each:
IoU of the unrefined writing, and of refine() with and without the guard, for both policies.
A new policy ships only where it beats the shipped one here.

    python scripts/refine_validate.py runs/refine-bc/brush/refine-brush.safetensors [--n 50]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from refine_quality import add_coarse_options, coarse_training_glyphs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("weights", help="the candidate's .safetensors (its .json card beside it)")
    ap.add_argument("--n", type=int, default=50)
    add_coarse_options(ap)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    from calli.refine.infer import _glyph_mask, iou, load_policy, refine, unrefined

    card = json.loads(Path(args.weights).with_suffix(".json").read_text())
    cand = load_policy(card["tool"], args.weights)
    tool = cand.tool
    ship = load_policy(tool)
    held_out = ship.card["settings"]["held_out"]
    data = coarse_training_glyphs(args)[-held_out:]
    pick = np.linspace(0, len(data) - 1, min(args.n, len(data))).round().astype(int)
    cols = {"unrefined": [], "shipped": [], "shipped alone": [], "new": [], "new alone": []}
    for i in pick:
        s = data[i]
        m = _glyph_mask(s)
        cols["unrefined"].append(iou(unrefined(s, tool), m))
        for name, p in (("shipped", ship), ("new", cand)):
            cols[name].append(iou(refine(s, tool, policy=p), m))
            cols[f"{name} alone"].append(iou(refine(s, tool, policy=p, guard=False), m))
    row = {k: float(np.mean(v)) for k, v in cols.items()}
    row["new_better_glyphs"] = int((np.array(cols["new"]) > np.array(cols["shipped"])).sum())
    row["new_worse_glyphs"] = int((np.array(cols["new"]) < np.array(cols["shipped"])).sum())
    row["new_below_unrefined"] = int((np.array(cols["new"]) < np.array(cols["unrefined"])).sum())
    print(f"{tool}, {len(pick)} held-out validation glyphs of train_1000\n")
    print(
        "| IoU | unrefined | shipped: refined | shipped: policy alone | new: refined "
        "| new: policy alone | new better / worse than shipped (refined) "
        "| new refined below unrefined |"
    )
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    print(
        f"| {tool} | {row['unrefined']:.4f} | {row['shipped']:.4f} | {row['shipped alone']:.4f} "
        f"| {row['new']:.4f} | {row['new alone']:.4f} | {row['new_better_glyphs']} / "
        f"{row['new_worse_glyphs']} | {row['new_below_unrefined']} |"
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(row, f, indent=1)


if __name__ == "__main__":
    main()
