"""The data model every stage shares, and its versioned JSON files.

Each file says what it is: ``{"format": "calli.strokes", "version": 1, ...}``. Reading a file
(1) parses it, (2) runs one-step upgrades until it reaches the version this calli writes, (3)
validates it against ``formats/<format>.v<version>.schema.json`` and (4) builds frozen records.
Coordinates are continuous canvas pixels, origin at the top-left corner, y down: pixel (row i,
column j) covers [j, j+1) × [i, i+1) and its centre is (j + 0.5, i + 0.5).
The first bad field is named by its JSON path, e.g. ``strokes[3].segments[0].w1: must be >= 0``.
Keys calli does not know are kept in ``extra`` and written back, so nothing is lost on a round trip.
"""

from __future__ import annotations

import base64
import io
import itertools
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from calli import __version__
from calli.errors import FormatError, InputError, VersionError
from calli.resources import formats_dir

STROKES = "calli.strokes"
TRAJECTORY = "calli.trajectory"
CALIBRATION = "calli.calibration"

#: The version of each format this calli writes (and the newest it reads).
CURRENT: dict[str, int] = {STROKES: 1, TRAJECTORY: 1, CALIBRATION: 1}

#: One-step upgrades: (format, from_version) -> function turning a from_version dict into
#: a from_version + 1 dict. v1 is the first version of every format, so none exist yet.
UPGRADES: dict[tuple[str, int], Callable[[dict], dict]] = {}

MAX_CANVAS_PX = 16384


# --------------------------------------------------------------------------- records


@dataclass(frozen=True)
class Canvas:
    width_px: int
    height_px: int


@dataclass(frozen=True)
class Provenance:
    method: str = "unknown"
    weights: str | None = None
    calli_version: str = __version__
    source: str | None = None


@dataclass(frozen=True)
class Segment:
    """A quadratic Bézier p0 → p2 with control p1 (px) and full widths w0, w1 (px) at its ends."""

    p0: tuple[float, float]
    p1: tuple[float, float]
    p2: tuple[float, float]
    w0: float
    w1: float


@dataclass(frozen=True)
class Stroke:
    """One pen-down run."""

    segments: tuple[Segment, ...]


@dataclass(frozen=True)
class Strokes:
    """Ordered strokes over a canvas: the output of decompose."""

    canvas: Canvas
    strokes: tuple[Stroke, ...]
    glyph_png: bytes | None = None  # binarised source glyph, black ink on white
    provenance: Provenance = field(default_factory=Provenance)
    extra: dict = field(default_factory=dict)  # unknown top-level keys, kept verbatim

    format = STROKES


@dataclass(frozen=True)
class Tool:
    """A writing tool by name, with the geometry parameters it was modelled with."""

    name: str
    params: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Trajectory:
    """Tool poses along each stroke: the output of refine.

    ``strokes`` holds one float array per stroke, shape (N, 4): x_px, y_px, r_px, theta_deg.
    """

    canvas: Canvas
    tool: Tool
    strokes: tuple[np.ndarray, ...]
    glyph_png: bytes | None = None
    provenance: Provenance = field(default_factory=Provenance)
    extra: dict = field(default_factory=dict)

    format = TRAJECTORY


@dataclass(frozen=True)
class WidthToZ:
    """Stroke width on paper (mm) → robot z (mm), piecewise linear through ``knots``."""

    kind: str  # "linear" or "piecewise-linear"
    knots: tuple[tuple[float, float], ...]  # (width_mm, z_mm), sorted by width
    domain_mm: tuple[float, float]
    residual_rms_mm: float | None = None

    def z_mm(self, width_mm: np.ndarray | float) -> np.ndarray:
        w = np.clip(np.asarray(width_mm, dtype=float), *self.domain_mm)
        ws, zs = zip(*self.knots, strict=True)
        if self.kind == "linear":
            slope = (zs[1] - zs[0]) / (ws[1] - ws[0])
            return zs[0] + slope * (w - ws[0])
        return np.interp(w, ws, zs)


@dataclass(frozen=True)
class Limits:
    """The user's reach and z limits for the arm (mm), stored in a calibration."""

    r_min_mm: float = 80.0
    r_max_mm: float = 320.0
    z_min_mm: float = -90.0
    z_max_mm: float = 150.0


@dataclass(frozen=True)
class Calibration:
    """Page → robot placement and width → z for one robot and tool."""

    robot_model: str
    page_width_mm: float
    page_height_mm: float
    page_to_robot: tuple[tuple[float, float, float], tuple[float, float, float]]
    pen_up_mm: float
    touch_mm: float
    width_to_z: WidthToZ
    speed_mm_s: float = 50.0
    accel_mm_s2: float = 200.0
    limits: Limits = field(default_factory=Limits)
    tool: str | None = None
    created: str | None = None
    measurements: tuple[tuple[float, float], ...] = ()  # (z_mm, width_mm)
    extra: dict = field(default_factory=dict)

    format = CALIBRATION

    def page_to_robot_xy(self, xy_mm: np.ndarray) -> np.ndarray:
        """(N, 2) page mm → (N, 2) robot mm."""
        m = np.asarray(self.page_to_robot, dtype=float)
        return np.asarray(xy_mm, dtype=float) @ m[:, :2].T + m[:, 2]


CalliFile = Strokes | Trajectory | Calibration


# --------------------------------------------------------------------------- schemas


@cache
def _registry():
    from referencing import Registry, Resource

    resources = []
    for path in sorted(formats_dir().glob("*.schema.json")):
        schema = json.loads(path.read_text())
        resources.append((schema["$id"], Resource.from_contents(schema)))
    return Registry().with_resources(resources)


