"""hanzi-writer export: the box, outlines from the ink split by stroke, medians, the command."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from typer.testing import CliRunner

from calli import formats
from calli.bench.build import outline_mask
from calli.bench.groundtruth import load_set
from calli.cli import app
from calli.errors import InputError
from calli.export import character_of, hanzi_writer, to_box
from calli.formats import Canvas, Provenance, Strokes

runner = CliRunner()


@pytest.fixture(scope="module")
def glyph_strokes():
    from calli.decompose.methods import make

    glyph = next(g for g in load_set("kaiti200") if g.n_strokes == 8)
    return glyph, make("reference+fit")(glyph.image, char=glyph.char, source=str(glyph.path))


def test_box_maps_a_square_canvas_onto_hanzi_writers_box():
    s = Strokes(Canvas(256, 256), ())
    got = to_box([[0, 0], [256, 256], [128, 128]], s)
    assert np.allclose(got, [[0, 900], [1024, -124], [512, 388]])
    wide = Strokes(Canvas(200, 100), ())  # centred in a 200 px square
    assert np.allclose(to_box([[0, 0], [200, 100]], wide), [[0, 900 - 256], [1024, 900 - 768]])


def test_outlines_cover_the_ink_and_follow_each_stroke(glyph_strokes):
    glyph, strokes = glyph_strokes
    doc = hanzi_writer(strokes)
    n = len(strokes.strokes)
    assert len(doc["strokes"]) == len(doc["medians"]) == n
    union = outline_mask(doc["strokes"], 256)
    ink = glyph.ink
    assert (union & ink).sum() / (union | ink).sum() > 0.95
    for path, median in zip(doc["strokes"], doc["medians"], strict=True):
        own = outline_mask([path], 256)
        px = np.array([[x * 256 / 1024, (900 - y) * 256 / 1024] for x, y in median])
        r = np.clip(px[:, 1].astype(int), 0, 255)
        c = np.clip(px[:, 0].astype(int), 0, 255)
        assert own[r, c].mean() > 0.7  # a stroke's median runs inside its own outline
        assert own.sum() < 0.6 * union.sum()  # and no outline is the whole glyph
    first = np.array(doc["medians"][0][0]) * 256 / 1024
    p0 = strokes.strokes[0].segments[0].p0
    assert abs(first[0] - p0[0]) < 2 and abs((900 * 256 / 1024 - first[1]) - p0[1]) < 2


def test_without_an_embedded_glyph_the_strokes_are_the_ink(glyph_strokes):
    _, strokes = glyph_strokes
    doc = hanzi_writer(replace(strokes, glyph_png=None))
    assert len(doc["strokes"]) == len(strokes.strokes) and all(doc["strokes"])


def test_which_character():
    s = Strokes(Canvas(8, 8), ())
    assert character_of(replace(s, extra={"reference": {"char": "永"}})) == "永"
    assert character_of(replace(s, provenance=Provenance(source="ukai.ttc:龍"))) == "龍"
    assert character_of(s, "out/U+6C38.json") == "永"
    assert character_of(replace(s, provenance=Provenance(source="glyphs/永.png"))) == "永"
    with pytest.raises(InputError, match="--char"):
        character_of(s, "glyph.json")
    with pytest.raises(InputError, match="no strokes"):
        hanzi_writer(s)


def test_command_writes_one_file_per_glyph_and_goes_on_past_bad_ones(glyph_strokes, tmp_path):
    glyph, strokes = glyph_strokes
    good = tmp_path / "a.json"
    good.write_text(formats.dumps(strokes))
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    out = tmp_path / "hw"
    res = runner.invoke(app, ["export", "hanzi-writer", str(good), str(bad), "-o", str(out)])
    assert res.exit_code == 1
    assert "bad.json" in res.output
    doc = json.loads((out / f"{glyph.char}.json").read_text(encoding="utf-8"))
    assert set(doc) == {"strokes", "medians"} and len(doc["medians"]) == len(strokes.strokes)
    res = runner.invoke(app, ["export", "hanzi-writer", str(good), "-o", str(out), "--char", "永"])
    assert res.exit_code == 0 and (out / "永.json").is_file()
    res = runner.invoke(
        app, ["export", "hanzi-writer", str(good), str(good), "-o", str(out), "--char", "永"]
    )
    assert res.exit_code == 2
    res = runner.invoke(app, ["export", "hanzi-writer", str(bad), "-o", str(out)])
    assert res.exit_code == 1 and "bad.json" in res.output and "Traceback" not in res.output
