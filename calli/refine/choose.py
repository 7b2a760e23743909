"""Refine's guard: stroke by stroke, keep a policy's poses only where they raise the glyph's IoU,
measured on exactly what is written.

The ink is drawn as :func:`calli.render.ink` draws it (the tool's footprints and the hulls of
consecutive ones, on a supersampled canvas, a pixel counting as ink when at least half covered)
and compared with the glyph's mask as :func:`calli.refine.infer.iou` compares it, so the
IoU :func:`choose` returns is the one the written trajectory scores, to the last bit. Each stroke
is drawn once per candidate, in its own window; a choice then changes only the pixels of that
window, so trying a stroke costs its window alone.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from calli.utensils import Utensil

_SHIFT = 4  # cv2 sub-pixel bits, as calli.render
_ONE = 1 << _SHIFT


def supersampling(h: int, w: int) -> int:
    """calli.render's supersampling factor for a canvas of h × w px."""
    return 4 if max(h, w) <= 2048 else 2 if max(h, w) <= 4096 else 1


class _Ink:
    """One stroke drawn on a window of the supersampled canvas: top-left (y0, x0), ss-aligned,
    and the 0/1 mask (uint8) of the window; None for no ink."""

    def __init__(self, tool: Utensil, poses: np.ndarray, canvas_w: int, big: tuple, ss: int):
        self.y0 = self.x0 = 0
        self.m: np.ndarray | None = None
        shapes, prev = [], None
        for x, y, r, th in np.asarray(poses, float):  # as calli.render._draw_footprints
            poly = tool.polygon(x * ss - 0.5, y * ss - 0.5, r * ss, th, canvas_w * ss)
            shape = (
                poly
                if prev is None
                else cv2.convexHull(np.vstack([prev, poly]).astype(np.float32))[:, 0]
            )
            shapes.append(np.round(shape * _ONE).astype(np.int32))
            prev = poly
        if not shapes:
            return
        allp = np.vstack(shapes)
        lo = (allp.min(0) >> _SHIFT) - 1
        hi = (allp.max(0) >> _SHIFT) + 2
        x0, y0 = max(int(lo[0]) // ss * ss, 0), max(int(lo[1]) // ss * ss, 0)
        x1 = min(-(-int(hi[0]) // ss) * ss, big[1])
        y1 = min(-(-int(hi[1]) // ss) * ss, big[0])
        if x1 <= x0 or y1 <= y0:
            return
        m = np.zeros((y1 - y0, x1 - x0), np.uint8)
        off = np.array([x0 << _SHIFT, y0 << _SHIFT], np.int32)
        for pts in shapes:
            cv2.fillConvexPoly(m, pts - off, 1, cv2.LINE_8, _SHIFT)
        self.y0, self.x0, self.m = y0, x0, m

    def box(self) -> tuple[int, int, int, int] | None:
        if self.m is None:
            return None
        return self.y0, self.x0, self.y0 + self.m.shape[0], self.x0 + self.m.shape[1]

    def add_to(self, count: np.ndarray) -> None:
        if self.m is not None:
            y0, x0, y1, x1 = self.box()
            count[y0:y1, x0:x1] += self.m


def _union(a, b):
    boxes = [x for x in (a, b) if x is not None]
    if not boxes:
        return None
    return (
        min(b[0] for b in boxes),
        min(b[1] for b in boxes),
        max(b[2] for b in boxes),
        max(b[3] for b in boxes),
    )


def _covered(big4: np.ndarray, ss: int) -> np.ndarray:
    """Whole pixels at least half covered, from a 0/1 supersampled mask (calli.render.ink > 0.5)."""
    img = big4.astype(np.uint8) * 255
    if ss == 1:
        return img >= 128
    h, w = img.shape[0] // ss, img.shape[1] // ss
    return cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA) >= 128


def choose(
    tool: Utensil,
    mask: np.ndarray,
    base: Sequence[np.ndarray],
    cand: Sequence[np.ndarray],
) -> tuple[list[np.ndarray], float, float]:
    """For each stroke, in order, the candidate's poses where they raise the IoU of the whole
    writing with ``mask`` (H, W), the others as chosen so far; else the base poses.

    Returns (poses per stroke, IoU of the base writing, IoU of the chosen writing). The second
    is never below the first: each accepted change raises the IoU.
    """
    h, w = mask.shape
    ss = supersampling(h, w)
    big = (h * ss, w * ss)
    count = np.zeros(big, np.uint16)  # strokes inking each supersampled pixel
    inks = [_Ink(tool, p, w, big, ss) for p in base]
    for ink in inks:
        ink.add_to(count)
    cov = _covered(count > 0, ss)
    inter, union = int((cov & mask).sum()), int((cov | mask).sum())
    start = inter / union if union else 1.0
    chosen = list(base)
    for k, poses in enumerate(cand):
        if poses is base[k] or (
            np.shape(poses) == np.shape(base[k]) and np.array_equal(poses, base[k])
        ):
            continue
        new = _Ink(tool, poses, w, big, ss)
        win = _union(inks[k].box(), new.box())
        if win is None:
            continue
        y0, x0, y1, x1 = win
        sl = (slice(y0, y1), slice(x0, x1))
        sl1 = (slice(y0 // ss, y1 // ss), slice(x0 // ss, x1 // ss))
        here = count[sl].copy()
        before = _covered(here > 0, ss)
        _shift(here, inks[k], y0, x0, -1)
        _shift(here, new, y0, x0, 1)
        after = _covered(here > 0, ss)
        g = mask[sl1]
        i2 = inter - int((before & g).sum()) + int((after & g).sum())
        u2 = union - int((before | g).sum()) + int((after | g).sum())
        if i2 * max(union, 1) > inter * max(u2, 1):  # i2 / u2 > inter / union, exactly
            count[sl] = here
            inter, union = i2, u2
            inks[k] = new
            chosen[k] = poses
    return chosen, start, inter / union if union else 1.0


def _shift(window: np.ndarray, ink: _Ink, y0: int, x0: int, sign: int) -> None:
    """Add (sign 1) or remove (-1) a stroke's ink on a window whose top-left is (y0, x0)."""
    if ink.m is None:
        return
    ys, xs = ink.y0 - y0, ink.x0 - x0
    h, w = ink.m.shape
    part = window[ys : ys + h, xs : xs + w]
    if sign > 0:
        part += ink.m
    else:
        part -= ink.m
