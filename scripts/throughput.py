"""Batch throughput on this machine: the local pool (1 and 2 workers) and Ray, start-up included.

python scripts/throughput.py [--n 200] [--method model] [--no-ray] [--json out.json]

Each configuration runs ``calli decompose FOLDER -o OUT --no-resume`` in a fresh process over
``n`` benchmark glyphs (the default method), timed from launch to exit, so Python start-up, the
pool's or Ray's start and every file write are in the figure. The outputs of every run are
compared with the one-process run's, file by file. A last in-process Ray run, with Ray already
up, gives the steady-state rate without Ray's start.

The cost model: one core decomposes a glyph in ``c`` seconds (the 1-worker rate, start-up
taken out) and a run pays a start-up ``s``; with ``e`` the measured efficiency of 2 workers,
N fonts of G glyphs on K cores take about s + N·G·c / (K·e).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BENCH = ROOT / "calli" / "data" / "bench" / "kaiti200"
GB2312 = 6763  # glyphs in a GB2312 font


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.glob("*.json"))}


CPU: list[float] = []  # CPU seconds of each _cli run, its pool workers included


def _cli(src: Path, out: Path, *extra: str) -> float:
    import resource

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    cmd = [sys.executable, "-m", "calli", "--quiet", "decompose", str(src), "-o", str(out)]
    subprocess.run([*cmd, "--no-resume", *extra], check=True, cwd=ROOT)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    CPU.append(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime)
    return wall


def _startup(src: Path, out: Path, *extra: str) -> float:
    """A one-glyph batch: what a run pays besides its glyphs (start-up, imports, one glyph)."""
    one = src.parent / "one"
    one.mkdir(exist_ok=True)
    first = sorted(src.glob("*.png"))[0]
    shutil.copy(first, one / first.name)
    return _cli(one, out, *extra)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--method", default=None, help="a -m for calli decompose (default: its own)")
    ap.add_argument("--no-ray", action="store_true")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    rows: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "in"
        src.mkdir()
        files = sorted(BENCH.glob("*.png"))
        for i in range(args.n):
            f = files[i * len(files) // args.n]
            shutil.copy(f, src / f.name)
        configs = [("local, 1 worker", ["-j", "1"]), ("local, 2 workers", ["-j", "2"])]
        if not args.no_ray:
            configs.append(("Ray on this machine, 2 CPUs", ["-j", "2", "--executor", "ray"]))
        method = ["-m", args.method] if args.method else []
        configs = [(label, [*extra, *method]) for label, extra in configs]
        ref = None
        start = _startup(src, Path(tmp) / "warm", *method)  # also warms the file cache
        start = _startup(src, Path(tmp) / "warm", *method)
        for label, extra in configs:
            out = Path(tmp) / label.replace(" ", "_").replace(",", "")
            wall = _cli(src, out, *extra)
            got = _files(out)
            ref = got if ref is None else ref
            same = sum(got.get(k) == v for k, v in ref.items())
            rows.append(
                {"run": label, "glyphs": len(got), "wall_s": wall, "identical": same}
                | {"cpu_s": CPU[-1]}
            )
        if not args.no_ray:
            rows.append(_ray_steady(src, Path(tmp) / "ray_steady", ref, args.method))
    one = rows[0]
    per_glyph = (one["wall_s"] - start) / max(args.n - 1, 1)  # c: core-seconds a glyph
    eff = rows[0]["wall_s"] / (2 * rows[1]["wall_s"])
    how = f"-m {args.method}" if args.method else "default method"
    print(f"{args.n} benchmark glyphs, {how} (load {os.getloadavg()[0]:.1f})")
    # CPU ms/glyph: the run's CPU time (driver and pool workers; a local Ray's raylet and
    # workers are not the driver's children, so not for Ray) over the glyphs
    print("| run | wall s | ms/glyph | glyphs/s | CPU ms/glyph | identical to 1 worker |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for r in rows:
        ms = 1e3 * r["wall_s"] / args.n
        cpu = f"{1e3 * r['cpu_s'] / args.n:.1f}" if "Ray" not in r["run"] else "–"
        print(
            f"| {r['run']} | {r['wall_s']:.2f} | {ms:.1f} | {args.n / r['wall_s']:.1f} | {cpu} | "
            f"{r['identical']}/{len(ref)} |"
        )
    print(f"start-up of a run s = {start:.2f} s; a glyph on one core c = {1e3 * per_glyph:.1f} ms;")
    print(f"2-worker efficiency e = {eff:.2f}")
    print("| fonts N × glyphs G | cores K | estimate |")
    print("| --- | ---: | ---: |")
    for n_fonts, cores in [(1, 2), (1, 16), (100, 64), (1000, 512)]:
        hours = (start + n_fonts * GB2312 * per_glyph / (cores * eff)) / 3600
        print(f"| {n_fonts} × {GB2312} | {cores} | {_human(hours)} |")
    if args.json:
        args.json.write_text(
            json.dumps({"rows": rows, "startup_s": start, "c_s": per_glyph, "e": eff}, indent=1)
        )


def _ray_steady(src: Path, out: Path, ref: dict, method: str | None) -> dict:
    """Ray already running: the batch alone, in this process."""
    import logging

    import ray

    from calli.batch import image_jobs, run_batch

    ray.init(num_cpus=2, include_dashboard=False, logging_level=logging.ERROR, log_to_driver=False)
    try:
        from calli.pipeline import DEFAULT_METHOD

        how = {"executor": "ray", "workers": 2, "fit": True}
        run_batch(image_jobs([src], out / "warm"), method or DEFAULT_METHOD, **how)
        t = time.perf_counter()
        run_batch(image_jobs([src], out), method or DEFAULT_METHOD, resume=False, **how)
        wall = time.perf_counter() - t
    finally:
        ray.shutdown()
    got = _files(out)
    same = sum(got.get(k) == v for k, v in ref.items())
    return {
        "run": "Ray, already up (in process)",
        "glyphs": len(got),
        "wall_s": wall,
        "identical": same,
    }


def _human(hours: float) -> str:
    minutes = hours * 60
    if hours >= 1:
        return f"{hours:.1f} h"
    return f"{minutes:.1f} min" if minutes < 10 else f"{minutes:.0f} min"


if __name__ == "__main__":
    main()
