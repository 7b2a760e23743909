"""Line art: does a method draw all of a thin single-line picture, or drop ink?

The smoke set is made here, reproducibly, from the Hershey vector fonts (PyPI ``Hershey-Fonts``,
the ``train`` extra): every glyph of four symbol faces (astrology, markers, meteorology,
symbolic) that has at least two polylines, drawn with a round pen ``--pen`` px wide on a 256-px
canvas, centred. These are pictograms and single-line drawings, not script: nothing here is
a benchmark or training character. For each method it prints the mean IoU of the rendered
strokes against the drawing's ink, the worst glyph, and the mean stroke count.

    python scripts/lineart.py [-m skeleton+fit -m model+fit ...] [--pen 3] [--limit 40]

A method is a spec string (``skeleton``, ``skeleton+fit``, ``model``, ``model+fit`` …). The same
script runs on older calli versions (it uses ``pipeline.decomposer(method, weights, fit,
order)`` positionally, and maps ``+fit`` itself), so figures before and after a change come
from one set.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

FACES = ("astrology", "markers", "meteorology", "symbolic")
SIZE = 256


def smoke_set(pen_px: float = 3.0, limit: int | None = None) -> list[tuple[str, np.ndarray]]:
    """(name, float grey image) for each line drawing, black ink on white."""
    import cv2
    from HersheyFonts import HersheyFonts

    out = []
    for face in FACES:
        h = HersheyFonts()
        h.load_default_font(face)
        for code in range(33, 127):
            lines = [np.asarray(s, float) for s in h.strokes_for_text(chr(code)) if len(s) > 1]
            if len(lines) < 2:
                continue
            pts = np.concatenate(lines)
            lo, hi = pts.min(0), pts.max(0)
            span = float((hi - lo).max())
            if span <= 0:
                continue
            k = (SIZE * 0.75) / span
            centre = (lo + hi) / 2
            img = np.full((SIZE * 4, SIZE * 4), 255, np.uint8)  # drawn at 4×, then averaged
            for ln in lines:
                xy = (ln - centre) * k * np.array([1.0, -1.0]) + SIZE / 2  # y up → y down
                cv2.polylines(
                    img, [np.round(xy * 4 * 16).astype(np.int32)], False, 0,
                    max(1, round(pen_px * 4)), cv2.LINE_AA, 4,
                )  # fmt: skip
            grey = cv2.resize(img, (SIZE, SIZE), interpolation=cv2.INTER_AREA)
            out.append((f"{face}:{chr(code)}", grey.astype(np.float32) / 255.0))
    if limit:
        step = max(1, len(out) // limit)
        out = out[::step][:limit]
    return out


def _decomposer(method: str):
    from calli.pipeline import decomposer

    body, _, weights = method.partition(":")
    base, *flags = body.split("+")
    order = "rules" if "rules" in flags else None
    return decomposer(base, weights or None, "fit" in flags, order)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("-m", "--method", action="append", default=None)
    ap.add_argument("--pen", type=float, default=3.0, help="pen width, px at 256")
    ap.add_argument("--limit", type=int, default=None, help="only about N glyphs")
    ap.add_argument("--per-glyph", action="store_true")
    args = ap.parse_args()
    from calli.render import ink

    methods = args.method or ["skeleton", "skeleton+fit", "model", "model+fit"]
    glyphs = smoke_set(args.pen, args.limit)
    print(f"line-art smoke set: {len(glyphs)} glyphs, pen {args.pen:g} px at {SIZE} px")
    print(f"{'method':22s} {'IoU':>6s} {'min IoU':>8s} {'worst':>14s} {'strokes':>8s} {'ms':>6s}")
    for m in methods:
        run = _decomposer(m)
        ious, counts, ms = [], [], []
        for name, grey in glyphs:
            t0 = time.perf_counter()
            s = run(grey, source=name)
            ms.append((time.perf_counter() - t0) * 1e3)
            target = grey < 0.5
            pred = ink(s) >= 0.5
            ious.append(float((pred & target).sum() / max((pred | target).sum(), 1)))
            counts.append(len(s.strokes))
            if args.per_glyph:
                print(f"  {m} {name}: IoU {ious[-1]:.3f}, {counts[-1]} strokes")
        k = int(np.argmin(ious))
        print(
            f"{m:22s} {np.mean(ious):6.3f} {ious[k]:8.3f} {glyphs[k][0]:>14s} "
            f"{np.mean(counts):8.1f} {np.mean(ms):6.0f}"
        )


if __name__ == "__main__":
    main()
