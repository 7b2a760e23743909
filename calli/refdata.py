"""Reference strokes of known characters: hanzi-writer-data 2.0.1, shipped inside calli.

hanzi-writer-data gives, for 9,574 characters, the strokes in writing order, each as an outline
and a median polyline, drawn on the AR PL fonts (Arphic Public License, ``ARPHICPL.TXT`` beside
the data). calli ships the medians and, per stroke, one width; the outlines stay out (they are
ten times the size and registration does not need them). Everything is read at run time from
``calli/data/hanzi-writer/`` with no network.

Units are hanzi-writer's: a 1024 box, x right from 0, **y up** from −124 to 900 (the font's
ascender). :func:`box_to_px` maps them onto a square image the way calli's benchmark renders
fonts (``px = X·S/1024``, ``py = (900 − Y)·S/1024``).

The packed file ``medians.npz`` holds flat arrays (no pickles):

``codepoints``  (C,) uint32, sorted
``stroke_start`` (C + 1,) int32: the strokes of character c are ``stroke_start[c]:[c+1]``
``point_start`` (S + 1,) int32: the points of stroke s are ``point_start[s]:[s+1]``
``points``      (P, 2) int16, hanzi-writer units, y up
``width``       (S,) int16: outline area / median length of each stroke (its mean full width)
``bbox``        (C, 4) int16: x0, y0, x1, y1 of the character's outlines, y up

Build it with ``python -m calli.bench.build_refdata`` (fetches the npm package through
:func:`calli.sources.hanzi_writer_dir`, writes the files above and ``SOURCE.json``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from calli.resources import data_dir

PACKAGE, VERSION = "hanzi-writer-data", "2.0.1"
EM_UNITS, ASCENDER = 1024, 900
DATA_FILE = "medians.npz"


def ref_dir() -> Path:
    return data_dir() / "hanzi-writer"


@dataclass(frozen=True)
class Reference:
    """One character's reference strokes, in writing order, hanzi-writer units (y up)."""

    char: str
    medians: tuple[np.ndarray, ...]  # per stroke (N, 2) float
    widths: tuple[float, ...]  # per stroke, mean full width
    bbox: tuple[float, float, float, float]  # x0, y0, x1, y1 of the outlines

    @property
    def n_strokes(self) -> int:
        return len(self.medians)


@cache
def _arrays() -> dict[str, np.ndarray]:
    path = ref_dir() / DATA_FILE
    if not path.is_file():
        from calli.errors import CalliError

        raise CalliError(f"calli is installed without its reference data ({path})")
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def known(char: str) -> bool:
    """Whether the reference data has this character."""
    if len(char) != 1:
        return False
    cps = _arrays()["codepoints"]
    i = int(np.searchsorted(cps, ord(char)))
    return i < len(cps) and int(cps[i]) == ord(char)


def lookup(char: str) -> Reference | None:
    """The reference strokes of ``char``, or None when hanzi-writer-data lacks it."""
    if not known(char):
        return None
    a = _arrays()
    c = int(np.searchsorted(a["codepoints"], ord(char)))
    s0, s1 = int(a["stroke_start"][c]), int(a["stroke_start"][c + 1])
    ps = a["point_start"]
    medians = tuple(a["points"][ps[s] : ps[s + 1]].astype(float) for s in range(s0, s1))
    widths = tuple(float(w) for w in a["width"][s0:s1])
    x0, y0, x1, y1 = (float(v) for v in a["bbox"][c])
    return Reference(char, medians, widths, (x0, y0, x1, y1))


def characters() -> list[str]:
    return [chr(int(c)) for c in _arrays()["codepoints"]]


def box_to_px(points, size: float) -> np.ndarray:
    """hanzi-writer units (y up) → px of a ``size`` square image (y down)."""
    p = np.asarray(points, float).reshape(-1, 2)
    k = size / EM_UNITS
    return np.column_stack([p[:, 0] * k, (ASCENDER - p[:, 1]) * k])


def px_to_box(points, size: float) -> np.ndarray:
    """The inverse of :func:`box_to_px`."""
    p = np.asarray(points, float).reshape(-1, 2)
    k = EM_UNITS / size
    return np.column_stack([p[:, 0] * k, ASCENDER - p[:, 1] * k])


# --------------------------------------------------------------------------- packing
