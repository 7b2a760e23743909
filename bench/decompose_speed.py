"""Decomposer speed on this machine: ms/glyph warm in batch, and a one-glyph CLI-like call.

Usage: python bench/decompose_speed.py [WEIGHTS] [--n 32] [--threads 1] [--workers 2] [--no-fit]

The batch figure decomposes ``n`` benchmark glyphs spread evenly over the set (it is sorted by
code point, so the first glyphs are the simplest), warm, as the CLI's batch mode does: in
``--workers`` processes, each drawing chunks of ``calli.batch.CHUNK`` glyphs as one batch.

The one-glyph figure runs ``calli decompose GLYPH.png -m model -o s.json`` in a fresh
interpreter (a glyph from the middle of the set, U+7 range), start-up included.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _share(args) -> tuple[int, int]:
    """One worker's glyphs, decomposed in chunks: (glyphs, strokes)."""
    weights, idx, threads, fit = args
    import torch

    from calli.batch import CHUNK
    from calli.bench.groundtruth import load_set
    from calli.decompose.infer import decompose_batch, load_model

    torch.set_num_threads(threads)
    glyphs = load_set()
    model = load_model(weights)
    n_strokes = 0
    for i in range(0, len(idx), CHUNK):
        greys = [glyphs[j].image for j in idx[i : i + CHUNK]]
        out = decompose_batch(greys, model, threads=threads, fit=fit)
        n_strokes += sum(len(s.strokes) for s in out)
    return len(idx), n_strokes


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("weights", nargs="?", default=None)
    ap.add_argument("--n", type=int, default=32)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--no-fit", action="store_true")
    args = ap.parse_args()

    import multiprocessing as mp

    from calli.bench.groundtruth import load_set

    glyphs = load_set()
    idx = [round(i * len(glyphs) / args.n) for i in range(args.n)]
    shares = [idx[w :: args.workers] for w in range(args.workers)]
    fit = not args.no_fit
    with mp.get_context("fork").Pool(args.workers) as pool:
        # warm up every worker (imports, weights) before the clock starts
        pool.map(_share, [(args.weights, [0], args.threads, fit)] * args.workers, chunksize=1)
        t0 = time.perf_counter()
        done = pool.map(_share, [(args.weights, s, args.threads, fit) for s in shares], chunksize=1)
        wall = time.perf_counter() - t0
    n = sum(d[0] for d in done)
    print(
        f"{n} glyphs spread over the set, {args.workers} worker(s) × {args.threads} thread(s), "
        f"fit {'on' if fit else 'off'}: {wall / n * 1e3:.1f} ms/glyph warm "
        f"({sum(d[1] for d in done) / n:.1f} strokes/glyph)"
    )

    with tempfile.TemporaryDirectory() as tmp:
        dest = Path(tmp) / "s.json"
        t0 = time.perf_counter()
        cmd = [sys.executable, "-m", "calli", "decompose", str(glyphs[100].path), "-m", "model"]
        subprocess.run([*cmd, "-o", str(dest)], check=True)
        print(f"one-glyph call, start-up included: {time.perf_counter() - t0:.2f} s")


if __name__ == "__main__":
    main()
