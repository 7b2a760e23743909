"""Why the learned segmentation gets a glyph's stroke count wrong, on validation characters.

For characters [START, START + N) of train_5000 (no segmentation model trains on them; drawn
in AR PL KaitiM GB without augmentation) the learned segmentation runs four times over the same
skeleton pieces: with the model's junction pairs and corner cuts, with the GT's junction pairs
(the labels of :func:`calli.decompose.learned_seg_labels.recorders`), with the GT's corner cuts, and
with both. A glyph whose count is wrong is put down to

* ``junction``: the GT's junction pairs alone make its count right;
* ``corner``: the GT's corner cuts alone do;
* ``junction+corner``: only both together do;
* ``finish``: with both, the pieces before the finish have the right count, but the finish
  (stub pruning, the ink guarantee) changes it;
* ``topology``: not even both: the skeleton has no node or corner where a GT stroke ends
  (``merged`` in the oracle's census), a spurious piece (``extra``), a GT stroke split over
  pieces that no decision joins (``split``), or a stroke with no piece (``missed``).

    python scripts/seg_errors.py [--start 4000] [--n 100] [--spec learned+fit] [--pictures DIR]

``--pictures`` writes a PNG per wrong glyph (GT medians left, the model's strokes right).
"""

import argparse
import itertools
from collections import Counter

from calli.bench import percharacter
from calli.bench.train_seg import add_selection_options, selected_glyphs
from calli.decompose import learned_seg
from calli.decompose import learned_seg_labels as labels
from calli.decompose.finish import FinishRecipe, finish
from calli.decompose.preprocess import prepare
from calli.decompose.skeleton import decompose_skeleton
from calli.decompose.skeleton_graph import pair_branches
from calli.decompose.spec import DecomposeSpec


def oracle_hooks(medians_work, r_scale: float = 2.0, matched: bool = False):
    """(pair, split) deciding as the GT labels say; where a piece has no label, the rules."""
    from calli.decompose.polyline import path_length

    lab = labels.Labeller(medians_work, r_scale, matched)

    def pair(g, dt):
        from calli.decompose.polyline import radius_at

        lab.on_graph(g, dt)
        ids_at = {}
        for node, hes, _dirs, r, _rule in learned_seg.junctions(g, dt):
            ids_at[node] = {he: lab.stroke(learned_seg.branch_points(g, he, r), r) for he in hes}
        deg = g.degrees()
        for he, _x in learned_seg.spur_candidates(g, dt):
            e = g.edges[he[0]]
            node = e.u if he[1] == 0 else e.v
            r = max(radius_at(dt, g.centre[node]), r_scale)
            if labels.spur_label(g, he, lab.dense, r, ids_at[node]) > 0.5 and deg[node] > 2:
                e.alive = False
                deg[e.u] -= 1
                deg[e.v] -= 1
        link = pair_branches(g, dt)
        for _node, hes, dirs, r, _rule in learned_seg.junctions(g, dt):
            ids = [lab.stroke(learned_seg.branch_points(g, he, r), r) for he in hes]
            if min(ids) < 0:
                continue  # some branch follows no GT stroke: keep the rules at this node
            for he in hes:
                link.pop(he, None)
            for i in range(len(hes)):
                same = [j for j in range(len(hes)) if j != i and ids[j] == ids[i]]
                if len(same) == 1:
                    link[hes[i]] = hes[same[0]]
            # a stub with nobody to go on with continues as the learned decoding does
            for i in range(len(hes)):
                if hes[i] in link or path_length(learned_seg.away_points(g, hes[i])) >= 3 * r:
                    continue
                free = [j for j in range(len(hes)) if j != i and hes[j] not in link]
                if free:
                    j = min(free, key=lambda j: float(dirs[i] @ dirs[j]))
                    link[hes[i]], link[hes[j]] = hes[j], hes[i]
        return link

    def split(pts, eps, min_piece, dt=None):
        if len(pts) < 3:
            return [pts]
        vs, _arc, rule_cuts, r_med = learned_seg.corner_candidates(pts, eps, min_piece)
        cuts = [0]
        for k in range(1, len(vs) - 1):
            lo, mid, hi = vs[k - 1], vs[k], vs[k + 1]
            c = max(1, int(r_med))
            a = lab.stroke(pts[lo : max(lo + 1, mid - c)], r_med)
            b = lab.stroke(pts[min(hi, mid + c) : hi + 1], r_med)
            if (a != b) if (a >= 0 and b >= 0) else (mid in rule_cuts):
                cuts.append(mid)
        cuts.append(len(pts) - 1)
        return [pts[i : j + 1] for i, j in itertools.pairwise(cuts) if j > i]

    return pair, split


