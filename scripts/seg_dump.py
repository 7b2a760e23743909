"""Dump a method's decompositions of benchmark sets, or compare two dumps exactly.

A change meant to leave the learned segmentation's decisions as they are (a faster feature
code) is checked by dumping before and after and comparing the stroke arrays bit for bit:

    python scripts/seg_dump.py -o /tmp/before.npz [--set kaiti200 --set ukai-trad100] [-m SPEC]
    python scripts/seg_dump.py --compare /tmp/before.npz /tmp/after.npz

Per glyph it keeps two arrays: the segmentation's own strokes
(:func:`calli.decompose.learned_seg.decompose` on the prepared mask, before the finish) and the
method's final strokes (``-m``, default ``learned+fit``), each as rows p0 p1 p2 w0 w1 with a
stroke index. Only whole sets are dumped and only equality is compared: no glyph is looked at.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np


def rows(strokes) -> np.ndarray:
    """(k, stroke, p0x, p0y, p1x, p1y, p2x, p2y, w0, w1) per segment."""
    out = [
        (k, *s.p0, *s.p1, *s.p2, s.w0, s.w1) for k, st in enumerate(strokes) for s in st.segments
    ]
    return np.array(out, float).reshape(-1, 9)


def dump(sets: list[str], spec: str, out: str) -> None:
    from calli.bench.groundtruth import load_set
    from calli.decompose import learned_seg
    from calli.decompose.methods import make
    from calli.decompose.preprocess import prepare
    from calli.io import write_atomic

    run = make(spec)
    arrays: dict[str, np.ndarray] = {}
    for name in sets:
        for i, glyph in enumerate(load_set(name)):
            arrays[f"{name}/{i}/seg"] = rows(learned_seg.decompose(prepare(glyph.image).mask))
            arrays[f"{name}/{i}/final"] = rows(run(glyph.image, char=glyph.char).strokes)
    import io

    buf = io.BytesIO()
    np.savez(buf, **arrays)
    write_atomic(out, buf.getvalue())
    print(f"{len(arrays) // 2} glyphs → {out}")


def compare(a: str, b: str) -> int:
    x, y = np.load(a), np.load(b)
    if set(x.files) != set(y.files):
        print(f"different glyphs: {len(set(x.files) ^ set(y.files))} keys differ")
        return 1
    bad = [k for k in sorted(x.files) if x[k].shape != y[k].shape or not np.array_equal(x[k], y[k])]
    print(f"{len(x.files)} arrays, {len(bad)} differ" + (f": {bad[:10]}" if bad else ""))
    return 1 if bad else 0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--set", action="append", dest="sets")
    ap.add_argument("-m", "--method", default="learned+fit")
    ap.add_argument("-o", "--out")
    ap.add_argument("--compare", nargs=2, metavar=("A", "B"))
    a = ap.parse_args()
    if a.compare:
        sys.exit(compare(*a.compare))
    if not a.out:
        ap.error("give -o OUT or --compare A B")
    dump(a.sets or ["kaiti200", "ukai-trad100"], a.method, a.out)


if __name__ == "__main__":
    main()
