"""Strokes → hanzi-writer character data, so any font's glyphs animate and quiz in hanzi-writer.

hanzi-writer (https://hanziwriter.org) reads one JSON object per character::

    {"strokes": ["M 531 651 L … Z", …], "medians": [[[x, y], …], …]}

``strokes`` are SVG path outlines of each stroke, ``medians`` the centreline each stroke is drawn
along (its animation and quiz path), in writing order, in a 1024-unit box with **y up** from −124
to 900. This module writes that from calli strokes:

* **The box.** The strokes' canvas, centred in a square of its longer side, is the box:
  ``X = (x + ox)·1024/S``, ``Y = 900 − (y + oy)·1024/S``. A glyph rendered by calli from a font
  (em box on a square canvas) therefore lands where the font put it, and one rendered the way
  calli's benchmark renders Arphic fonts lands exactly on hanzi-writer-data's own box.
* **Outlines from the glyph's ink, split by stroke.** The ink is the strokes file's embedded
  glyph (or, without one, the strokes drawn by :func:`calli.render.ink`), upsampled ``SUPER``×
  and blurred by ``SMOOTH_PX``, so that edges are smooth rather than pixel stairs. Stroke k owns
  the ink inside its own drawn footprint grown by ``GROW_PX``, plus the ink that no footprint
  reaches and that lies nearest to it (distance to its centreline less its half width).
  Footprints overlap where strokes cross, as hanzi-writer's own outlines do, so an earlier
  stroke is whole before a later one covers it. Each stroke's region becomes closed contours
  (outer borders and holes), simplified within ``SIMPLIFY_PX`` and written as ``M x y L … Z``
  in whole units.
* **Medians** are the strokes' centrelines, sampled and simplified to within ``SIMPLIFY_PX``,
  in whole units, from the stroke's start.

Which character a file is: see :func:`character_of`.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from calli.errors import InputError
from calli.formats import Strokes

EM_UNITS, ASCENDER = 1024, 900
SUPER = 4  # upsampling of the ink before tracing outlines
GROW_PX = 1.0  # footprint growth, canvas px
SIMPLIFY_PX = 0.35  # outline and median tolerance, canvas px
SMOOTH_PX = 0.8  # blur of the binary ink before tracing, canvas px


def _box(strokes: Strokes):
    """(scale units per px, ox, oy) of the canvas in the 1024 box."""
    w, h = strokes.canvas.width_px, strokes.canvas.height_px
    side = max(w, h)
    return EM_UNITS / side, (side - w) / 2.0, (side - h) / 2.0


def to_box(xy: np.ndarray, strokes: Strokes) -> np.ndarray:
    """Canvas px (y down) → hanzi-writer units (y up)."""
    k, ox, oy = _box(strokes)
    p = np.asarray(xy, float).reshape(-1, 2)
    return np.column_stack([(p[:, 0] + ox) * k, ASCENDER - (p[:, 1] + oy) * k])


def _ink(strokes: Strokes) -> np.ndarray:
    from calli.formats import decode_glyph

    w, h = strokes.canvas.width_px, strokes.canvas.height_px
    if strokes.glyph_png:
        ink = decode_glyph(strokes.glyph_png)
        if ink.shape == (h, w) and ink.any():
            return ink
    from calli.render import ink as draw

    return draw(strokes) >= 0.5


def stroke_regions(strokes: Strokes, ink: np.ndarray, sup: int = SUPER) -> list[np.ndarray]:
    """Per stroke, a boolean (H·sup, W·sup) region of the ink it owns (see the module)."""
    import cv2
    from scipy.spatial import cKDTree

    from calli.geometry import sample_stroke

    h, w = ink.shape
    big = cv2.resize(ink.astype(np.float32), (w * sup, h * sup), interpolation=cv2.INTER_LINEAR)
    big = cv2.GaussianBlur(big, (0, 0), SMOOTH_PX * sup) >= 0.5  # no pixel staircase
    samples, owner, radius = [], [], []
    regions = []
    for k, st in enumerate(strokes.strokes):
        xyw = sample_stroke(st, 0.5)
        samples.append(xyw[:, :2] * sup)
        owner.append(np.full(len(xyw), k))
        radius.append((xyw[:, 2] / 2 + GROW_PX) * sup)
        fp = np.zeros_like(big, np.uint8)
        for (x, y), r in zip(xyw[:, :2] * sup, radius[-1], strict=True):
            cv2.circle(fp, (int(x), int(y)), max(int(r), 1), 1, -1)
        regions.append((fp > 0) & big)
    if not regions:
        return []
    pts, own, rad = np.vstack(samples), np.concatenate(owner), np.concatenate(radius)
    claimed = np.any(regions, axis=0)
    rr, cc = np.nonzero(big & ~claimed)
    if len(rr):
        q = np.column_stack([cc, rr]) + 0.5
        kk = min(16, len(pts))
        dist, idx = cKDTree(pts).query(q, k=kk)
        dist, idx = dist.reshape(len(q), kk), idx.reshape(len(q), kk)
        best = idx[np.arange(len(q)), np.argmin(dist - rad[idx], axis=1)]
        for k in range(len(regions)):
            sel = own[best] == k
            regions[k][rr[sel], cc[sel]] = True
    return regions


def _path(region: np.ndarray, strokes: Strokes, sup: int) -> str:
    import cv2

    img = np.ascontiguousarray(region, dtype=np.uint8)
    contours, _ = cv2.findContours(img, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    parts = []
    for c in contours:
        c = cv2.approxPolyDP(c, SIMPLIFY_PX * sup, True).reshape(-1, 2)
        if len(c) < 3:
            continue
        xy = to_box((c.astype(float) + 0.5) / sup, strokes)
        pts = np.round(xy).astype(int)
        body = " L ".join(f"{x} {y}" for x, y in pts[1:])
        parts.append(f"M {pts[0, 0]} {pts[0, 1]} L {body} Z")
    return " ".join(parts)


def _median(stroke, strokes: Strokes) -> list[list[int]]:
    import cv2

    from calli.geometry import sample_stroke

    xy = sample_stroke(stroke, 0.5)[:, :2]
    if len(xy) >= 3:
        keep = cv2.approxPolyDP(xy.astype(np.float32).reshape(-1, 1, 2), SIMPLIFY_PX, False)
        xy = keep.reshape(-1, 2).astype(float)
    pts = np.round(to_box(xy, strokes)).astype(int)
    out = [pts[0].tolist()]
    for p in pts[1:]:
        if p.tolist() != out[-1]:
            out.append(p.tolist())
    if len(out) == 1:
        out.append(out[0])
    return out


def hanzi_writer(strokes: Strokes) -> dict:
    """The hanzi-writer character data of one glyph's strokes."""
    if not strokes.strokes:
        raise InputError("the strokes file has no strokes to export")
    regions = stroke_regions(strokes, _ink(strokes))
    paths = [_path(r, strokes, SUPER) for r in regions]
    for i, p in enumerate(paths):
        if not p:  # a stroke that owns no ink still needs an outline: its own footprint
            from dataclasses import replace

            from calli.render import ink as draw

            one = draw(replace(strokes, strokes=(strokes.strokes[i],))) >= 0.5
            paths[i] = _path(stroke_regions(strokes, one)[i], strokes, SUPER)
    return {"strokes": paths, "medians": [_median(st, strokes) for st in strokes.strokes]}


