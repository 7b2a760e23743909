"""Anything writable → strokes on the page, in millimetres, ready for a plotter or a robot.

Three inputs are accepted: a calli.strokes file (a glyph, or a page from ``calli compose``), a
calli.trajectory file, and an SVG (from calli, Inkscape or vpype). Paths keep their document
order and their direction: a calligraphy stroke is never reversed. An SVG written by calli
carries its calli document in ``<metadata>`` and is read from that, losslessly.

A page knows its size in mm and is placed as it is. A foreign SVG keeps its own width, height
and viewBox (its origin goes to ``at``) unless a size is given, which scales its drawing's
bounding box. Its curves are flattened to :data:`FLATTEN_TOL_MM`, a deviation the arm cannot
show, and straight runs stay single segments, so the arm gets few commands.

Page coordinates: origin at the top-left of the drawing's placement, x right, y down, mm.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from calli.errors import InputError

MM_PER_CSS_PX = 25.4 / 96.0
#: Curves are flattened to polylines within this distance (mm): half the Magician's ±0.2 mm
#: repeatability, and far below a pen's width.
FLATTEN_TOL_MM = 0.1
#: The largest drawing calli places (mm): a size beyond it is a typo, not a sheet.
MAX_EXTENT_MM = 10000.0


@dataclass(frozen=True)
class PageStroke:
    """One pen-down run on the page: (N, 2) positions, (N,) full widths and tool angles."""

    xy_mm: np.ndarray
    width_mm: np.ndarray
    theta_deg: np.ndarray  # NaN where the source has no orientation


@dataclass(frozen=True)
class Drawing:
    strokes: tuple[PageStroke, ...]
    tool: str | None  # the tool a trajectory was refined for, if any
    source: str
    extent_mm: tuple[float, float]  # the placed canvas (or SVG drawing) size: width, height
    at_mm: tuple[float, float] = (0.0, 0.0)  # where its top-left corner sits on the page
    notes: tuple[str, ...] = ()  # what was read but will not be drawn (fills, text), for the user
    glyph_of: tuple[int | None, ...] = ()  # on a page: each stroke's glyph index
    glyph_chars: tuple[str | None, ...] = ()  # on a page: each glyph's character

    def bbox_mm(self) -> tuple[float, float, float, float]:
        if not self.strokes:
            return (0.0, 0.0, 0.0, 0.0)
        xy = np.concatenate([s.xy_mm for s in self.strokes])
        return (*xy.min(axis=0).tolist(), *xy.max(axis=0).tolist())

    def length_mm(self) -> float:
        return float(
            sum(np.linalg.norm(np.diff(s.xy_mm, axis=0), axis=1).sum() for s in self.strokes)
        )


def _canvas_strokes(obj, step_px: float) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(xy_px, width_px, theta) per stroke of a Strokes or Trajectory record."""
    from calli.formats import Strokes
    from calli.geometry import sample_stroke

    out = []
    if isinstance(obj, Strokes):
        for st in obj.strokes:
            xyw = sample_stroke(st, step_px)
            out.append((xyw[:, :2], xyw[:, 2], np.full(len(xyw), np.nan)))
    else:
        from calli.utensils import get_tool

        tool = get_tool(obj.tool.name, obj.tool.params)
        for pts in obj.strokes:
            out.append((pts[:, :2], np.array([tool.width_px(r) for r in pts[:, 2]]), pts[:, 3]))
    return out


def _flatten(seg, tol: float) -> np.ndarray:
    """Points along one svgelements path segment, within ``tol`` of the curve (px)."""
    from svgelements import Arc, Close, CubicBezier, Line, Move, QuadraticBezier

    if isinstance(seg, Move):
        return np.asarray([[seg.end.x, seg.end.y]], float)
    if isinstance(seg, Line | Close):
        return np.asarray([[seg.start.x, seg.start.y], [seg.end.x, seg.end.y]], float)
    if isinstance(seg, Arc):
        parts = [_flatten(c, tol) for c in seg.as_cubic_curves()]
        return np.concatenate(parts) if parts else np.zeros((0, 2))
    if isinstance(seg, CubicBezier | QuadraticBezier):
        ctrl = np.asarray([[p.x, p.y] for p in seg], float)  # start, control(s), end
        # Wang's bound: n segments keep a degree-d Bézier within tol of its chords.
        d = len(ctrl) - 1
        second = np.linalg.norm(ctrl[2:] - 2 * ctrl[1:-1] + ctrl[:-2], axis=1).max()
        n = max(1, int(np.ceil(np.sqrt(d * (d - 1) * second / (8.0 * tol)))))
        return np.asarray(seg.npoint(np.linspace(0.0, 1.0, n + 1)), float).reshape(-1, 2)
    return np.zeros((0, 2))


