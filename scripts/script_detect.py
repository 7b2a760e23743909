"""Fit and check the image features that tell pen or script lines from brush glyphs.

The detector (:func:`calli.decompose.latin.image_script`) decides hanzi or Latin from the ink
alone when the character is not known. It learns from training renders only:

- hanzi: characters of manifests/train_5000.txt in AR PL KaitiM GB and AR PL UKai, and every
  other one of its characters written in at most five strokes (the simple hanzi a pen letter
  is most easily taken for; the check has the rest); a third of the same in Noto Sans CJK and
  Noto Serif CJK (print faces);
- Latin letters: a-z, A-Z of Hershey faces that are not benchmark faces (the benchmark's are
  the script faces), and of the Latin fonts below;
- Latin words: the words below, set in those fonts.

The fonts are Debian packages (fetched once into the cache): four script faces (Kristi, Ecolier
court, TeX Gyre Chorus, URW Z003) and the italics of DejaVu and Noto. The check holds out other
characters, other words, the odd Hershey faces and one more script face (Kaushan Script).
Dancing Script, the face of the bundled cursive-word example, is used by neither.

    python scripts/script_detect.py [N]     # check (N hanzi per Kai font, default 150)
    python scripts/script_detect.py --fit   # fit, write weights/script-v1.json, check
"""

import string
import sys
from pathlib import Path

import numpy as np

from calli.bench import hershey
from calli.bench.build_latin import BENCH_FACES
from calli.decompose import latin
from calli.decompose.preprocess import prepare
from calli.fonts import load_font, render_char
from calli.resources import data_dir
from calli.sources import FONTS, ensure_deb, ensure_font

TRAIN_FACES = ("rowmans", "rowmand", "timesi", "timesr", "futural", "greek", "timesib")
#: Latin faces: (Debian package, version, file inside it).
SCRIPT_FONTS = {
    "kristi": ("fonts-kristi", "20101220-1", "usr/share/fonts/truetype/kristi/Kristi.ttf"),
    "ecolier": (
        "fonts-ecolier-court",
        "1.00-6",
        "usr/share/fonts/truetype/ecolier-court/Ecolier-court.ttf",
    ),
    "chorus": (
        "fonts-texgyre",
        "20180621-6",
        "usr/share/texmf/fonts/opentype/public/tex-gyre/texgyrechorus-mediumitalic.otf",
    ),
    "z003": (
        "fonts-urw-base35",
        "20200910-7",
        "usr/share/fonts/opentype/urw-base35/Z003-MediumItalic.otf",
    ),
    "kaushan": (
        "fonts-kaushanscript",
        "1.02-2.1",
        "usr/share/fonts/opentype/kaushanscript/KaushanScript-Regular.otf",
    ),
}
PRINT_FONTS = (
    "/usr/share/fonts/truetype/dejavu/DejaVuSerif-Italic.ttf",
    "/usr/share/fonts/truetype/dejavu/DejaVuSans-Oblique.ttf",
    "/usr/share/fonts/truetype/noto/NotoSerif-Italic.ttf",
    "/usr/share/fonts/truetype/noto/NotoSans-Italic.ttf",
)
#: Print-style CJK faces of Debian's fonts-noto-cjk (the Simplified Chinese face of each .ttc).
CJK_FONTS = (
    "/usr/share/fonts/opentype/noto/NotoSansCJK-Regular.ttc",
    "/usr/share/fonts/opentype/noto/NotoSerifCJK-Regular.ttc",
)
CJK_INDEX = 2
FIT_FONTS = ("kristi", "ecolier", "chorus", "z003")
CHECK_FONTS = ("kaushan", "kristi", "chorus")
FIT_WORDS = [
    "hello",
    "world",
    "minimum",
    "brush",
    "letter",
    "ink",
    "paper",
    "write",
    "stroke",
    "order",
    "robot",
    "garden",
    "summer",
    "winter",
    "yellow",
    "quick",
    "brown",
    "fox",
    "jumps",
    "lazy",
    "dog",
    "music",
    "river",
    "stone",
    "light",
    "night",
    "dream",
    "smile",
    "happy",
    "water",
]
#: Hanzi of at most this many strokes are a class of their own in the fit and the check.
SIMPLE_STROKES = 5
CHECK_WORDS = [
    "apple",
    "house",
    "window",
    "silver",
    "orange",
    "people",
    "little",
    "morning",
    "forest",
    "cloud",
]


