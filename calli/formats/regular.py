"""The schema's rules for strokes and trajectory files, checked without JSON Schema.

Importing jsonschema costs ~0.1 s and checking a glyph's hundreds of segments or poses with it
~50 µs each, more than a one-glyph ``calli refine`` may take in all. :func:`regular` says
whether a document certainly passes its schema, checking every rule of the current strokes and
trajectory schemas in plain Python (the numbers all at once with numpy), with the limits read
from the schema files themselves. It answers False on anything irregular, and the caller then
runs the schema, which names the first bad field; so a False costs time, never a message.
"""

from __future__ import annotations

import itertools
import json
from functools import cache
from typing import Any

import numpy as np

from calli.formats.records import STROKES, TRAJECTORY
from calli.resources import formats_dir

_SEGMENT_KEYS = ("p0", "p1", "p2", "w0", "w1")
_SEGMENT_KEY_SET = frozenset(_SEGMENT_KEYS)
_STROKE_KEYS = frozenset(("segments", "glyph"))
_POSE_STROKE_KEYS = frozenset(("points", "glyph"))


def _schema(fmt: str, version: int) -> dict:
    return json.loads((formats_dir() / f"{fmt}.v{version}.schema.json").read_text())


def _range(array: dict) -> tuple[np.ndarray, np.ndarray]:
    """The least and greatest value of each item of a fixed-length array of numbers."""
    items = array["prefixItems"]
    if not array["minItems"] == array["maxItems"] == len(items):
        raise ValueError("not a fixed-length array")
    if any(x["type"] != "number" for x in items):
        raise ValueError("not an array of numbers")
    return (
        np.array([x["minimum"] for x in items], float),
        np.array([x["maximum"] for x in items], float),
    )


@cache
def _segment_rules(version: int) -> tuple[np.ndarray, np.ndarray]:
    """The least and greatest value of a strokes segment's 8 numbers (p0, p1, p2, w0, w1), as
    the schema's ``point`` and ``width`` definitions set them."""
    defs = _schema(STROKES, version)["$defs"]
    point_lo, point_hi = _range(defs["point"])
    w = defs["width"]
    lo = np.r_[np.tile(point_lo, 3), [w["minimum"]] * 2]
    return lo, np.r_[np.tile(point_hi, 3), [w["maximum"]] * 2]


@cache
def _rules(version: int) -> dict:
    """The limits of the strokes and trajectory schemas of ``version`` (they share $defs)."""
    defs = _schema(STROKES, version)["$defs"]
    traj = _schema(TRAJECTORY, version)["properties"]
    pose = traj["strokes"]["items"]["properties"]["points"]["items"]
    page = defs["page"]["properties"]
    cv = defs["canvas"]["properties"]["width"], defs["canvas"]["properties"]["height"]
    return {
        "pose": _range(pose),
        "canvas": [(c["minimum"], c["maximum"]) for c in cv],
        "page_mm": (page["width_mm"]["maximum"], page["height_mm"]["maximum"]),
        "box": _range(page["glyphs"]["items"]["properties"]["box"]),
        "tools": tuple(traj["tool"]["properties"]["name"]["enum"]),
        "encoding": defs["glyph"]["properties"]["encoding"]["const"],
    }


def _number(v: Any) -> bool:
    """JSON Schema's "number" (a bool is not one)."""
    return type(v) in (int, float)


def _within(rows: list, lo: np.ndarray, hi: np.ndarray) -> bool:
    """Whether ``rows`` are lists of len(lo) numbers, each within its column's bounds."""
    n = len(lo)
    if not all(type(r) is list and len(r) == n for r in rows):
        return False
    if not set(map(type, itertools.chain.from_iterable(rows))) <= {int, float}:
        return False
    if not rows:
        return True
    try:
        a = np.array(rows, float)
    except OverflowError:  # an integer too large for a float
        return False
    return bool(((a >= lo) & (a <= hi)).all())


