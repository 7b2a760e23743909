"""The committed benchmark sets, and their ground truth as strokes.

A set lives in ``calli/data/bench/<name>/``: one PNG per glyph and ``groundtruth.json`` (see
:mod:`calli.bench.build`). Everything here runs offline from those files.
"""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import numpy as np

from calli.errors import InputError
from calli.formats import Canvas, Provenance, Segment, Stroke, Strokes, encode_glyph
from calli.resources import data_dir

DEFAULT_SET = "kaiti200"
#: Narrowest width given to a ground-truth stroke (px): a median may run past the ink at a tip.
MIN_WIDTH_PX = 2.0


def set_dir(name: str = DEFAULT_SET) -> Path:
    path = data_dir() / "bench" / name
    if not (path / "groundtruth.json").is_file():
        have = sorted(p.name for p in (data_dir() / "bench").glob("*") if p.is_dir())
        raise InputError(f"no benchmark set {name!r}; available: {', '.join(have) or 'none'}")
    return path


def list_sets() -> list[str]:
    root = data_dir() / "bench"
    return sorted(p.name for p in root.glob("*") if (p / "groundtruth.json").is_file())


@dataclass(frozen=True, eq=False)
class Glyph:
    """One benchmark glyph. ``image`` is float grey in [0, 1] (1 = white), read on first use."""

    char: str
    codepoint: str  # "U+6C38"
    path: Path  # its PNG
    medians: tuple[np.ndarray, ...]  # per stroke, in writing order, (N, 2) px, y down
    set_name: str = DEFAULT_SET
    _cache: dict = field(default_factory=dict, repr=False, compare=False, hash=False)

    @property
    def n_strokes(self) -> int:
        return len(self.medians)

    @property
    def image(self) -> np.ndarray:
        if "image" not in self._cache:
            from calli.io import read_image

            img = read_image(self.path)
            img.setflags(write=False)
            self._cache["image"] = img
        return self._cache["image"]

    @property
    def ink(self) -> np.ndarray:
        """The binarised target: True where the glyph image is darker than mid-grey."""
        return self.image < 0.5

    @property
    def canvas(self) -> Canvas:
        h, w = self.image.shape
        return Canvas(w, h)


@cache
def _read(name: str) -> tuple[Glyph, ...]:
    folder = set_dir(name)
    doc = json.loads((folder / "groundtruth.json").read_text(encoding="utf-8"))
    out = []
    for g in doc["glyphs"]:
        medians = tuple(np.asarray(m, dtype=float).reshape(-1, 2) for m in g["medians_px"])
        for m in medians:
            m.setflags(write=False)
        if len(medians) != g["n_strokes"]:
            raise InputError(f"{name}/{g['file']}: n_strokes disagrees with its medians")
        out.append(Glyph(g["char"], g["codepoint"], folder / g["file"], medians, name))
    return tuple(out)


def load_set(name: str = DEFAULT_SET, limit: int | None = None) -> list[Glyph]:
    """The glyphs of a committed set, in the order of its ground truth (by code point)."""
    glyphs = list(_read(name))
    return glyphs[:limit] if limit is not None else glyphs


def median_stroke(median: np.ndarray, dt: np.ndarray, step_px: float = 8.0) -> Stroke:
    """A median polyline as straight segments (exact), cut every ``step_px`` for the widths."""
    pts = np.asarray(median, float).reshape(-1, 2)
    if len(pts) == 1:
        pts = np.vstack([pts, pts + [0.5, 0.0]])
    dense = [pts[:1]]
    for a, b in itertools.pairwise(pts):
        n = max(1, int(np.ceil(np.hypot(*(b - a)) / step_px)))
        dense.append(a + (b - a) * (np.arange(1, n + 1)[:, None] / n))
    dense = np.vstack(dense)
    h, w = dt.shape
    r = np.clip(np.round(dense[:, 1]).astype(int), 0, h - 1)
    c = np.clip(np.round(dense[:, 0]).astype(int), 0, w - 1)
    widths = np.maximum(2.0 * dt[r, c], MIN_WIDTH_PX)
    segs = [
        Segment(tuple(a), tuple((a + b) / 2), tuple(b), float(wa), float(wb))
        for a, b, wa, wb in zip(dense[:-1], dense[1:], widths[:-1], widths[1:], strict=True)
        if np.hypot(*(b - a)) > 0
    ]
    if not segs:
        a = dense[0]
        segs = [Segment(tuple(a), tuple(a + [0.25, 0]), tuple(a + [0.5, 0]), widths[0], widths[0])]
    return Stroke(tuple(segs))


def _strokes_from_medians(glyph: Glyph, medians, method: str) -> Strokes:
    """Medians as strokes; full widths 2·DT of the glyph's ink along them."""
    from scipy.ndimage import distance_transform_edt, maximum_filter

    ink = glyph.ink
    # The local maximum over a 5×5 window keeps a median that runs a little off-centre (or past
    # a tip) as wide as the stroke it follows.
    dt = maximum_filter(distance_transform_edt(ink), size=5)
    return Strokes(
        glyph.canvas,
        tuple(median_stroke(m, dt) for m in medians),
        glyph_png=encode_glyph(ink),
        provenance=Provenance(method=method, source=f"{glyph.set_name}/{glyph.path.name}"),
    )


def gt_strokes(glyph: Glyph) -> Strokes:
    """The ground-truth medians as strokes, in their true order: the sanity row (SNR = 1)."""
    return _strokes_from_medians(glyph, glyph.medians, "gt")


def sorted_order(starts: list[tuple[float, float]]) -> list[int]:
    """Indices sorted by x + y of each start point (ties keep their original order)."""
    return sorted(range(len(starts)), key=lambda i: starts[i][0] + starts[i][1])


def sorted_strokes(glyph: Glyph) -> Strokes:
    """The ground-truth strokes reordered by x + y of their start point: the reference row.

    On hanzi this naive order already gets a fair τ, so a method's τ means something only
    above it.
    """
    order = sorted_order([tuple(m[0]) for m in glyph.medians])
    return _strokes_from_medians(glyph, [glyph.medians[i] for i in order], "sorted-gt")
