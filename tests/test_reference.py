"""Known characters: the shipped reference data and its registration onto glyphs."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from calli import refdata
from calli.bench import percharacter as pc
from calli.bench.groundtruth import load_set
from calli.decompose.methods import make
from calli.decompose.spec import DEFAULT


def decompose(grey, char, *, source=None, fit=True):
    """The known-character method, as ``calli decompose --char`` runs it."""
    return make("reference+fit" if fit else "reference")(grey, source=source, char=char)


UMING = "/usr/share/fonts/truetype/arphic/uming.ttc"


def test_reference_data_is_shipped_with_its_source_and_licence():
    folder = refdata.ref_dir()
    source = json.loads((folder / "SOURCE.json").read_text())
    assert (source["package"], source["version"]) == ("hanzi-writer-data", "2.0.1")
    data = (folder / refdata.DATA_FILE).read_bytes()
    assert hashlib.sha256(data).hexdigest() == source["files"][refdata.DATA_FILE]
    assert len(data) < 4e6
    assert "ARPHIC PUBLIC LICENSE" in (folder / "ARPHICPL.TXT").read_text().upper()
    assert source["characters"] == len(refdata.characters()) > 9000


def test_lookup():
    ref = refdata.lookup("永")
    assert ref.n_strokes == 5 and len(ref.widths) == 5
    x0, y0, x1, y1 = ref.bbox
    assert -124 <= y0 < y1 <= 900 + 100 and 0 <= x0 < x1 <= 1024
    assert refdata.lookup("a") is None and not refdata.known("ab")
    assert refdata.known("龍")
    p = np.array([[0.0, 900.0], [1024.0, -124.0]])
    assert np.allclose(refdata.box_to_px(p, 256), [[0, 0], [256, 256]])
    assert np.allclose(refdata.px_to_box(refdata.box_to_px(p, 100), 100), p)


@pytest.mark.parametrize("set_name", ["kaiti200", "ukai-trad100"])
def test_reference_strokes_land_on_the_font_they_were_drawn_on(set_name):
    glyphs = load_set(set_name)[40::30]
    for g in glyphs:
        s = decompose(g.image, g.char, source=g.char)
        assert s.provenance.method == "reference+fit"
        assert s.extra["reference"]["fallback"] is None
        r = pc.evaluate(s, g.medians, g.ink.shape)
        assert r["glyph_exact"], (g.char, r)


def _uming(char: str, size: int = 256) -> np.ndarray:
    from PIL import Image, ImageDraw, ImageFont

    font = ImageFont.truetype(UMING, size)
    img = Image.new("L", (size, size), 255)
    ascent, descent = font.getmetrics()
    ImageDraw.Draw(img).text((0, size * ascent / (ascent + descent)), char, font=font, anchor="ls")
    return np.asarray(img, np.float32) / 255.0


def test_another_font_keeps_the_reference_count_and_order_and_covers_the_ink():
    import os

    from calli.bench import metrics

    if not os.path.exists(UMING):
        pytest.skip("fonts-arphic-uming is not installed")
    used = 0
    for ch in "永和林回":  # in kaiti200 or train_5000; nothing here tunes anything
        grey = _uming(ch)
        s = decompose(grey, ch)
        if s.provenance.method != "reference+fit":
            assert s.extra["reference"]["fallback"].startswith("low confidence")
            continue
        used += 1
        assert len(s.strokes) == refdata.lookup(ch).n_strokes
        ink = grey < 0.5
        drawn = metrics.rasterise(s, ink.shape) >= 0.5
        assert metrics.iou(ink, drawn) > 0.85
        starts = [st.segments[0].p0 for st in s.strokes]
        if ch == "林":  # the left 木 is written before the right one
            assert max(x for x, _ in starts[:4]) < min(x for x, _ in starts[4:])
    assert used >= 3


def test_strokes_map_back_to_the_input_pixels():
    g = load_set("kaiti200")[100]
    a = decompose(g.image, g.char)
    big = np.kron(g.image, np.ones((2, 2), np.float32))  # the same glyph at 512 px
    b = decompose(big, g.char)
    assert b.canvas.width_px == 512 and len(a.strokes) == len(b.strokes)
    for sa, sb in zip(a.strokes, b.strokes, strict=True):
        pa, pb = np.array(sa.segments[0].p0), np.array(sb.segments[0].p0)
        assert np.hypot(*(2 * pa - pb)) < 6.0


def test_unknown_character_falls_back_silently(recwarn):
    grey = np.ones((64, 64), np.float32)
    grey[10:54, 28:36] = 0.0
    s = decompose(grey, "a")
    assert s.provenance.method == DEFAULT
    assert s.extra["reference"]["fallback"] == "no reference"
    s = decompose(grey, None, fit=False)
    assert s.provenance.method == "learned"  # the default, unfitted
    assert len(recwarn) == 0


def test_the_wrong_character_falls_back_with_its_reason():
    g = next(x for x in load_set("kaiti200") if x.n_strokes == 1)  # a one-stroke glyph
    s = decompose(g.image, "龍")
    assert s.provenance.method == DEFAULT
    why = s.extra["reference"]["fallback"]
    assert why.startswith("low confidence"), why
    assert len(s.strokes) < 5


def test_without_fit_the_provenance_says_so():
    g = load_set("kaiti200")[120]
    s = decompose(g.image, g.char, fit=False)
    assert s.provenance.method == "reference"
    assert len(s.strokes) == g.n_strokes
    conf = s.extra["reference"]
    assert set(conf) >= {"ink_covered", "on_ink_min", "residual_px", "fallback", "char"}
