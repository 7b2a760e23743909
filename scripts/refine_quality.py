"""Refinement quality per tool on a 50-glyph subset of the benchmark.

For every glyph the coarse strokes come from the default decomposer (``learned+fit``, what
``calli decompose`` gives; ``--no-fit``: the same without the fit). Each tool
then writes them twice: unrefined (calli.refine.infer.unrefined, the coarse strokes as they are,
which is also the policy's zero action) and refined by the shipped policy. Both are
rendered with calli.render.ink and compared with the glyph by IoU (coverage > 0.5 against
the benchmark glyph's ink). refine's guard compares with the glyph image the strokes carry (the
decomposer's binarisation, a few pixels off the benchmark's), so "glyphs worse" is also counted
against that image, in brackets: there it is 0 by construction. Pen lifts are strokes − 1;
ms/glyph times refine() alone, after a warm-up.
"Policy only" is refine(guard=False): no per-stroke fallback to the unrefined poses. "Joined,
unrefined" writes the coarse strokes after refine's false-break repair but without the policy,
so that the policy's own share of the gain shows.

    python scripts/refine_quality.py [--n 50] [--set kaiti200] [--no-fit] [--json OUT]
    python scripts/refine_quality.py --docs docs      # the README images, docs/refine-{tool}.png
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def subset(glyphs: list, n: int) -> list:
    """``n`` glyphs spread evenly over the set (it is sorted by code point)."""
    if n >= len(glyphs):
        return glyphs
    idx = np.linspace(0, len(glyphs) - 1, n).round().astype(int)
    return [glyphs[i] for i in idx]


def add_coarse_options(ap: argparse.ArgumentParser) -> None:
    """``--coarse`` and ``--cache``: which strokes the training glyphs get, and where they are
    cached (by default where ``calli train refine`` caches them)."""
    ap.add_argument("--coarse", default=None, help="coarse strokes' spec (default: the default)")
    ap.add_argument(
        "--cache",
        default=None,
        help="the coarse strokes' cache (default: runs/refine/coarse/SPEC, calli train refine's;"
        " decomposed again where missing)",
    )


def coarse_training_glyphs(args: argparse.Namespace) -> list:
    """The train_1000 glyphs with coarse strokes from ``args.coarse`` (default: the default
    decomposer), through the cache :func:`add_coarse_options` names."""
    from calli.decompose.methods import make
    from calli.decompose.spec import DEFAULT
    from calli.refine.sac import training_glyphs

    run = make(args.coarse or DEFAULT)
    cache = args.cache or f"runs/refine/coarse/{run.spec.name}"
    return training_glyphs(run, "train_1000", cache=cache)


def docs_images(folder: str, image: str | None = None, weights_dir: str | None = None) -> None:
    """The same glyph (永 by default) written unrefined and refined by each tool, side by side."""
    from pathlib import Path

    import cv2

    from calli.decompose.methods import make
    from calli.decompose.spec import DEFAULT
    from calli.io import png_bytes, read_image
    from calli.refine.infer import iou, load_policy, refine, unrefined
    from calli.render import picture
    from calli.resources import data_dir

    grey = read_image(image or data_dir() / "examples" / "yong.png")
    strokes = make(DEFAULT)(grey)  # what `calli decompose` gives
    mask = grey < 0.5
    size = 384
    for tool in ("brush", "fude", "marker"):
        w = None if weights_dir is None else f"{weights_dir}/refine-{tool}.safetensors"
        ref = refine(strokes, tool, policy=load_policy(tool, w))
        raw = unrefined(strokes, tool)
        panels = []
        for name, obj in (("coarse strokes", strokes), ("unrefined", raw), ("refined", ref)):
            img = picture(obj, size=size, overlay=True)
            label = name if obj is strokes else f"{name}  IoU {iou(obj, mask):.3f}"
            cv2.putText(
                img, label, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (20, 20, 160), 1, cv2.LINE_AA
            )
            panels.append(img)
        sheet = np.hstack(
            [np.pad(p, ((4, 4), (4, 4), (0, 0)), constant_values=255) for p in panels]
        )
        cv2.putText(
            sheet,
            tool,
            (size * 3 - 80, size - 10),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.8,
            (0, 0, 0),
            2,
            cv2.LINE_AA,
        )
        Path(folder).mkdir(parents=True, exist_ok=True)
        (Path(folder) / f"refine-{tool}.png").write_bytes(png_bytes(sheet))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=50)
    ap.add_argument("--set", default="kaiti200")
    ap.add_argument("--tools", default="brush,fude,marker")
    ap.add_argument("--weights-dir", default=None, help="folder with refine-{tool}.safetensors")
    ap.add_argument("--json", default=None)
    ap.add_argument(
        "--docs", default=None, help="write the README images into this folder and stop"
    )
    ap.add_argument("--image", default=None, help="glyph image for --docs (default: 永)")
    ap.add_argument(
        "--no-fit", action="store_true", help="coarse strokes from the skeleton alone, unfitted"
    )
    args = ap.parse_args()
    if args.docs:
        docs_images(args.docs, args.image, args.weights_dir)
        return

    from calli.bench.groundtruth import load_set
    from calli.decompose.methods import make
    from calli.decompose.spec import DEFAULT, DecomposeSpec
    from calli.geometry import join_false_breaks
    from calli.refine.infer import _glyph_mask, iou, load_policy, pen_lifts, refine, unrefined

    glyphs = subset(load_set(args.set), args.n)
    run = make(DecomposeSpec.parse(DEFAULT).with_options(fit=not args.no_fit))
    coarse = [run(g.image) for g in glyphs]
    masks = [g.ink for g in glyphs]
    rows = []
    for tool in args.tools.split(","):
        w = None if args.weights_dir is None else f"{args.weights_dir}/refine-{tool}.safetensors"
        policy = load_policy(tool, w)
        refine(coarse[0], tool, policy=policy)  # warm-up
        iu, ij, ir, ip, lc, lr, ms, own = [], [], [], [], [], [], [], []
        for s, m in zip(coarse, masks, strict=True):
            t = time.perf_counter()
            traj = refine(s, tool, policy=policy)
            ms.append(1000 * (time.perf_counter() - t))
            iu.append(iou(unrefined(s, tool), m))
            g = _glyph_mask(s)  # the glyph image refine sees (its guard's reference)
            own.append(iou(traj, g) - iou(unrefined(s, tool), g))
            ij.append(iou(unrefined(join_false_breaks(s, _glyph_mask(s)), tool), m))
            ir.append(iou(traj, m))
            ip.append(iou(refine(s, tool, policy=policy, guard=False), m))
            lc.append(pen_lifts(s))
            lr.append(pen_lifts(traj))
        iu, ir = np.array(iu), np.array(ir)
        rows.append(
            {
                "tool": tool,
                "glyphs": len(coarse),
                "iou_unrefined": float(iu.mean()),
                "iou_joined_unrefined": float(np.mean(ij)),
                "iou_refined": float(ir.mean()),
                "iou_policy_only": float(np.mean(ip)),
                "glyphs_improved": int((ir > iu).sum()),
                "glyphs_worse": int((ir < iu).sum()),
                "glyphs_worse_own_glyph": int((np.array(own) < 0).sum()),
                "pen_lifts_coarse": int(sum(lc)),
                "pen_lifts_refined": int(sum(lr)),
                "glyphs_with_more_lifts": int(sum(b > a for a, b in zip(lc, lr, strict=True))),
                "ms_per_glyph": float(np.mean(ms)),
                "ms_per_glyph_max": float(np.max(ms)),
                "policy": str(policy.path.name),
                "policy_train_seconds": policy.card.get("train_seconds"),
            }
        )
    how = run.spec.name + (", unfitted" if args.no_fit else "")
    print(f"{args.set}, {len(coarse)} glyphs, coarse strokes from {how}\n")
    print(
        "| tool | IoU unrefined | IoU joined, unrefined | IoU refined | IoU policy only (no guard) "
        "| glyphs improved | glyphs worse (on the strokes' own glyph image) "
        "| pen lifts coarse → refined | ms/glyph (max) |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(
            f"| {r['tool']} | {r['iou_unrefined']:.3f} | {r['iou_joined_unrefined']:.3f} | "
            f"{r['iou_refined']:.3f} | "
            f"{r['iou_policy_only']:.3f} | "
            f"{r['glyphs_improved']}/{r['glyphs']} | {r['glyphs_worse']} "
            f"({r['glyphs_worse_own_glyph']}) | "
            f"{r['pen_lifts_coarse']} → {r['pen_lifts_refined']} | "
            f"{r['ms_per_glyph']:.0f} ({r['ms_per_glyph_max']:.0f}) |"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
