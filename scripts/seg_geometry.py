"""Where the learned segmentation's geometry loses against the rules', on validation characters.

For characters [START, START + N) of train_5000 (no model trains on them) drawn in AR PL KaitiM
GB (``--font ukai``: AR PL UKai), both specs decompose each glyph; the script prints the mean
CD and IoU of each, the glyphs where spec A's CD exceeds spec B's most, and with ``--pictures``
writes a PNG per worst glyph: the ink each spec leaves bare (red) or draws outside the ink
(blue), with its strokes.

    python scripts/seg_geometry.py [--start 4000] [--n 100] [--font kaiti|ukai] [--worst 12]
        [--pictures DIR] [A B]      # default: learned+fit skeleton+fit
"""

import argparse

import numpy as np

from calli.bench import build as kb
from calli.bench import metrics
from calli.bench.train_seg import add_selection_options, selected_chars
from calli.decompose.methods import make
from calli.sources import ensure_font


def picture(path, grey, outs, names, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from seg_errors import draw_strokes  # this folder's script, beside this one

    target = grey < 0.5
    fig, ax = plt.subplots(1, len(outs), figsize=(3.2 * len(outs), 3.4))
    cmap = plt.get_cmap("tab20")
    for a, (pred, mask, stats), name in zip(ax, outs, names, strict=True):
        rgb = np.ones((*target.shape, 3))
        rgb[target] = 0.75
        rgb[target & ~mask] = (1.0, 0.1, 0.1)
        rgb[mask & ~target] = (0.2, 0.4, 1.0)
        a.imshow(rgb)
        a.set_axis_off()
        draw_strokes(a, pred, grey.shape[1], cmap, lw=1, fontsize=6, colour="k")
        a.set_title(f"{name}: {len(pred.strokes)} CD {stats[0]:.2f} IoU {stats[1]:.3f}", fontsize=7)
    fig.suptitle(title, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=170)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser()
    add_selection_options(ap)
    ap.add_argument("--font", choices=("kaiti", "ukai"), default="kaiti")
    ap.add_argument("--worst", type=int, default=12)
    ap.add_argument("--pictures", default=None)
    ap.add_argument("specs", nargs="*", default=["learned+fit", "skeleton+fit"])
    a = ap.parse_args()
    chars = selected_chars(a)
    font = ensure_font(a.font)
    shape = (kb.SIZE_PX, kb.SIZE_PX)
    runs = [make(s) for s in a.specs]
    res: dict[str, list] = {}
    for ch in chars:
        grey = kb.render_char(font, ch, kb.SIZE_PX) / 255.0
        target = grey < 0.5
        outs = []
        for run in runs:
            pred = run(grey, char=ch)
            mask = metrics.rasterise(pred, shape) >= 0.5
            outs.append((pred, mask, (metrics.cd(target, mask)[0], metrics.iou(target, mask))))
        res[ch] = (grey, outs)
    for name, k in zip(a.specs, range(len(runs)), strict=True):
        cds = [res[ch][1][k][2][0] for ch in chars]
        ious = [res[ch][1][k][2][1] for ch in chars]
        bare = [int((res[ch][0] < 0.5)[~res[ch][1][k][1]].sum()) for ch in chars]
        shapes = f"CD {np.mean(cds):.4f} IoU {np.mean(ious):.4f}"
        print(f"{name:24s} {shapes} bare px {np.mean(bare):.1f}")
    diff = sorted(chars, key=lambda ch: res[ch][1][1][2][0] - res[ch][1][0][2][0])
    print("\nworst (A's CD − B's CD, A's n, B's n):")
    for ch in diff[: a.worst]:
        (pa, _, sa), (pb, _, sb) = res[ch][1][:2]
        d = sa[0] - sb[0]
        print(f"  {ch} {d:+.3f} IoU {sa[1] - sb[1]:+.4f} n {len(pa.strokes)} / {len(pb.strokes)}")
        if a.pictures:
            from pathlib import Path

            Path(a.pictures).mkdir(parents=True, exist_ok=True)
            title = f"U+{ord(ch):04X} {d:+.3f}"
            picture(f"{a.pictures}/{ch}.png", res[ch][0], res[ch][1], a.specs, title)
    gain = np.array([res[ch][1][1][2][0] - res[ch][1][0][2][0] for ch in chars])
    print(f"\nA worse on {int((gain < -1e-4).sum())}, better on {int((gain > 1e-4).sum())} glyphs")
    breakdown(res, chars)


def breakdown(res, chars) -> None:
    """A − B summed over the glyphs, by how A's stroke count compares with B's: CD, IoU, the ink
    each leaves bare and draws outside the ink (px per glyph)."""
    print("\nA − B by stroke count (summed over glyphs; px: mean per glyph of the group)")
    head = f"{'glyphs':>6s} {'ΣΔCD':>8s} {'ΣΔIoU':>8s} {'Δbare px':>9s} {'Δspill px':>9s}"
    print(f"{'A vs B':8s} {head}")
    groups: dict[str, list] = {"fewer": [], "same": [], "more": []}
    for ch in chars:
        grey, ((pa, ma, sa), (pb, mb, sb), *_) = res[ch]
        na, nb = len(pa.strokes), len(pb.strokes)
        key = "fewer" if na < nb else "more" if na > nb else "same"
        target = grey < 0.5
        bare = int((target & ~ma).sum()) - int((target & ~mb).sum())
        spill = int((ma & ~target).sum()) - int((mb & ~target).sum())
        groups[key].append((sa[0] - sb[0], sa[1] - sb[1], bare, spill))
    for key, rows in groups.items():
        if rows:
            r = np.array(rows, float)
            print(
                f"{key:8s} {len(rows):6d} {r[:, 0].sum():+8.3f} {r[:, 1].sum():+8.4f} "
                f"{r[:, 2].mean():+9.1f} {r[:, 3].mean():+9.1f}"
            )


if __name__ == "__main__":
    main()
