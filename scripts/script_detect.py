"""Measure the image features that tell pen lines from brush glyphs, on training renders only.

Hanzi: the first N characters of manifests/train_5000.txt in AR PL KaitiM GB and AR PL UKai.
Latin: a-z, A-Z of Hershey faces that are not benchmark faces (scripts, scriptc, cursive).
Prints each feature's range per class and the accuracy of calli.decompose.latin.image_script.

    python scripts/script_detect.py [N]     # check
    python scripts/script_detect.py --fit   # fit the weights
"""

import string
import sys

import numpy as np

from calli.bench import hershey
from calli.bench.build_latin import BENCH_FACES
from calli.decompose import latin
from calli.decompose.preprocess import prepare
from calli.fonts import render_char
from calli.resources import data_dir
from calli.sources import FONTS, ensure_font

TRAIN_FACES = ("rowmans", "rowmand", "timesi", "timesr", "futural", "greek", "timesib")


def main(n: int = 150) -> None:
    chars = (data_dir() / "manifests" / "train_5000.txt").read_text(encoding="utf-8").split()[:n]
    rows = {"hanzi": [], "latin": []}
    for key in ("kaiti", "ukai"):
        font = ensure_font(key)
        for ch in chars:
            img = render_char(font, ch, 256, index=FONTS[key].index)
            rows["hanzi"].append(prepare(img / 255.0).mask)
    for face in TRAIN_FACES:
        assert face not in BENCH_FACES
        font = hershey.read_face(hershey.font_dir() / f"{face}.jhf")
        for ch in string.ascii_letters:
            img = hershey.render(hershey.to_px(font[ch], 256, None))
            rows["latin"].append(prepare(img / 255.0).mask)
    for cls, masks in rows.items():
        feats = [latin.image_features(m) for m in masks]
        guess = [latin.image_script(m) for m in masks]
        acc = np.mean([g == cls for g in guess])
        print(f"{cls}: {len(masks)} glyphs, image_script right {100 * acc:.1f} %")
        for k in feats[0]:
            v = np.array([f[k] for f in feats])
            print(
                f"  {k}: min {v.min():.3f} p5 {np.percentile(v, 5):.3f} "
                f"median {np.median(v):.3f} p95 {np.percentile(v, 95):.3f} max {v.max():.3f}"
            )


def fit(n: int = 150, steps: int = 3000) -> None:
    """Fit the logistic weights of image_script (printed for calli/decompose/latin.py)."""
    import calli.decompose.latin as L

    chars = (data_dir() / "manifests" / "train_5000.txt").read_text(encoding="utf-8").split()
    xs, ys = [], []
    for key in ("kaiti", "ukai"):
        font = ensure_font(key)
        for ch in chars[n : 2 * n]:  # not the characters main() checks on
            m = prepare(render_char(font, ch, 256, index=FONTS[key].index) / 255.0).mask
            xs.append([L.image_features(m)[k] for k in L.FEATURES])
            ys.append(0.0)
    for face in TRAIN_FACES[::2]:
        font = hershey.read_face(hershey.font_dir() / f"{face}.jhf")
        for ch in string.ascii_letters:
            m = prepare(hershey.render(hershey.to_px(font[ch], 256, None)) / 255.0).mask
            xs.append([L.image_features(m)[k] for k in L.FEATURES])
            ys.append(1.0)
    x, y = np.array(xs), np.array(ys)
    mean, scale = x.mean(0), x.std(0) + 1e-9
    z = (x - mean) / scale
    w, b = np.zeros(z.shape[1]), 0.0
    weight = np.where(y == 1, 0.5 / y.mean(), 0.5 / (1 - y.mean()))
    for _ in range(steps):
        p = 1 / (1 + np.exp(-(z @ w + b)))
        g = (p - y) * weight
        w -= 0.1 * (z.T @ g / len(y) + 1e-3 * w)
        b -= 0.1 * g.mean()
    acc = np.mean(((z @ w + b) > 0) == (y == 1))
    print(f"fit on {len(y)} glyphs, training accuracy {100 * acc:.1f} %")
    print("DETECT_MEAN =", np.round(mean, 5).tolist())
    print("DETECT_SCALE =", np.round(scale, 5).tolist())
    print("DETECT_W =", np.round(w, 5).tolist())
    print("DETECT_B =", round(float(b), 5))


if __name__ == "__main__":
    if sys.argv[1:2] == ["--fit"]:
        fit()
    else:
        main(int(sys.argv[1]) if len(sys.argv) > 1 else 150)