def _latin_font(key: str) -> str:
    package, version, path = SCRIPT_FONTS[key]
    return str(ensure_deb(package, version) / path)


def render_text(font_path: str, text: str, size: int = 160) -> np.ndarray:
    """A word (or letter) as float grey, black on white, with room around it."""
    from PIL import Image, ImageDraw

    font = load_font(font_path, size)
    x0, y0, x1, y1 = font.getbbox(text)
    img = Image.new("L", (x1 - x0 + size, y1 - y0 + size), 255)
    ImageDraw.Draw(img).text((size // 2 - x0, size // 2 - y0), text, font=font, fill=0)
    return np.asarray(img, np.float32) / 255.0


def simple_hanzi(chars: list[str], most: int = SIMPLE_STROKES) -> list[str]:
    """The characters of ``chars`` written in at most ``most`` strokes (hanzi-writer-data):
    the hanzi a pen letter is most easily taken for."""
    import json

    from calli.sources import hanzi_writer_dir

    root = hanzi_writer_dir()
    return [
        ch
        for ch in chars
        if len(json.loads((root / f"{ch}.json").read_text(encoding="utf-8"))["strokes"]) <= most
    ]


def masks(part: str, n: int) -> dict[str, list[np.ndarray]]:
    """Working masks of the fit or the check part: {"hanzi": [...], "latin": [...], ...}."""
    chars = (data_dir() / "manifests" / "train_5000.txt").read_text(encoding="utf-8").split()
    fit = part == "fit"
    out: dict[str, list[np.ndarray]] = {
        "hanzi": [],
        "simple hanzi": [],
        "latin": [],
        "latin words": [],
    }
    simple = simple_hanzi(chars)
    for key in ("kaiti", "ukai"):
        font = ensure_font(key)
        for cls, some in (
            ("hanzi", chars[n : 2 * n] if fit else chars[:n]),
            ("simple hanzi", simple[::2] if fit else simple[1::2]),
        ):
            for ch in some:
                img = render_char(font, ch, 256, index=FONTS[key].index)
                out[cls].append(prepare(img / 255.0).mask)
    if fit:  # print-style hanzi too: thin even strokes (sans) and thin-thick ones (serif)
        for path in CJK_FONTS:
            for ch in chars[n : 2 * n : 3] + simple[::6]:
                img = render_char(path, ch, 256, index=CJK_INDEX)
                out["hanzi"].append(prepare(img / 255.0).mask)
    for face in TRAIN_FACES[::2] if fit else TRAIN_FACES[1::2]:
        assert face not in BENCH_FACES
        font = hershey.read_face(hershey.font_dir() / f"{face}.jhf")
        for ch in string.ascii_letters:
            img = hershey.render(hershey.to_px(font[ch], 256, None))
            out["latin"].append(prepare(img / 255.0).mask)
    faces = [_latin_font(k) for k in (FIT_FONTS if fit else CHECK_FONTS)]
    faces += list(PRINT_FONTS[::2] if fit else PRINT_FONTS[1::2])
    letters = string.ascii_letters[::3] if fit else string.ascii_letters[1::3]
    for face in faces:
        for ch in letters:
            out["latin"].append(prepare(render_text(face, ch)).mask)
        for word in FIT_WORDS if fit else CHECK_WORDS:
            out["latin words"].append(prepare(render_text(face, word)).mask)
    return out


def check(n: int = 150) -> dict[str, float]:
    """Share called right (Latin, or hanzi for hanzi) of each class of the check part."""
    from calli.io import read_image

    rows = masks("check", n)
    rows["the cursive-word example"] = [
        prepare(read_image(data_dir() / "examples" / "cursive-word.png")).mask
    ]
    out = {}
    for cls, ms in rows.items():
        want = "hanzi" if cls.endswith("hanzi") else "latin"
        out[cls] = float(np.mean([latin.image_script(m) == want for m in ms]))
        print(f"{cls}: {len(ms)} glyphs, image_script right {100 * out[cls]:.1f} %")
    return out


def fit(n: int = 150, steps: int = 8000, hanzi_wrong: float = 0.01, l2: float = 1e-4) -> None:
    """Fit the logistic weights of image_script over :func:`latin.detect_terms`, and the margin
    that calls at most ``hanzi_wrong`` of the training hanzi Latin; write them with their card
    to weights/script-v1.json, then check them."""
    import json
    import time

    from calli.io import write_atomic
    from calli.resources import weights_dir

    t0 = time.perf_counter()
    rows = masks("fit", n)
    xs, ys = [], []
    for cls, ms in rows.items():
        for m in ms:
            f = latin.image_features(m)
            xs.append([f[k] for k in latin.FEATURES])
            ys.append(0.0 if cls.endswith("hanzi") else 1.0)
    x, y = latin.detect_terms(np.array(xs)), np.array(ys)
    mean, scale = x.mean(0), x.std(0) + 1e-9
    z = (x - mean) / scale
    w, b = np.zeros(z.shape[1]), 0.0
    weight = np.where(y == 1, 0.5 / y.mean(), 0.5 / (1 - y.mean()))
    for _ in range(steps):
        p = 1 / (1 + np.exp(-(z @ w + b)))
        g = (p - y) * weight
        w -= 0.1 * (z.T @ g / len(y) + l2 * w)
        b -= 0.1 * g.mean()
    score = z @ w + b
    margin = max(float(np.quantile(score[y == 0], 1 - hanzi_wrong)), 0.0)
    acc = float(np.mean((score > margin) == (y == 1)))
    recall = float(np.mean(score[y == 1] > margin))
    print(f"fit on {int((y == 0).sum())} hanzi and {int(y.sum())} Latin renders")
    print(f"training accuracy at the margin {margin:.2f}: {100 * acc:.1f} %")
    card = {
        "name": "script-v1",
        "what": "hanzi or latin from the ink alone (calli.decompose.latin.image_script)",
        "features": list(latin.FEATURES),
        "terms": "the features, then every product of two, squares included (detect_terms)",
        "mean": np.round(mean, 6).tolist(),
        "scale": np.round(scale, 6).tolist(),
        "w": np.round(w, 6).tolist(),
        "b": round(float(b), 6),
        "margin": round(margin, 4),
        "fit": {
            "model": f"logistic, classes weighted equally, L2 {l2:g}, {steps} steps of 0.1",
            "margin": f"the {100 * (1 - hanzi_wrong):g}th percentile of the training hanzi",
            "data": {k: len(v) for k, v in rows.items()},
            "hanzi": f"train_5000 characters {n}-{2 * n - 1} in AR PL KaitiM GB and AR PL UKai",
            "latin": "a-z, A-Z of Hershey faces " + ", ".join(TRAIN_FACES[::2]) + ", and every"
            " third letter and the words "
            + " ".join(FIT_WORDS)
            + " in "
            + ", ".join(FIT_FONTS)
            + " and "
            + ", ".join(Path(f).stem for f in PRINT_FONTS[::2]),
            "training_accuracy": round(acc, 4),
            "training_latin_recall": round(recall, 4),
            "seconds": round(time.perf_counter() - t0, 1),
        },
    }
    path = weights_dir() / latin.DETECT_WEIGHTS
    write_atomic(path, json.dumps(card, indent=1, ensure_ascii=False) + "\n")
    latin.detector.cache_clear()
    card["check"] = {
        "data": f"train_5000 characters 0-{n - 1}; Hershey faces "
        + ", ".join(TRAIN_FACES[1::2])
        + "; other letters and the words "
        + " ".join(CHECK_WORDS)
        + " in "
        + ", ".join(CHECK_FONTS)
        + " and "
        + ", ".join(Path(f).stem for f in PRINT_FONTS[1::2]),
        "right": {k: round(v, 4) for k, v in check(n).items()},
    }
    write_atomic(path, json.dumps(card, indent=1, ensure_ascii=False) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    if sys.argv[1:2] == ["--fit"]:
        fit()
    else:
        check(int(sys.argv[1]) if len(sys.argv) > 1 else 150)
