"""Refine's guard: stroke by stroke, keep a policy's poses only where they raise the glyph's IoU,
measured on exactly what is written.

The ink is drawn as :func:`calli.render.ink` draws it (the tool's footprints and the hulls of
consecutive ones, on a supersampled canvas, a pixel counting as ink when at least half covered)
and compared with the glyph's mask as :func:`calli.refine.infer.iou` compares it, so the
IoU :func:`choose` returns is the one the written trajectory scores, to the last bit. Each stroke
is drawn once per candidate, in its own window; a choice then changes only the pixels of that
window, so trying a stroke costs its window alone (:class:`Writing`, also used to search for
the best residual actions directly, scripts/refine_headroom.py).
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

    def __init__(
        self,
        tool: Utensil,
        poses: np.ndarray,
        canvas_w: int,
        big: tuple,
        ss: int,
        cache: dict | None = None,
    ):
        self.y0 = self.x0 = 0
        self.m: np.ndarray | None = None
        shapes, prev, last = [], None, None
        for pose in np.asarray(poses, float).tolist():  # as render._draw_footprints
            pose = tuple(pose)
            # ``cache``: pose → footprint, (previous pose, pose) → fixed-point outline
            poly = cache.get(pose) if cache is not None else None
            if poly is None:
                x, y, r, th = pose
                poly = tool.polygon(x * ss - 0.5, y * ss - 0.5, r * ss, th, canvas_w * ss)
                if cache is not None:
                    cache[pose] = poly
            key = (last, pose)
            shape = cache.get(key) if cache is not None else None
            if shape is None:
                hull = (
                    poly
                    if prev is None
                    else cv2.convexHull(np.concatenate((prev, poly)).astype(np.float32))[:, 0]
                )
                shape = np.round(hull * _ONE).astype(np.int32)
                if cache is not None:
                    cache[key] = shape
            shapes.append(shape)
            prev, last = poly, pose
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


class Writing:
    """The whole writing of a glyph, stroke by stroke, and its exact IoU with ``mask`` (H, W);
    a stroke's poses can be tried (:meth:`iou_with`) and changed (:meth:`set`) at the cost of
    that stroke's window."""

    def __init__(
        self,
        tool: Utensil,
        mask: np.ndarray,
        poses: Sequence[np.ndarray],
        keep_drawn: bool = False,
    ):
        self.tool, self.mask = tool, mask
        h, w = mask.shape
        self.ss = supersampling(h, w)
        self.big = (h * self.ss, w * self.ss)
        self.count = np.zeros(self.big, np.uint16)  # strokes inking each supersampled pixel
        self.poses = list(poses)
        # with keep_drawn, the footprints and outlines drawn so far: a search redraws many
        self.cache: dict | None = {} if keep_drawn else None
        self.inks = [self._ink(p) for p in self.poses]
        box = None
        for ink in self.inks:
            ink.add_to(self.count)
            box = _union(box, ink.box())
        # Outside the inks' box (ss-aligned) nothing is covered: count only inside it.
        self.inter, self.union = 0, int(mask.sum())
        if box is not None:
            y0, x0, y1, x1 = box
            cov = _covered(self.count[y0:y1, x0:x1] > 0, self.ss)
            g = mask[y0 // self.ss : y1 // self.ss, x0 // self.ss : x1 // self.ss]
            self.inter = int((cov & g).sum())
            self.union += int((cov & ~g).sum())

    def _ink(self, poses: np.ndarray) -> _Ink:
        if self.cache is not None and len(self.cache) > 200_000:
            self.cache.clear()
        return _Ink(self.tool, poses, self.mask.shape[1], self.big, self.ss, self.cache)

    @property
    def iou(self) -> float:
        return self.inter / self.union if self.union else 1.0

    def _try(self, k: int, poses: np.ndarray):
        new = self._ink(poses)
        win = _union(self.inks[k].box(), new.box())
        if win is None:
            return new, None, self.inter, self.union
        y0, x0, y1, x1 = win
        ss = self.ss
        sl = (slice(y0, y1), slice(x0, x1))
        here = self.count[sl].copy()
        before = _covered(here > 0, ss)
        _shift(here, self.inks[k], y0, x0, -1)
        _shift(here, new, y0, x0, 1)
        after = _covered(here > 0, ss)
        g = self.mask[y0 // ss : y1 // ss, x0 // ss : x1 // ss]
        inter = self.inter - int((before & g).sum()) + int((after & g).sum())
        union = self.union - int((before | g).sum()) + int((after | g).sum())
        return new, (sl, here), inter, union

    def iou_with(self, k: int, poses: np.ndarray) -> float:
        """The IoU were stroke ``k`` written with ``poses`` instead (nothing changes)."""
        _, _, inter, union = self._try(k, poses)
        return inter / union if union else 1.0

    def set(self, k: int, poses: np.ndarray, only_if_better: bool = False) -> bool:
        """Write stroke ``k`` with ``poses`` (with ``only_if_better``: only where the IoU rises,
        compared exactly as fractions); whether it changed."""
        new, patch, inter, union = self._try(k, poses)
        if only_if_better and not inter * max(self.union, 1) > self.inter * max(union, 1):
            return False
        if patch is not None:
            self.count[patch[0]] = patch[1]
        self.inter, self.union = inter, union
        self.inks[k], self.poses[k] = new, poses
        return True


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
    writing = Writing(tool, mask, base)
    start = writing.iou
    for k, poses in enumerate(cand):
        same = np.shape(poses) == np.shape(base[k]) and np.array_equal(poses, base[k])
        if not same:
            writing.set(k, poses, only_if_better=True)
    return writing.poses, start, writing.iou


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
