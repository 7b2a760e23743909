"""What ``calli refine --finetune N`` buys: IoU gain and time per glyph for a few N.

The glyphs are training characters the shipped policies never trained on (the held-out tail of
``train_1000``, which training keeps for its evaluations), never benchmark characters: fine-
tuning trains on the glyph it writes, so the glyphs here must be ones no figure is tuned on.
Coarse strokes from the default decomposer (learned+fit; ``--coarse`` for another). For each
glyph: refine() without fine-tuning, then with N steps (seeded), the wall time of the whole call
and the IoU of both renderings with the glyph (refine keeps the fine-tuned result only when it
is better).

    python scripts/refine_finetune.py [--tools brush] [--steps 2000,20000] [--glyphs 3]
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tools", default="brush,fude,marker")
    ap.add_argument("--steps", default="2000,20000")
    ap.add_argument("--glyphs", type=int, default=3)
    ap.add_argument("--weights-dir", default=None, help="folder with refine-{tool}.safetensors")
    add_coarse_options(ap)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    import torch

    torch.set_num_threads(1)
    from calli.refine.infer import _glyph_mask, iou, load_policy, refine

    held_out = load_policy("brush").card["settings"]["held_out"]
    data = coarse_training_glyphs(args)[-held_out:]
    pick = np.linspace(0, len(data) - 1, args.glyphs).round().astype(int)
    glyphs = [data[i] for i in pick]
    rows = []
    print("| tool | N | s/glyph | IoU before | IoU after | gain | glyphs improved |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for tool in args.tools.split(","):
        w = None if args.weights_dir is None else f"{args.weights_dir}/refine-{tool}.safetensors"
        policy = load_policy(tool, w)
        for n in [int(v) for v in args.steps.split(",")]:
            before, after, secs = [], [], []
            for s in glyphs:
                mask = _glyph_mask(s)
                before.append(iou(refine(s, tool, policy=policy), mask))
                t = time.perf_counter()
                traj = refine(s, tool, policy=policy, finetune_steps=n, seed=0)
                secs.append(time.perf_counter() - t)
                after.append(iou(traj, mask))
            gain = np.array(after) - np.array(before)
            rows.append(
                {
                    "tool": tool,
                    "steps": n,
                    "glyphs": len(glyphs),
                    "seconds_per_glyph": float(np.mean(secs)),
                    "iou_before": float(np.mean(before)),
                    "iou_after": float(np.mean(after)),
                    "gain": float(gain.mean()),
                    "gain_max": float(gain.max()),
                    "glyphs_improved": int((gain > 0).sum()),
                }
            )
            r = rows[-1]
            print(
                f"| {tool} | {n} | {r['seconds_per_glyph']:.1f} | {r['iou_before']:.4f} | "
                f"{r['iou_after']:.4f} | {r['gain']:+.4f} (max {r['gain_max']:+.4f}) | "
                f"{r['glyphs_improved']}/{len(glyphs)} |",
                flush=True,
            )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
