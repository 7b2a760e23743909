"""The corner-aware fit on Latin letters no benchmark uses: CD and IoU with and without it.

Usage: python scripts/fit_corners_latin.py [--faces timesi,rowmans,futural]

The letters a–z, A–Z of Hershey faces outside the benchmark's (``build_latin.BENCH_FACES``),
rendered as the benchmark renders its own, decomposed by the default method with the plain fit
(``fit_corners.CORNER_DEG`` = 360: no corner) and with the corner-aware one (the shipped
degree), scored as ``calli bench`` scores (:mod:`calli.bench.metrics`: CD, IoU of the drawing).
"""

from __future__ import annotations

import argparse
import statistics


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--faces", default="timesi,rowmans,futural")
    a = ap.parse_args()
    import numpy as np

    from calli.bench import build_latin, hershey, metrics
    from calli.decompose import fit_corners
    from calli.pipeline import decomposer

    faces = a.faces.split(",")
    assert not set(faces) & set(build_latin.BENCH_FACES), "a benchmark face"
    shipped = fit_corners.CORNER_DEG
    run = decomposer("skeleton+fit+learned")
    print(f"{'face':10s} {'fit':12s} {'n':>4s} {'CD':>7s} {'IoU':>7s}")
    for face in faces:
        glyphs = []
        for ch in build_latin.LETTERS:
            strokes = hershey.glyph_strokes(face, ch)
            if strokes:
                glyphs.append(build_latin.letter(strokes, thickened=False)[1])
        for name, deg in (("plain", 360.0), (f"corners {shipped:g}°", shipped)):
            fit_corners.CORNER_DEG = deg
            cds, ious = [], []
            for img in glyphs:
                grey = img.astype(np.float32) / 255.0
                out = run(grey)
                target = grey < 0.5 if grey.mean() > 0.5 else grey >= 0.5
                drawn = metrics.rasterise(out, target.shape) >= 0.5
                cds.append(metrics.cd(target, drawn)[0])
                ious.append(metrics.iou(target, drawn))
            print(
                f"{face:10s} {name:12s} {len(glyphs):4d} {statistics.mean(cds):7.4f}"
                f" {statistics.mean(ious):7.4f}"
            )
        fit_corners.CORNER_DEG = shipped


if __name__ == "__main__":
    main()
