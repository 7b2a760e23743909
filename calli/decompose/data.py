"""Training images for the decomposer: phase-1 line drawings and phase-2 glyph images.

Only images: the model is unsupervised, so no stroke ground truth is ever read here.

Phase 1 replaces QuickDraw (not obtainable offline) with two generators, rendered on the fly
at the working size (cheap with OpenCV, far below the cost of one training step):

- Hershey single-stroke fonts (the ``Hershey-Fonts`` package, MIT): 1–3 characters of a random
  font, random size, position and pen width.
- Random Bézier sketches: 1–8 strokes, each a chain of 1–3 quadratic Béziers, drawn as discs
  of a width that varies along the stroke, like a brush.

Phase 2 renders the manifest's characters once with the Kai fonts into a cached ``.npy`` and
augments them with a random scale and shift.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from calli.geometry import quad_bezier

HERSHEY_FONTS = (
    "futural",
    "futuram",
    "scripts",
    "scriptc",
    "cursive",
    "timesr",
    "rowmans",
    "greek",
)


# --------------------------------------------------------------------------- fonts and glyphs


def font_path(name: str = "kaiti") -> Path:
    """A Debian Kai font file ("kaiti": AR PL KaitiM GB, "ukai": AR PL UKai), fetched once."""
    from calli.sources import ensure_font

    return Path(ensure_font(name))


def training_chars(n: int = 1000) -> list[str]:
    """The phase-2 manifest (calli/data/manifests, disjoint from the benchmark)."""
    from calli.errors import InputError
    from calli.resources import data_dir

    manifest = data_dir() / "manifests" / f"train_{n}.txt"
    if not manifest.exists():
        raise InputError(f"no training manifest of {n} characters ({manifest.name})")
    return [c for line in manifest.read_text("utf-8").splitlines() for c in line.strip()][:n]


def glyph_bank(
    chars: list[str], fonts: tuple[str, ...] = ("kaiti", "ukai"), size: int = 128
) -> np.ndarray:
    """(N, size, size) uint8 ink coverage (255 = ink) for every char × font, cached on disk."""
    import hashlib

    import cv2

    key = hashlib.sha1(("".join(chars) + "|".join(fonts) + str(size)).encode()).hexdigest()[:12]
    from calli.fonts import render_char
    from calli.sources import cache_dir

    path = cache_dir() / "decompose" / f"glyphs_{key}.npy"
    if path.exists():
        return np.load(path)
    out = []
    for name in fonts:
        fp = font_path(name)
        for c in chars:
            grey = render_char(fp, c, 256)
            ink = cv2.resize(255 - grey, (size, size), interpolation=cv2.INTER_AREA)
            if ink.max() > 64:
                out.append(ink)
    bank = np.stack(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.save(path, bank)
    return bank


# --------------------------------------------------------------------------- phase 1 drawings


def _hershey():
    try:
        from HersheyFonts import HersheyFonts
    except ImportError:
        return None
    fonts = {}
    for name in HERSHEY_FONTS:
        f = HersheyFonts()
        f.load_default_font(name)
        fonts[name] = f
    return fonts


def _draw_polylines(img: np.ndarray, lines: list[np.ndarray], width: float, rng) -> None:
    import cv2

    for pts in lines:
        if len(pts) < 2:
            continue
        w = max(1, round(width * rng.uniform(0.8, 1.2)))
        cv2.polylines(img, [np.round(pts * 4).astype(np.int32)], False, 255, w, cv2.LINE_AA, 2)


def hershey_drawing(fonts, rng, size: int = 128) -> np.ndarray:
    text_len = int(rng.integers(1, 4))
    font = fonts[HERSHEY_FONTS[int(rng.integers(len(HERSHEY_FONTS)))]]
    text = "".join(chr(int(rng.integers(33, 127))) for _ in range(text_len))
    lines = [np.asarray(s, dtype=np.float64) for s in font.strokes_for_text(text)]
    lines = [s for s in lines if len(s) >= 2]
    img = np.zeros((size, size), np.uint8)
    if not lines:
        return img
    allp = np.concatenate(lines)
    lo, hi = allp.min(0), allp.max(0)
    span = max(float((hi - lo).max()), 1e-6)
    box = rng.uniform(0.35, 0.9) * size
    scale = box / span
    off = rng.uniform(0.05 * size, size - 0.05 * size - (hi - lo) * scale + 1e-6)
    lines = [(s - lo) * scale + off for s in lines]
    _draw_polylines(img, lines, rng.uniform(1.5, 7.0), rng)
    if rng.random() < 0.5:  # Hershey y points up; flip about half so both senses appear
        img = img[::-1].copy()
    return img


def bezier_sketch(rng, size: int = 128) -> np.ndarray:
    import cv2

    img = np.zeros((size, size), np.uint8)
    n = int(rng.integers(1, 9))
    base_w = rng.uniform(1.0, 4.5)  # half-width, px
    for _ in range(n):
        p = rng.uniform(0.1, 0.9, 2) * size
        for _ in range(int(rng.integers(1, 4))):
            step = rng.uniform(0.1, 0.45) * size
            ang = rng.uniform(0, 2 * np.pi)
            q2 = np.clip(p + step * np.array([np.cos(ang), np.sin(ang)]), 4, size - 4)
            q1 = (p + q2) / 2 + rng.normal(0, 0.25 * step, 2)
            t = np.linspace(0, 1, max(8, int(step)))[:, None]
            pts = quad_bezier(p, q1, q2, t)
            w0, w1 = base_w * rng.uniform(0.5, 1.5, 2)
            for k, (x, y) in enumerate(pts):
                r = w0 + (w1 - w0) * k / (len(pts) - 1)
                cv2.circle(img, (int(x * 4), int(y * 4)), int(r * 4), 255, -1, cv2.LINE_AA, 2)
            p = q2
    return img


# --------------------------------------------------------------------------- batches


def _augment(ink: np.ndarray, rng, size: int) -> np.ndarray:
    import cv2

    s = rng.uniform(0.8, 1.1)
    dx, dy = rng.uniform(-10, 10, 2)
    c = size / 2
    m = np.array([[s, 0, c - s * c + dx], [0, s, c - s * c + dy]], dtype=np.float32)
    return cv2.warpAffine(ink, m, (size, size), flags=cv2.INTER_LINEAR, borderValue=0)


def random_ink_points(ink: np.ndarray, rng) -> np.ndarray:
    """A random ink pixel centre per image (x, y) px: (B, H, W) float → (B, 2)."""
    out = np.zeros((len(ink), 2), np.float32)
    for i, im in enumerate(ink):
        ys, xs = np.nonzero(im > 0.5)
        if len(xs) == 0:
            out[i] = im.shape[1] / 2
        else:
            k = int(rng.integers(len(xs)))
            out[i] = (xs[k] + 0.5, ys[k] + 0.5)
    return out


class Sampler:
    """Batches of (target, dt, cursor) as float32 numpy arrays for a phase."""

    def __init__(self, phase: int, size: int = 128, n_chars: int = 1000, seed: int = 0):
        from calli.decompose.losses import distance_map

        self.phase, self.size = phase, size
        self.rng = np.random.default_rng(seed)
        self._dt = distance_map
        if phase == 1:
            self.fonts = _hershey()
        else:
            self.bank = glyph_bank(training_chars(n_chars), size=size)

    def one(self) -> np.ndarray:
        rng = self.rng
        for _ in range(10):
            if self.phase == 1:
                if self.fonts is not None and rng.random() < 0.5:
                    img = hershey_drawing(self.fonts, rng, self.size)
                else:
                    img = bezier_sketch(rng, self.size)
            else:
                img = _augment(self.bank[int(rng.integers(len(self.bank)))], rng, self.size)
            if (img > 127).mean() > 0.005:
                break
        return img.astype(np.float32) / 255.0

    def batch(self, bsz: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        tgt = np.stack([self.one() for _ in range(bsz)])  # (B, H, W)
        dt = np.stack([self._dt(t) for t in tgt])  # (B, H, W)
        cur = random_ink_points(tgt, self.rng)  # (B, 2)
        return tgt[:, None], dt[:, None], cur
