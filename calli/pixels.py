"""Raster primitives of the decompose path that need neither ``scipy.ndimage`` nor the
``skimage.morphology`` package.

Importing ``skimage.morphology`` pulls in ``scipy.ndimage`` and ``scipy.spatial``: about 0.6 s
before the first glyph, a third of a one-glyph ``calli decompose`` and the largest part of a
batch's start-up. The decompose path used four things from them; each is here, computing the
same values (tests compare them with scipy's and scikit-image's on random and benchmark
images):

- :func:`skeletonize`: scikit-image's 2-D Zhang–Suen thinning, its Cython function loaded on
  its own (the public ``skimage.morphology.skeletonize`` where that is not possible);
- :func:`components`: ``scipy.ndimage.label`` with 8-connectivity, labels numbered by their
  first pixel in row-major order as scipy numbers them, plus ``find_objects``' boxes, from
  OpenCV's connected components;
- :func:`neighbour_count`: each pixel's count of 8-neighbours set;
- :func:`bilinear`: ``scipy.ndimage.map_coordinates(..., order=1, mode="nearest")``.
"""

from __future__ import annotations

import functools

import numpy as np

_THINNING = "skimage.morphology._skeletonize_various_cy"
_FAILED: list[bool] = []  # set when the private function refused a call: use the public one


@functools.cache
def _thinning():
    """scikit-image's Zhang–Suen thinning (its ``_fast_skeletonize``), loaded without the
    ``skimage.morphology`` package; None where that module cannot be found or loaded."""
    import importlib.util
    import sys
    from pathlib import Path

    module = sys.modules.get(_THINNING)
    if module is None:
        try:
            import skimage

            folder = Path(skimage.__file__).parent / "morphology"
            (path,) = folder.glob("_skeletonize_various_cy.*")
            spec = importlib.util.spec_from_file_location(_THINNING, path)
            module = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(module)
        except Exception:  # another layout or build of scikit-image: use its public function
            return None
    return getattr(module, "_fast_skeletonize", None)


def window(mask: np.ndarray, margin: int) -> tuple[slice, slice] | None:
    """The rows and columns that hold the mask's set pixels, widened by ``margin`` on each side
    (within the image); None for an empty mask. Operations that look only at a pixel's
    neighbours within ``margin`` give the same result on this window, pasted back, as on the
    whole image, for less work: a glyph fills about seven tenths of its canvas."""
    mask = np.asarray(mask, bool)
    rows = np.flatnonzero(mask.any(axis=1))
    if not len(rows):
        return None
    cols = np.flatnonzero(mask.any(axis=0))
    h, w = mask.shape
    return (
        slice(max(int(rows[0]) - margin, 0), min(int(rows[-1]) + margin + 1, h)),
        slice(max(int(cols[0]) - margin, 0), min(int(cols[-1]) + margin + 1, w)),
    )


def skeletonize(mask: np.ndarray) -> np.ndarray:
    """``skimage.morphology.skeletonize`` of a 2-D mask (bool, the same pixels). Thinning
    looks at 3×3 neighbourhoods, so it runs on the ink's :func:`window` with a 1-px margin."""
    mask = np.asarray(mask, bool)
    win = window(mask, 1)
    out = np.zeros(mask.shape, bool)
    if win is not None:
        out[win] = _skeletonize(mask[win])
    return out


def _skeletonize(mask: np.ndarray) -> np.ndarray:
    thin = None if _FAILED else _thinning()
    if thin is not None:
        try:
            return np.asarray(thin(np.asarray(mask).astype(bool, order="C", copy=False)), bool)
        except (TypeError, ValueError):  # a scikit-image whose private function changed
            _FAILED.append(True)
    from skimage.morphology import skeletonize as public

    return public(mask)


