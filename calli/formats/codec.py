"""Reading and writing calli files: parse, upgrade, validate, build frozen records, and back."""

from __future__ import annotations

import base64
import io
import itertools
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from calli.errors import FormatError, InputError
from calli.formats.records import (
    CALIBRATION,
    STROKES,
    TRAJECTORY,
    Calibration,
    CalliFile,
    Canvas,
    GlyphBox,
    Limits,
    Page,
    Provenance,
    Segment,
    Stroke,
    Strokes,
    Tool,
    Trajectory,
    WidthToZ,
)
from calli.formats.schema import CURRENT, upgrade, validate

# --------------------------------------------------------------------------- reading


def parse_json(text: str | bytes, name: str = "input") -> Any:
    if isinstance(text, bytes):
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError:
            raise InputError(f"{name}: not a calli file (not UTF-8 text)") from None
    if not text.strip():
        raise InputError(f"{name}: the file is empty")
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise InputError(
            f"{name}: not JSON ({e.msg} at line {e.lineno} column {e.colno})"
        ) from None


def read_source(source: str | Path) -> bytes:
    """Bytes of a path, or of stdin for ``-``."""
    import sys

    if str(source) == "-":
        return sys.stdin.buffer.read()
    path = Path(source)
    if not path.exists():
        raise InputError(f"{path}: no such file")
    if path.is_dir():
        raise InputError(f"{path}: is a folder, expected a file")
    return path.read_bytes()


def loads(data: str | bytes, name: str = "input") -> CalliFile:
    """Parse, upgrade, validate and build the record for any calli file."""
    doc = parse_json(data, name)
    try:
        if isinstance(doc, dict):
            doc = upgrade(doc)
        fmt, _ = validate(doc)
        return _BUILD[fmt](doc)
    except FormatError as e:
        raise type(e)(f"{name}: {e}") from None


def load(source: str | Path) -> CalliFile:
    name = "stdin" if str(source) == "-" else str(source)
    return loads(read_source(source), name)


def load_as(source: str | Path, *kinds: type) -> CalliFile:
    obj = load(source)
    if not isinstance(obj, kinds):
        want = " or ".join(k.format for k in kinds)
        raise InputError(f"{source}: is a {obj.format} file, expected {want}")
    return obj


def _pt(p) -> tuple[float, float]:
    return (float(p[0]), float(p[1]))


def _canvas(d: dict) -> Canvas:
    return Canvas(int(d["width"]), int(d["height"]))


def _glyph(doc: dict) -> bytes | None:
    g = doc.get("glyph")
    if not g:
        return None
    try:
        return base64.b64decode(g["data"], validate=True)
    except ValueError:
        raise FormatError("is not valid base64", "glyph.data") from None


def _prov(doc: dict) -> Provenance:
    p = doc.get("provenance") or {}
    return Provenance(
        method=p.get("method", "unknown"),
        weights=p.get("weights"),
        calli_version=p.get("calli_version", "unknown"),
        source=p.get("source"),
        ink_coverage=p.get("ink_coverage"),
        fallback=p.get("fallback"),
    )


def _page(doc: dict, glyph_of: list[int | None]) -> Page | None:
    """The page of a v2 file, with each stroke's glyph index checked against it."""
    pg = doc.get("page")
    if pg is None:
        for i, g in enumerate(glyph_of):
            if g is not None:
                raise FormatError("a stroke names its glyph only on a page", f"strokes[{i}].glyph")
        return None
    glyphs = tuple(GlyphBox(tuple(float(v) for v in g["box"]), g.get("char")) for g in pg["glyphs"])
    for i, g in enumerate(glyph_of):
        if g is None:
            raise FormatError("a page's strokes each name their glyph", f"strokes[{i}]")
        if g >= len(glyphs):
            raise FormatError(f"the page has {len(glyphs)} glyphs", f"strokes[{i}].glyph")
    return Page(float(pg["width_mm"]), float(pg["height_mm"]), glyphs)


def _extra(doc: dict, known: set[str]) -> dict:
    return {k: v for k, v in doc.items() if k not in known}


_COMMON = {"format", "version", "canvas", "strokes", "glyph", "provenance", "page"}


def _build_strokes(doc: dict) -> Strokes:
    strokes = tuple(
        Stroke(
            tuple(
                Segment(_pt(s["p0"]), _pt(s["p1"]), _pt(s["p2"]), float(s["w0"]), float(s["w1"]))
                for s in st["segments"]
            ),
            st.get("glyph"),
        )
        for st in doc["strokes"]
    )
    page = _page(doc, [st.glyph for st in strokes])
    return Strokes(
        _canvas(doc["canvas"]), strokes, _glyph(doc), _prov(doc), _extra(doc, _COMMON), page
    )


