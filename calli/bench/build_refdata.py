"""Pack hanzi-writer-data into the compact file calli ships (:mod:`calli.refdata`).

``python -m calli.bench.build_refdata [--out DIR]``: fetches ``hanzi-writer-data@2.0.1`` with
npm (:func:`calli.sources.hanzi_writer_dir`), keeps each stroke's median and one mean width
(outline area / median length), and writes ``medians.npz``, ``SOURCE.json`` and the licence.
A build tool, like :mod:`calli.bench.build`: nothing at run time imports it.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np

from calli.bench.build import outline_polygons
from calli.refdata import ASCENDER, DATA_FILE, EM_UNITS, PACKAGE, VERSION, ref_dir


def _polygon_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def _stroke_shape(path_d: str, median: np.ndarray) -> tuple[float, np.ndarray]:
    """(mean full width, outline points) of one stroke, in hanzi-writer units."""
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

    from calli.io import write_atomic
    from calli.sources import cache_dir, hanzi_writer_dir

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