def _simplify(pts: np.ndarray, tol: float) -> np.ndarray:
    """Drop points within ``tol`` of the line through their neighbours (Douglas–Peucker), so an
    oversampled polyline (vpype's output, say) becomes the few segments it really is."""
    import cv2

    keep = np.ones(len(pts), bool)
    keep[1:] = np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9  # repeated points
    pts = pts[keep]
    if len(pts) <= 2:
        return pts
    far = int(np.linalg.norm(pts - pts[0], axis=1).argmax())
    if np.linalg.norm(pts[-1] - pts[0]) < tol and 0 < far < len(pts) - 1:
        # A closed loop: its chord is a point, so simplify the two halves either side of the
        # point farthest from the start.
        return np.concatenate([_simplify(pts[: far + 1], tol)[:-1], _simplify(pts[far:], tol)])
    out = cv2.approxPolyDP(pts.astype(np.float32).reshape(-1, 1, 2), float(tol), False)
    out = out.reshape(-1, 2).astype(float)
    out[0], out[-1] = pts[0], pts[-1]  # exact ends
    return out


def _svg_strokes(path: Path, tol_px: float) -> tuple[list, tuple[float, float] | None, list[str]]:
    """Every path (and shape) of an SVG, in document order, as polylines in CSS px; the
    document's size in CSS px (None when it states none); notes on what is not drawn."""
    from svgelements import SVG, Shape, Text
    from svgelements import Path as SPath

    try:
        svg = SVG.parse(str(path), reify=True)
    except Exception as e:  # svgelements raises many kinds on bad XML
        raise InputError(f"{path}: not a readable SVG ({type(e).__name__})") from None
    out, fills, texts = [], 0, 0
    for el in svg.elements():
        if isinstance(el, Text):
            texts += 1
            continue
        if not isinstance(el, Shape) or el.values.get("visibility") == "hidden":
            continue
        no_stroke = el.stroke is None or el.stroke.value is None
        filled = not (el.fill is None or el.fill.value is None)
        if no_stroke and not filled:
            continue  # invisible: neither stroked nor filled
        fills += filled
        width = float(el.stroke_width or 1.0) if not no_stroke else 1.0
        for sub in SPath(el).as_subpaths():
            pieces = [_flatten(seg, tol_px) for seg in SPath(sub)]
            pieces = [p for p in pieces if len(p)]
            if not pieces:
                continue
            pts = _simplify(np.concatenate(pieces), tol_px)
            if len(pts) < 2:
                continue
            out.append((pts, np.full(len(pts), width), np.full(len(pts), np.nan)))
    notes = []
    if fills:
        notes.append(f"{fills} filled shape{'s' * (fills > 1)}: only the outline is drawn")
    if texts:
        notes.append(f"{texts} <text> element{'s' * (texts > 1)} not drawn (convert text to paths)")
    size = None
    if svg.values.get("width") is not None and svg.width and svg.height:
        size = (float(svg.width), float(svg.height))
    elif svg.viewbox is not None:
        size = (float(svg.viewbox.width), float(svg.viewbox.height))
    return out, size, notes


def load_renderable(source: str | Path, size_mm: float | None = None):
    """What ``calli render`` draws: the calli record of a strokes or trajectory file (or of
    the document calli embedded in an SVG it wrote); a foreign SVG as a Strokes record of its
    paths, 1 CSS px to a canvas px (the SVG's notes ride along in ``extra``)."""
    from calli import formats

    name = "stdin" if str(source) == "-" else str(source)
    data = formats.read_source(source)
    obj = _record(data, name)
    if obj is not None:
        return obj
    drawing = _drawing(data, name, source, size_mm, (0.0, 0.0), 0.5)
    strokes = as_strokes(drawing, 1.0 / MM_PER_CSS_PX)
    return replace(strokes, extra={"notes": list(drawing.notes)}) if drawing.notes else strokes


def _is_svg(data: bytes) -> bool:
    text = data.lstrip()[:512].lower()
    return text.startswith(b"<?xml") or text.startswith(b"<svg") or b"<svg" in text


def _record(data: bytes, name: str):
    from calli import formats
    from calli.render import embedded_document

    if _is_svg(data):
        doc = embedded_document(data.decode("utf-8", "replace"))
        return None if doc is None else formats.loads(json.dumps(doc), name)
    if name.lower().endswith(".svg") and not data.lstrip().startswith(b"{"):
        raise InputError(f"{name}: not a readable SVG")
    obj = formats.loads(data, name)
    if isinstance(obj, formats.Calibration):
        raise InputError(f"{name}: is a calibration, not a drawing")
    return obj


