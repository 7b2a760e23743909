"""Validate decomposers on training-manifest characters that no model was trained on.

The models train on the first 4,000 (segmentation, ``calli.bench.train_seg.VALIDATION_START``)
and 1,200 (order) characters of train_5000; this takes characters [START, START + N) of the
same manifest (never a benchmark character; by default 4000–4099), drawn in AR PL KaitiM GB
(``--font ukai``: AR PL UKai) without augmentation, and prints count-exact, glyph-exact, the
shape metrics of ``calli bench`` (CD, IoU, τ) and the error census per spec. The
segmentation's decoding thresholds are chosen on 4200–4399 (``scripts/seg_sweep.py``), never
on a benchmark set.

    python scripts/learned_val.py [--start 4000] [--n 150] [--font kaiti|ukai] \
        [--spread | --complex val|train|all] [--seg-weights W] [--corner-sure S] SPEC...
"""

import argparse

import numpy as np

from calli.bench import build as kb
from calli.bench import metrics, percharacter
from calli.bench.train_seg import add_selection_options, selected_glyphs
from calli.decompose.methods import make


def main() -> None:
    ap = argparse.ArgumentParser()
    add_selection_options(ap, n=150)
    ap.add_argument("--font", choices=("kaiti", "ukai"), default="kaiti")
    ap.add_argument("--seg-weights", default=None, help="segmentation weights (default: shipped)")
    ap.add_argument("--corner-sure", type=float, default=None, help="seg-v2: 1")
    ap.add_argument(
        "--fit-pieces", type=float, default=None, help="fit corners as piece ends (degrees)"
    )
    ap.add_argument("--fit-pieces-eps", type=float, default=None, help="their DP tolerance, px")
    ap.add_argument("specs", nargs="+")
    a = ap.parse_args()
    from calli.decompose import learned_seg

    if a.seg_weights:  # every learned segmentation below loads these instead
        w = learned_seg.load(a.seg_weights)
        learned_seg.load = lambda path=None: w
    if a.corner_sure is not None:  # and decodes its corners with this threshold
        decompose = learned_seg.decompose
        learned_seg.decompose = lambda mask, path=None: decompose(
            mask, path, corner_sure=a.corner_sure
        )
    if a.fit_pieces is not None:  # every fit below cuts strokes at corners this sharp
        from calli.decompose import fit_corners

        fit_corners.CORNER_DEG = a.fit_pieces  # 360: the plain fit
        if a.fit_pieces_eps is not None:
            fit_corners.EPS_PX = a.fit_pieces_eps
    glyphs = selected_glyphs(a, a.font)
    shape = (kb.SIZE_PX, kb.SIZE_PX)
    head = "count-exact glyph-exact    CD    IoU     τ merged split missed extra swaps"
    print(f"{'spec':28s} {head}")
    for spec in a.specs:
        run = make(spec)
        rows, cds, ious, taus = [], [], [], []
        for name, img, meds in glyphs:
            pred = run(img, char=None if ":" in name else name)
            rows.append(percharacter.evaluate(pred, meds, shape))
            target, mask = img < 0.5, metrics.rasterise(pred, shape) >= 0.5
            cds.append(metrics.cd(target, mask)[0])
            ious.append(metrics.iou(target, mask))
            taus.append(metrics.order(meds, metrics.footprints(pred, shape))[0])
        ce = 100 * np.mean([r["count_exact"] for r in rows])
        ge = 100 * np.mean([r["glyph_exact"] for r in rows])
        census = [sum(r[k] for r in rows) for k in ("merged", "split", "missed", "extra", "swaps")]
        shapes = f"{np.mean(cds):6.4f} {np.mean(ious):6.4f} {np.nanmean(taus):5.3f}"
        print(f"{spec:28s} {ce:10.1f}% {ge:10.1f}% {shapes} " + " ".join(f"{c:6d}" for c in census))


if __name__ == "__main__":
    main()
