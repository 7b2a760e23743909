"""More benchmark sets, built the way :mod:`calli.bench.build` builds kaiti200.

``python -m calli.bench.build_sets [--out DIR] [--check]`` writes ``bench/ukai-trad100/``: 100
traditional characters, none in GB2312 (so none in ``manifests/train_*.txt``, which the builder
checks), drawn in AR PL UKai (Debian ``fonts-arphic-ukai``, face 0 "AR PL UKai CN", pinned), with
their hanzi-writer-data 2.0.1 medians as ground truth. The selection is kaiti200's rule (round
robin over stroke-count bins, smallest SHA-256 of a seed and the character) over the characters
whose rendering overlaps their filled hanzi-writer outlines by IoU ≥ ``MIN_OUTLINE_IOU``, i.e.
whose strokes were drawn on this very font. The files are those of kaiti200 (``U+XXXX.png``,
``groundtruth.json``, ``ARPHICPL.TXT``, ``SHA256SUMS``), so
:func:`calli.bench.groundtruth.load_set` reads the set as it is.
"""

from __future__ import annotations

import hashlib
import json
import sys
import zlib
from pathlib import Path

import numpy as np

SET_NAME = "ukai-trad100"
N_GLYPHS = 100
SEED = "calli-ukai-trad100-v1"
MIN_OUTLINE_IOU = 0.97


def _sums(folder: Path) -> str:
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.name != "SHA256SUMS")
    return "".join(f"{hashlib.sha256(p.read_bytes()).hexdigest()}  {p.name}\n" for p in files)


def candidates(hw_dir: Path) -> list[str]:
    """hanzi-writer-data characters outside GB2312 and every training manifest, by code point."""
    from calli.bench.build import gb2312_hanzi
    from calli.resources import data_dir

    gb = set(gb2312_hanzi())
    train: set[str] = set()
    for path in (data_dir() / "manifests").glob("train_*.txt"):
        train |= set(path.read_text(encoding="utf-8").split())
    chars = [p.stem for p in hw_dir.glob("*.json") if len(p.stem) == 1]
    cjk = [ch for ch in chars if 0x3400 <= ord(ch) <= 0x9FFF or 0xF900 <= ord(ch) <= 0xFAFF]
    return sorted((ch for ch in cjk if ch not in gb and ch not in train), key=ord)


def build(out: Path, log=print) -> dict:
    """Fetch, check and write ``bench/ukai-trad100`` under the data root ``out``."""
    from calli.bench import build as kb

    spec = kb.FONTS["ukai"]
    font = kb.ensure_font("ukai")
    hw_dir = kb.hanzi_writer_dir()
    pool = candidates(hw_dir)
    hw = kb.read_hanzi_writer(hw_dir, pool)
    counts = {
        ch: len(hw[ch]["medians"])
        for ch in pool
        if len(hw[ch]["strokes"]) == len(hw[ch]["medians"])
    }
    # Rank first, render only as many as needed: the IoU check costs ~10 ms a glyph.
    ranked = sorted(counts, key=lambda ch: hashlib.sha256(f"{SEED}:{ch}".encode()).hexdigest())
    images, ious, drawn_on_font = {}, {}, {}
    for ch in ranked:
        img = kb.render_char(font, ch, kb.SIZE_PX, index=spec.index)
        if (img < 128).sum() < 20:
            continue
        iou = kb.outline_iou(img, hw[ch]["strokes"])
        if iou >= MIN_OUTLINE_IOU:
            images[ch], ious[ch] = img, iou
            drawn_on_font[ch] = counts[ch]
        if len(drawn_on_font) >= 20 * N_GLYPHS:
            break
    chosen = kb.select_benchmark(drawn_on_font, N_GLYPHS, SEED)
    log(f"{len(pool)} candidates; {len(drawn_on_font)} drawn on {spec.family}; chose {len(chosen)}")
    glyphs = [
        {
            "char": ch,
            "codepoint": kb.codepoint(ch),
            "file": f"{kb.codepoint(ch)}.png",
            "n_strokes": counts[ch],
            "outline_iou": round(ious[ch], 4),
            "medians_px": [kb.to_px(m).tolist() for m in hw[ch]["medians"]],
        }
        for ch in chosen
    ]
    meta = {
        "format": "calli.bench-set",
        "version": 1,
        "name": SET_NAME,
        "size_px": kb.SIZE_PX,
        "ink": "black on white, 8-bit grey, anti-aliased",
        "mapping": "px = X*256/1024, py = (900 - Y)*256/1024 from hanzi-writer-data units",
        "provenance": {
            "font": kb.font_record(spec, font, index=spec.index),
            "strokes": {"npm_package": kb.HW_PACKAGE, "version": kb.HW_VERSION},
            "selection": {
                "seed": SEED,
                "pool": "hanzi-writer-data characters (CJK blocks) not in GB2312 nor in any "
                "training manifest, whose rendering overlaps their outlines by IoU >= "
                f"{MIN_OUTLINE_IOU}, first {20 * N_GLYPHS} by sha256(seed:char)",
                "rule": "round-robin over stroke-count bins 1..24 and 25+, most populous first; "
                "within a bin, smallest sha256(seed:char)",
            },
            "renderer": "Pillow ImageFont.truetype, anchor ls at y = 900*256/1024",
        },
    }
    folder = out / "bench" / SET_NAME
    folder.mkdir(parents=True, exist_ok=True)
    for old in folder.glob("U+*.png"):
        old.unlink()
    for g in glyphs:
        (folder / g["file"]).write_bytes(kb.png_grey(images[g["char"]]))
    head = json.dumps(meta, ensure_ascii=False, indent=1)[:-2]
    body = ",\n".join(
        " " + json.dumps(g, ensure_ascii=False, separators=(",", ":")) for g in glyphs
    )
    (folder / "groundtruth.json").write_text(
        f'{head},\n "glyphs":[\n{body}\n ]\n}}\n', encoding="utf-8"
    )
    kaiti_root = kb.ensure_deb(kb.FONTS["kaiti"].package, kb.FONTS["kaiti"].version)
    licence = zlib.decompress((kaiti_root / kb.LICENCE_IN_FONT_PACKAGE).read_bytes(), 31)
    (folder / "ARPHICPL.TXT").write_bytes(licence)
    (folder / "SHA256SUMS").write_text(_sums(folder))
    size = sum(p.stat().st_size for p in folder.iterdir())
    log(f"wrote {len(glyphs)} glyphs to {folder} ({size / 1e6:.2f} MB)")
    return {"set": str(folder), "mean_outline_iou": float(np.mean([ious[c] for c in chosen]))}


def check(committed: Path, log=print) -> list[str]:
    """Rebuild into a temporary folder; the files whose SHA-256 differs from the committed."""
    from calli.bench.build import check_set

    return check_set(build, SET_NAME, committed, log)


def main(argv: list[str] | None = None) -> int:
    from calli.bench.build import run_builder

    return run_builder("calli.bench.build_sets", __doc__, build, check, argv)


if __name__ == "__main__":
    sys.exit(main())
