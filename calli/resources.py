"""Where the files that ship with calli live, installed or in a checkout.

A wheel carries ``formats/`` and ``weights/`` inside the package as ``calli/_formats`` and
``calli/_weights``; a source checkout has them at the repository root.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

_PKG = Path(__file__).resolve().parent


@cache
def _find(installed: str, checkout: str) -> Path:
    for candidate in (_PKG / installed, _PKG.parent / checkout):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(f"calli is installed without its {checkout}/ folder")


def formats_dir() -> Path:
    return _find("_formats", "formats")


def weights_dir() -> Path:
    return _find("_weights", "weights")


def data_dir() -> Path:
    """Data committed inside the package itself (benchmark sets, small corpora)."""
    return _PKG / "data"
