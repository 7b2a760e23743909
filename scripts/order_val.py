"""Validate and analyse the learned order on train_5000 characters no model trained on.

Characters [START, START + N) of train_5000 (the order trainer's validation slice, never a
benchmark character) are drawn in AR PL KaitiM GB without augmentation and decomposed once per
segmenter; the strokes are cached (``--cache``). For each weights file it prints, over the glyphs
whose strokes all match the GT one-to-one (correctly segmented), how many come out in exactly
the GT order under the rules, the local-search decode and the exact decode, the mean τ over all
glyphs' matched strokes, and whether the exact decode's errors are the model's (the GT order
scores lower) or the search's. ``--pairs`` counts the wrongly ordered GT stroke pairs by kind.

    python scripts/order_val.py [--start 4000] [--n 300] [--pairs] WEIGHTS...
"""

import argparse
from collections import Counter
from pathlib import Path

import numpy as np

from calli.bench import train_order as to
from calli.decompose import learned

SEGMENTERS = ("skeleton+fit", "learned+fit+rules")


def val_glyphs(start: int, n: int, cache: Path) -> list[dict]:
    """The validation glyphs' strokes (see the module), built once into ``cache``."""
    from safetensors.numpy import save_file

    from calli.bench import build as kb
    from calli.decompose.methods import make
    from calli.decompose.spec import DecomposeSpec
    from calli.resources import data_dir
    from calli.sources import ensure_font, hanzi_writer_dir

    if not cache.is_file():
        chars = (data_dir() / "manifests" / "train_5000.txt").read_text("utf-8").split()
        chars = chars[start : start + n]
        hw = kb.read_hanzi_writer(hanzi_writer_dir(), chars)
        font = ensure_font("kaiti")
        out: dict[str, list] = {k: [] for k in ("pts", "slen", "sgt", "gn", "gkind", "gchar")}
        out["gexact"] = []
        for kind in SEGMENTERS:
            run = make(DecomposeSpec.parse(kind).with_options(script="hanzi"))
            for c, ch in enumerate(chars):
                img = kb.render_char(font, ch, kb.SIZE_PX)
                meds = [kb.to_px(m) for m in hw[ch]["medians"]]
                lines, gt, exact = to._glyph_strokes(kind, run, img, meds, None, augment=False)
                out["pts"] += lines
                out["slen"] += [len(p) for p in lines]
                out["sgt"].append(gt)
                out["gn"].append(len(lines))
                out["gkind"].append(to.KINDS.index(kind))
                out["gchar"].append(start + c)
                out["gexact"].append(exact)
        arrays = {
            "pts": np.vstack(out.pop("pts")).astype(np.float32),
            "sgt": np.concatenate(out.pop("sgt")).astype(np.int32),
        }
        arrays |= {k: np.array(v, np.int32) for k, v in out.items()}
        cache.parent.mkdir(parents=True, exist_ok=True)
        save_file(arrays, str(cache))
    return to.load_raw([cache])


def _tau(seq: list[int]) -> float:
    n = len(seq)
    if n < 2:
        return 1.0
    inv = sum(1 for i in range(n) for j in range(i + 1, n) if seq[i] > seq[j])
    return 1.0 - 4.0 * inv / (n * (n - 1))


def _kind(p: np.ndarray) -> str:
    from calli.decompose.order import _heading

    return _heading(p) if len(p) > 1 else "."


def _relation(a: np.ndarray, b: np.ndarray) -> str:
    """How GT-earlier stroke a sits against b: cross, a encloses b, touch, above, left, other."""
    from calli.decompose.order import _crossing
    from calli.decompose.polyline import douglas_peucker

    sa = a[douglas_peucker(a, 1.5)] if len(a) > 2 else a
    sb = b[douglas_peucker(b, 1.5)] if len(b) > 2 else b
    if len(sa) > 1 and len(sb) > 1 and _crossing(sa, sb, 10.0):
        return "cross"
    la, hb = a.min(0), a.max(0)
    if (la <= b.min(0)).all() and (hb >= b.max(0)).all():
        return "a-holds-b"
    if (b.min(0) <= la).all() and (b.max(0) >= hb).all():
        return "b-holds-a"
    from scipy.spatial import cKDTree

    if cKDTree(b).query(a)[0].min() < 6:
        return "touch"
    if a[:, 1].mean() < b[:, 1].mean() - 10:
        return "above"
    if a[:, 1].mean() > b[:, 1].mean() + 10:
        return "below"
    return "left" if a[:, 0].mean() < b[:, 0].mean() else "right"


