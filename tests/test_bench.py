"""The committed benchmark set, its ground truth, the builder's pure parts and a short run."""

from __future__ import annotations

import hashlib
import json
import os
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from calli.bench import build, groundtruth, run
from calli.resources import data_dir

SET = data_dir() / "bench" / "kaiti200"
MANIFESTS = data_dir() / "manifests"


def sums(folder: Path) -> dict[str, str]:
    lines = (folder / "SHA256SUMS").read_text().splitlines()
    return {name: digest for digest, name in (ln.split("  ", 1) for ln in lines)}


@pytest.mark.parametrize("folder", [SET, MANIFESTS], ids=["set", "manifests"])
def test_committed_files_match_their_checksums(folder):
    listed = sums(folder)
    present = {p.name for p in folder.iterdir() if p.is_file() and p.name != "SHA256SUMS"}
    assert set(listed) == present
    for name, digest in listed.items():
        assert hashlib.sha256((folder / name).read_bytes()).hexdigest() == digest, name


def test_ground_truth_is_complete_and_spread_over_stroke_counts():
    doc = json.loads((SET / "groundtruth.json").read_text(encoding="utf-8"))
    glyphs = doc["glyphs"]
    assert len(glyphs) == 200 and doc["size_px"] == 256
    assert doc["provenance"]["strokes"] == {"npm_package": "hanzi-writer-data", "version": "2.0.1"}
    assert doc["provenance"]["font"]["family"] == "AR PL KaitiM GB"
    bins = Counter(min(g["n_strokes"], 25) for g in glyphs)
    assert sorted(bins) == list(range(1, 26)) and min(bins.values()) >= 5
    gb = set(build.gb2312_hanzi())
    for g in glyphs:
        assert g["char"] in gb and g["codepoint"] == f"U+{ord(g['char']):04X}"
        assert g["file"] == g["codepoint"] + ".png" and (SET / g["file"]).is_file()
        assert len(g["medians_px"]) == g["n_strokes"]
        pts = np.concatenate([np.asarray(m, float) for m in g["medians_px"]])
        assert pts.min() >= 0 and pts.max() <= 256
        assert g["outline_iou"] >= build.MIN_OUTLINE_IOU
    assert (SET / "ARPHICPL.TXT").read_text().startswith("ARPHIC PUBLIC LICENSE")
    assert sum(p.stat().st_size for p in SET.iterdir()) < 5_000_000


def test_manifests_are_nested_and_disjoint_from_the_benchmark():
    bench = {g.char for g in groundtruth.load_set()}
    gb = set(build.gb2312_hanzi())
    prev: list[str] = []
    for k in build.TRAIN_SIZES:
        chars = (MANIFESTS / f"train_{k}.txt").read_text(encoding="utf-8").splitlines()
        assert len(chars) == len(set(chars)) == k
        assert set(chars) <= gb and not set(chars) & bench
        assert chars[: len(prev)] == prev
        prev = chars


def test_gb2312_list():
    gb = build.gb2312_hanzi()
    assert len(gb) == len(set(gb)) == 6763
    assert gb[0] == "啊" and gb[-1] == "齄"


def test_load_set_and_gt_strokes():
    glyphs = groundtruth.load_set(limit=5)
    assert len(glyphs) == 5 and glyphs[0].char == "一"
    for g in glyphs:
        assert g.image.shape == (256, 256) and g.image.dtype == np.float32
        assert g.ink.sum() > 100
        st = groundtruth.gt_strokes(g)
        assert len(st.strokes) == g.n_strokes and st.provenance.method == "gt"
        srt = groundtruth.sorted_strokes(g)
        starts = [s.segments[0].p0 for s in srt.strokes]
        assert [x + y for x, y in starts] == sorted(x + y for x, y in starts)
    with pytest.raises(Exception, match="no benchmark set"):
        groundtruth.load_set("nope")


def test_gt_snr_is_exactly_one():
    from calli.bench.metrics import evaluate

    for g in groundtruth.load_set()[::40]:
        r = evaluate(groundtruth.gt_strokes(g), g)
        assert r["snr"] == 1.0 and r["coverage"] == 1.0 and r["iou"] > 0.8


