"""Stage 3: draw strokes and trajectories as PNG or SVG.

Coordinates are continuous: pixel (i, j) covers [j, j+1) × [i, i+1), its centre at
(j + 0.5, i + 0.5). Drawing happens on a 4× supersampled canvas that is box-filtered down, so edge
pixels get their true coverage. Strokes render as variable-width centrelines: discs of the local
width every half output pixel along each Bézier. A trajectory renders with its tool: the
footprint at every pose, and the convex hull of each pair of consecutive footprints, so fast
motion leaves no gaps.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import numpy as np

from calli.formats import CalliFile, Strokes, Trajectory, decode_glyph, to_dict
from calli.geometry import sample_stroke
from calli.utensils import get_tool

CALLI_NS = "https://calli.invalid/ns/1"
INKSCAPE_NS = "http://www.inkscape.org/namespaces/inkscape"
MAX_RENDER_PX = 8192
_SHIFT = 4  # cv2 sub-pixel bits
_ONE = 1 << _SHIFT


def _scale_for(obj: CalliFile, size: int | None) -> tuple[float, int, int]:
    w, h = obj.canvas.width_px, obj.canvas.height_px
    s = 1.0 if size is None else size / w
    out_w, out_h = max(1, round(w * s)), max(1, round(h * s))
    if max(out_w, out_h) > MAX_RENDER_PX:
        raise ValueError(
            f"the rendering would be {out_w}×{out_h} px, over the {MAX_RENDER_PX} px limit"
        )
    return s, out_w, out_h


def order_colours(n: int) -> np.ndarray:
    """RGB uint8 (n, 3) running blue → red with writing order."""
    if n <= 0:
        return np.zeros((0, 3), np.uint8)
    t = np.linspace(0.0, 1.0, n) if n > 1 else np.zeros(1)
    # Through violet keeps every colour saturated and far from the grey overlay.
    r = np.clip(2 * t, 0, 1)
    b = np.clip(2 * (1 - t), 0, 1)
    g = 0.15 * np.ones_like(t)
    return (np.column_stack([r, g, b]) * 230).astype(np.uint8)


def _draw_centreline(img: np.ndarray, xyw: np.ndarray, s: float, colour) -> None:
    import cv2

    for x, y, w in xyw:
        r = max(w * s / 2.0, 0.5)
        cv2.circle(
            img,
            (round((x * s - 0.5) * _ONE), round((y * s - 0.5) * _ONE)),
            round(r * _ONE),
            colour,
            -1,
            cv2.LINE_8,
            _SHIFT,
        )


def _draw_footprints(
    img: np.ndarray, tool, pts: np.ndarray, s: float, canvas_w: float, colour
) -> None:
    import cv2

    prev = None
    for x, y, r, th in pts:
        poly = tool.polygon(x * s - 0.5, y * s - 0.5, r * s, th, canvas_w * s)
        shape = (
            poly
            if prev is None
            else cv2.convexHull(np.vstack([prev, poly]).astype(np.float32))[:, 0]
        )
        cv2.fillConvexPoly(img, np.round(shape * _ONE).astype(np.int32), colour, cv2.LINE_8, _SHIFT)
        prev = poly


def ink(obj: Strokes | Trajectory, size: int | None = None) -> np.ndarray:
    """Ink coverage in [0, 1], float32 (H, W), at the canvas size or ``size`` px wide."""
    s, w, h = _scale_for(obj, size)
    img = np.zeros((h, w), np.uint8)
    _draw(obj, img, s, [255] * max(1, len(obj.strokes)))
    return img.astype(np.float32) / 255.0


def _draw(obj: Strokes | Trajectory, img: np.ndarray, s: float, colours) -> None:
    """Draw onto ``img`` through a supersampled canvas, so edge pixels get their true coverage.

    (OpenCV's anti-aliased fills widen shapes by about a pixel; box-filtering a 4× drawing
    does not.)
    """
    import cv2

    h, w = img.shape[:2]
    ss = 4 if max(h, w) <= 2048 else 2 if max(h, w) <= 4096 else 1
    big = cv2.resize(img, (w * ss, h * ss), interpolation=cv2.INTER_NEAREST) if ss > 1 else img
    _draw_big(obj, big, s * ss, colours)
    if ss > 1:
        img[...] = cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA)


def _draw_big(obj: Strokes | Trajectory, img: np.ndarray, s: float, colours) -> None:
    if isinstance(obj, Strokes):
        for stroke, c in zip(obj.strokes, colours, strict=False):
            # A disc every 2 drawing px (half an output px at 4× supersampling) is smooth enough.
            _draw_centreline(img, sample_stroke(stroke, step_px=2.0 / max(s, 1e-6)), s, _c(c))
    else:
        tool = get_tool(obj.tool.name, obj.tool.params)
        for pts, c in zip(obj.strokes, colours, strict=False):
            _draw_footprints(img, tool, pts, s, obj.canvas.width_px, _c(c))


def _c(c) -> tuple:
    return tuple(int(v) for v in np.atleast_1d(c))


def stroke_starts(obj: Strokes | Trajectory) -> list[tuple[float, float]]:
    if isinstance(obj, Strokes):
        return [st.segments[0].p0 for st in obj.strokes]
    return [(float(p[0, 0]), float(p[0, 1])) for p in obj.strokes]


def picture(
    obj: Strokes | Trajectory, size: int | None = None, order: bool = False, overlay: bool = False
) -> np.ndarray:
    """The rendering as uint8: grey (H, W) for plain ink, RGB (H, W, 3) with order or overlay."""
    import cv2

    s, w, h = _scale_for(obj, size)
    if not order and not overlay:
        return (255 - ink(obj, size) * 255).round().astype(np.uint8)
    img = np.full((h, w, 3), 255, np.uint8)
    if overlay and obj.glyph_png:
        glyph = decode_glyph(obj.glyph_png)
        glyph = cv2.resize(glyph.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0
        img[glyph] = (215, 215, 215)
    n = len(obj.strokes)
    colours = order_colours(n) if order else np.zeros((n, 3), np.uint8)
    _draw(obj, img, s, colours)
    if order:
        fs = max(0.3, min(w, h) / 700)
        for i, (x, y) in enumerate(stroke_starts(obj)):
            org = (int(x * s) + 2, int(y * s) - 2)
            cv2.putText(
                img, str(i + 1), org, cv2.FONT_HERSHEY_SIMPLEX, fs, (255, 255, 255), 3, cv2.LINE_AA
            )
            cv2.putText(
                img,
                str(i + 1),
                org,
                cv2.FONT_HERSHEY_SIMPLEX,
                fs,
                _c(colours[i] // 2),
                1,
                cv2.LINE_AA,
            )
    return img


def record_strokes(rec, obj: Strokes | Trajectory, size: int | None = None) -> None:
    """Log the canvas after each stroke, coloured by order, on the ``stroke`` timeline."""
    from dataclasses import replace

    for i in range(len(obj.strokes)):
        rec.set_step("stroke", i + 1)
        rec.image("canvas", picture(replace(obj, strokes=obj.strokes[: i + 1]), size, order=True))


def png(
    obj: Strokes | Trajectory, size: int | None = None, order: bool = False, overlay: bool = False
) -> bytes:
    from calli.io import png_bytes

    return png_bytes(picture(obj, size, order, overlay))


def _path_d(pts: np.ndarray) -> str:
    return "M" + " L".join(f"{x:.2f},{y:.2f}" for x, y in pts[:, :2])


def _stroke_d(obj: Strokes | Trajectory, i: int) -> tuple[str, float]:
    """SVG path data of stroke i, and its mean full width in px."""
    if isinstance(obj, Strokes):
        segs = obj.strokes[i].segments
        d = f"M{segs[0].p0[0]:.2f},{segs[0].p0[1]:.2f}"
        d += "".join(f" Q{s.p1[0]:.2f},{s.p1[1]:.2f} {s.p2[0]:.2f},{s.p2[1]:.2f}" for s in segs)
        return d, float(np.mean([(s.w0 + s.w1) / 2 for s in segs]))
    pts = obj.strokes[i]
    d = _path_d(pts) if len(pts) > 1 else f"M{pts[0, 0]:.2f},{pts[0, 1]:.2f} l0.01,0"
    return d, float(2 * pts[:, 2].mean())


def svg(obj: Strokes | Trajectory, width_mm: float | None = None, order: bool = False) -> str:
    """An SVG with one ``<path>`` per stroke, in writing order, never reversed.

    The paths sit in one Inkscape layer; sizes are in mm with a viewBox in canvas px; the whole
    calli document is embedded in ``<metadata>`` so that reading the SVG back loses nothing.
    """
    import svgwrite

    w, h = obj.canvas.width_px, obj.canvas.height_px
    width_mm = width_mm or w * 25.4 / 96.0  # default: CSS px
    height_mm = width_mm * h / w
    dwg = svgwrite.Drawing(
        size=(f"{width_mm:.3f}mm", f"{height_mm:.3f}mm"), viewBox=f"0 0 {w} {h}", debug=False
    )
    dwg.attribs["xmlns:inkscape"] = INKSCAPE_NS
    kind = "strokes" if isinstance(obj, Strokes) else f"{obj.tool.name} trajectory"
    layer = dwg.g(
        id="layer1", **{"inkscape:groupmode": "layer", "inkscape:label": f"1 calli {kind}"}
    )
    layer.attribs.update(fill="none", stroke="black")
    layer.attribs["stroke-linecap"] = "round"
    layer.attribs["stroke-linejoin"] = "round"
    colours = order_colours(len(obj.strokes))
    for i in range(len(obj.strokes)):
        d, width = _stroke_d(obj, i)
        path = dwg.path(d=d, id=f"stroke{i + 1}")
        path.attribs["stroke-width"] = f"{width:.3f}"
        path.attribs["data-calli-order"] = str(i + 1)
        if order:
            path.attribs["stroke"] = "rgb({},{},{})".format(*colours[i])
        layer.add(path)
    dwg.add(layer)
    ET.register_namespace("calli", CALLI_NS)
    meta = ET.Element(f"{{{CALLI_NS}}}document")
    meta.text = json.dumps(to_dict(obj), ensure_ascii=False, separators=(",", ":"))
    dwg.set_metadata(meta)
    return dwg.tostring()


def embedded_document(svg_text: str) -> dict | None:
    """The calli document embedded in an SVG that calli wrote, or None."""
    try:
        root = ET.fromstring(svg_text)
    except ET.ParseError:
        return None
    node = root.find(f".//{{{CALLI_NS}}}document")
    return json.loads(node.text) if node is not None and node.text else None
