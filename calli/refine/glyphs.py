"""What CalliEnv writes on: a glyph's coarse strokes sampled into points, its mask, its
contour distance and the territory of each stroke; and synthetic glyphs for tests.

The environment itself (:mod:`calli.refine.env`) reads these; nothing here knows the RL.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import cv2
import numpy as np

from calli.formats import Strokes, decode_glyph
from calli.geometry import STAMP_SHIFT, resample_polyline, sample_stroke


def stroke_samples(strokes: Strokes, step_px: float, extend: int = 0) -> list[np.ndarray]:
    """Points (N, 3: x, y, full width px) of each coarse stroke with segments, ``step_px``
    apart, with ``extend`` points extrapolated past each end (at the end's width). The env
    writes from these and :func:`calli.refine.infer.unrefined` writes them as they are, so the
    zero action is exactly the unrefined writing."""
    out = []
    for st in strokes.strokes:
        if not st.segments:
            continue
        xy = resample_polyline(sample_stroke(st, step_px=1.0), step_px)
        if len(xy) == 1:
            xy = np.vstack([xy, xy + [0.5, 0.0, 0.0]])
        for _ in range(extend):
            d0, d1 = xy[0, :2] - xy[1, :2], xy[-1, :2] - xy[-2, :2]
            n0, n1 = np.hypot(*d0), np.hypot(*d1)
            head = np.r_[xy[0, :2] + d0 / max(n0, 1e-6) * step_px, xy[0, 2]]
            tail = np.r_[xy[-1, :2] + d1 / max(n1, 1e-6) * step_px, xy[-1, 2]]
            xy = np.vstack([head, xy, tail])
        out.append(xy)
    return out


def directions(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit directions (N, 2) from P_{i-1} to P_{i+1}, and the signed curvature (N,):
    sin(turn / 2), positive when the stroke turns toward the across-offset axis (−v_y, v_x),
    0 at the ends."""
    d = np.gradient(xy, axis=0)
    v = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    rho = np.zeros(len(xy))
    if len(xy) > 2:
        a, b = xy[1:-1] - xy[:-2], xy[2:] - xy[1:-1]
        cos = (a * b).sum(1) / np.maximum(
            np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-9
        )
        side = np.sign(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])  # b · (−a_y, a_x)
        rho[1:-1] = side * np.sqrt(np.clip((1 - cos) / 2, 0, 1))
    return v, rho


@dataclass
class Glyph:
    """A glyph prepared once for many episodes: mask, contour distance, points, territories
    (computed when first asked for: refinement at inference needs none)."""

    mask: np.ndarray  # (H, W) bool, True = ink
    dist: np.ndarray  # (H, W) float32, px to the nearest background pixel
    points: list[np.ndarray]  # per stroke (N, 2) px
    canvas_w: int
    widths: list[np.ndarray] = field(default_factory=list)  # per stroke (N,): the coarse width
    # per (tool, max_offset): the zero-action ink of every stroke, for scope="glyph" (see CalliEnv)
    context: dict = field(default_factory=dict, repr=False)

    @cached_property
    def territory(self) -> np.ndarray:
        """(H, W) int16: the index of the nearest stroke on ink, -1 elsewhere."""
        return territories(self.mask, self.points)

    @classmethod
    def from_strokes(
        cls,
        strokes: Strokes,
        step_px: float | None = None,
        extend: int = 0,
        mask: np.ndarray | None = None,
    ) -> Glyph:
        """``mask``: the glyph's ink, when the caller has decoded it already."""
        if mask is None:
            if strokes.glyph_png is None:
                raise ValueError("the strokes carry no glyph image; refinement needs the glyph")
            mask = decode_glyph(strokes.glyph_png)
        w = strokes.canvas.width_px
        if mask.shape != (strokes.canvas.height_px, w):
            mask = (
                cv2.resize(
                    mask.astype(np.uint8),
                    (w, strokes.canvas.height_px),
                    interpolation=cv2.INTER_NEAREST,
                )
                > 0
            )
        step = step_px if step_px is not None else 4.0 * w / 256
        xyw = stroke_samples(strokes, step, extend)
        pts = [p[:, :2] for p in xyw]
        return cls(mask, contour_distance(mask), pts, w, [p[:, 2] for p in xyw])