_CP = re.compile(r"U\+([0-9A-Fa-f]{4,6})")


def character_of(strokes: Strokes, name: str = "") -> str:
    """Which character a strokes file is, from (in this order) what ``calli decompose`` recorded
    (``extra["reference"]["char"]``), a source ending in ``:<char>`` (font jobs record
    ``font.ttf:永``), or a ``U+XXXX`` or one-character name in the source or the file's name."""
    ref = strokes.extra.get("reference")
    if isinstance(ref, dict) and isinstance(ref.get("char"), str) and len(ref["char"]) == 1:
        return ref["char"]
    source = strokes.provenance.source or ""
    if len(source) >= 2 and source[-2] == ":":
        return source[-1]
    for text in (source, name):
        stem = Path(text).stem if text else ""
        m = _CP.search(stem)
        if m:
            return chr(int(m.group(1), 16))
        if len(stem) == 1 and ord(stem) > 127:
            return stem
    raise InputError(f"{name or 'input'}: cannot tell which character it is; give it with --char")


def write_hanzi_writer(strokes: Strokes, out_dir: Path, char: str) -> Path:
    """Write ``<out_dir>/<char>.json`` atomically; returns its path."""
    from calli.io import write_atomic

    doc = hanzi_writer(strokes)
    path = Path(out_dir) / f"{char}.json"
    write_atomic(path, json.dumps(doc, ensure_ascii=False, separators=(",", ":")) + "\n")
    return path
