"""Anything writable → strokes on the page, in millimetres, ready for a plotter or a robot.

Three inputs are accepted: a calli.strokes file, a calli.trajectory file, and an SVG (from
calli, Inkscape or vpype). Paths keep their document order and their direction: a calligraphy
stroke is never reversed. An SVG written by calli carries its calli document in ``<metadata>``
and is read from that, losslessly.

Page coordinates: origin at the top-left of the drawing's placement, x right, y down, mm.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calli.errors import InputError

MM_PER_CSS_PX = 25.4 / 96.0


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


def _svg_strokes(path: Path, step_px: float) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Every path (and shape) of an SVG, in document order, as polylines in CSS px."""
    from svgelements import SVG, Shape
    from svgelements import Path as SPath

    try:
        svg = SVG.parse(str(path), reify=True)
    except Exception as e:  # svgelements raises many kinds on bad XML
        raise InputError(f"{path}: not a readable SVG ({type(e).__name__})") from None
    out = []
    for el in svg.elements():
        if not isinstance(el, Shape) or el.values.get("visibility") == "hidden":
            continue
        no_stroke = el.stroke is None or el.stroke.value is None
        if no_stroke and (el.fill is None or el.fill.value is None):
            continue  # invisible: neither stroked nor filled
        width = float(el.stroke_width or 1.0)
        for sub in SPath(el).as_subpaths():
            sub = SPath(sub)
            length = sub.length(error=1e-3)
            if not length or length <= 0:
                continue
            n = max(2, int(np.ceil(length / step_px)) + 1)
            pts = np.asarray(sub.npoint(np.linspace(0, 1, n)), dtype=float).reshape(-1, 2)
            out.append((pts, np.full(n, width), np.full(n, np.nan)))
    return out


def load_drawing(
    source: str | Path,
    *,
    size_mm: float | None = None,
    at_mm: tuple[float, float] = (0.0, 0.0),
    step_mm: float = 0.5,
) -> Drawing:
    """Read any writable file and place it on the page.

    ``size_mm`` is the width given to the canvas (strokes, trajectories) or to the drawing's
    bounding box (foreign SVGs); without it a canvas pixel is a CSS pixel (1/96 in) and an SVG
    keeps its own units. ``at_mm`` is where the top-left corner goes on the page.
    """
    from calli import formats
    from calli.render import embedded_document

    name = str(source)
    data = formats.read_source(source)
    text = data.lstrip()[:512].lower()
    obj = None
    is_svg = text.startswith(b"<?xml") or text.startswith(b"<svg") or b"<svg" in text
    if is_svg:
        doc = embedded_document(data.decode("utf-8", "replace"))
        if doc is not None:
            obj = formats.loads(json.dumps(doc), name)
    elif name.lower().endswith(".svg"):
        raise InputError(f"{name}: not a readable SVG")
    else:
        obj = formats.loads(data, name)
        if isinstance(obj, formats.Calibration):
            raise InputError(f"{name}: is a calibration, not a drawing")
    if obj is not None:
        px_mm = (size_mm / obj.canvas.width_px) if size_mm else MM_PER_CSS_PX
        raw = _canvas_strokes(obj, step_mm / px_mm)
        origin = np.zeros(2)
        tool = obj.tool.name if isinstance(obj, formats.Trajectory) else None
        extent = (obj.canvas.width_px * px_mm, obj.canvas.height_px * px_mm)
    else:
        if str(source) == "-":
            import tempfile

            with tempfile.NamedTemporaryFile(suffix=".svg") as f:
                f.write(data)
                f.flush()
                raw = _svg_strokes(Path(f.name), step_mm / MM_PER_CSS_PX)
        else:
            raw = _svg_strokes(Path(source), step_mm / MM_PER_CSS_PX)
        if not raw:
            raise InputError(f"{name}: the SVG has no paths to write")
        allxy = np.concatenate([r[0] for r in raw])
        origin = allxy.min(axis=0)
        span = np.ptp(allxy, axis=0)
        px_mm = (size_mm / (float(span[0]) or 1.0)) if size_mm else MM_PER_CSS_PX
        tool = None
        extent = (float(span[0]) * px_mm, float(span[1]) * px_mm)
    strokes = tuple(
        PageStroke((xy - origin) * px_mm + np.asarray(at_mm, float), w * px_mm, th)
        for xy, w, th in raw
        if len(xy)
    )
    return Drawing(strokes, tool, name, extent, (float(at_mm[0]), float(at_mm[1])))