def load_drawing(
    source: str | Path,
    *,
    size_mm: float | None = None,
    at_mm: tuple[float, float] = (0.0, 0.0),
    step_mm: float = 0.5,
) -> Drawing:
    """Read any writable file and place it on the page.

    ``size_mm`` is the width given to the canvas (strokes, trajectories) or to the drawing's
    bounding box (foreign SVGs); without it a page keeps its size in mm, a canvas pixel is a
    CSS pixel (1/96 in) and an SVG keeps its own units. ``at_mm`` is where the top-left corner
    goes on the page. ``step_mm`` samples calli's strokes (their widths vary along them).
    """
    from calli import formats

    name = "stdin" if str(source) == "-" else str(source)
    return _drawing(formats.read_source(source), name, source, size_mm, at_mm, step_mm)


def _drawing(
    data: bytes,
    name: str,
    source: str | Path,
    size_mm: float | None,
    at_mm: tuple[float, float],
    step_mm: float,
) -> Drawing:
    from calli import formats

    if size_mm is not None and not 0 < size_mm <= MAX_EXTENT_MM:
        raise InputError(f"a drawing {size_mm:g} mm wide is beyond calli's {MAX_EXTENT_MM:g} mm")
    obj = _record(data, name)
    notes: list[str] = []
    glyph_of: tuple = ()
    chars: tuple = ()
    if obj is not None:
        page = obj.page
        if size_mm:
            px_mm = size_mm / obj.canvas.width_px
        elif page is not None:
            px_mm = page.width_mm / obj.canvas.width_px
        else:
            px_mm = MM_PER_CSS_PX
        raw = _canvas_strokes(obj, step_mm / px_mm)
        origin = np.zeros(2)
        tool = obj.tool.name if isinstance(obj, formats.Trajectory) else None
        extent = (obj.canvas.width_px * px_mm, obj.canvas.height_px * px_mm)
        if page is not None:
            glyph_of = (
                obj.glyph_of
                if isinstance(obj, formats.Trajectory)
                else tuple(st.glyph for st in obj.strokes)
            )
            chars = tuple(g.char for g in page.glyphs)
    else:
        tol_px = FLATTEN_TOL_MM / MM_PER_CSS_PX
        if str(source) == "-":
            import tempfile

            with tempfile.NamedTemporaryFile(suffix=".svg") as f:
                f.write(data)
                f.flush()
                raw, doc_size, notes = _svg_strokes(Path(f.name), tol_px)
        else:
            raw, doc_size, notes = _svg_strokes(Path(source), tol_px)
        if not raw:
            raise InputError(f"{name}: the SVG has no paths to write")
        allxy = np.concatenate([r[0] for r in raw])
        tool = None
        if size_mm or doc_size is None:
            origin = allxy.min(axis=0)
            span = np.ptp(allxy, axis=0)
            px_mm = (size_mm / (float(span[0]) or 1.0)) if size_mm else MM_PER_CSS_PX
            extent = (float(span[0]) * px_mm, float(span[1]) * px_mm)
            if size_mm:  # scaled art: flatten again so the tolerance holds on paper
                raw = [(_simplify(xy, FLATTEN_TOL_MM / px_mm), *rest) for xy, *rest in raw]
                raw = [(xy, w[: len(xy)], th[: len(xy)]) for xy, w, th in raw]
        else:
            origin, px_mm = np.zeros(2), MM_PER_CSS_PX
            extent = (doc_size[0] * px_mm, doc_size[1] * px_mm)
    if max(extent) > MAX_EXTENT_MM:
        raise InputError(f"{name}: the drawing is {max(extent):.0f} mm across, beyond 10 m")
    strokes = tuple(
        PageStroke((xy - origin) * px_mm + np.asarray(at_mm, float), w * px_mm, th)
        for xy, w, th in raw
        if len(xy)
    )
    return Drawing(
        strokes,
        tool,
        name,
        extent,
        (float(at_mm[0]), float(at_mm[1])),
        tuple(notes),
        glyph_of,
        chars,
    )


def as_strokes(drawing: Drawing, px_per_mm: float = 96 / 25.4):
    """A drawing as a calli Strokes record (straight segments) over its extent, so that a
    foreign SVG renders like a calli file."""
    from calli.formats import Canvas, Segment, Stroke, Strokes

    w = max(1, round(drawing.extent_mm[0] * px_per_mm))
    h = max(1, round(drawing.extent_mm[1] * px_per_mm))
    at = np.asarray(drawing.at_mm)
    out = []
    for s in drawing.strokes:
        xy = (s.xy_mm - at) * px_per_mm
        wd = s.width_mm * px_per_mm
        segs = tuple(
            Segment(tuple(a), tuple((a + b) / 2), tuple(b), float(wa), float(wb))
            for a, b, wa, wb in zip(xy[:-1], xy[1:], wd[:-1], wd[1:], strict=True)
        )
        if segs:
            out.append(Stroke(segs))
    return Strokes(Canvas(w, h), tuple(out))
