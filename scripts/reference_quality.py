"""Known characters: how well the reference strokes land on fonts they were and were not drawn from.

Usage: python scripts/reference_quality.py [--n 50] [--n-sets 0] [--workers 2] [--sheets DIR]
       [--tune] [--only NAME ...] [--methods reference+fit learned+fit]

Rows, each decomposed by ``reference+fit`` (the character given) and, for comparison, by the
default for an image, ``learned+fit`` (any spec with ``--methods``; before 22 Dec 2026 every
other method was run as ``skeleton+fit`` whatever its name), in a ``--workers`` process pool
(ms/glyph = wall time / glyphs):

* ``kaiti200``: the Kaiti benchmark (GT = hanzi-writer medians, the font they were drawn on);
* ``ukai-trad100``: traditional characters in AR PL UKai (GT likewise);
* ``noto-serif``, ``noto-sans``, ``uming``: Noto Serif CJK SC, Noto Sans CJK SC and AR PL UMing
  CN (Debian ``fonts-noto-cjk``, ``fonts-arphic-uming``), fonts the reference was not drawn on,
  drawing kaiti200's characters. There is no stroke GT: count-exact is against the reference's
  count, IoU and CD against the glyph's own ink.

With ``--tune`` every row draws ``train_5000`` characters instead (Kaiti with GT from the same
data), the only characters the thresholds of :mod:`calli.decompose.reference` were set on.
``--sheets DIR`` writes a 50-glyph contact sheet per row, strokes coloured by order, failures
framed in red and listed.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

NOTO = "/usr/share/fonts/opentype/noto"
FONTS = {
    "noto-serif": (f"{NOTO}/NotoSerifCJK-Regular.ttc", 2),
    "noto-sans": (f"{NOTO}/NotoSansCJK-Regular.ttc", 2),
    "uming": ("/usr/share/fonts/truetype/arphic/uming.ttc", 0),
}
_FONT_CACHE: dict = {}


def _image(kind: str, char: str) -> tuple[np.ndarray, object]:
    """(grey image, GT glyph or None) of one character in one row's font."""
    from calli.bench.groundtruth import Glyph, load_set
    from calli.fonts import render_char
    from calli.sources import ensure_font

    if kind in ("kaiti200", "ukai-trad100"):
        g = next(x for x in load_set(kind) if x.char == char)
        return g.image, g
    if kind in ("kaiti-train", "ukai-train"):
        from calli.refdata import box_to_px, lookup

        font = ensure_font("kaiti" if kind == "kaiti-train" else "ukai")
        img = render_char(font, char).astype(np.float32) / 255.0
        ref = lookup(char)
        medians = tuple(box_to_px(m, 256) for m in ref.medians)
        g = Glyph(char, f"U+{ord(char):04X}", Path(f"{char}.png"), medians, kind)
        g._cache["image"] = img
        return img, g
    from PIL import Image, ImageDraw, ImageFont

    path, index = FONTS[kind.removesuffix("-train")]
    if path not in _FONT_CACHE:
        _FONT_CACHE[path] = ImageFont.truetype(path, 256, index=index)
    font = _FONT_CACHE[path]
    ascent, descent = font.getmetrics()
    img = Image.new("L", (256, 256), 255)
    ImageDraw.Draw(img).text(
        (0, 256 * ascent / (ascent + descent)), char, font=font, fill=0, anchor="ls"
    )
    return np.asarray(img, np.float32) / 255.0, None


def _one(args: tuple[str, str, str]) -> dict:
    """One glyph by one method: its figures and strokes."""
    kind, char, method = args
    import torch

    torch.set_num_threads(1)
    from calli.bench import metrics
    from calli.bench import percharacter as pc
    from calli.decompose.methods import make
    from calli.refdata import lookup

    grey, glyph = _image(kind, char)
    t0 = time.perf_counter()
    known = char if method.startswith("reference") else None  # only the lookup is told
    s = make(method)(grey, source=f"{kind}:{char}", char=known)
    ms = (time.perf_counter() - t0) * 1000
    target = grey < 0.5
    pred = metrics.rasterise(s, target.shape) >= 0.5
    ref = lookup(char)
    row = {
        "char": char,
        "ms": ms,
        "iou": metrics.iou(target, pred),
        "cd": metrics.cd(target, pred)[0],
        "n_ref": ref.n_strokes if ref else None,
        "n_pred": len(s.strokes),
        "fallback": (s.extra.get("reference") or {}).get("fallback"),
        "strokes": s,
    }
    if glyph is not None:
        row.update(pc.evaluate(s, glyph.medians, target.shape))
    else:
        row["count_exact"] = ref is not None and len(s.strokes) == ref.n_strokes
    return row


def _image_only(args: tuple[str, str, str]) -> int:
    return _image(args[0], args[1])[0].shape[0]


def _decompose_only(args: tuple[str, str, str]) -> int:
    """One glyph decomposed and nothing else (the speed rows): its stroke count."""
    kind, char, method = args
    import torch

    torch.set_num_threads(1)
    from calli.decompose.methods import make

    grey, _ = _image(kind, char)
    return len(make(method)(grey, char=char if method.startswith("reference") else None).strokes)


