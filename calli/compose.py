"""A text on a page: lay the characters out, decompose each, and keep them as one strokes file.

The page is one calli.strokes v2 file: its canvas spans the sheet (``page.width_mm`` ×
``page.height_mm``), ``page.glyphs`` holds each glyph's cell (px) and character in writing
order, and every stroke names its glyph. Strokes stay in writing order, glyph by glyph.

Layouts: ``columns`` run top to bottom and right to left, as traditional Chinese is written;
``rows`` run left to right and top to bottom. Latin text always runs as words in rows, each
letter a glyph whose cell is as wide as the font's advance, and a word is never split over two
rows. A newline starts a new column (or row); a space in CJK text leaves an empty cell.

Later stages take the page as they take a glyph: :func:`refine_page` refines each glyph with
:func:`calli.refine.infer.refine` and joins the results into one trajectory of the page.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from calli.errors import InputError
from calli.formats import (
    MAX_CANVAS_PX,
    Canvas,
    GlyphBox,
    Page,
    Provenance,
    Strokes,
    Tool,
    Trajectory,
    decode_glyph,
    encode_glyph,
)

#: Glyphs are decomposed on a square canvas of this many px (as ``calli decompose --font``).
GLYPH_PX = 256
LAYOUTS = ("auto", "columns", "rows")
#: Tool parameters that are fractions of the canvas width (see calli.utensils): on a page
#: they are rescaled so that the tool keeps its size relative to a glyph.
WIDTH_FRACTION_PARAMS = frozenset({"r_max", "tip_a", "length", "thickness"})


@dataclass(frozen=True)
class Layout:
    """Where glyphs go on the page, all in mm."""

    page_mm: tuple[float, float] = (210.0, 297.0)  # width, height
    glyph_mm: float = 40.0  # the side of a glyph's em square
    spacing_mm: float = 4.0  # between neighbouring glyphs of a column (row)
    line_mm: float = 8.0  # between columns (rows)
    margin_mm: float = 15.0
    direction: str = "auto"  # "columns", "rows", or auto: rows for Latin text, else columns


@dataclass(frozen=True)
class Cell:
    """One glyph's place: its character and its em square's top-left corner and advance (mm)."""

    char: str
    x_mm: float
    y_mm: float
    advance_mm: float  # the cell's width: glyph_mm, or a Latin letter's advance


def is_latin(char: str) -> bool:
    return char.isascii() or ("\u00c0" <= char <= "\u024f")


def layout_cells(text: str, layout: Layout, advance: Callable[[str], float]) -> list[Cell]:
    """The cells of ``text``; ``advance(char)`` is a Latin letter's advance as a fraction of
    the em. Raises InputError when the text does not fit on the page."""
    if layout.direction not in LAYOUTS:
        raise InputError(f"--layout must be one of {', '.join(LAYOUTS)}, not {layout.direction!r}")
    w, h = layout.page_mm
    g, m = layout.glyph_mm, layout.margin_mm
    if g <= 0 or min(w, h) - 2 * m < g:
        raise InputError(
            f"a {g:g} mm glyph does not fit inside the {w:g}×{h:g} mm page's {m:g} mm margins"
        )
    latin = any(is_latin(c) and not c.isspace() for c in text)
    direction = layout.direction
    if direction == "auto":
        direction = "rows" if latin else "columns"
    if latin and direction == "columns":
        raise InputError("Latin text runs as words in rows: use --layout rows")
    cells: list[Cell] = []
    if direction == "columns":
        x, y = w - m - g, m
        for ch in text:
            if ch == "\n" or y + g > h - m + 1e-9:
                x, y = x - g - layout.line_mm, m
                if ch == "\n":
                    continue
            if x < m - 1e-9:
                raise _overflow(text, len(cells), layout)
            if not ch.isspace():
                cells.append(Cell(ch, x, y, g))
            y += g + layout.spacing_mm
        return cells
    x, y = m, m
    for word in _words(text):
        if word == "\n":
            x, y = m, y + g + layout.line_mm
            continue
        widths = [g * (advance(c) if is_latin(c) else 1.0) for c in word]
        gap = [layout.spacing_mm if not is_latin(c) else 0.0 for c in word]
        span = sum(widths) + sum(gap[:-1])
        if x > m and x + span > w - m + 1e-9:
            x, y = m, y + g + layout.line_mm
        if y + g > h - m + 1e-9:
            raise _overflow(text, len(cells), layout)
        for c, cw, gp in zip(word, widths, gap, strict=True):
            if x + cw > w - m + 1e-9:  # a word longer than a row, or CJK running on
                x, y = m, y + g + layout.line_mm
                if y + g > h - m + 1e-9:
                    raise _overflow(text, len(cells), layout)
            if not c.isspace():
                cells.append(Cell(c, x, y, cw))
            x += cw + gp
    return cells


def _words(text: str) -> list[str]:
    """Latin words (with their trailing space), single CJK characters and newlines."""
    out: list[str] = []
    for ch in text:
        if ch == "\n":
            out.append("\n")
        elif is_latin(ch) and out and out[-1] != "\n" and is_latin(out[-1][-1]):
            if out[-1][-1] == " " and ch != " ":
                out.append(ch)
            else:
                out[-1] += ch
        else:
            out.append(ch)
    return out


def _overflow(text: str, placed: int, layout: Layout) -> InputError:
    total = sum(1 for c in text if not c.isspace())
    w, h = layout.page_mm
    return InputError(
        f"the text does not fit: {placed} of {total} glyphs fit on the {w:g}×{h:g} mm page "
        f"at {layout.glyph_mm:g} mm; use a smaller --glyph-size or a larger --page"
    )


# --------------------------------------------------------------------------- composing


def glyph_images(font_path: Path, chars: list[str], size: int = GLYPH_PX) -> list[np.ndarray]:
    """Each character drawn from the font as ``calli decompose --font`` draws it (grey [0, 1]);
    every missing character is named at once, before any work."""
    from calli.fonts import covers, load_font, render_glyph

    have = covers(font_path, chars)
    missing = sorted({c for c in chars if c not in have})
    if missing:
        names = ", ".join(f"{c!r} (U+{ord(c):04X})" for c in missing)
        raise InputError(f"{font_path.name} has no glyph for {names}")
    font = load_font(font_path, size)
    return [render_glyph(font, c, size) for c in chars]


def glyph_decomposer(method: str | None = None) -> Callable[..., Strokes]:
    """The decomposer ``calli decompose`` uses: the one place compose asks for it."""
    from calli.pipeline import DEFAULT_METHOD, decomposer

    return decomposer(method or DEFAULT_METHOD)


def advance_of(font_path: Path, size: int = GLYPH_PX) -> Callable[[str], float]:
    """A Latin letter's advance as a fraction of the em, from the font."""
    from calli.fonts import load_font

    font = load_font(font_path, size)
    return lambda ch: float(font.getlength(ch)) / size


