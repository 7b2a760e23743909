"""The learned segmentation's own cost: its two hooks against the rules', in process, one thread.

Usage: python scripts/seg_speed.py [--set kaiti200] [--n 200] [--repeat 2]

Every glyph of the set is prepared once; then, per pass, each glyph goes through
``decompose_skeleton`` with the learned hooks (:func:`calli.decompose.learned_seg.learned_pair`,
``learned_split``, with the detours) and with the rules' (``pair_branches``,
``split_by_grammar``), in turn, so a busy machine slows both alike. Printed per pass: wall
ms/glyph inside each hook and for the whole ``decompose_skeleton``, and the difference.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"  # one thread, before numpy loads

import argparse  # noqa: E402
import time  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--set", default="kaiti200")
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=2)
    a = ap.parse_args()
    import cv2

    cv2.setNumThreads(1)
    from calli.bench.groundtruth import load_set
    from calli.decompose import learned_seg
    from calli.decompose.preprocess import prepare
    from calli.decompose.skeleton import decompose_skeleton, split_by_grammar
    from calli.decompose.skeleton_graph import pair_branches

    glyphs = load_set(a.set)
    glyphs = [glyphs[i * len(glyphs) // a.n] for i in range(min(a.n, len(glyphs)))]
    masks = [prepare(g.image).mask for g in glyphs]
    w = learned_seg.load()
    acc: dict[str, float] = {}

    def timed(name, f):
        def run(*args):
            t = time.perf_counter()
            out = f(*args)
            acc[name] = acc.get(name, 0.0) + time.perf_counter() - t
            return out

        return run

    decompose_skeleton(masks[0])  # warm: imports, caches
    for _ in range(a.repeat):
        acc.clear()
        for m in masks:
            detours: dict = {}
            pair = timed("learned pair", learned_seg.learned_pair(w, detours=detours))
            split = timed("learned split", learned_seg.learned_split(w, detours=detours))
            t = time.perf_counter()
            decompose_skeleton(m, pair=pair, split=split)
            acc["learned total"] = acc.get("learned total", 0.0) + time.perf_counter() - t
            t = time.perf_counter()
            rules = timed("rules' pair", pair_branches), timed("rules' split", split_by_grammar)
            decompose_skeleton(m, pair=rules[0], split=rules[1])
            acc["rules total"] = acc.get("rules total", 0.0) + time.perf_counter() - t
        ms = {k: 1e3 * v / len(masks) for k, v in acc.items()}
        print(
            "  ".join(f"{k} {v:.2f}" for k, v in ms.items())
            + f"  learned − rules {ms['learned total'] - ms['rules total']:.2f} ms/glyph"
        )


if __name__ == "__main__":
    main()