def characters(kind: str, n: int, tune: bool, n_sets: int = 0) -> list[str]:
    from calli.bench.groundtruth import load_set
    from calli.refdata import known
    from calli.resources import data_dir

    if tune:
        chars = (data_dir() / "manifests" / "train_5000.txt").read_text(encoding="utf-8").split()
        chars = [c for c in chars if known(c)]
        return chars[-n:]  # the end of the seeded ranking: the smaller manifests hold its start
    pool = [g.char for g in load_set("ukai-trad100" if kind == "ukai-trad100" else "kaiti200")]
    if kind in ("kaiti200", "ukai-trad100") and n_sets == 0:
        return pool  # the whole benchmark set
    if kind in ("kaiti200", "ukai-trad100"):
        n = n_sets
    step = max(1, len(pool) // n)
    return pool[::step][:n]


def summary(rows: list[dict], wall_s: float) -> dict:
    from collections import Counter

    n = len(rows)
    out = {
        "n": n,
        "count_exact": np.mean([r["count_exact"] for r in rows]),
        "iou": np.mean([r["iou"] for r in rows]),
        "cd": np.mean([r["cd"] for r in rows]),
        "fallback": np.mean([r["fallback"] not in (None,) for r in rows]),
        "ms_batch": wall_s * 1000 / n,
        "ms_glyph": np.mean([r["ms"] for r in rows]),
    }
    if "glyph_exact" in rows[0]:
        out["glyph_exact"] = np.mean([r["glyph_exact"] for r in rows])
    reasons = Counter((r["fallback"] or "").split(":")[0] for r in rows if r["fallback"])
    out["reasons"] = dict(reasons)
    return out


def sheet(rows: list[dict], path: Path, title: str) -> list[str]:
    """A contact sheet of up to 50 glyphs (10 × 5), coloured by order; the failures' lines."""
    import cv2

    from calli.io import png_bytes, write_atomic
    from calli.render import picture

    tile, cols = 160, 10
    rows = rows[:50]
    h = (len(rows) + cols - 1) // cols
    img = np.full((h * tile + 30, cols * tile, 3), 255, np.uint8)
    cv2.putText(img, title, (6, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
    failures = []
    for k, r in enumerate(rows):
        y, x = 30 + (k // cols) * tile, (k % cols) * tile
        pic = picture(r["strokes"], size=tile - 8, order=True, overlay=True)
        ph, pw = pic.shape[:2]
        img[y + 4 : y + 4 + ph, x + 4 : x + 4 + pw] = pic
        bad = r["fallback"] or not r["count_exact"] or not r.get("glyph_exact", True)
        if bad:
            cv2.rectangle(img, (x + 1, y + 1), (x + tile - 2, y + tile - 2), (220, 0, 0), 2)
            why = r["fallback"] or (
                "count" if not r["count_exact"] else f"order/match {r.get('swaps', 0)} swaps"
            )
            failures.append(f"{k + 1:2d} {r['char']} U+{ord(r['char']):04X}: {why}")
    write_atomic(path, png_bytes(img))
    return failures


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n", type=int, default=50)
    parser.add_argument("--n-sets", type=int, default=0, help="GT sets: glyphs (0: all)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--sheets", type=Path)
    parser.add_argument("--tune", action="store_true")
    parser.add_argument("--speed", type=int, default=0, help="also time N glyphs, nothing else")
    parser.add_argument("--only", nargs="*")
    parser.add_argument("--methods", nargs="*", default=["reference+fit", "learned+fit"])
    args = parser.parse_args(argv)
    kinds = ["kaiti200", "ukai-trad100", *FONTS]
    if args.tune:
        kinds = ["kaiti-train", *(f"{k}-train" for k in FONTS)]
    if args.only:
        kinds = [k for k in kinds if k in args.only or k.removesuffix("-train") in args.only]
    header = (
        "| row | method | n | count-exact | glyph-exact | IoU | CD px | fallback (reasons) "
        "| ms/glyph, batch | ms/glyph, in worker |"
    )
    print(header)
    print("|" + "---|" * (header.count("|") - 1))
    fails_all = {}
    with ProcessPoolExecutor(args.workers) as pool:
        list(pool.map(_one, [("uming", "永", "reference+fit")] * args.workers))  # warm up
        for kind in kinds:
            chars = characters(kind, args.n, args.tune, args.n_sets)
            for method in args.methods:
                t0 = time.perf_counter()
                rows = list(pool.map(_one, [(kind, c, method) for c in chars], chunksize=4))
                s = summary(rows, time.perf_counter() - t0)
                ge = f"{s['glyph_exact']:.1%}" if "glyph_exact" in s else "–"
                fb = f"{s['fallback']:.1%} {s['reasons']}" if method == "reference+fit" else "–"
                print(
                    f"| {kind} | {method} | {s['n']} | {s['count_exact']:.1%} | {ge} | "
                    f"{s['iou']:.3f} | {s['cd']:.2f} | {fb} | {s['ms_batch']:.0f} | "
                    f"{s['ms_glyph']:.0f} |",
                    flush=True,
                )
                if args.sheets and method == "reference+fit":
                    args.sheets.mkdir(parents=True, exist_ok=True)
                    fails_all[kind] = sheet(rows, args.sheets / f"{kind}.png", f"{kind}: {method}")
        if args.speed:
            print("\n| speed: 2-worker batch, decomposition only | method | glyphs | ms/glyph |")
            print("|---|---|---|---|")
            for kind in ("kaiti200", "noto-sans"):
                chars = characters(kind, args.speed, False, args.speed)
                for method in args.methods:
                    jobs = [(kind, c, method) for c in chars]
                    list(pool.map(_image_only, jobs[: 2 * args.workers]))  # fonts loaded
                    t0 = time.perf_counter()
                    list(pool.map(_decompose_only, jobs, chunksize=4))
                    ms = (time.perf_counter() - t0) * 1000 / len(jobs)
                    print(f"| {kind} | {method} | {len(jobs)} | {ms:.0f} |", flush=True)
    for kind, fails in fails_all.items():
        print(f"\n{kind}: {len(fails)} failures on the sheet")
        for line in fails:
            print("  " + line)
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    sys.exit(main())
