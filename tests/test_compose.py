"""calli compose: a text laid out on a page, one strokes file that refine, render and write take."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from calli import formats as F
from calli.cli import app
from calli.compose import Layout, layout_cells, refine_page, split_page
from calli.errors import InputError

FONT = Path("/usr/share/fonts/truetype/arphic-gkai00mp/gkai00mp.ttf")
needs_font = pytest.mark.skipif(not FONT.exists(), reason="needs Debian's fonts-arphic-gkai00mp")


def run(*args):
    return CliRunner().invoke(app, [str(a) for a in args], prog_name="calli")


def _cells(text, **kw):
    return layout_cells(text, Layout(**kw), lambda ch: 0.5)


def test_columns_run_top_to_bottom_and_right_to_left() -> None:
    cells = _cells("永字八法", page_mm=(100, 100), glyph_mm=40, margin_mm=5, line_mm=6)
    assert [c.char for c in cells] == list("永字八法")
    assert [(c.x_mm, c.y_mm) for c in cells] == [(55, 5), (55, 49), (9, 5), (9, 49)]
    # a newline starts the next column; a space leaves a cell empty
    cells = _cells("永\n字 八", page_mm=(100, 150), glyph_mm=40, margin_mm=5, line_mm=6)
    assert [(c.char, c.x_mm, c.y_mm) for c in cells] == [
        ("永", 55, 5),
        ("字", 9, 5),
        ("八", 9, 93),
    ]


def test_rows_keep_latin_words_whole() -> None:
    cells = _cells("ab cd", page_mm=(60, 100), glyph_mm=20, margin_mm=5, line_mm=4)
    rows = {c.char: c.y_mm for c in cells}
    assert set(rows.values()) == {5}  # "ab cd" is 50 mm at 10 mm a letter: one row
    cells = _cells("abc defg", page_mm=(60, 100), glyph_mm=20, margin_mm=5, line_mm=4)
    by = {c.char: (c.x_mm, c.y_mm) for c in cells}
    assert by["d"] == (5, 29) and by["g"][1] == 29  # the second word moved down whole
    assert by["b"][0] - by["a"][0] == pytest.approx(10)  # the advance, not the em


def test_layout_errors_say_what_to_change() -> None:
    with pytest.raises(InputError, match=r"2 of 4 glyphs fit .* --glyph-size or a larger --page"):
        _cells("永字八法", page_mm=(100, 100), glyph_mm=40, margin_mm=8)
    with pytest.raises(InputError, match="Latin text runs as words in rows"):
        _cells("abc", direction="columns")
    with pytest.raises(InputError, match="does not fit inside"):
        _cells("永", page_mm=(30, 30), glyph_mm=40)
    assert [c.char for c in _cells("abc")] == list("abc")  # auto: Latin runs in rows


@pytest.fixture(scope="module")
def page(tmp_path_factory) -> Path:
    if not FONT.exists():
        pytest.skip("needs Debian's fonts-arphic-gkai00mp")
    path = tmp_path_factory.mktemp("page") / "page.json"
    res = run(
        "compose", "--font", FONT, "--text", "永字", "--page", "60x30mm", "--glyph-size", "24mm",
        "--margin", "3mm", "--spacing", "2mm", "--line-spacing", "4mm", "-o", path,
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    return path


@needs_font
def test_compose_writes_one_page_glyph_by_glyph(page) -> None:
    p = F.load_as(page, F.Strokes)
    assert p.page.width_mm == 60 and p.page.height_mm == 30
    assert [g.char for g in p.page.glyphs] == ["永", "字"]
    assert p.canvas.width_px == round(60 * 256 / 24)
    glyphs = [s.glyph for s in p.strokes]
    assert glyphs == sorted(glyphs) and set(glyphs) == {0, 1}  # writing order, glyph by glyph
    # every stroke stays inside its glyph's cell; 永 (first) is in the right-hand column
    from calli.geometry import sample_stroke

    for s in p.strokes:
        x0, y0, x1, y1 = p.page.glyphs[s.glyph].box_px
        xy = sample_stroke(s, 2.0)[:, :2]
        assert (xy[:, 0] >= x0 - 1).all() and (xy[:, 0] <= x1 + 1).all()
        assert (xy[:, 1] >= y0 - 1).all() and (xy[:, 1] <= y1 + 1).all()
    assert p.page.glyphs[0].box_px[0] > p.page.glyphs[1].box_px[0]


@needs_font
def test_a_page_splits_into_its_glyphs_and_back(page) -> None:
    p = F.load_as(page, F.Strokes)
    parts = split_page(p)
    assert [len(g.strokes) for _, g in parts] == [
        sum(s.glyph == i for s in p.strokes) for i in range(2)
    ]
    ink = F.decode_glyph(p.glyph_png)
    assert sum(F.decode_glyph(g.glyph_png).sum() for _, g in parts) == ink.sum()
    traj = refine_page(p, "fude")
    assert traj.page == p.page and len(traj.glyph_of) == len(traj.strokes)
    one = F.load_as(page, F.Strokes)
    from calli.refine.infer import refine

    alone = refine(split_page(one)[1][1], "fude")
    mine = [a for a, g in zip(traj.strokes, traj.glyph_of, strict=True) if g == 1]
    (x0, y0) = parts[1][0]
    assert len(mine) == len(alone.strokes)
    for a, b in zip(mine, alone.strokes, strict=True):
        assert np.allclose(a[:, :2] - (x0, y0), b[:, :2]) and np.allclose(a[:, 2:], b[:, 2:])
    # the tool keeps its size relative to a glyph on the larger page canvas
    ratio = 256 / p.canvas.width_px
    assert traj.tool.params["r_max"] == pytest.approx(alone.tool.params["r_max"] * ratio)
    assert F.to_dict(F.loads(F.dumps(traj))) == F.to_dict(traj)


def test_latin_neighbours_ink_stays_with_its_own_glyph() -> None:
    """Latin cells overlap (a letter's em square is wider than its advance): the split gives
    each glyph only the ink nearest its own strokes."""
    from calli.formats import Canvas, GlyphBox, Page, Segment, Stroke, Strokes

    ink = np.zeros((64, 128), bool)
    ink[10:50, 18:22] = True  # an "l" at x 20
    ink[10:50, 42:46] = True  # another at x 44, inside the first one's em square
    strokes = tuple(
        Stroke((Segment((x, 10.0), (x, 30.0), (x, 50.0), 4.0, 4.0),), g)
        for g, x in ((0, 20.0), (1, 44.0))
    )
    page = Strokes(
        Canvas(128, 64),
        strokes,
        F.encode_glyph(ink),
        page=Page(64.0, 32.0, (GlyphBox((10, 0, 34, 64), "l"), GlyphBox((34, 0, 58, 64), "l"))),
    )
    first, second = (F.decode_glyph(g.glyph_png) for _, g in split_page(page, size=64))
    assert first.sum() == second.sum() == 160
    assert first[10:50, 8:12].all() and not first[:, 32:36].any()  # the neighbour left out
    assert second[10:50, 8:12].all()


@needs_font
def test_refine_render_and_write_take_the_page(page, tmp_path, calibration_example) -> None:
    traj = tmp_path / "page-fude.json"
    res = run("refine", page, "-t", "fude", "-o", traj)
    assert res.exit_code == 0, res.output
    png = tmp_path / "page.png"
    assert run("render", traj, "-o", png).exit_code == 0
    from PIL import Image

    assert Image.open(png).size == (640, 320)
    res = run("write", traj, "-c", calibration_example, "--dry-run")  # an 80 mm page
    assert res.exit_code == 0, res.output
    assert "strokes" in res.stdout.splitlines()[0]
    from calli.plan import load_drawing

    d = load_drawing(traj)
    assert d.extent_mm == pytest.approx((60.0, 30.0)) and d.glyph_chars == ("永", "字")
