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

Build it with ``python -m calli.refdata`` (fetches the npm package through
:func:`calli.bench.build.hanzi_writer_dir`, writes the files above and ``SOURCE.json``).
"""

from __future__ import annotations

import hashlib
import json
import sys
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


def _polygon_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def _stroke_shape(path_d: str, median: np.ndarray) -> tuple[float, np.ndarray]:
    """(mean full width, outline points) of one stroke, in hanzi-writer units."""
    from calli.bench.build import outline_polygons

    # outline_polygons maps to px with y down; at size 1024 that is X and 900 − Y.
    polys = outline_polygons(path_d, EM_UNITS)
    pts = np.vstack(polys) if polys else median
    area = sum(_polygon_area(p) for p in polys)
    length = float(np.hypot(*np.diff(median, axis=0).T).sum()) if len(median) > 1 else 0.0
    width = area / length if length > 1 else 2.0 * np.sqrt(area / np.pi)
    box_pts = np.column_stack([pts[:, 0], ASCENDER - pts[:, 1]])
    return width, box_pts


def pack(folder: Path) -> dict[str, np.ndarray]:
    """The arrays of ``medians.npz`` from a folder of hanzi-writer ``<char>.json`` files."""
    files = sorted(
        (p for p in folder.glob("*.json") if len(p.stem) == 1 and p.stem != "_"),
        key=lambda p: ord(p.stem),
    )
    cps, stroke_start, point_start, points, widths, boxes = [], [0], [0], [], [], []
    for path in files:
        doc = json.loads(path.read_text(encoding="utf-8"))
        medians = [np.asarray(m, float).reshape(-1, 2) for m in doc["medians"]]
        if len(medians) != len(doc["strokes"]) or not medians:
            continue
        outline = []
        for d, m in zip(doc["strokes"], medians, strict=True):
            w, pts = _stroke_shape(d, m)
            widths.append(round(w))
            outline.append(pts)
            points.append(np.round(m).astype(np.int16))
            point_start.append(point_start[-1] + len(m))
        allp = np.vstack(outline)
        boxes.append([*np.floor(allp.min(0)), *np.ceil(allp.max(0))])
        cps.append(ord(path.stem))
        stroke_start.append(stroke_start[-1] + len(medians))
    return {
        "codepoints": np.asarray(cps, np.uint32),
        "stroke_start": np.asarray(stroke_start, np.int32),
        "point_start": np.asarray(point_start, np.int32),
        "points": np.vstack(points).astype(np.int16),
        "width": np.asarray(widths, np.int16),
        "bbox": np.asarray(boxes, np.int16),
    }


def build(out: Path | None = None, log=print) -> Path:
    """Fetch hanzi-writer-data 2.0.1 and write the packed reference data into ``out``."""
    import io

    from calli.bench.build import cache_dir, hanzi_writer_dir
    from calli.io import write_atomic

    out = out or ref_dir()
    out.mkdir(parents=True, exist_ok=True)
    folder = hanzi_writer_dir()
    arrays = pack(folder)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    data = buf.getvalue()
    write_atomic(out / DATA_FILE, data)
    write_atomic(out / "ARPHICPL.TXT", (folder / "ARPHICPL.TXT").read_bytes())
    tgz = cache_dir() / "npm" / f"{PACKAGE}-{VERSION}.tgz"
    source = {
        "package": PACKAGE,
        "version": VERSION,
        "registry": "npm",
        "licence": "Arphic Public License (ARPHICPL.TXT), derived from the AR PL fonts",
        "package_sha256": hashlib.sha256(tgz.read_bytes()).hexdigest() if tgz.is_file() else None,
        "files": {DATA_FILE: hashlib.sha256(data).hexdigest()},
        "characters": len(arrays["codepoints"]),
        "strokes": len(arrays["width"]),
        "kept": "medians (rounded to units), per-stroke mean width, per-character outline box",
    }
    write_atomic(out / "SOURCE.json", json.dumps(source, indent=1, ensure_ascii=False) + "\n")
    n, mb = source["characters"], len(data) / 1e6
    log(f"packed {n} characters into {out / DATA_FILE} ({mb:.2f} MB)")
    return out


if __name__ == "__main__":
    build(Path(sys.argv[1]) if len(sys.argv) > 1 else None)
