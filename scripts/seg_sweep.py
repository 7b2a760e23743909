"""Choose the learned segmentation's decoding thresholds on held-out training characters.

Characters [START, START + N) of train_5000 (default 4200–4399: inside the validation slice
4000–4999 that no segmentation model trains on, and apart from the 4000–4099 that
``scripts/learned_val.py`` reports), drawn in AR PL KaitiM GB (``--font``: another face of
``calli.sources.FONTS``; in a print face the medians do not lie on the ink, so only the
count-exact share means anything there). ``--compounds N``: N synthetic compounds of those
characters instead (``calli.bench.train_seg.compose``). For every combination of the
knobs, the learned segmentation runs with the shared finish (no fit, no order: count only) and
the count-exact share and the census are printed; with ``--fit`` the strokes are fitted and put
in the learned order as ``learned+fit`` does, and glyph-exact, CD and IoU are printed too.

    python scripts/seg_sweep.py [--start 4200] [--n 200] [--compounds N] [--font F] \
        [--weights W] [--fit] \
        [--sure 0 1 2] [--corner-sure 0 1 2] [--spur-p 0.3 0.5 0.7] [--prune 40 80 120] \
        [--prune-continue 0 1]
"""

import argparse
import itertools

import numpy as np

from calli.bench import metrics, percharacter
from calli.bench.train_seg import add_selection_options, selected_glyphs
from calli.decompose import learned_seg
from calli.decompose.finish import FinishRecipe, finish
from calli.decompose.learned import reorder
from calli.decompose.preprocess import prepare
from calli.decompose.spec import DecomposeSpec


def main() -> None:
    ap = argparse.ArgumentParser()
    add_selection_options(ap, start=4200, n=200)
    ap.add_argument("--weights", default=None)
    ap.add_argument(
        "--font", default="kaiti", help="a face of calli.sources.FONTS (print faces: count only)"
    )
    ap.add_argument("--sure", type=float, nargs="+", default=[learned_seg.SURE])
    ap.add_argument("--corner-sure", type=float, nargs="+", default=[learned_seg.CORNER_SURE])
    ap.add_argument("--spur-p", type=float, nargs="+", default=[learned_seg.SPUR_P])
    ap.add_argument("--prune", type=int, nargs="+", default=[learned_seg.PRUNE_PX])
    ap.add_argument("--prune-continue", type=int, nargs="+", default=[1])
    ap.add_argument("--fit", action="store_true", help="fit and order: glyph-exact, CD, IoU")
    a = ap.parse_args()
    spec = DecomposeSpec("learned", fit=a.fit)
    glyphs = [
        (grey, prepare(grey), meds, grey.shape) for _, grey, meds in selected_glyphs(a, a.font)
    ]
    head = "sure corner spur_p prune cont count-exact merged split missed extra"
    print(head + (" glyph-exact     CD    IoU" if a.fit else ""))
    knobs = (a.sure, a.corner_sure, a.spur_p, a.prune, a.prune_continue)
    for sure, c_sure, spur_p, prune, cont in itertools.product(*knobs):
        rows, cds, ious = [], [], []
        for grey, prep, meds, shape in glyphs:
            props = learned_seg.decompose(prep.mask, a.weights, sure, spur_p, c_sure)
            out = finish(
                list(props), prep, spec, FinishRecipe(prune_px=prune, prune_continue=bool(cont))
            )
            rows.append(percharacter.evaluate(out, meds, shape))
            if a.fit:
                out = reorder(out)
                rows[-1] = percharacter.evaluate(out, meds, shape)
                target, mask = grey < 0.5, metrics.rasterise(out, shape) >= 0.5
                cds.append(metrics.cd(target, mask)[0])
                ious.append(metrics.iou(target, mask))
        ce = 100 * np.mean([r["count_exact"] for r in rows])
        census = [sum(r[k] for r in rows) for k in ("merged", "split", "missed", "extra")]
        tail = ""
        if a.fit:
            ge = 100 * np.mean([r["glyph_exact"] for r in rows])
            tail = f" {ge:10.1f}% {np.mean(cds):6.4f} {np.mean(ious):6.4f}"
        print(
            f"{sure:4.1f} {c_sure:6.1f} {spur_p:6.2f} {prune:5d}"
            f" {cont:4d} {ce:10.1f}% " + " ".join(f"{c:5d}" for c in census) + tail,
            flush=True,
        )


if __name__ == "__main__":
    main()