def compose(
    text: str,
    font: str | Path,
    layout: Layout = Layout(),
    *,
    method: str | None = None,
    progress: Callable[[int, int, str], None] | None = None,
) -> Strokes:
    """Lay ``text`` out on a page and decompose every glyph: one Strokes of the page."""
    from calli.fonts import font_files

    text = text.replace("\r\n", "\n")
    if not text.strip():
        raise InputError("--text is empty")
    font_path = font_files(font)[0]
    cells = layout_cells(text, layout, advance_of(font_path))
    images = glyph_images(font_path, [c.char for c in cells])
    run = glyph_decomposer(method)
    glyphs = []
    for i, (cell, grey) in enumerate(zip(cells, images, strict=True)):
        if progress:
            progress(i, len(cells), cell.char)
        glyphs.append(run(grey, source=f"{font_path.name}:{cell.char}", char=cell.char))
    return assemble(cells, glyphs, layout.page_mm, layout.glyph_mm, f"{font_path.name}:{text}")


def assemble(
    cells: list[Cell],
    glyphs: list[Strokes],
    page_mm: tuple[float, float],
    glyph_mm: float,
    source: str | None = None,
) -> Strokes:
    """Glyph strokes placed in their cells: one page. Every glyph has the same square canvas."""
    from calli.geometry import translate

    size = glyphs[0].canvas.width_px if glyphs else GLYPH_PX
    px_mm = size / glyph_mm
    w_px, h_px = round(page_mm[0] * px_mm), round(page_mm[1] * px_mm)
    if max(w_px, h_px) > MAX_CANVAS_PX:
        raise InputError(
            f"the page would be {w_px}×{h_px} px, over calli's {MAX_CANVAS_PX} px canvas: "
            "use a larger --glyph-size or a smaller --page"
        )
    ink = np.zeros((h_px, w_px), bool)
    strokes, boxes = [], []
    for i, (cell, g) in enumerate(zip(cells, glyphs, strict=True)):
        x0, y0 = cell.x_mm * px_mm, cell.y_mm * px_mm
        boxes.append(GlyphBox((x0, y0, x0 + cell.advance_mm * px_mm, y0 + size), cell.char))
        strokes.extend(replace(translate(st, x0, y0), glyph=i) for st in g.strokes)
        if g.glyph_png is not None:
            _paste(ink, decode_glyph(g.glyph_png), round(x0), round(y0))
    prov = glyphs[0].provenance if glyphs else Provenance()
    return Strokes(
        Canvas(w_px, h_px),
        tuple(strokes),
        encode_glyph(ink),
        replace(prov, source=source, ink_coverage=None, fallback=None),
        page=Page(float(page_mm[0]), float(page_mm[1]), tuple(boxes)),
    )