def segments_regular(doc: dict, version: int) -> bool:
    """Whether every stroke of a strokes document passes the schema's stroke rules: a non-empty
    list of segments, each with its 8 numbers in range, and a glyph index ≥ 0 if any; and holds
    nothing more than calli writes (else the schema and the non-finite walk read it all)."""
    strokes = doc.get("strokes")
    if type(strokes) is not list:
        return False
    rows = []
    for st in strokes:
        if type(st) is not dict or not st.keys() <= _STROKE_KEYS:
            return False
        segs = st.get("segments")
        if type(segs) is not list or not segs or not _glyph_index(st):
            return False
        for g in segs:
            if type(g) is not dict or g.keys() != _SEGMENT_KEY_SET:
                return False
            if not all(type(g[k]) is list and len(g[k]) == 2 for k in _SEGMENT_KEYS[:3]):
                return False
            rows.append([*g["p0"], *g["p1"], *g["p2"], g["w0"], g["w1"]])
    return _within(rows, *_segment_rules(version))


def poses_regular(doc: dict, version: int) -> bool:
    """Whether every stroke of a trajectory passes the schema's stroke rules (a non-empty list
    of poses of 4 numbers in range, a glyph index ≥ 0 if any) and holds nothing more."""
    strokes = doc.get("strokes")
    if type(strokes) is not list:
        return False
    rows = []
    for st in strokes:
        if type(st) is not dict or not st.keys() <= _POSE_STROKE_KEYS:
            return False
        pts = st.get("points")
        if type(pts) is not list or not pts or not _glyph_index(st):
            return False
        rows.extend(pts)
    return _within(rows, *_rules(version)["pose"])


def _glyph_index(st: dict) -> bool:
    return "glyph" not in st or (type(st["glyph"]) is int and st["glyph"] >= 0)


def _rest_regular(doc: dict, rules: dict) -> bool:
    """The rules outside the strokes: canvas, glyph image, provenance, page."""
    canvas = doc.get("canvas")
    if type(canvas) is not dict:
        return False
    for key, (lo, hi) in zip(("width", "height"), rules["canvas"], strict=True):
        v = canvas.get(key)
        if type(v) is not int or not lo <= v <= hi:
            return False
    g = doc.get("glyph")
    if "glyph" in doc and not (type(g) is dict and g.get("encoding") == rules["encoding"]):
        return False
    if "glyph" in doc and not (type(g.get("data")) is str and g["data"]):
        return False
    p = doc.get("provenance", {})
    if type(p) is not dict:
        return False
    if any(k in p and type(p[k]) is not str for k in ("method", "calli_version")):
        return False
    if any(k in p and p[k] is not None and type(p[k]) is not str for k in ("weights", "source")):
        return False
    if "fallback" in p and p["fallback"] is not None and type(p["fallback"]) is not str:
        return False
    c = p.get("ink_coverage")
    if c is not None and not (_number(c) and 0 <= c <= 1):
        return False
    return "page" not in doc or _page_regular(doc["page"], rules)


def _page_regular(page: Any, rules: dict) -> bool:
    if type(page) is not dict or type(page.get("glyphs")) is not list:
        return False
    for key, hi in zip(("width_mm", "height_mm"), rules["page_mm"], strict=True):
        v = page.get(key)
        if not _number(v) or not 0 < v <= hi:
            return False
    boxes = []
    for g in page["glyphs"]:
        if type(g) is not dict or "box" not in g:
            return False
        if "char" in g and g["char"] is not None and type(g["char"]) is not str:
            return False
        boxes.append(g["box"])
    return _within(boxes, *rules["box"])


def _tool_regular(tool: Any, rules: dict) -> bool:
    if type(tool) is not dict or type(tool.get("name")) is not str:
        return False
    if tool["name"] not in rules["tools"] or type(tool.get("params")) is not dict:
        return False
    return all(_number(v) for v in tool["params"].values())


def regular(doc: dict, fmt: str, version: int) -> bool:
    """Whether ``doc`` certainly passes the schema of a strokes or trajectory file of the
    version calli writes (``fmt`` and ``version`` being its format and version); False when
    unsure. Older versions go to their schema (the caller's job: it knows which is current)."""
    if fmt not in (STROKES, TRAJECTORY) or doc.get("format") != fmt:
        return False
    if type(doc.get("version")) is not int or doc["version"] != version:
        return False
    try:
        rules = _rules(version)
    except (OSError, KeyError, TypeError, ValueError):  # a schema of another shape: use it
        return False
    if fmt == TRAJECTORY:
        if not _tool_regular(doc.get("tool"), rules) or not poses_regular(doc, version):
            return False
    elif not segments_regular(doc, version):
        return False
    return _rest_regular(doc, rules)
