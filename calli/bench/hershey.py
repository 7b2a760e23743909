"""Hershey single-line fonts (``.jhf``, Debian ``hershey-fonts-data``): read and draw them.

A ``.jhf`` file holds one glyph per record, printable ASCII from the space on: a 5-character id,
a 3-character count of coordinate pairs, then the pairs as characters (value = code − ``ord('R')``),
the first pair being the left and right margins and `` R`` lifting the pen. Records wrap at 72
columns. The y axis points down; the baseline of the script faces is at y = 9.

:func:`glyph_strokes` gives a letter's polylines in the font's own order (the order the pen
draws them), :func:`to_px` maps them onto a square image and :func:`render` draws them with a
round pen, anti-aliased by 4× supersampling.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from calli.errors import CalliError

PACKAGE, VERSION = "hershey-fonts-data", "0.1-1.1"
FOLDER = "usr/share/hershey-fonts"
#: Hershey units → px on a 256 px canvas: the 40-unit box of the faces fills the image.
UNITS_PER_IMAGE = 40.0
#: The pen's full width in Hershey units (≈ 9 px at 256 px, like a fine brush-pen line).
PEN_UNITS = 1.4
SUPERSAMPLE = 4


def font_dir() -> Path:
    """The folder of ``.jhf`` files of the pinned Debian package, fetched once."""
    from calli.sources import ensure_deb

    path = ensure_deb(PACKAGE, VERSION) / FOLDER
    if not path.is_dir():
        raise CalliError(f"{PACKAGE} {VERSION} has no {FOLDER}")
    return path


def _records(text: str) -> list[str]:
    """The glyph records of a ``.jhf`` file, continuation lines joined."""
    out: list[str] = []
    for line in text.splitlines():
        line = line.rstrip("\n\r")
        if not line:
            continue
        head = line[:5].strip()
        if head.isdigit() and len(line) >= 8 and line[5:8].strip().isdigit():
            out.append(line)
        elif out:
            out[-1] += line
    return out


def parse(text: str) -> list[tuple[float, float, list[np.ndarray]]]:
    """Per record: (left margin, right margin, polylines as (N, 2) arrays, y down)."""
    glyphs = []
    for rec in _records(text):
        n = int(rec[5:8])
        body = rec[8:]
        pairs = [body[2 * k : 2 * k + 2] for k in range(n)]
        if len(pairs) != n or any(len(p) != 2 for p in pairs):
            raise CalliError(f"malformed Hershey record {rec[:8]!r}")
        left, right = ord(pairs[0][0]) - 82, ord(pairs[0][1]) - 82
        strokes, cur = [], []
        for p in pairs[1:]:
            if p == " R":
                if cur:
                    strokes.append(np.array(cur, float))
                cur = []
            else:
                cur.append((ord(p[0]) - 82, ord(p[1]) - 82))
        if cur:
            strokes.append(np.array(cur, float))
        glyphs.append((float(left), float(right), strokes))
    return glyphs


def read_face(path: Path) -> dict[str, list[np.ndarray]]:
    """Printable ASCII character → its polylines (y down, Hershey units), in pen order."""
    glyphs = parse(path.read_text(encoding="ascii"))
    out = {}
    for k, (_, _, strokes) in enumerate(glyphs[:95]):
        out[chr(32 + k)] = [_dedupe(s) for s in strokes if len(_dedupe(s)) >= 1]
    return out


def _dedupe(pts: np.ndarray) -> np.ndarray:
    keep = np.ones(len(pts), bool)
    keep[1:] = np.any(np.diff(pts, axis=0) != 0, axis=1)
    return pts[keep]


def glyph_strokes(face: str, ch: str) -> list[np.ndarray]:
    """The polylines of ``ch`` in Hershey face ``face`` (e.g. "scripts"), in pen order."""
    path = font_dir() / f"{face}.jhf"
    if not path.is_file():
        raise CalliError(f"no Hershey face {face!r} in {path.parent}")
    return read_face(path)[ch]


def to_px(
    strokes: list[np.ndarray], size: int = 256, centre: tuple[float, float] | None = None
) -> list[np.ndarray]:
    """Hershey units → px: the strokes' box centred horizontally, y = 0 at mid-height."""
    scale = size / UNITS_PER_IMAGE
    if centre is None:
        xs = np.concatenate([s[:, 0] for s in strokes])
        centre = ((xs.min() + xs.max()) / 2, 0.0)
    return [(s - np.asarray(centre)) * scale + size / 2 for s in strokes]


def render(
    strokes_px: list[np.ndarray], size: int = 256, pen_px: float | None = None
) -> np.ndarray:
    """uint8 grey (0 ink, 255 paper) of polylines drawn with a round pen ``pen_px`` wide."""
    from PIL import Image, ImageDraw

    pen = (PEN_UNITS * size / UNITS_PER_IMAGE) if pen_px is None else pen_px
    k = SUPERSAMPLE
    img = Image.new("L", (size * k, size * k), 255)
    draw = ImageDraw.Draw(img)
    w = max(1, round(pen * k))
    r = w / 2
    for s in strokes_px:
        pts = [(float(x) * k, float(y) * k) for x, y in s]
        if len(pts) > 1:
            draw.line(pts, fill=0, width=w, joint="curve")
        for x, y in pts:
            draw.ellipse([x - r, y - r, x + r, y + r], fill=0)
    a = np.asarray(img, np.float64).reshape(size, k, size, k).mean(axis=(1, 3))
    return np.round(a).astype(np.uint8)