def _paste(dest: np.ndarray, mask: np.ndarray, x: int, y: int) -> None:
    h, w = mask.shape
    ys, xs = (
        slice(max(y, 0), min(y + h, dest.shape[0])),
        slice(max(x, 0), min(x + w, dest.shape[1])),
    )
    dest[ys, xs] |= mask[ys.start - y : ys.stop - y, xs.start - x : xs.stop - x]


# --------------------------------------------------------------------------- split and join


def split_page(page: Strokes, size: int = GLYPH_PX) -> list[tuple[tuple[float, float], Strokes]]:
    """Each glyph of a page as a Strokes of its own square canvas (``size`` px, the em square
    from the cell's top-left corner), with the offset that puts it back. The glyph image of
    each holds the page ink nearest to that glyph's strokes, so a neighbour's ink (Latin cells
    overlap) never leaks into it."""
    from calli.geometry import translate

    if page.page is None:
        raise InputError("not a page: the strokes have no page (use calli compose)")
    ink = decode_glyph(page.glyph_png) if page.glyph_png is not None else None
    owner = _ink_owner(page, ink) if ink is not None else None
    out = []
    for i, box in enumerate(page.page.glyphs):
        x0, y0 = box.box_px[0], box.box_px[1]
        mine = [
            replace(translate(st, -x0, -y0), glyph=None) for st in page.strokes if st.glyph == i
        ]
        png = None
        if owner is not None:
            crop = np.zeros((size, size), bool)
            _paste(crop, (owner == i) & ink, -round(x0), -round(y0))
            png = encode_glyph(crop)
        out.append(((x0, y0), Strokes(Canvas(size, size), tuple(mine), png, page.provenance)))
    return out


def _ink_owner(page: Strokes, ink: np.ndarray) -> np.ndarray:
    """For every ink pixel, the glyph whose strokes pass nearest (-1 elsewhere)."""
    from scipy.spatial import cKDTree

    from calli.geometry import sample_stroke

    pts, who = [], []
    for st in page.strokes:
        xy = sample_stroke(st, 2.0)[:, :2]
        pts.append(xy)
        who.append(np.full(len(xy), st.glyph))
    owner = np.full(ink.shape, -1, int)
    if not pts:
        return owner
    ys, xs = np.nonzero(ink)
    _, nearest = cKDTree(np.concatenate(pts)).query(np.column_stack([xs + 0.5, ys + 0.5]))
    owner[ys, xs] = np.concatenate(who)[nearest]
    return owner


def join_page(page: Strokes, parts: list[Trajectory | None]) -> Trajectory:
    """Glyph trajectories (in the order of ``split_page``; None for a glyph without strokes)
    put back on the page."""
    done = [p for p in parts if p is not None]
    if page.page is None or not done:
        raise InputError("the page has no strokes to refine")
    strokes, glyph_of = [], []
    for i, (box, traj) in enumerate(zip(page.page.glyphs, parts, strict=True)):
        for pts in () if traj is None else traj.strokes:
            moved = np.array(pts, dtype=float)
            moved[:, 0] += box.box_px[0]
            moved[:, 1] += box.box_px[1]
            strokes.append(moved)
            glyph_of.append(i)
    first = done[0]
    ratio = first.canvas.width_px / page.canvas.width_px
    params = {
        k: (v * ratio if k in WIDTH_FRACTION_PARAMS else v) for k, v in first.tool.params.items()
    }
    return Trajectory(
        page.canvas,
        Tool(first.tool.name, params),
        tuple(strokes),
        page.glyph_png,
        replace(first.provenance, source=page.provenance.source),
        page=page.page,
        glyph_of=tuple(glyph_of),
    )


def refine_page(
    page: Strokes,
    tool: str,
    *,
    progress: Callable[[int, int], None] | None = None,
    **refine_kw,
) -> Trajectory:
    """Refine every glyph of a page with :func:`calli.refine.infer.refine`; one trajectory."""
    from calli.refine.infer import refine

    glyphs = split_page(page)
    parts = []
    for i, (_, strokes) in enumerate(glyphs):
        if progress:
            progress(i, len(glyphs))
        parts.append(refine(strokes, tool, **refine_kw) if strokes.strokes else None)
    return join_page(page, parts)
