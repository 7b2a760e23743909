"""Build the benchmark set and the training manifests from pinned public packages.

Run it as ``python -m calli.bench.build [--out DIR] [--check]``. It fetches three packages with
their ordinary clients into a cache (``~/.cache/calli``, or ``$CALLI_CACHE``):

* the font "AR PL KaitiM GB" (Debian ``fonts-arphic-gkai00mp``), which the strokes were drawn on;
* ``hanzi-writer-data@2.0.1`` (npm): per character, the stroke outlines and medians in order;
* Unihan's ``kTotalStrokes`` (Debian ``unicode-data``), an independent stroke count.

and writes, under the data root (``calli/data`` by default):

* ``bench/kaiti200/``: 200 simplified GB2312 characters rendered at 256×256 (``U+XXXX.png``,
  8-bit grey, black on white), ``groundtruth.json`` (stroke count and ordered medians in px),
  ``ARPHICPL.TXT`` (the licence of both the font and the data) and ``SHA256SUMS``;
* ``manifests/train_{500,1000,2000,5000}.txt``: nested character lists disjoint from the
  benchmark, one character per line, for the low-resource study (training uses images only),
  and their ``SHA256SUMS``.

Why the output is reproducible: selection ranks characters by SHA-256 of a fixed seed and the
character (no library RNG whose stream could change), the PNGs are written by a tiny encoder
here (no timestamps, no encoder-version chunks; only the zlib stream could differ between zlib
builds), the JSON is written with a fixed layout, and every package version is pinned.
``--check`` rebuilds into a temporary folder and compares file by file.

The hanzi-writer-data box maps onto a 256 px image exactly: ``px = X·256/1024`` and
``py = (900 − Y)·256/1024`` (Y up; gkai00mp has 1024 units per em and ascender 900). The font is
drawn with Pillow's ``anchor='ls'`` at baseline ``y = 900·S/1024`` so that the same formula holds.
"""

from __future__ import annotations

import argparse
import bz2
import hashlib
import json
import re
import struct
import sys
import tempfile
import zlib
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from calli.errors import CalliError
from calli.fonts import render_char
from calli.geometry import quad_bezier
from calli.sources import (
    ASCENDER,
    EM_UNITS,
    FONTS,
    HW_PACKAGE,
    HW_VERSION,
    ensure_deb,
    ensure_font,
    hanzi_writer_dir,
)

SET_NAME = "kaiti200"
SIZE_PX = 256
N_BENCH = 200
TRAIN_SIZES = (500, 1000, 2000, 5000)
SEED = "calli-kaiti200-v1"
UNICODE_PACKAGE, UNICODE_VERSION = "unicode-data", "15.0.0-1"
#: The least IoU between a rendered benchmark glyph (ink = grey < 128) and its filled
#: hanzi-writer outlines (pixel centres inside). Measured: mean 0.997, min 0.989 over kaiti200,
#: so the outlines are the font's own and the mapping is exact; below this, something broke.
MIN_OUTLINE_IOU = 0.97


LICENCE_IN_FONT_PACKAGE = "usr/share/doc/fonts-arphic-gkai00mp/license/english/ARPHICPL.TXT.gz"


# --------------------------------------------------------------------------- fetching


# --------------------------------------------------------------------------- sources


def gb2312_hanzi() -> list[str]:
    """The 6,763 GB2312 hanzi (see calli.fonts, which the font batch jobs share)."""
    from calli.fonts import gb2312_hanzi as hanzi

    return hanzi()


def read_hanzi_writer(folder: Path, chars: Iterable[str]) -> dict[str, dict]:
    """char → its hanzi-writer JSON (``strokes`` outlines and ``medians``)."""
    out = {}
    for ch in chars:
        path = folder / f"{ch}.json"
        if not path.is_file():
            raise CalliError(f"hanzi-writer-data {HW_VERSION} has no {path.name}")
        out[ch] = json.loads(path.read_text(encoding="utf-8"))
    return out