def trim_off_ink(poses: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Drop end poses whose centre is off the ink: they would only add ink outside the glyph."""
    h, w = dist.shape
    xi = np.clip(np.round(poses[:, 0]).astype(int), 0, w - 1)
    yi = np.clip(np.round(poses[:, 1]).astype(int), 0, h - 1)
    inside = np.flatnonzero(dist[yi, xi] >= 1.0)
    if len(inside) == 0:
        return poses
    lo, hi = int(inside[0]), int(inside[-1]) + 1
    if hi - lo < 2:
        return poses
    return poses[lo:hi]


def contour_distance(mask: np.ndarray) -> np.ndarray:
    return cv2.distanceTransform(mask.astype(np.uint8), cv2.DIST_L2, 5).astype(np.float32)


def territories(mask: np.ndarray, points: Sequence[np.ndarray]) -> np.ndarray:
    """Each ink pixel's nearest coarse stroke (by its centreline), -1 off the ink."""
    h, w = mask.shape
    lab = np.zeros((h, w), np.int32)
    for k in range(len(points) - 1, -1, -1):
        p = np.round(points[k] * (1 << STAMP_SHIFT)).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(lab, [p], False, k + 1, 1, cv2.LINE_8, STAMP_SHIFT)
    out = np.full((h, w), -1, np.int16)
    if lab.max() == 0:
        return out
    _, labels = cv2.distanceTransformWithLabels(
        (lab == 0).astype(np.uint8), cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL
    )
    zero = lab == 0
    owner = np.zeros(labels.max() + 1, np.int32)
    owner[labels[~zero]] = lab[~zero]  # label id of each centreline pixel → its stroke
    out[mask] = owner[labels[mask]] - 1
    return out


def bilinear(img: np.ndarray, x: float, y: float) -> float:
    h, w = img.shape
    x, y = min(max(x, 0.0), w - 1.001), min(max(y, 0.0), h - 1.001)
    x0, y0 = int(x), int(y)
    fx, fy = x - x0, y - y0
    # in float64 whatever x and y are (a float32 image times a Python float stays float32)
    p00, p01 = float(img[y0, x0]), float(img[y0, x0 + 1])
    p10, p11 = float(img[y0 + 1, x0]), float(img[y0 + 1, x0 + 1])
    a = p00 * (1 - fx) + p01 * fx
    b = p10 * (1 - fx) + p11 * fx
    return float(a * (1 - fy) + b * fy)


def synthetic_glyphs(n: int, seed: int = 0, size: int = 256) -> list[Strokes]:
    """Random glyphs with imperfect coarse strokes, for tests and development.

    The glyph is 1–4 random Bézier strokes rendered with their widths; the coarse strokes are
    the same centrelines jittered, shortened at both ends by about half a width (as a skeleton
    is) and occasionally broken in two (a false break).
    """
    from calli.formats import Canvas, Provenance, Segment, Stroke, encode_glyph
    from calli.render import ink

    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        true, coarse = [], []
        for _ in range(int(rng.integers(1, 5))):
            p0 = rng.uniform(0.2, 0.8, 2) * size
            p2 = np.clip(p0 + rng.normal(0, 0.3, 2) * size, 0.1 * size, 0.9 * size)
            p1 = (p0 + p2) / 2 + rng.normal(0, 0.08, 2) * size
            w0, w1 = rng.uniform(0.03, 0.09, 2) * size
            true.append(Stroke((Segment(tuple(p0), tuple(p1), tuple(p2), w0, w1),)))
            xy = resample_polyline(sample_stroke(true[-1], 1.0), 1.0)
            cut = max(1, int(min(w0, w1) / 2))
            xy = xy[cut:-cut] if len(xy) > 2 * cut + 4 else xy
            xy[:, :2] += rng.normal(0, 1.5, 2)
            xy[:, 2] *= rng.uniform(0.7, 1.3)
            parts = [xy]
            if len(xy) > 40 and rng.random() < 0.25:
                c = int(rng.integers(15, len(xy) - 15))
                parts = [xy[: c - 3], xy[c + 3 :]]
            from calli.geometry import polyline_to_stroke

            coarse += [polyline_to_stroke(q[:, :2], q[:, 2], tol_px=1.0) for q in parts]
        canvas = Canvas(size, size)
        mask = ink(Strokes(canvas, tuple(true))) > 0.5
        out.append(Strokes(canvas, tuple(coarse), encode_glyph(mask), Provenance("synthetic")))
    return out


def training_glyphs(
    decompose: Callable[[np.ndarray], Strokes],
    manifest: str = "train_1000",
    limit: int | None = None,
    font: str = "kaiti",
    cache: str | Path | None = None,
) -> list[Strokes]:
    """Coarse strokes of the manifest's glyphs, as a decomposer gives them.

    Training never sees ground-truth medians: each character is rendered from the font and
    decomposed by ``decompose(grey) -> Strokes`` (the shipped policies: learned+fit, the default).
    Results are cached as calli.strokes files in ``cache`` (default: none).
    """
    from calli.fonts import render_char
    from calli.formats import dumps, load, loads
    from calli.io import write_atomic
    from calli.resources import data_dir
    from calli.sources import ensure_font

    chars = (data_dir() / "manifests" / f"{manifest}.txt").read_text(encoding="utf-8").split()
    chars = chars[:limit] if limit is not None else chars
    folder = Path(cache) if cache is not None else None
    if folder is not None:
        folder.mkdir(parents=True, exist_ok=True)
    font_path = ensure_font(font)
    out = []
    for ch in chars:
        f = folder / f"U+{ord(ch):04X}.json" if folder is not None else None
        if f is not None and f.is_file():
            out.append(load(f))
            continue
        grey = render_char(font_path, ch, 256).astype(np.float32) / 255.0
        s = decompose(grey)
        if f is not None:
            text = dumps(s)
            write_atomic(f, text)
            # what a later run reads back (its floats as written): a first run and a resumed
            # one then train on the same strokes, and find the same cached searches
            s = loads(text)
        out.append(s)
    return [s for s in out if s.strokes and s.glyph_png is not None]