def run(grey, meds, pair, split, spec, order: bool):
    prep = prepare(grey)
    props = decompose_skeleton(prep.mask, pair=pair, split=split)
    recipe = FinishRecipe(prune_px=learned_seg.PRUNE_PX, prune_continue=True)
    out = finish(list(props), prep, spec, recipe)
    if order:
        from calli.decompose.learned import reorder

        out = reorder(out)
    return out, len(props), percharacter.evaluate(out, meds, grey.shape)


def draw_strokes(ax, pred, width_px: int, cmap, lw: float, fontsize: float, colour: str) -> None:
    """Each predicted stroke on a matplotlib axis showing an image ``width_px`` wide, numbered
    at its start in writing order."""
    from calli.geometry import sample_strokes

    k_px = width_px / pred.canvas.width_px
    for k, xyw in enumerate(sample_strokes(pred.strokes, 1.0)):
        xy = xyw[:, :2] * k_px
        if len(xy):
            ax.plot(xy[:, 0], xy[:, 1], color=cmap(k % 20), lw=lw)
            ax.text(*xy[0], str(k + 1), fontsize=fontsize, color=colour)


def picture(path, grey, meds, pred, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(6, 3.2))
    for a in ax:
        a.imshow(grey, cmap="gray", vmin=0, vmax=1.6)
        a.set_axis_off()
    cmap = plt.get_cmap("tab20")
    for k, m in enumerate(meds):
        ax[0].plot(m[:, 0], m[:, 1], color=cmap(k % 20), lw=2)
        ax[0].text(*m[0], str(k + 1), fontsize=7, color="red")
    draw_strokes(ax[1], pred, grey.shape[1], cmap, lw=2, fontsize=7, colour="red")
    ax[0].set_title(f"GT {len(meds)}", fontsize=8)
    ax[1].set_title(title, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser()
    add_selection_options(ap)
    ap.add_argument("--weights", default=None, help="segmentation weights (default: shipped)")
    ap.add_argument("--fit", action="store_true", help="fit the geometry (slower; count same)")
    ap.add_argument("--pictures", default=None)
    ap.add_argument(
        "--matched", action="store_true", help="oracle labels by the medians' graph paths"
    )
    a = ap.parse_args()
    spec = DecomposeSpec("learned", fit=a.fit)
    w = learned_seg.load(a.weights)
    detours: dict = {}  # the dropped spurs, from the pair hook to the split hook
    model = (
        learned_seg.learned_pair(w, detours=detours),
        learned_seg.learned_split(w, detours=detours),
    )
    causes: Counter = Counter()
    oracle_census: Counter = Counter()
    totals = Counter()
    for ch, grey, meds in selected_glyphs(a):
        prep = prepare(grey)
        work = [prep.transform.to_work(m) - 0.5 for m in meds]
        o_pair, o_split = oracle_hooks(work, matched=a.matched)
        pred, _, ev = run(grey, meds, *model, spec, order=True)
        totals["glyphs"] += 1
        totals["count_exact"] += ev["count_exact"]
        totals["glyph_exact"] += ev["glyph_exact"]
        _, n_props, ev_b = run(grey, meds, o_pair, o_split, spec, order=False)
        totals["oracle_count_exact"] += ev_b["count_exact"]
        if ev["count_exact"]:
            continue
        _, _, ev_j = run(grey, meds, o_pair, model[1], spec, order=False)
        _, _, ev_c = run(grey, meds, model[0], o_split, spec, order=False)
        if ev_j["count_exact"]:
            cause = "junction"
        elif ev_c["count_exact"]:
            cause = "corner"
        elif ev_b["count_exact"]:
            cause = "junction+corner"
        elif n_props == len(meds):
            cause = "finish"
        else:
            kinds = [k for k in ("merged", "split", "missed", "extra") if ev_b[k]]
            cause = "topology:" + "+".join(kinds or ["?"])
            oracle_census.update({k: ev_b[k] for k in kinds})
        causes[cause] += 1
        n_pred = ev["n_pred"]
        print(f"{ch} gt {len(meds)} pred {n_pred} oracle {ev_b['n_pred']} ({n_props}): {cause}")
        if a.pictures:
            from pathlib import Path

            Path(a.pictures).mkdir(parents=True, exist_ok=True)
            picture(
                f"{a.pictures}/{ch.replace('|', '_')}.png",
                grey,
                meds,
                pred,
                f"pred {n_pred} ({cause})",
            )
    n = totals["glyphs"]
    print(
        f"\n{n} glyphs: count-exact {100 * totals['count_exact'] / n:.1f} %, glyph-exact "
        f"{100 * totals['glyph_exact'] / n:.1f} %, oracle decisions count-exact "
        f"{100 * totals['oracle_count_exact'] / n:.1f} %"
    )
    print("causes of the wrong counts:")
    for k, v in causes.most_common():
        print(f"  {k:28s} {v}")
    print("oracle census of the topology glyphs:", dict(oracle_census))


if __name__ == "__main__":
    main()
