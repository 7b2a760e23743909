"""Checking a parsed document against its schema, and the one-step upgrades between versions.

Each format and version has one JSON Schema, ``formats/<format>.v<version>.schema.json``. The
first bad field is named by its JSON path, e.g. ``strokes[3].segments[0].w1: must be >= 0``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from functools import cache
from typing import Any

from calli import __version__
from calli.errors import FormatError, VersionError
from calli.formats.records import CALIBRATION, STROKES, TRAJECTORY
from calli.formats.regular import poses_regular, regular, segments_regular
from calli.resources import formats_dir

#: The version of each format this calli writes (and the newest it reads).
CURRENT: dict[str, int] = {STROKES: 2, TRAJECTORY: 2, CALIBRATION: 1}


def _v1_to_v2(doc: dict) -> dict:
    """strokes/trajectory v1 → v2: v2 only adds optional fields (a page, each stroke's glyph),
    so a v1 file is a single glyph as it stands."""
    return dict(doc, version=2)


#: One-step upgrades: (format, from_version) -> function turning a from_version dict into
#: a from_version + 1 dict.
UPGRADES: dict[tuple[str, int], Callable[[dict], dict]] = {
    (STROKES, 1): _v1_to_v2,
    (TRAJECTORY, 1): _v1_to_v2,
}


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


def json_path(parts) -> str:
    """``["strokes", 3, "glyph"]`` → ``strokes[3].glyph``."""
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or "(top level)"


def _say(error) -> str:
    """A short English message for a jsonschema error."""
    v, val = error.validator, error.validator_value
    if v == "minimum":
        return f"must be >= {val}" + (" (the limit calli accepts)" if val < 0 else "")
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


def _first_of_each(doc: dict, key: str) -> dict:
    """The document cut to its first stroke's first ``key`` item (segment or pose), for the rest
    of the checks: every stroke has passed its rules already."""
    first = doc["strokes"][:1]
    return dict(doc, strokes=[dict(st, **{key: st[key][:1]}) for st in first])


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
    small = doc  # what the non-finite walk and the schema still have to read
    if fmt == STROKES and segments_regular(doc, version):
        # every segment has passed its rules (finite, in bounds) and the strokes hold nothing
        # else: the rest of the checks need only the first stroke's first segment
        small = _first_of_each(doc, "segments")
    elif fmt == TRAJECTORY and poses_regular(doc, version):
        small = _first_of_each(doc, "points")  # the same for the poses
    bad = _non_finite(small, [])
    if bad is not None:
        raise FormatError(
            "must be a finite number (NaN and infinity are not allowed)", json_path(bad)
        )
    if version == CURRENT[fmt] and regular(doc, fmt, version):
        return fmt, version  # every rule checked without JSON Schema (calli.formats.regular)
    errors = sorted(
        _validator(fmt, version).iter_errors(small), key=lambda e: list(e.absolute_path)
    )
    if errors:
        # The deepest error on the first bad path says the most.
        first = errors[0]
        same = [e for e in errors if list(e.absolute_path) == list(first.absolute_path)]
        first = max(same, key=lambda e: len(list(e.absolute_schema_path)))
        raise FormatError(_say(first), json_path(first.absolute_path))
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
