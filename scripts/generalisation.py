"""Decompose glyphs from outside the training distribution and report the IoU of each rendering.

The bundled examples: 永 (Kaiti, in-distribution reference), 龍 (traditional, AR PL UKai), an
English cursive word (Dancing Script) and a Tamil letter (Lohit Tamil).

    python scripts/generalisation.py [--method skeleton --method skeleton+fit --method model]

Methods: skeleton, skeleton+fit, model, model-nofit (as in ``calli bench``).
"""

from __future__ import annotations

import argparse


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--method", action="append", default=None)
    args = ap.parse_args()
    from calli.io import read_image
    from calli.pipeline import decomposer
    from calli.render import ink
    from calli.resources import data_dir

    methods = args.method or ["skeleton", "model"]
    names = ["yong", "long-ukai", "cursive-word", "tamil-a"]
    print(f"{'glyph':14s}" + "".join(f"{m:>22s}" for m in methods))

    def make(m: str):
        base = m.removesuffix("+fit").removesuffix("-nofit")
        fit = True if m.endswith("+fit") else False if m.endswith("-nofit") else None
        return decomposer(base, fit=fit)

    runs = {m: make(m) for m in methods}
    for name in names:
        grey = read_image(data_dir() / "examples" / f"{name}.png")
        target = grey < 0.5  # the examples are dark ink on white
        cells = []
        for m in methods:
            s = runs[m](grey, source=name)
            pred = ink(s) >= 0.5
            iou = float((pred & target).sum() / max((pred | target).sum(), 1))
            cells.append(f"IoU {iou:.3f}, {len(s.strokes):2d} strokes")
        print(f"{name:14s}" + "".join(f"{c:>22s}" for c in cells))


if __name__ == "__main__":
    main()