def _build_trajectory(doc: dict) -> Trajectory:
    strokes = tuple(np.asarray(st["points"], dtype=float).reshape(-1, 4) for st in doc["strokes"])
    for a in strokes:
        a.setflags(write=False)
    glyph_of = [st.get("glyph") for st in doc["strokes"]]
    page = _page(doc, glyph_of)
    tool = Tool(doc["tool"]["name"], {k: float(v) for k, v in doc["tool"]["params"].items()})
    return Trajectory(
        _canvas(doc["canvas"]),
        tool,
        strokes,
        _glyph(doc),
        _prov(doc),
        _extra(doc, _COMMON | {"tool"}),
        page,
        tuple(glyph_of) if page is not None else (),
    )


def _build_calibration(doc: dict) -> Calibration:
    wz = doc["width_to_z"]
    knots = tuple((float(w), float(z)) for w, z in wz["knots"])
    ws = [k[0] for k in knots]
    if wz["kind"] == "linear" and len(knots) != 2:
        raise FormatError("a linear map has exactly 2 knots", "width_to_z.knots")
    if any(b <= a for a, b in itertools.pairwise(ws)):
        raise FormatError("knot widths must increase strictly", "width_to_z.knots")
    lim = doc["limits"]
    ws_ = lim["workspace"]
    known = {"format", "version", "robot", "tool", "page", "page_to_robot", "z", "width_to_z"}
    known |= {"limits", "created", "measurements"}
    return Calibration(
        robot_model=doc["robot"]["model"],
        page_width_mm=float(doc["page"]["width_mm"]),
        page_height_mm=float(doc["page"]["height_mm"]),
        page_to_robot=tuple(tuple(float(v) for v in row) for row in doc["page_to_robot"]),
        pen_up_mm=float(doc["z"]["pen_up_mm"]),
        touch_mm=float(doc["z"]["touch_mm"]),
        width_to_z=WidthToZ(
            wz["kind"],
            knots,
            (float(wz["domain_mm"][0]), float(wz["domain_mm"][1])),
            wz.get("residual_rms_mm"),
        ),
        speed_mm_s=float(lim["speed_mm_s"]),
        accel_mm_s2=float(lim["accel_mm_s2"]),
        limits=Limits(
            float(ws_["r_min_mm"]),
            float(ws_["r_max_mm"]),
            float(ws_["z_min_mm"]),
            float(ws_["z_max_mm"]),
        ),
        tool=doc.get("tool"),
        created=doc.get("created"),
        measurements=tuple(
            (float(m["z_mm"]), float(m["width_mm"])) for m in doc.get("measurements", [])
        ),
        extra=_extra(doc, known),
    )


_BUILD: dict[str, Callable[[dict], CalliFile]] = {
    STROKES: _build_strokes,
    TRAJECTORY: _build_trajectory,
    CALIBRATION: _build_calibration,
}


# --------------------------------------------------------------------------- writing


def _r(x: float, nd: int = 3) -> float:
    return round(float(x), nd)


def _glyph_doc(png: bytes | None) -> dict:
    return (
        {"glyph": {"encoding": "png;base64", "data": base64.b64encode(png).decode()}} if png else {}
    )


def _prov_doc(p: Provenance) -> dict:
    return {
        "provenance": {
            "method": p.method,
            "weights": p.weights,
            "calli_version": p.calli_version,
            "source": p.source,
            **({"ink_coverage": _r(p.ink_coverage, 4)} if p.ink_coverage is not None else {}),
            **({"fallback": p.fallback} if p.fallback is not None else {}),
        }
    }


def _page_doc(page: Page | None) -> dict:
    if page is None:
        return {}
    glyphs = [{"char": g.char, "box": [_r(v) for v in g.box_px]} for g in page.glyphs]
    return {"page": {"width_mm": page.width_mm, "height_mm": page.height_mm, "glyphs": glyphs}}


def _glyph_key(glyph: int | None) -> dict:
    return {} if glyph is None else {"glyph": int(glyph)}