def _score(s: np.ndarray, order: list[int]) -> float:
    ls = -np.logaddexp(0.0, -s)
    return sum(ls[order[i], order[j]] for i in range(len(order)) for j in range(i + 1, len(order)))


def _score(s: np.ndarray, order: list[int]) -> float:
    ls = -np.logaddexp(0.0, -s)
    return sum(ls[order[i], order[j]] for i in range(len(order)) for j in range(i + 1, len(order)))


def evaluate(weights: str, glyphs: list[dict], pairs: bool = False) -> None:
    w = learned.load(weights)
    for kind in SEGMENTERS:
        gs = [g for g in glyphs if to.KINDS[g["kind"]] == kind]
        exact = [g for g in gs if g["exact"]]
        hits = Counter()
        taus = {"rules": [], "local": [], "exact": []}
        cause = Counter()
        bad_pairs = Counter()
        for g in gs:
            lines, gt = g["lines"], g["gt"]
            s = learned.pair_logits(w, lines, 256.0)
            orders = {"rules": list(range(len(lines))), "local": learned.decode(s)}
            orders["exact"] = learned.decode_exact(s) if len(lines) <= 12 else orders["local"]
            for name, o in orders.items():
                seq = [int(gt[i]) for i in o if gt[i] >= 0]
                taus[name].append(_tau(seq))
                if g["exact"] and seq == sorted(seq):
                    hits[name] += 1
            if not g["exact"]:
                continue
            o = orders["exact"]
            if [int(gt[i]) for i in o] == sorted(gt.tolist()):
                continue
            truth = list(np.argsort(gt))
            wrong = _score(s, truth) < _score(s, o) - 1e-9
            cause["model (GT order scores lower)" if wrong else "search"] += 1
            if pairs:
                pos = {x: k for k, x in enumerate(o)}
                for i in range(len(lines)):
                    for j in range(len(lines)):
                        if gt[i] < gt[j] and pos[i] > pos[j]:
                            key = (_kind(lines[i]), _kind(lines[j]), _relation(lines[i], lines[j]))
                            bad_pairs[key] += 1
        print(
            f"{weights or learned.WEIGHTS_NAME} on {kind}: {len(exact)} of {len(gs)} glyphs "
            "segmented correctly; order-exact among them: "
            + ", ".join(f"{k} {hits[k]}" for k in taus)
            + "; mean τ (matched strokes, all glyphs): "
            + ", ".join(f"{k} {np.mean(v):.4f}" for k, v in taus.items())
        )
        print("  wrong exact decodes:", dict(cause))
        if pairs:
            rel = Counter()
            for (_, _, r), c in bad_pairs.items():
                rel[r] += c
            print("  wrong pairs by relation (GT-first stroke a vs b):", dict(rel.most_common()))
            print("  top (a kind, b kind, relation):", bad_pairs.most_common(15))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--start", type=int, default=4000)
    ap.add_argument("--n", type=int, default=300)
    ap.add_argument("--cache", type=Path, default=None)
    ap.add_argument("--pairs", action="store_true")
    ap.add_argument("weights", nargs="*")
    a = ap.parse_args()
    cache = a.cache or Path(f"runs/order-val-{a.start}-{a.n}.safetensors")
    glyphs = val_glyphs(a.start, a.n, cache)
    for w in a.weights or [None]:
        evaluate(w, glyphs, a.pairs)


if __name__ == "__main__":
    main()
