"""Decomposer speed on this machine: ms/glyph warm in batch, and a one-glyph CLI-like call.

Usage: python bench/decompose_speed.py [WEIGHTS] [--n 32] [--threads 2]

The CLI-like figure starts a fresh interpreter that imports calli, loads the default weights,
reads one glyph PNG, decomposes it and writes the strokes JSON, i.e. what `calli decompose
glyph.png` does, start-up included.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ONE_GLYPH = """
import sys
from calli.io import read_image
from calli.decompose.infer import decompose
from calli import formats
s = decompose(read_image(sys.argv[1]), source=sys.argv[1])
open(sys.argv[2], "w").write(formats.dumps(s))
"""


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("weights", nargs="?", default=None)
    ap.add_argument("--n", type=int, default=32)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()

    import torch

    from calli.bench.groundtruth import load_set
    from calli.decompose.infer import decompose_batch, load_model

    torch.set_num_threads(args.threads)
    glyphs = load_set(limit=args.n)
    greys = [g.image for g in glyphs]
    model = load_model(args.weights)
    decompose_batch(greys[:4], model)  # warm up
    t0 = time.perf_counter()
    out = decompose_batch(greys, model, threads=args.threads)
    ms = (time.perf_counter() - t0) / len(greys) * 1e3
    n_strokes = sum(len(s.strokes) for s in out) / len(out)
    print(
        f"batch of {len(greys)}, {args.threads} thread(s): {ms:.1f} ms/glyph warm "
        f"({n_strokes:.1f} strokes/glyph)"
    )

    with tempfile.TemporaryDirectory() as tmp:
        dest = Path(tmp) / "s.json"
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-c", ONE_GLYPH, str(glyphs[0].path), str(dest)], check=True
        )
        print(f"one-glyph call, start-up included: {time.perf_counter() - t0:.2f} s")


if __name__ == "__main__":
    main()