def to_dict(obj: CalliFile) -> dict:
    """The JSON document of a record (validated before it is returned)."""
    if isinstance(obj, Strokes):
        doc = {
            "format": STROKES,
            "version": CURRENT[STROKES],
            "canvas": {"width": obj.canvas.width_px, "height": obj.canvas.height_px},
            "strokes": [
                {
                    "segments": [
                        {
                            "p0": [_r(s.p0[0]), _r(s.p0[1])],
                            "p1": [_r(s.p1[0]), _r(s.p1[1])],
                            "p2": [_r(s.p2[0]), _r(s.p2[1])],
                            "w0": _r(s.w0),
                            "w1": _r(s.w1),
                        }
                        for s in st.segments
                    ],
                    **_glyph_key(st.glyph),
                }
                for st in obj.strokes
            ],
            **_page_doc(obj.page),
            **_prov_doc(obj.provenance),
            **_glyph_doc(obj.glyph_png),
        }
    elif isinstance(obj, Trajectory):
        doc = {
            "format": TRAJECTORY,
            "version": CURRENT[TRAJECTORY],
            "canvas": {"width": obj.canvas.width_px, "height": obj.canvas.height_px},
            "tool": {"name": obj.tool.name, "params": dict(obj.tool.params)},
            "strokes": [
                {
                    "points": [[_r(v) for v in row] for row in np.asarray(a, dtype=float)],
                    **_glyph_key(obj.glyph_of[i] if obj.page is not None else None),
                }
                for i, a in enumerate(obj.strokes)
            ],
            **_page_doc(obj.page),
            **_prov_doc(obj.provenance),
            **_glyph_doc(obj.glyph_png),
        }
    elif isinstance(obj, Calibration):
        wz = obj.width_to_z
        doc = {
            "format": CALIBRATION,
            "version": CURRENT[CALIBRATION],
            "robot": {"model": obj.robot_model},
            "page": {"width_mm": obj.page_width_mm, "height_mm": obj.page_height_mm},
            "page_to_robot": [list(row) for row in obj.page_to_robot],
            "z": {"pen_up_mm": obj.pen_up_mm, "touch_mm": obj.touch_mm},
            "width_to_z": {
                "kind": wz.kind,
                "knots": [list(k) for k in wz.knots],
                "domain_mm": list(wz.domain_mm),
                **(
                    {"residual_rms_mm": wz.residual_rms_mm}
                    if wz.residual_rms_mm is not None
                    else {}
                ),
            },
            "limits": {
                "speed_mm_s": obj.speed_mm_s,
                "accel_mm_s2": obj.accel_mm_s2,
                "workspace": {
                    "r_min_mm": obj.limits.r_min_mm,
                    "r_max_mm": obj.limits.r_max_mm,
                    "z_min_mm": obj.limits.z_min_mm,
                    "z_max_mm": obj.limits.z_max_mm,
                },
            },
            **({"tool": obj.tool} if obj.tool else {}),
            **({"created": obj.created} if obj.created else {}),
            "measurements": [{"z_mm": z, "width_mm": w} for z, w in obj.measurements],
        }
    else:
        raise TypeError(f"not a calli record: {type(obj).__name__}")
    doc.update(obj.extra)
    validate(doc)
    return doc


def dumps(obj: CalliFile) -> str:
    return json.dumps(to_dict(obj), ensure_ascii=False, separators=(",", ":")) + "\n"


# --------------------------------------------------------------------------- glyph images


def encode_glyph(ink: np.ndarray) -> bytes:
    """A boolean ink mask (True = ink) → 1-bit PNG, black ink on white."""
    import cv2

    paper = np.where(np.asarray(ink, dtype=bool), 0, 255).astype(np.uint8)
    ok, png = cv2.imencode(".png", paper, [cv2.IMWRITE_PNG_BILEVEL, 1])
    if not ok:  # pragma: no cover - OpenCV encodes any 2-D uint8 image
        raise ValueError("could not encode the glyph as PNG")
    return png.tobytes()


def decode_glyph(png: bytes) -> np.ndarray:
    """1-bit PNG → boolean ink mask (True = ink).

    A PNG of one 8-bit grey channel holding only black and white (what :func:`encode_glyph`
    writes) is read with OpenCV, which refine has loaded anyway; anything else with Pillow,
    whose first image costs ~0.1 s of plugin loading. Both read such a PNG to the same pixels.
    """
    if png[:8] == b"\x89PNG\r\n\x1a\n":
        import cv2

        img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED)
        plain = img is not None and img.ndim == 2 and img.dtype == np.uint8
        if plain and not ((img != 0) & (img != 255)).any():
            return img < 128
    from PIL import Image

    try:
        img = Image.open(io.BytesIO(png)).convert("L")
    except Exception:
        raise FormatError("is not a PNG image", "glyph.data") from None
    return np.asarray(img) < 128
