"""The Latin script benchmark set, built from the Hershey script faces.

``python -m calli.bench.build_latin [--out DIR] [--check]`` writes ``bench/hershey-script104/``:
a–z and A–Z of the Hershey faces ``scripts`` (simplex script) and ``scriptc`` (complex script)
from Debian ``hershey-fonts-data`` 0.1-1.1 (pinned), drawn at 256×256 with a round pen
``PEN_UNITS`` wide, anti-aliased by supersampling. The ground truth is the font's polylines in
the font's order. ``scriptc`` thickens some lines by drawing a second, short polyline along
them; a polyline that lies (≥ ``COVER_FRAC`` of its length) within one pen width of a longer
one of the same letter is such a thickening and is left out of its ground truth (it adds no
ink of its own). ``cursive.jhf`` is the same drawing as ``scripts`` for every letter, so it is
benchmark data too and must never be trained on.

Every letter of a face shares one frame (y = 4.5 Hershey units at mid-height, 6.4 px a unit);
each letter is centred horizontally. The files are those of kaiti200 (``<face>-U+XXXX.png``,
``groundtruth.json``, ``SHA256SUMS``, the font's licence as ``COPYRIGHT``), so
:func:`calli.bench.groundtruth.load_set` reads the set as it is.
"""

from __future__ import annotations

import hashlib
import string
import sys
from pathlib import Path

import numpy as np

SET_NAME = "hershey-script104"
FACES = ("scripts", "scriptc")
#: Faces that must never be trained on: the benchmark's own, and cursive (= scripts).
BENCH_FACES = ("scripts", "scriptc", "cursive")
LETTERS = string.ascii_lowercase + string.ascii_uppercase
MID_Y = 4.5
COVER_FRAC = 0.9
COPYRIGHT = "usr/share/doc/hershey-fonts-data/copyright"


def _length(p: np.ndarray) -> float:
    return float(np.hypot(*np.diff(p, axis=0).T).sum()) if len(p) > 1 else 0.0


def drop_thickenings(strokes: list[np.ndarray], pen: float) -> list[np.ndarray]:
    """The polylines that are not a thickening of a longer one (see the module)."""
    from calli.geometry import resample_polyline

    dense = [resample_polyline(s, 0.25) if len(s) > 1 else s for s in strokes]
    out = []
    for i, s in enumerate(strokes):
        longer = [
            dense[j] for j in range(len(strokes)) if j != i and _length(strokes[j]) > _length(s)
        ]
        if longer:
            pts = dense[i]
            d = np.min(
                [
                    np.hypot(*(pts[:, None, :] - o[None, :, :]).transpose(2, 0, 1)).min(1)
                    for o in longer
                ],
                axis=0,
            )
            if (d <= pen).mean() >= COVER_FRAC:
                continue
        out.append(s)
    return out


def letter(face_strokes: list[np.ndarray], thickened: bool, size: int = 256):
    """(medians in px, uint8 image) of one letter."""
    from calli.bench import hershey

    strokes = drop_thickenings(face_strokes, hershey.PEN_UNITS) if thickened else face_strokes
    xs = np.concatenate([s[:, 0] for s in face_strokes])
    centre = ((xs.min() + xs.max()) / 2, MID_Y)
    img = hershey.render(hershey.to_px(face_strokes, size, centre), size)
    return hershey.to_px(strokes, size, centre), img


def _sums(folder: Path) -> str:
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.name != "SHA256SUMS")
    return "".join(f"{hashlib.sha256(p.read_bytes()).hexdigest()}  {p.name}\n" for p in files)


def build(out: Path, log=print) -> dict:
    """Fetch the faces and write ``bench/hershey-script104`` under the data root ``out``."""
    import json

    from calli.bench import build as kb
    from calli.bench import hershey
    from calli.sources import ensure_deb

    root = ensure_deb(hershey.PACKAGE, hershey.VERSION)
    glyphs, images = [], {}
    for face in FACES:
        path = hershey.font_dir() / f"{face}.jhf"
        font = hershey.read_face(path)
        for ch in LETTERS:
            medians, img = letter(font[ch], thickened=face == "scriptc")
            name = f"{face}-{kb.codepoint(ch)}.png"
            images[name] = img
            glyphs.append(
                {
                    "char": ch,
                    "codepoint": kb.codepoint(ch),
                    "face": face,
                    "file": name,
                    "n_strokes": len(medians),
                    "medians_px": [np.round(m, 3).tolist() for m in medians],
                }
            )
    meta = {
        "format": "calli.bench-set",
        "version": 1,
        "name": SET_NAME,
        "size_px": 256,
        "ink": "black on white, 8-bit grey, anti-aliased (4x supersampled round pen)",
        "mapping": f"px = (x - xmid)*6.4 + 128, py = (y - {MID_Y})*6.4 + 128 from Hershey units",
        "pen_px": hershey.PEN_UNITS * 256 / hershey.UNITS_PER_IMAGE,
        "provenance": {
            "font": {
                "debian_package": hershey.PACKAGE,
                "version": hershey.VERSION,
                "files": [f"{hershey.FOLDER}/{f}.jhf" for f in FACES],
                "sha256": {
                    f: hashlib.sha256((hershey.font_dir() / f"{f}.jhf").read_bytes()).hexdigest()
                    for f in FACES
                },
            },
            "strokes": "the font's polylines in the font's order; scriptc thickenings dropped "
            f"(>= {COVER_FRAC} of a polyline within one pen width of a longer one)",
            "renderer": "PIL ImageDraw lines + round caps at 4x, box-averaged",
        },
    }
    folder = out / "bench" / SET_NAME
    folder.mkdir(parents=True, exist_ok=True)
    for old in folder.glob("*.png"):
        old.unlink()
    for name, img in images.items():
        (folder / name).write_bytes(kb.png_grey(img))
    head = json.dumps(meta, ensure_ascii=False, indent=1)[:-2]
    body = ",\n".join(
        " " + json.dumps(g, ensure_ascii=False, separators=(",", ":")) for g in glyphs
    )
    (folder / "groundtruth.json").write_text(
        f'{head},\n "glyphs":[\n{body}\n ]\n}}\n', encoding="utf-8"
    )
    (folder / "COPYRIGHT").write_bytes((root / COPYRIGHT).read_bytes())
    (folder / "SHA256SUMS").write_text(_sums(folder))
    size = sum(p.stat().st_size for p in folder.iterdir())
    log(f"wrote {len(glyphs)} glyphs to {folder} ({size / 1e6:.2f} MB)")
    return {"set": str(folder), "glyphs": len(glyphs)}


def check(committed: Path, log=print) -> list[str]:
    """Rebuild into a temporary folder; the files whose SHA-256 differs from the committed."""
    from calli.bench.build import check_set

    return check_set(build, SET_NAME, committed, log)


def main(argv: list[str] | None = None) -> int:
    from calli.bench.build import run_builder

    return run_builder("calli.bench.build_latin", __doc__, build, check, argv)


if __name__ == "__main__":
    sys.exit(main())