def unihan_total_strokes(unicode_root: Path) -> dict[str, int]:
    """char → Unihan kTotalStrokes (the first value, which is the one for China)."""
    path = unicode_root / "usr/share/unicode/Unihan_IRGSources.txt.bz2"
    if not path.is_file():
        raise CalliError(f"{UNICODE_PACKAGE} has no {path.name}")
    out = {}
    with bz2.open(path, "rt", encoding="utf-8") as f:
        for line in f:
            if "\tkTotalStrokes\t" in line:
                cp, _, value = line.rstrip("\n").split("\t")
                out[chr(int(cp[2:], 16))] = int(value.split()[0])
    return out


# --------------------------------------------------------------------------- selection


def _rank(seed: str, ch: str) -> str:
    return hashlib.sha256(f"{seed}:{ch}".encode()).hexdigest()


def select_benchmark(counts: dict[str, int], n: int = N_BENCH, seed: str = SEED) -> list[str]:
    """``n`` characters spread evenly over stroke counts 1, 2, …, 24 and 25+.

    Each bin gets its share in round-robin, the most populous bins first, never more than it
    holds (one stroke has only 5 characters); within a bin the characters with the smallest
    SHA-256(seed:char) win. Returned sorted by code point.
    """
    bins: dict[int, list[str]] = {}
    for ch, k in counts.items():
        bins.setdefault(min(k, 25), []).append(ch)
    keys = sorted(bins, key=lambda b: (-len(bins[b]), b))
    take = dict.fromkeys(keys, 0)
    total = 0
    while total < n:
        grew = False
        for b in keys:
            if total < n and take[b] < len(bins[b]):
                take[b] += 1
                total += 1
                grew = True
        if not grew:
            raise CalliError(f"only {total} characters to choose {n} from")
    chosen = []
    for b in keys:
        chosen += sorted(bins[b], key=lambda ch: _rank(seed, ch))[: take[b]]
    return sorted(chosen)


def select_training(
    pool: Iterable[str], sizes=TRAIN_SIZES, seed: str = SEED
) -> dict[int, list[str]]:
    """Nested training lists (each a prefix of one seeded ranking of ``pool``)."""
    ranked = sorted(pool, key=lambda ch: _rank(seed + ":train", ch))
    if len(ranked) < max(sizes):
        raise CalliError(f"only {len(ranked)} characters for a {max(sizes)}-character manifest")
    return {k: ranked[:k] for k in sizes}


# --------------------------------------------------------------------------- rendering