def components(mask: np.ndarray) -> tuple[np.ndarray, list[tuple[slice, slice]]]:
    """8-connected components of a 2-D mask: the label image (int32, 0 off the mask, 1… in
    the order of each component's first pixel in row-major order) and each label's box
    (rows, columns), as ``scipy.ndimage.label(mask, np.ones((3, 3)))`` and ``find_objects``
    give them."""
    import cv2

    full = np.asarray(mask, bool)
    win = window(full, 0)  # components lie inside the ink's window, in the same raster order
    if win is None:
        return np.zeros(full.shape, np.int32), []
    src = np.ascontiguousarray(full[win], dtype=np.uint8)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(src, connectivity=8, ltype=_ltype(src))
    flat = lab.ravel()
    on = np.flatnonzero(flat)
    found, at = np.unique(flat[on], return_index=True)  # each label's first pixel: on[at]
    order = found[np.argsort(on[at], kind="stable")]  # OpenCV's labels, in scipy's order
    renumber = np.zeros(n, np.int32)
    renumber[order] = np.arange(1, len(order) + 1, dtype=np.int32)
    x, y, w, h = (stats[order, k] for k in range(4))
    r0, c0 = win[0].start, win[1].start
    boxes = [
        (slice(int(y0) + r0, int(y0 + hh) + r0), slice(int(x0) + c0, int(x0 + ww) + c0))
        for x0, y0, ww, hh in zip(x, y, w, h, strict=True)
    ]
    out = np.zeros(full.shape, np.int32)
    out[win] = renumber[lab]
    return out, boxes


def labels(mask: np.ndarray, connectivity: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Connected components of a 2-D mask in OpenCV's numbering (0 off the mask), and the
    number of pixels of each label: (H, W) labels, (count,) sizes. No boxes: OpenCV's
    statistics cost several times its labelling."""
    import cv2

    src = np.ascontiguousarray(mask, dtype=np.uint8)
    n, lab = cv2.connectedComponents(src, connectivity=connectivity, ltype=_ltype(src))
    return lab, np.bincount(lab.ravel(), minlength=n)


def _ltype(img: np.ndarray) -> int:
    """16-bit labels where they hold every component the image can have (at most one in two
    pixels, plus the background): OpenCV labels into them over twice as fast."""
    import cv2

    return cv2.CV_16U if img.size <= 2 * (2**16 - 2) else cv2.CV_32S


def neighbour_count(mask: np.ndarray) -> np.ndarray:
    """For every pixel, how many of its 8 neighbours are set (uint8; off the image counts 0):
    0 beyond a pixel of the set ones' :func:`window`, so only that window is counted."""
    mask = np.asarray(mask, bool)
    full = np.zeros(mask.shape, np.uint8)
    win = window(mask, 1)
    if win is None:
        return full
    m = np.pad(mask[win], 1).astype(np.uint8)
    h, w = m.shape[0] - 2, m.shape[1] - 2
    out = full[win]  # a view: the counts go straight into the whole image
    for dr in (0, 1, 2):
        for dc in (0, 1, 2):
            if dr != 1 or dc != 1:
                out += m[dr : dr + h, dc : dc + w]
    return full


def bilinear(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``img`` at the points (x, y) in pixel indices, interpolated linearly, with points beyond
    the edges taking the edge's values: what ``map_coordinates(img, [y, x], order=1,
    mode="nearest")`` gives (in float64, summed in the same order, to the last bit; then in
    ``img``'s dtype)."""
    out_dtype = img.dtype
    img = np.asarray(img, np.float64)
    h, w = img.shape
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    x0, y0 = np.floor(x), np.floor(y)
    tx, ty = x - x0, y - y0
    x0, y0 = x0.astype(np.intp), y0.astype(np.intp)
    xa, xb = np.clip(x0, 0, w - 1), np.clip(x0 + 1, 0, w - 1)
    ya, yb = np.clip(y0, 0, h - 1), np.clip(y0 + 1, 0, h - 1)
    v = img[ya, xa] * (1 - ty) * (1 - tx)
    v = v + img[ya, xb] * (1 - ty) * tx
    v = v + img[yb, xa] * ty * (1 - tx)
    v = v + img[yb, xb] * ty * tx
    return v if out_dtype == np.float64 else v.astype(out_dtype)