def test_run_bench_report_and_sheet(tmp_path):
    calls = []
    rep = run.run_bench(
        ["gt", "sorted-gt", "skeleton"], limit=3, progress=lambda *a: calls.append(a)
    )
    assert [m.method for m in rep.methods] == ["gt", "sorted-gt", "skeleton"]
    assert len(calls) == 9 and rep.n_glyphs == 3
    gt_row = rep.rows[0]
    assert gt_row["snr"] == 1.0 and gt_row["abs_log_snr"] == 0.0 and gt_row["n"] == 3
    assert gt_row["ms_per_glyph"] >= 0 and gt_row["peak_mb"] > 0
    doc = run.report_json(rep)
    text = json.dumps(doc, allow_nan=False, ensure_ascii=False)
    assert json.loads(text)["glyphs"]["skeleton"][0]["char"] == "一"
    headers, rows = run.table_rows(rep)
    assert headers[0] == "method" and "ms/glyph" in headers and len(rows) == 3
    assert "sorted-gt" in run.text_table(rep)
    path = run.contact_sheet(rep, tmp_path / "sheet.png", tile=64)
    from PIL import Image

    with Image.open(path) as im:
        assert im.size[0] >= 4 * 64 and im.mode == "RGB"


def test_register_a_method():
    from calli.bench.groundtruth import gt_strokes

    run.register("test-gt-reversed", lambda image, glyph: _reversed(gt_strokes(glyph)))
    try:
        rep = run.run_bench(["test-gt-reversed"], limit=3)
        # 三 (glyph 2) reversed: τ = −1.
        assert rep.methods[0].glyphs[1]["tau"] == -1.0
    finally:
        del run.METHODS["test-gt-reversed"]
    with pytest.raises(Exception, match="unknown method"):
        run.run_bench(["nope"], limit=1)


def _reversed(st):
    from dataclasses import replace

    return replace(st, strokes=st.strokes[::-1])


# --------------------------------------------------------------------------- builder


def test_selection_is_deterministic_and_spread():
    counts = {chr(0x4E00 + i): 1 + i % 30 for i in range(3000)}
    a = build.select_benchmark(counts, n=50, seed="s")
    assert a == build.select_benchmark(dict(reversed(counts.items())), n=50, seed="s")
    assert a != build.select_benchmark(counts, n=50, seed="t")
    assert len({min(counts[c], 25) for c in a}) == 25
    train = build.select_training(set(counts) - set(a), sizes=(10, 20), seed="s")
    assert train[20][:10] == train[10] and not set(train[20]) & set(a)


def test_png_encoder_round_trips_and_is_stable(tmp_path):
    from calli.io import read_image

    img = (np.arange(37 * 23) % 256).astype(np.uint8).reshape(23, 37)
    data = build.png_grey(img)
    assert data == build.png_grey(img.copy())
    (tmp_path / "a.png").write_bytes(data)
    assert np.array_equal(np.round(read_image(tmp_path / "a.png") * 255).astype(np.uint8), img)


def test_outline_polygons_follow_the_box_mapping():
    (poly,) = build.outline_polygons("M 0 900 L 1024 900 L 1024 -124 L 0 -124 Z", 256)
    assert np.allclose(poly[[0, 1, 2, 3]], [[0, 0], [256, 0], [256, 256], [0, 256]])
    assert build.outline_mask(["M 0 900 L 512 900 L 512 388 L 0 388 Z"], 256).sum() == 128 * 128


def test_missing_client_is_one_clear_line(tmp_path, monkeypatch):
    from calli import sources
    from calli.errors import CalliError

    with pytest.raises(CalliError, match="is not installed"):
        sources._run(["calli-no-such-tool-xyz"], tmp_path, "hint")


def test_a_downloaded_deb_is_found_with_or_without_its_epoch():
    from pathlib import Path

    from calli.sources import downloaded_deb

    noto = Path("fonts-noto-cjk_1%3a20220127+repack1-1_all.deb")  # as apt-get names it
    kai = Path("fonts-arphic-gkai00mp_2.11-16_all.deb")
    other = Path("fonts-noto-cjk_1%3a20240101-1_all.deb")
    found = [other, noto, kai]
    assert downloaded_deb(found, "fonts-noto-cjk", "1:20220127+repack1-1") == noto
    assert downloaded_deb(found, "fonts-arphic-gkai00mp", "2.11-16") == kai
    assert downloaded_deb(found, "fonts-arphic-gkai00mp", "2.11-17") is None


@pytest.mark.skipif(
    not os.environ.get("CALLI_BENCH_REBUILD"),
    reason="set CALLI_BENCH_REBUILD=1 (needs apt-get and npm, or a filled cache)",
)
def test_builder_reproduces_the_committed_set():
    assert build.check(data_dir(), log=lambda m: None) == []


def test_a_bare_bench_runs_the_default_first_and_no_method_twice():
    from calli.bench.run import default_methods
    from calli.decompose.spec import DEFAULT

    methods = default_methods()
    assert methods[0] == DEFAULT and methods[1] == "reference+fit" and methods[-1] == "gt"
    assert len(set(methods)) == len(methods) and not any(m.startswith("model") for m in methods)
