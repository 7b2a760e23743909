"""Glyph images from font files, for batch conversion of whole fonts or folders of fonts.

Each character is drawn on a square canvas of ``size`` px with the font's em box mapped onto it:
the baseline sits at ascent / (ascent + descent) of the height, so every glyph of a font shares
one coordinate frame (for the AR PL fonts this is exactly the hanzi-writer-data grid).
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np

from calli.errors import InputError

FONT_SUFFIXES = {".ttf", ".otf", ".ttc", ".otc", ".woff", ".woff2"}


def gb2312_hanzi() -> list[str]:
    """The 6,763 hanzi of GB2312 (rows 16–87), in code order."""
    out = []
    for row in range(16, 88):
        for col in range(1, 95):
            try:
                out.append(bytes([0xA0 + row, 0xA0 + col]).decode("gb2312"))
            except UnicodeDecodeError:
                continue
    return out


def font_files(path: str | Path) -> list[Path]:
    """A font file, or every font file below a folder (recursively, sorted)."""
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such font file or folder")
    if p.is_dir():
        found = sorted(f for f in p.rglob("*") if f.suffix.lower() in FONT_SUFFIXES)
        if not found:
            raise InputError(f"{p}: no font files (.ttf, .otf, .ttc, .woff) in this folder")
        return found
    if p.suffix.lower() not in FONT_SUFFIXES:
        raise InputError(f"{p}: not a font file (expected .ttf, .otf, .ttc or .woff)")
    return [p]


@cache
def _outlines(font_path: Path):
    """The font's character map and a per-glyph "has an outline" test (fontTools, lazy: a glyph
    is decoded only when asked about, so one character costs little in a 20,000-glyph font)."""
    import logging

    from fontTools.ttLib import TTCollection, TTFont

    # Debian's AR PL fonts have 4 stray bytes after their glyf table; fontTools says so, once a
    # process, to stderr, which a user can do nothing about.
    logging.getLogger("fontTools.ttLib.tables._g_l_y_f").setLevel(logging.ERROR)
    try:
        font = (
            TTCollection(str(font_path)).fonts[0]
            if font_path.suffix.lower() in (".ttc", ".otc")
            else TTFont(str(font_path), lazy=True)
        )
        cmap = font.getBestCmap() or {}
        glyphset = font.getGlyphSet()
    except Exception:
        raise InputError(f"{font_path}: not a readable font") from None
    glyf = font.get("glyf")

    def drawn(name: str) -> bool:
        return name in glyphset and (glyf is None or glyf[name].numberOfContours != 0)

    return cmap, drawn


def covers(font_path: Path, chars) -> set[str]:
    """Those of ``chars`` the font maps to a glyph with a non-empty outline."""
    cmap, drawn = _outlines(Path(font_path))
    return {
        c
        for c in chars
        if len(c) == 1 and ord(c) >= 0x21 and ord(c) in cmap and drawn(cmap[ord(c)])
    }


def covered_chars(font_path: Path) -> set[str]:
    """Characters the font maps to a glyph with a non-empty outline."""
    cmap, _ = _outlines(Path(font_path))
    return covers(font_path, [chr(code) for code in cmap])


def charset(name: str, font_path: Path) -> list[str]:
    """``gb2312`` (the GB2312 hanzi the font covers) or ``all`` (every covered character)."""
    if name.lower() == "gb2312":
        have = covers(font_path, gb2312_hanzi())  # only these glyphs are read
        return [c for c in gb2312_hanzi() if c in have]
    if name.lower() == "all":
        return sorted(covered_chars(font_path))
    raise InputError(f"unknown charset {name!r}; choose gb2312 or all")


def load_font(font_path: str | Path, size: int, index: int = 0):
    """A Pillow font at ``size`` px per em (``index``: the face inside a .ttc)."""
    from PIL import ImageFont

    try:
        return ImageFont.truetype(str(font_path), size, index=index)
    except OSError:
        raise InputError(f"{font_path}: not a readable font") from None


def render_glyph(
    font, char: str, size: int = 256, baseline_frac: float | None = None
) -> np.ndarray:
    """One character as float grey [0, 1] (white paper, black ink), em box on the canvas.

    The baseline sits at ``baseline_frac`` of the height: by default ascent / (ascent + descent)
    of the font, so every glyph of a font shares one frame.
    """
    from PIL import Image, ImageDraw

    if baseline_frac is None:
        ascent, descent = font.getmetrics()
        baseline_frac = ascent / max(ascent + descent, 1)
    img = Image.new("L", (size, size), 255)
    ImageDraw.Draw(img).text((0, size * baseline_frac), char, font=font, fill=0, anchor="ls")
    return np.asarray(img, dtype=np.float32) / 255.0


def render_char(font_path: str | Path, char: str, size: int = 256, index: int = 0) -> np.ndarray:
    """One character, black on white, uint8 (size, size), in the hanzi-writer box.

    The baseline sits at ``900·size/1024`` and the pen starts at x = 0, so a font with 1024
    units per em and ascender 900 (every Arphic font) maps by ``px = X·size/1024``,
    ``py = (900 − Y)·size/1024``: the frame of hanzi-writer-data and of the benchmark.
    """
    from calli.sources import ASCENDER, EM_UNITS

    font = load_font(font_path, size, index)
    grey = render_glyph(font, char, size, baseline_frac=ASCENDER / EM_UNITS)
    return np.round(grey * 255).astype(np.uint8)


def glyph_name(char: str) -> str:
    """A file-system-safe name for a character: U+6C38."""
    return f"U+{ord(char):04X}"
