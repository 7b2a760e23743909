"""Decompose glyphs from outside the training distribution and report the IoU of each rendering.

The bundled examples: 永 (Kaiti, in-distribution reference), 龍 (traditional, AR PL UKai), an
English cursive word (Dancing Script) and a Tamil letter (Lohit Tamil).

    python scripts/generalisation.py [--method learned+fit --method skeleton+fit --method model+fit]
        [--picture docs/smoke-order.png]

Methods: a method name (unfitted), ``NAME+fit``, or a whole spec (``skeleton+fit+learned``);
by default the default (``learned+fit``), the rules (``skeleton+fit``) and the paper's model
(``model+fit``). With
``--picture``, one row per method of the glyphs rendered with their strokes coloured by
writing order (blue → red, numbered), as ``calli render --order`` draws them.
"""

from __future__ import annotations

import argparse


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--method", action="append", default=None)
    ap.add_argument("--picture", default=None, help="write the order pictures here (PNG)")
    ap.add_argument("--size", type=int, default=192, help="each picture's side, px")
    args = ap.parse_args()
    import numpy as np

    from calli.io import png_bytes, read_image, write_atomic
    from calli.pipeline import decomposer
    from calli.render import ink, picture
    from calli.resources import data_dir

    methods = args.method or ["learned+fit", "skeleton+fit", "model+fit"]
    names = ["yong", "long-ukai", "cursive-word", "tamil-a"]
    print(f"{'glyph':14s}" + "".join(f"{m:>22s}" for m in methods))

    def make(m: str):
        if "+" in m.removesuffix("+fit"):
            return decomposer(m)  # a whole spec
        base = m.removesuffix("+fit").removesuffix("-nofit")
        fit = True if m.endswith("+fit") else False if m.endswith("-nofit") else None
        return decomposer(base, fit=fit)

    runs = {m: make(m) for m in methods}
    rows: dict[str, list[np.ndarray]] = {m: [] for m in methods}
    for name in names:
        grey = read_image(data_dir() / "examples" / f"{name}.png")
        target = grey < 0.5  # the examples are dark ink on white
        cells = []
        for m in methods:
            s = runs[m](grey, source=name)
            pred = ink(s) >= 0.5
            iou = float((pred & target).sum() / max((pred | target).sum(), 1))
            cells.append(f"IoU {iou:.3f}, {len(s.strokes):2d} strokes")
            if args.picture:
                rows[m].append(_cell(picture(s, order=True), args.size, f"{m}: {name}"))
        print(f"{name:14s}" + "".join(f"{c:>22s}" for c in cells))
    if args.picture:
        sheet = np.concatenate([np.concatenate(r, axis=1) for r in rows.values()], axis=0)
        write_atomic(args.picture, png_bytes(sheet))
        print(f"wrote {args.picture}")


def _cell(img, size: int, label: str):
    """One picture fitted into a white size × size cell (aspect kept), labelled at the top."""
    import cv2
    import numpy as np

    h, w = img.shape[:2]
    k = (size - 18) / max(h, w)
    small = cv2.resize(
        img, (max(1, round(w * k)), max(1, round(h * k))), interpolation=cv2.INTER_AREA
    )
    cell = np.full((size, size, 3), 255, np.uint8)
    y0, x0 = 16 + (size - 16 - small.shape[0]) // 2, (size - small.shape[1]) // 2
    cell[y0 : y0 + small.shape[0], x0 : x0 + small.shape[1]] = small
    cv2.putText(cell, label, (3, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (60, 60, 60), 1, cv2.LINE_AA)
    cv2.rectangle(cell, (0, 0), (size - 1, size - 1), (200, 200, 200), 1)
    return cell


if __name__ == "__main__":
    main()
