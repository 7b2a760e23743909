"""Copy a trained refinement policy into weights/ with its card completed for users.

The card ``calli train refine`` writes says how the policy was trained (settings, data, steps,
seconds, every evaluation); this adds what a reader of weights/ needs: a description, the
limitations, the recipe that reproduces it, and its benchmark figures from
``scripts/refine_quality.py --json`` (the row of its tool).

    python scripts/refine_ship.py runs/refine brush --quality /tmp/quality.json [--to weights]
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

DESCRIPTION = (
    "SAC actor ({obs} -> {hidden} -> {act}) that adapts coarse strokes to the {tool}: a residual "
    "from the unrefined pose at each sampled point ({parts}), so that the zero action writes the "
    "unrefined trajectory. Deterministic use: a = tanh(mu(s)). Also holds both critics and log "
    "alpha for fine-tuning."
)
PARTS = {
    "brush": "offset along and across the stroke, size",
    "fude": "offset along and across the stroke, size, angle",
    "marker": "offset along and across the stroke, nib angle",
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", help="the --out folder of calli train refine")
    ap.add_argument("tool")
    ap.add_argument("--quality", default=None, help="scripts/refine_quality.py --json output")
    ap.add_argument("--minutes", type=float, default=None, help="the --minutes of the run")
    ap.add_argument("--to", default="weights")
    ap.add_argument("--recipe", default=None, help="the command that reproduces the run")
    ap.add_argument("--validation", default=None, help="scripts/refine_validate.py --json output")
    args = ap.parse_args()
    src = Path(args.run) / args.tool
    card = json.loads((src / f"refine-{args.tool}.json").read_text())
    state = json.loads((src / "checkpoint.json").read_text())
    card["description"] = DESCRIPTION.format(
        obs=card["obs_dim"],
        hidden=" -> ".join(map(str, card["actor_hidden"])),
        act=card["act_dim"],
        tool=args.tool,
        parts=PARTS[args.tool],
    )
    card["limitations"] = (
        f"Trained on {card['data']['train_glyphs']} Kaiti glyphs (256 px) with coarse strokes from "
        f"{', '.join(card['data']['decomposers'])}"
        + (", for a fixed wall-clock budget" if args.minutes else "")
        + " on one shared CPU core (niced, beside other jobs); the state sees the glyph only "
        "through the contour distances r and d."
    )
    minutes = f" --minutes {args.minutes:g}" if args.minutes else ""
    card["recipe"] = args.recipe or (
        f"calli train refine --tool {args.tool}{minutes} (the default settings)"
    )
    if args.validation:
        card["validation"] = {
            **json.loads(Path(args.validation).read_text()),
            "set": "the 50 held-out train_1000 glyphs (scripts/refine_validate.py)",
        }
    card["run"] = {
        "env_steps": state["env_steps"],
        "grad_steps": state["grad_steps"],
        "train_seconds": round(state["train_seconds"], 1),
        "note": "the whole run; env_steps/train_seconds above are at the selected evaluation",
    }
    if args.quality:
        rows = json.loads(Path(args.quality).read_text())
        row = next(r for r in rows if r["tool"] == args.tool)
        card["benchmark"] = {
            **row,
            "set": "kaiti200, 50-glyph subset, default strokes (scripts/refine_quality.py)",
        }
    dest = Path(args.to)
    shutil.copyfile(
        src / f"refine-{args.tool}.safetensors", dest / f"refine-{args.tool}.safetensors"
    )
    (dest / f"refine-{args.tool}.json").write_text(json.dumps(card, indent=1) + "\n")
    print(f"{dest}/refine-{args.tool}.safetensors (+ .json)")


if __name__ == "__main__":
    main()
