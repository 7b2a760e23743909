"""Decompose speed of two source trees, glyph by glyph in lockstep: what a change saves.

Usage: python scripts/decompose_ab.py OLD_TREE [NEW_TREE] [--n 200] [-m SPEC ...]

Two worker processes, one importing calli from each tree (``PYTHONPATH``; NEW_TREE defaults
to this checkout; an old tree is e.g. ``git archive d2e406e | tar -x -C /tmp/base``), each on
one thread, decompose the same glyph with the same method in turn, the order of the two
alternating from glyph to glyph, and report their CPU time. On a shared machine whose speed
drifts by a third within a minute (this project's), two runs of
``scripts/decompose_speed.py`` one after the other can differ by more than a change saves;
taking turns glyph by glyph, both trees see the same drift, and the mean of the per-glyph
differences is what the change saves.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"  # one thread, before numpy loads (the workers inherit it)

import argparse  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

DEFAULT_RUN = ["learned+fit", "learned", "skeleton+fit+learned", "skeleton+fit", "skeleton"]


def worker() -> None:
    """Read "METHOD INDEX" lines; decompose that benchmark glyph; answer its CPU seconds."""
    import time

    import cv2

    cv2.setNumThreads(1)
    import calli
    from calli.bench.groundtruth import load_set
    from calli.pipeline import decomposer

    glyphs = load_set()
    runs: dict = {}
    print(Path(calli.__file__).resolve().parent.parent, flush=True)
    for line in sys.stdin:
        name, i = line.split()
        g = glyphs[int(i)]
        if name not in runs:
            runs[name] = decomposer(name)
            runs[name](g.image, char=g.char)  # warm: imports, caches
        c = time.process_time()
        runs[name](g.image, char=g.char)
        print(time.process_time() - c, flush=True)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("old", help="the tree to compare against")
    ap.add_argument("new", nargs="?", default=str(Path(__file__).resolve().parent.parent))
    ap.add_argument("--n", type=int, default=200, help="glyphs, spread over the set")
    ap.add_argument("-m", "--method", action="append", help="a spec string (repeatable)")
    args = ap.parse_args()
    names = args.method or DEFAULT_RUN
    procs = []
    for tree in (args.old, args.new):
        env = dict(os.environ, PYTHONPATH=str(Path(tree).resolve()))
        p = subprocess.Popen(
            [sys.executable, __file__, "--worker"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env=env,
        )
        procs.append(p)
        print(f"{'old' if len(procs) == 1 else 'new'}: calli from {p.stdout.readline().strip()}")

    def ask(p, name: str, i: int) -> float:
        p.stdin.write(f"{name} {i}\n")
        p.stdin.flush()
        return float(p.stdout.readline())

    from calli.bench.groundtruth import load_set

    total = len(load_set())
    idx = [i * total // args.n for i in range(min(args.n, total))]
    cpu = {name: ([], []) for name in names}
    for k, i in enumerate(idx):
        for name in names:
            turn = (0, 1) if k % 2 == 0 else (1, 0)  # old first, then new first: drift cancels
            for side in turn:
                cpu[name][side].append(ask(procs[side], name, i))
    for p in procs:
        p.stdin.close()
        p.wait()
    print(f"{len(idx)} benchmark glyphs, lockstep, one thread each (load {os.getloadavg()[0]:.1f})")
    print(f"{'method':22s} {'old CPU ms':>10s} {'new CPU ms':>10s} {'saved':>7s} {'± (2 se)':>9s}")
    for name, (old, new) in cpu.items():
        diff = [1e3 * (a - b) for a, b in zip(old, new, strict=True)]
        se = statistics.stdev(diff) / len(diff) ** 0.5 if len(diff) > 1 else 0.0
        print(
            f"{name:22s} {1e3 * statistics.mean(old):10.1f} {1e3 * statistics.mean(new):10.1f} "
            f"{statistics.mean(diff):7.2f} {2 * se:9.2f}"
        )


if __name__ == "__main__":
    if sys.argv[1:] == ["--worker"]:
        worker()
    else:
        main()
