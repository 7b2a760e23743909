"""Frozen settings records from JSON: the one reader every config and card goes through.

``settings_from(Config, data)`` builds a dataclass from a dict or JSON text: JSON lists become
tuples where the field holds a tuple, a nested dataclass field is built the same way, and keys
the class does not know are dropped (``strict=False``, for cards written by other versions) or
refused (``strict=True``, for a file a user wrote by hand).
"""

from __future__ import annotations

import dataclasses
import json
from typing import Any, TypeVar

from calli.errors import InputError

T = TypeVar("T")


def _default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def settings_from(cls: type[T], data: str | bytes | dict, *, strict: bool = False) -> T:
    """An instance of the dataclass ``cls`` from ``data`` (see the module)."""
    if isinstance(data, str | bytes):
        try:
            data = json.loads(data)
        except json.JSONDecodeError as e:
            raise InputError(f"{cls.__name__}: not JSON ({e.msg}, line {e.lineno})") from None
    if not isinstance(data, dict):
        raise InputError(f"{cls.__name__}: expected a JSON object, got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(fields))
    if strict and unknown:
        raise InputError(f"{cls.__name__}: unknown settings {', '.join(unknown)}")
    values = {}
    for name, v in data.items():
        if name not in fields:
            continue
        d = _default(fields[name])
        if isinstance(d, tuple) and isinstance(v, list):
            v = tuple(v)
        elif dataclasses.is_dataclass(d) and isinstance(v, dict):
            v = settings_from(type(d), v, strict=strict)
        values[name] = v
    try:
        return cls(**values)
    except TypeError as e:
        raise InputError(f"{cls.__name__}: {e}") from None
