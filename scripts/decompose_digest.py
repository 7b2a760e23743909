"""A SHA-256 of each method's output on the benchmark glyphs: a speed-up must leave them unchanged.

Usage: python scripts/decompose_digest.py [--n 200] [-m SPEC ...] [--per-glyph]

Every glyph of the benchmark set is decomposed by each method (a spec string, as
:func:`calli.pipeline.decomposer` takes it), its strokes written with calli's JSON writer
(:func:`calli.formats.codec.dumps`, floats as ``repr`` writes them, the glyph PNG and the
ink coverage included), and the documents hashed in turn. Two runs print the same digest for a
method only if every float of every stroke is the same. ``--per-glyph`` prints each glyph's own
digest too, to find the first glyph where two versions part.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"  # one thread, as the speed script runs, before numpy loads

import argparse  # noqa: E402
import hashlib  # noqa: E402

DEFAULT_RUN = ["learned+fit", "learned", "skeleton+fit+learned", "skeleton+fit", "skeleton"]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=200, help="glyphs, spread over the set")
    ap.add_argument("-m", "--method", action="append", help="a spec string (repeatable)")
    ap.add_argument("--per-glyph", action="store_true")
    args = ap.parse_args()
    names = args.method or DEFAULT_RUN

    import cv2

    cv2.setNumThreads(1)
    from calli.bench.groundtruth import load_set
    from calli.formats.codec import dumps
    from calli.pipeline import decomposer

    glyphs = load_set()
    idx = [i * len(glyphs) // args.n for i in range(min(args.n, len(glyphs)))]
    for name in names:
        run = decomposer(name)
        digest = hashlib.sha256()
        for i in idx:
            doc = dumps(run(glyphs[i].image, char=glyphs[i].char)).encode()
            digest.update(doc)
            if args.per_glyph:
                print(f"  {name} {i:4d} {glyphs[i].char} {hashlib.sha256(doc).hexdigest()[:16]}")
        print(f"{name:22s} {digest.hexdigest()}")


if __name__ == "__main__":
    main()
