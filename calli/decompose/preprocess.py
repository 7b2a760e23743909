"""Preprocessing shared by every decompose method: any glyph image → a square working mask.

Steps, and why:

1. **Grey.** Accept (H, W) grey (float in [0, 1] or uint8), (H, W, 3) RGB or (H, W, 4) RGBA
   (alpha composited on white, like :func:`calli.io.read_image`), of any size.
2. **Refuse nothing-to-see images.** If the darkest and lightest pixels are within 0.1 the
   image has no contrast: "blank" when it is light, "all ink" when it is dark. Fewer than
   ``MIN_INK_PX`` ink pixels after binarising is also "blank".
3. **Binarise with Otsu** on 256 grey levels. The threshold splits the pixels into a dark and a
   light class.
4. **Polarity.** Ink is whichever class the border is *not*: the frame of width
   ``max(1, min(H, W) // 50)`` px votes, and a class holding at least 60% of it is the
   background. When the frame is split closer than that (the glyph touches the edges), the
   majority class of the whole image is the background. Dark-on-light and light-on-dark both
   work; the ink strength ``s = (g − background mean) / (ink mean − background mean)``, clipped
   to [0, 1], keeps the anti-aliasing for step 5 (``s = 0.5`` is Otsu's cut).
5. **Crop and scale.** Take the ink's bounding box, grow it to a square with ``margin`` (a
   fraction of its side) on every side, pad outside the image with background, and resample the
   ink strength to ``size × size`` (area averaging when shrinking, bilinear when enlarging); the
   working mask is ``s >= 0.5``. Every method then sees glyphs at one scale with one margin.
6. **Map back.** :class:`Affine` maps working px to input px; :func:`map_strokes_back` applies
   it to strokes, widths included. Coordinates are continuous px, as calli's renderer and the
   benchmark's ground truth use them: pixel (row i, column j) covers x in [j, j + 1) and
   y in [i, i + 1), so its centre is (j + 0.5, i + 0.5). cv2's resize follows the same rule,
   which makes the map a plain scale and offset.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from calli.errors import InputError
from calli.formats import Canvas, Segment, Stroke, Strokes

WORK_SIZE = 256
MARGIN = 0.06
MIN_INK_PX = 4
BORDER_VOTE = 0.6


@dataclass(frozen=True)
class Affine:
    """Working px → input px: ``x_in = scale·x_work + dx``, ``y_in = scale·y_work + dy``."""

    scale: float  # input px per working px
    dx: float
    dy: float

    def to_input(self, xy) -> np.ndarray:
        p = np.asarray(xy, float)
        return p * self.scale + np.array([self.dx, self.dy])

    def to_work(self, xy) -> np.ndarray:
        p = np.asarray(xy, float)
        return (p - np.array([self.dx, self.dy])) / self.scale


@dataclass(frozen=True)
class Prepared:
    """A glyph ready for decomposition."""

    mask: np.ndarray  # (size, size) bool, True = ink, in working px
    ink: np.ndarray  # (H, W) bool, True = ink, at the input's resolution
    transform: Affine  # working px → input px
    canvas: Canvas  # the input's size
    dark_ink: bool  # True when the input was dark ink on a light ground


def to_grey(image: np.ndarray) -> np.ndarray:
    """Float grey (H, W) in [0, 1] from grey, RGB or RGBA (on white), float or uint8."""
    a = np.asarray(image)
    if a.dtype == bool:
        a = (~a).astype(np.float32)  # a boolean array is an ink mask
    elif np.issubdtype(a.dtype, np.integer):
        a = a.astype(np.float32) / (65535.0 if a.max(initial=0) > 255 else 255.0)
    else:
        a = a.astype(np.float32)
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if a.ndim == 3 and a.shape[2] in (3, 4):
        rgb = a[:, :, :3]
        if a.shape[2] == 4:
            alpha = a[:, :, 3:4]
            rgb = rgb * alpha + (1.0 - alpha)
        a = rgb @ np.array([0.299, 0.587, 0.114], np.float32)
    if a.ndim != 2:
        raise InputError(f"expected a grey, RGB or RGBA image, got an array of shape {a.shape}")
    if a.shape[0] < 2 or a.shape[1] < 2:
        raise InputError(f"the image is {a.shape[1]}×{a.shape[0]} px: too small to hold a glyph")
    if not np.isfinite(a).all():
        raise InputError("the image holds NaN or infinite values")
    return np.clip(a, 0.0, 1.0)


def _otsu(grey: np.ndarray) -> float:
    import cv2

    g8 = np.round(grey * 255).astype(np.uint8)
    t, _ = cv2.threshold(g8, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    return (float(t) + 0.5) / 255.0  # cv2 puts pixels <= t in the dark class


def ink_strength(grey: np.ndarray) -> tuple[np.ndarray, bool]:
    """Ink strength in [0, 1] (0.5 = Otsu's cut) and whether the ink is dark."""
    if float(grey.max() - grey.min()) < 0.1:
        what = "blank (no ink)" if grey.mean() >= 0.5 else "all ink (no background)"
        raise InputError(f"the image is {what}: nothing to decompose")
    t = _otsu(grey)
    dark = grey < t
    h, w = grey.shape
    b = max(1, min(h, w) // 50)
    frame = np.concatenate(
        [dark[:b].ravel(), dark[-b:].ravel(), dark[:, :b].ravel(), dark[:, -b:].ravel()]
    )
    dark_frame = frame.mean()
    if dark_frame <= 1 - BORDER_VOTE:
        dark_ink = True
    elif dark_frame >= BORDER_VOTE:
        dark_ink = False
    else:
        dark_ink = dark.mean() < 0.5
    ink_mean = grey[dark].mean() if dark_ink else grey[~dark].mean()
    bg_mean = grey[~dark].mean() if dark_ink else grey[dark].mean()
    s = np.clip((grey - bg_mean) / (ink_mean - bg_mean), 0.0, 1.0).astype(np.float32)
    return s, dark_ink


def prepare(image: np.ndarray, size: int = WORK_SIZE, margin: float = MARGIN) -> Prepared:
    """Binarise, crop to the ink with a margin and scale into a ``size`` square (see module)."""
    import cv2

    grey = to_grey(image)
    s, dark_ink = ink_strength(grey)
    ink = s >= 0.5
    if ink.sum() < MIN_INK_PX:
        raise InputError(f"the image is blank: fewer than {MIN_INK_PX} ink pixels")
    if ink.mean() > 0.98:
        raise InputError("the image is all ink: no background around the glyph")
    ys, xs = np.nonzero(ink)
    x0, x1, y0, y1 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1  # corner coordinates
    side = max(x1 - x0, y1 - y0)
    side = int(np.ceil(side * (1 + 2 * margin))) + 2
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    ox, oy = int(np.floor(cx - side / 2)), int(np.floor(cy - side / 2))
    h, w = grey.shape
    crop = np.zeros((side, side), np.float32)
    sx0, sy0 = max(ox, 0), max(oy, 0)
    sx1, sy1 = min(ox + side, w), min(oy + side, h)
    crop[sy0 - oy : sy1 - oy, sx0 - ox : sx1 - ox] = s[sy0:sy1, sx0:sx1]
    interp = cv2.INTER_AREA if side > size else cv2.INTER_LINEAR
    work = cv2.resize(crop, (size, size), interpolation=interp)
    k = side / size  # continuous px: x_in = ox + x_work·side/size
    transform = Affine(k, float(ox), float(oy))
    return Prepared(work >= 0.5, ink, transform, Canvas(w, h), dark_ink)


def map_stroke(stroke: Stroke, transform: Affine) -> Stroke:
    """:meth:`Affine.to_input` of every point, in plain floats (the same products and sums)."""
    k, dx, dy = float(transform.scale), float(transform.dx), float(transform.dy)

    def at(p) -> tuple[float, float]:
        return (float(p[0]) * k + dx, float(p[1]) * k + dy)

    return Stroke(
        tuple(
            Segment(at(sg.p0), at(sg.p1), at(sg.p2), float(sg.w0) * k, float(sg.w1) * k)
            for sg in stroke.segments
        )
    )


def map_strokes_back(strokes: Strokes, transform: Affine, canvas: Canvas) -> Strokes:
    """Strokes in working px → the same strokes in the input's px, on the input's canvas."""
    return replace(
        strokes, canvas=canvas, strokes=tuple(map_stroke(s, transform) for s in strokes.strokes)
    )