def to_px(points, size: int = SIZE_PX) -> np.ndarray:
    """hanzi-writer units (Y up) → image px (y down)."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    return np.column_stack([p[:, 0] * size / EM_UNITS, (ASCENDER - p[:, 1]) * size / EM_UNITS])


_TOKEN = re.compile(r"[MLQCZ]|-?\d+(?:\.\d+)?")


def outline_polygons(path_d: str, size: int = SIZE_PX) -> list[np.ndarray]:
    """A hanzi-writer outline (SVG ``M/L/Q/C/Z``) as closed polygons in px, curves flattened."""
    tokens = _TOKEN.findall(path_d)
    polys: list[list[np.ndarray]] = []
    pos = np.zeros(2)
    i, cmd = 0, "M"
    t = np.linspace(0, 1, 9)[1:, None]
    while i < len(tokens):
        if tokens[i].isalpha():
            cmd = tokens[i]
            i += 1
            if cmd == "Z":
                continue
        need = {"M": 1, "L": 1, "Q": 2, "C": 3}[cmd]
        pts = [
            np.array([float(tokens[i + 2 * k]), float(tokens[i + 2 * k + 1])]) for k in range(need)
        ]
        i += 2 * need
        if cmd == "M":
            polys.append([pts[0]])
        elif cmd == "L":
            polys[-1].append(pts[0])
        elif cmd == "Q":
            a, b = pts
            polys[-1].extend(quad_bezier(pos, a, b, t))
        else:
            a, b, c = pts
            u = 1 - t
            polys[-1].extend(u**3 * pos + 3 * u * u * t * a + 3 * u * t * t * b + t**3 * c)
        pos = pts[-1]
    return [to_px(np.vstack(p), size) for p in polys if len(p) >= 3]


def outline_mask(paths: Iterable[str], size: int = SIZE_PX) -> np.ndarray:
    """Boolean (size, size): the union of the filled hanzi-writer outlines.

    A pixel is inside when its centre is (pixel (i, j) has its centre at (j + 0.5, i + 0.5)
    in the box's continuous coordinates).
    """
    from skimage.draw import polygon

    img = np.zeros((size, size), bool)
    for d in paths:
        for poly in outline_polygons(d, size):
            rr, cc = polygon(poly[:, 1] - 0.5, poly[:, 0] - 0.5, shape=img.shape)
            img[rr, cc] = True
    return img


def outline_iou(grey: np.ndarray, paths: Iterable[str]) -> float:
    ink = np.asarray(grey) < 128
    ref = outline_mask(paths, ink.shape[0])
    union = np.logical_or(ink, ref).sum()
    return float(np.logical_and(ink, ref).sum() / union) if union else 1.0


# --------------------------------------------------------------------------- writing


def png_grey(img: np.ndarray) -> bytes:
    """A deterministic 8-bit grey PNG: IHDR, one IDAT (Up filter, zlib level 9), IEND."""
    img = np.ascontiguousarray(img, dtype=np.uint8)
    h, w = img.shape

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (
            struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
        )

    up = np.diff(img.astype(np.int16), axis=0, prepend=0).astype(np.uint8)  # filter 2: Up
    raw = np.column_stack([np.full(h, 2, np.uint8), up]).tobytes()
    ihdr = struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", zlib.compress(raw, 9))
        + chunk(b"IEND", b"")
    )


def codepoint(ch: str) -> str:
    return f"U+{ord(ch):04X}"


def _sha256sums(folder: Path) -> str:
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.name != "SHA256SUMS")
    return "".join(f"{hashlib.sha256(p.read_bytes()).hexdigest()}  {p.name}\n" for p in files)


def _glyph_line(entry: dict) -> str:
    return json.dumps(entry, ensure_ascii=False, separators=(",", ":"))


def _write_set(
    folder: Path, meta: dict, glyphs: list[dict], images: dict[str, np.ndarray], licence: bytes
) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for old in folder.glob("U+*.png"):
        old.unlink()
    for g in glyphs:
        (folder / g["file"]).write_bytes(png_grey(images[g["char"]]))
    head = json.dumps(meta, ensure_ascii=False, indent=1)[:-2]  # reopen the object for glyphs
    body = ",\n".join(" " + _glyph_line(g) for g in glyphs)
    (folder / "groundtruth.json").write_text(
        f'{head},\n "glyphs":[\n{body}\n ]\n}}\n', encoding="utf-8"
    )
    (folder / "ARPHICPL.TXT").write_bytes(licence)
    (folder / "SHA256SUMS").write_text(_sha256sums(folder))


def font_record(spec, font: Path, **more) -> dict:
    """Which font a set was rendered from, for its provenance: package, version, file, hash."""
    return {
        "family": spec.family,
        "debian_package": spec.package,
        "version": spec.version,
        "file": spec.path,
        **more,
        "sha256": hashlib.sha256(font.read_bytes()).hexdigest(),
    }


def build(out: Path, log=print) -> dict:
    """Fetch, check and write the benchmark set and the manifests under the data root ``out``."""
    spec = FONTS["kaiti"]
    font = ensure_font("kaiti")
    font_root = ensure_deb(spec.package, spec.version)
    hw_dir = hanzi_writer_dir()
    unihan = unihan_total_strokes(ensure_deb(UNICODE_PACKAGE, UNICODE_VERSION))
    gb = gb2312_hanzi()
    hw = read_hanzi_writer(hw_dir, gb)
    counts = {ch: len(hw[ch]["medians"]) for ch in gb}
    bad_shape = [ch for ch in gb if len(hw[ch]["strokes"]) != counts[ch]]
    if bad_shape:
        raise CalliError(f"hanzi-writer strokes and medians disagree for {''.join(bad_shape[:10])}")
    bench = select_benchmark(counts)
    # Integrity: two independent sources must agree on every benchmark character.
    wrong = [ch for ch in bench if unihan.get(ch) != counts[ch]]
    if wrong:
        detail = ", ".join(f"{ch} {counts[ch]} vs {unihan.get(ch)}" for ch in wrong[:5])
        raise CalliError(f"stroke counts differ from Unihan kTotalStrokes: {detail}")
    n_agree = sum(unihan.get(ch) == counts[ch] for ch in gb)
    log(f"stroke counts: hanzi-writer = Unihan for {n_agree}/{len(gb)} GB2312 hanzi")

    images, glyphs, ious = {}, [], []
    for ch in bench:
        img = render_char(font, ch, SIZE_PX)
        iou = outline_iou(img, hw[ch]["strokes"])
        if iou < MIN_OUTLINE_IOU:
            raise CalliError(
                f"{ch}: rendering and hanzi-writer outlines overlap by IoU {iou:.3f} only"
            )
        ious.append(iou)
        images[ch] = img
        medians = [to_px(m).tolist() for m in hw[ch]["medians"]]
        glyphs.append(
            {
                "char": ch,
                "codepoint": codepoint(ch),
                "file": f"{codepoint(ch)}.png",
                "n_strokes": counts[ch],
                "outline_iou": round(iou, 4),
                "medians_px": medians,
            }
        )
    log(f"rendering vs filled outlines: mean IoU {np.mean(ious):.3f}, min {np.min(ious):.3f}")
    meta = {
        "format": "calli.bench-set",
        "version": 1,
        "name": SET_NAME,
        "size_px": SIZE_PX,
        "ink": "black on white, 8-bit grey, anti-aliased",
        "mapping": "px = X*256/1024, py = (900 - Y)*256/1024 from hanzi-writer-data units",
        "provenance": {
            "font": font_record(spec, font),
            "strokes": {"npm_package": HW_PACKAGE, "version": HW_VERSION},
            "stroke_count_check": {
                "debian_package": UNICODE_PACKAGE,
                "version": UNICODE_VERSION,
                "field": "kTotalStrokes",
            },
            "selection": {
                "seed": SEED,
                "rule": "round-robin over stroke-count bins 1..24 and 25+, most populous first; "
                "within a bin, smallest sha256(seed:char)",
            },
            "renderer": "Pillow ImageFont.truetype, anchor ls at y = 900*256/1024",
        },
    }
    licence = zlib.decompress((font_root / LICENCE_IN_FONT_PACKAGE).read_bytes(), 31)
    set_dir = out / "bench" / SET_NAME
    _write_set(set_dir, meta, glyphs, images, licence)

    train = select_training(set(gb) - set(bench))
    man_dir = out / "manifests"
    man_dir.mkdir(parents=True, exist_ok=True)
    for k, chars in train.items():
        (man_dir / f"train_{k}.txt").write_text(
            "".join(ch + "\n" for ch in chars), encoding="utf-8"
        )
    (man_dir / "SHA256SUMS").write_text(_sha256sums(man_dir))
    size = sum(p.stat().st_size for p in set_dir.iterdir())
    log(f"wrote {len(glyphs)} glyphs to {set_dir} ({size / 1e6:.2f} MB) and manifests to {man_dir}")
    return {
        "set": str(set_dir),
        "manifests": str(man_dir),
        "mean_outline_iou": float(np.mean(ious)),
    }


# --------------------------------------------------------------------------- checking


def _sums(path: Path) -> dict[str, str]:
    if not path.is_file():
        return {}
    return {
        name: digest for digest, name in (ln.split("  ", 1) for ln in path.read_text().splitlines())
    }


def compare(built: Path, committed: Path) -> list[str]:
    """Differences between two data roots' sets and manifests; empty when they are identical."""
    from calli.io import read_image

    problems = []
    for sub in (Path("bench") / SET_NAME, Path("manifests")):
        a, b = _sums(built / sub / "SHA256SUMS"), _sums(committed / sub / "SHA256SUMS")
        if not b:
            problems.append(f"{committed / sub}: no SHA256SUMS")
            continue
        stale = _sums_stale(committed / sub)
        problems += [f"{committed / sub / n}: does not match its SHA256SUMS" for n in stale]
        for name in sorted(set(a) | set(b)):
            if a.get(name) == b.get(name):
                continue
            if name not in a or name not in b:
                where = "only in the rebuild" if name in a else "only in the committed set"
                problems.append(f"{sub / name}: {where}")
            elif name.endswith(".png"):
                same = np.array_equal(
                    read_image(built / sub / name), read_image(committed / sub / name)
                )
                what = "same pixels, different PNG bytes (zlib build?)" if same else "pixels differ"
                problems.append(f"{sub / name}: {what}")
            else:
                problems.append(f"{sub / name}: contents differ")
    return problems


def _sums_stale(folder: Path) -> list[str]:
    return [
        name
        for name, digest in _sums(folder / "SHA256SUMS").items()
        if not (folder / name).is_file()
        or hashlib.sha256((folder / name).read_bytes()).hexdigest() != digest
    ]


def check(committed: Path, log=print) -> list[str]:
    """Rebuild into a temporary folder and compare with the committed data root."""
    with tempfile.TemporaryDirectory(prefix="calli-bench-") as tmp:
        build(Path(tmp), log=log)
        return compare(Path(tmp), committed)


def check_set(build_fn, set_name: str, committed: Path, log=print) -> list[str]:
    """Rebuild a data root holding one set (``build_fn(out, log=)``) in a temporary folder; the
    lines of that set's SHA256SUMS that differ from the committed ones."""
    with tempfile.TemporaryDirectory(prefix=f"calli-{set_name}-") as tmp:
        build_fn(Path(tmp), log=log)
        a = (Path(tmp) / "bench" / set_name / "SHA256SUMS").read_text().splitlines()
        path = committed / "bench" / set_name / "SHA256SUMS"
        b = path.read_text().splitlines() if path.is_file() else []
        return sorted(set(a) ^ set(b))


def run_builder(name: str, doc: str, build_fn, check_fn, argv: list[str] | None = None) -> int:
    """The command line every data builder shares: build into ``--out``, or ``--check`` that a
    rebuild in a temporary folder gives the committed files."""
    from calli.resources import data_dir

    parser = argparse.ArgumentParser(prog=f"python -m {name}", description=doc.split("\n")[0])
    parser.add_argument(
        "--out", type=Path, default=data_dir(), help="data root (default: calli/data)"
    )
    parser.add_argument(
        "--check", action="store_true", help="rebuild in a temp dir and compare with --out"
    )
    args = parser.parse_args(argv)
    log = lambda msg: print(msg, file=sys.stderr)  # noqa: E731
    try:
        if args.check:
            problems = check_fn(args.out, log=log)
            for p in problems:
                print(f"DIFFERS {p}")
            print("check: identical" if not problems else f"check: {len(problems)} differences")
            return 0 if not problems else 1
        build_fn(args.out, log=log)
    except CalliError as e:
        print(f"{name}: error: {e}", file=sys.stderr)
        return 1
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_builder("calli.bench.build", __doc__, build, check, argv)


if __name__ == "__main__":
    sys.exit(main())