@cache
def _validator(fmt: str, version: int):
    from jsonschema import Draft202012Validator

    path = formats_dir() / f"{fmt}.v{version}.schema.json"
    schema = json.loads(path.read_text())
    return Draft202012Validator(schema, registry=_registry())


def _json_path(parts) -> str:
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or "(top level)"


def _say(error) -> str:
    """A short English message for a jsonschema error."""
    v, val = error.validator, error.validator_value
    if v == "minimum":
        return f"must be >= {val}"
    if v == "maximum":
        return f"must be <= {val} (the limit calli accepts)"
    if v == "exclusiveMinimum":
        return f"must be > {val}"
    if v == "type":
        return f"must be of type {val if isinstance(val, str) else ' or '.join(val)}"
    if v == "required":
        missing = [k for k in val if k not in error.instance]
        return f"missing required field {missing[0]!r}" if missing else error.message
    if v == "const":
        return f"must be {val!r}"
    if v == "enum":
        return f"must be one of {', '.join(map(repr, val))}"
    if v in ("minItems", "maxItems"):
        n = len(error.instance)
        return f"has {n} items, {'at least' if v == 'minItems' else 'at most'} {val} allowed"
    return error.message


def _non_finite(obj: Any, path: list) -> list | None:
    if isinstance(obj, float) and not math.isfinite(obj):
        return path
    if isinstance(obj, dict):
        items = obj.items()
    elif isinstance(obj, list):
        items = enumerate(obj)
    else:
        return None
    for k, v in items:
        found = _non_finite(v, [*path, k])
        if found is not None:
            return found
    return None


def validate(doc: Any) -> tuple[str, int]:
    """Upgrade-free check of a parsed document. Returns (format, version) or raises FormatError."""
    if not isinstance(doc, dict):
        raise FormatError("not a calli file: the top level must be a JSON object")
    fmt, version = doc.get("format"), doc.get("version")
    if fmt not in CURRENT:
        known = ", ".join(CURRENT)
        raise FormatError(f"not a calli file: format is {fmt!r}, expected one of {known}")
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise FormatError("must be a positive integer", "version")
    if version > CURRENT[fmt]:
        raise VersionError(
            f"{fmt} v{version} was written by a newer calli; this calli {__version__} reads up to "
            f"v{CURRENT[fmt]}: upgrade calli"
        )
    bad = _non_finite(doc, [])
    if bad is not None:
        raise FormatError(
            "must be a finite number (NaN and infinity are not allowed)", _json_path(bad)
        )
    errors = sorted(_validator(fmt, version).iter_errors(doc), key=lambda e: list(e.absolute_path))
    if errors:
        # The deepest error on the first bad path says the most.
        first = errors[0]
        same = [e for e in errors if list(e.absolute_path) == list(first.absolute_path)]
        first = max(same, key=lambda e: len(list(e.absolute_schema_path)))
        raise FormatError(_say(first), _json_path(first.absolute_path))
    return fmt, version


def upgrade(doc: dict) -> dict:
    """Run one-step upgrades until ``doc`` is at the version this calli writes."""
    fmt = doc.get("format")
    version = doc.get("version")
    while fmt in CURRENT and isinstance(version, int) and version < CURRENT[fmt]:
        step = UPGRADES.get((fmt, version))
        if step is None:
            raise VersionError(
                f"{fmt} v{version} is too old and no upgrade to v{version + 1} exists"
            )
        doc = step(doc)
        if doc.get("version") != version + 1:
            raise RuntimeError(f"upgrade of {fmt} v{version} did not produce v{version + 1}")
        version = doc["version"]
    return doc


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
    except FormatError as e:
        raise type(e)(f"{name}: {e}") from None
    return _BUILD[fmt](doc)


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
    )


def _extra(doc: dict, known: set[str]) -> dict:
    return {k: v for k, v in doc.items() if k not in known}


_COMMON = {"format", "version", "canvas", "strokes", "glyph", "provenance"}


def _build_strokes(doc: dict) -> Strokes:
    strokes = tuple(
        Stroke(
            tuple(
                Segment(_pt(s["p0"]), _pt(s["p1"]), _pt(s["p2"]), float(s["w0"]), float(s["w1"]))
                for s in st["segments"]
            )
        )
        for st in doc["strokes"]
    )
    return Strokes(_canvas(doc["canvas"]), strokes, _glyph(doc), _prov(doc), _extra(doc, _COMMON))


def _build_trajectory(doc: dict) -> Trajectory:
    strokes = tuple(np.asarray(st["points"], dtype=float).reshape(-1, 4) for st in doc["strokes"])
    for a in strokes:
        a.setflags(write=False)
    tool = Tool(doc["tool"]["name"], {k: float(v) for k, v in doc["tool"]["params"].items()})
    return Trajectory(
        _canvas(doc["canvas"]),
        tool,
        strokes,
        _glyph(doc),
        _prov(doc),
        _extra(doc, _COMMON | {"tool"}),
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
        }
    }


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
                    ]
                }
                for st in obj.strokes
            ],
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
                {"points": [[_r(v) for v in row] for row in np.asarray(a, dtype=float)]}
                for a in obj.strokes
            ],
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
    from PIL import Image

    img = Image.fromarray(~np.asarray(ink, dtype=bool)).convert("1")
    buf = io.BytesIO()
    img.save(buf, format="PNG", optimize=True)
    return buf.getvalue()


def decode_glyph(png: bytes) -> np.ndarray:
    """1-bit PNG → boolean ink mask (True = ink)."""
    from PIL import Image

    try:
        img = Image.open(io.BytesIO(png)).convert("L")
    except Exception:
        raise FormatError("is not a PNG image", "glyph.data") from None
    return np.asarray(img) < 128
