"""The data model every stage shares, and its versioned JSON files.

Each file says what it is: ``{"format": "calli.strokes", "version": 2, ...}``. Reading a file
(1) parses it, (2) runs one-step upgrades until it reaches the version this calli writes, (3)
validates it against ``formats/<format>.v<version>.schema.json`` and (4) builds frozen records.
Coordinates are continuous canvas pixels, origin at the top-left corner, y down: pixel (row i,
column j) covers [j, j+1) × [i, i+1) and its centre is (j + 0.5, i + 0.5).
The first bad field is named by its JSON path, e.g. ``strokes[3].segments[0].w1: must be >= 0``.
Keys calli does not know are kept in ``extra`` and written back, so nothing is lost on a round trip.

Three modules: :mod:`~calli.formats.records` (the frozen dataclasses),
:mod:`~calli.formats.schema` (validation, versions, upgrades) and :mod:`~calli.formats.codec`
(JSON in and out, glyph images).
"""

from calli.formats.codec import (
    decode_glyph,
    dumps,
    encode_glyph,
    load,
    load_as,
    loads,
    parse_json,
    read_source,
    to_dict,
)
from calli.formats.records import (
    CALIBRATION,
    MAX_CANVAS_PX,
    MAX_PAGE_MM,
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
from calli.formats.schema import CURRENT, UPGRADES, json_path, upgrade, validate

__all__ = [
    "CALIBRATION",
    "CURRENT",
    "MAX_CANVAS_PX",
    "MAX_PAGE_MM",
    "STROKES",
    "TRAJECTORY",
    "UPGRADES",
    "Calibration",
    "CalliFile",
    "Canvas",
    "GlyphBox",
    "Limits",
    "Page",
    "Provenance",
    "Segment",
    "Stroke",
    "Strokes",
    "Tool",
    "Trajectory",
    "WidthToZ",
    "decode_glyph",
    "dumps",
    "encode_glyph",
    "json_path",
    "load",
    "load_as",
    "loads",
    "parse_json",
    "read_source",
    "to_dict",
    "upgrade",
    "validate",
]
