"""Decompose speed in process, on one thread: ms/glyph of each method over the benchmark set.

Usage: python scripts/decompose_speed.py [--n 200] [-m SPEC ...] [--profile]

Every glyph is decomposed by every method in turn (so a busy machine slows them alike), warm
(each method runs once before the clock starts), through the same entry point as the CLI
(:func:`calli.pipeline.decomposer`), with the image already decoded. A method is a spec string
(:mod:`calli.decompose.spec`): ``learned+fit`` is the default, ``learned`` is it with
``--no-fit``; ``skeleton+fit+learned`` (the default before it) is the rules' strokes in the
learned order, ``skeleton+fit`` and ``skeleton`` the rules' strokes and order with and without
the fit; ``model…`` specs need torch; ``reference+fit`` is given each glyph's character.
"in fit" is the time spent inside ``calli.decompose.fit.fit_strokes`` itself; "the fit alone"
lines are the difference of a method with and without the fit (which also moves the cost of
what runs after the fit on the fitted strokes: the order model, the coverage).
``--profile`` adds a cProfile of the first method: where the time goes.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"  # one thread, before numpy or torch load

import argparse  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

DEFAULT_RUN = ["learned+fit", "learned", "skeleton+fit+learned", "skeleton+fit", "skeleton"]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=200, help="glyphs, spread over the set")
    ap.add_argument("-m", "--method", action="append", help="a spec string (repeatable)")
    ap.add_argument("--profile", action="store_true")
    args = ap.parse_args()
    names = args.method or DEFAULT_RUN

    import cv2

    cv2.setNumThreads(1)
    import calli.decompose.fit as fit_module
    from calli.bench.groundtruth import load_set
    from calli.pipeline import decomposer

    glyphs = load_set()
    idx = [i * len(glyphs) // args.n for i in range(min(args.n, len(glyphs)))]
    runs = {name: decomposer(name) for name in names}
    in_fit = [0.0]  # seconds inside fit_strokes, whichever method called it
    fit_strokes = fit_module.fit_strokes

    def timed_fit(*a, **k):
        t = time.perf_counter()
        try:
            return fit_strokes(*a, **k)
        finally:
            in_fit[0] += time.perf_counter() - t

    fit_module.fit_strokes = timed_fit  # the finish looks it up at each call
    if any(name.startswith("model") for name in names):
        import torch

        torch.set_num_threads(1)
    for run in runs.values():
        run(glyphs[idx[0]].image, char=glyphs[idx[0]].char)  # warm: imports, caches
    times: dict[str, list[float]] = {name: [] for name in names}
    cpu: dict[str, list[float]] = {name: [] for name in names}
    fit_time: dict[str, float] = dict.fromkeys(names, 0.0)
    for i in idx:
        for name, run in runs.items():
            t, c, f = time.perf_counter(), time.process_time(), in_fit[0]
            run(glyphs[i].image, char=glyphs[i].char)
            times[name].append(time.perf_counter() - t)
            cpu[name].append(time.process_time() - c)
            fit_time[name] += in_fit[0] - f
    print(f"{len(idx)} benchmark glyphs, in process, one thread (load {os.getloadavg()[0]:.1f})")
    # CPU ms: this process's CPU time; on a busy machine it is close to what an idle core
    # takes (time waiting for a core is not in it; slower caches still are)
    # in fit: the time inside fit_strokes itself (0 for a method without the fit)
    print(
        f"{'method':22s} {'ms/glyph':>9s} {'median':>7s} {'p90':>7s} {'CPU ms':>7s} {'in fit':>7s}"
    )
    for name, ts in times.items():
        p90 = sorted(ts)[int(0.9 * (len(ts) - 1))]
        print(
            f"{name:22s} {1e3 * statistics.mean(ts):9.1f} {1e3 * statistics.median(ts):7.1f} "
            f"{1e3 * p90:7.1f} {1e3 * statistics.mean(cpu[name]):7.1f} "
            f"{1e3 * fit_time[name] / len(ts):7.1f}"
        )
    for with_fit, without in (
        ("learned+fit", "learned"),
        ("skeleton+fit+learned", "skeleton+learned"),
        ("skeleton+fit", "skeleton"),
    ):
        if with_fit in times and without in times:
            fit = statistics.mean(times[with_fit]) - statistics.mean(times[without])
            fit_cpu = statistics.mean(cpu[with_fit]) - statistics.mean(cpu[without])
            print(
                f"the fit alone ({with_fit} − {without}): {1e3 * fit:.1f} ms/glyph "
                f"({1e3 * fit_cpu:.1f} CPU ms)"
            )
    if args.profile:
        import cProfile
        import pstats

        run = runs[names[0]]
        prof = cProfile.Profile()
        prof.enable()
        for i in idx:
            run(glyphs[i].image, char=glyphs[i].char)
        prof.disable()
        pstats.Stats(prof).sort_stats("tottime").print_stats(15)


if __name__ == "__main__":
    main()
