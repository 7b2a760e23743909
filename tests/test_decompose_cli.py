"""The decompose command: single images, pipes, folders, fonts, resume and bad files."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from calli import formats as F
from calli.cli import app
from calli.resources import data_dir

runner = CliRunner()
YONG = data_dir() / "examples" / "yong.png"


def run(*args, input=None):
    return runner.invoke(app, list(args), input=input, prog_name="calli")


def test_single_image_to_stdout():
    res = run("decompose", str(YONG), "--method", "skeleton")
    assert res.exit_code == 0, res.output
    s = F.loads(res.stdout)
    assert isinstance(s, F.Strokes) and s.strokes and s.provenance.method == "skeleton+fit"
    assert s.canvas == F.Canvas(256, 256) and s.glyph_png


def test_stdin_pipe_to_file(tmp_path):
    out = tmp_path / "s.json"
    res = run("decompose", "-", "-m", "skeleton", "-o", str(out), input=YONG.read_bytes())
    assert res.exit_code == 0, res.output
    assert isinstance(F.load(out), F.Strokes)


@pytest.mark.parametrize(
    ("data", "needle"),
    [
        (b"", "empty"),
        (b"not an image at all", "not an image"),
        (b"\x89PNG\r\n\x1a\nbroken", "not an image"),
    ],
)
def test_bad_images_one_line(tmp_path, data, needle):
    bad = tmp_path / "bad.png"
    bad.write_bytes(data)
    out = tmp_path / "s.json"
    res = run("decompose", str(bad), "-m", "skeleton", "-o", str(out))
    assert res.exit_code == 1 and needle in res.stderr and res.stderr.count("\n") == 1
    assert not out.exists()


@pytest.mark.parametrize("fill", [255, 0])
def test_blank_and_all_ink_refused(tmp_path, fill):
    p = tmp_path / "flat.png"
    Image.new("L", (64, 64), fill).save(p)
    res = run("decompose", str(p), "-m", "skeleton")
    assert res.exit_code == 1 and res.stderr.startswith("calli: error:")


def test_wrong_file_type(tmp_path, strokes_example):
    res = run("decompose", str(strokes_example), "-m", "skeleton")
    assert res.exit_code == 1 and "not an image" in res.stderr


def test_folder_batch_mirrors_names_resumes_and_lists_failures(tmp_path):
    src = tmp_path / "in"
    (src / "sub").mkdir(parents=True)
    shutil.copy(YONG, src / "a.png")
    img = np.asarray(Image.open(YONG).convert("L"))
    Image.fromarray(255 - img).convert("RGB").save(src / "sub" / "b.jpg")  # light on dark, RGB
    (src / "sub" / "broken.png").write_bytes(b"garbage")
    (src / "notes.txt").write_text("not an image; ignored")
    out = tmp_path / "out"
    res = run("decompose", str(src), "-m", "skeleton", "-o", str(out))
    assert res.exit_code == 1, res.output
    assert "broken.png" in res.stderr and "1 of 3 glyphs failed" in res.stderr
    assert (out / "a.json").exists() and (out / "sub" / "b.json").exists()
    assert not (out / "sub" / "broken.json").exists()
    a_before = (out / "a.json").stat().st_mtime_ns
    # resume: finished outputs are skipped, the bad one is tried (and fails) again
    res = run("decompose", str(src), "-m", "skeleton", "-o", str(out))
    assert "2 already done" in res.stderr
    assert (out / "a.json").stat().st_mtime_ns == a_before
    res = run("decompose", str(src), "-m", "skeleton", "-o", str(out), "--no-resume", "-j", "2")
    assert "2 decomposed" in res.stderr


def test_batch_needs_output_folder(tmp_path):
    res = run("decompose", str(YONG), str(YONG), "-m", "skeleton")
    assert res.exit_code == 1 and "-o DIR" in res.stderr


def test_font_option_errors(tmp_path):
    assert "either --text or --charset" in run("decompose", "--font", str(YONG)).stderr
    assert "go with --font" in run("decompose", str(YONG), "--text", "永").stderr
    res = run(
        "decompose", "--font", str(tmp_path / "none.ttf"), "--text", "永", "-o", str(tmp_path / "o")
    )
    assert res.exit_code == 1 and "no such font" in res.stderr


def test_unknown_method():
    res = run("decompose", str(YONG), "--method", "magic")
    assert res.exit_code == 2 and "unknown method" in res.stderr


def _tiny_font(path):
    """A two-glyph TrueType font built on the spot: 一 (a bar) and 口 (a box)."""
    from fontTools.fontBuilder import FontBuilder
    from fontTools.pens.ttGlyphPen import TTGlyphPen

    def rect(pen, x0, y0, x1, y1):
        pen.moveTo((x0, y0))
        pen.lineTo((x0, y1))
        pen.lineTo((x1, y1))
        pen.lineTo((x1, y0))
        pen.closePath()

    glyphs = {}
    pen = TTGlyphPen(None)
    glyphs[".notdef"] = pen.glyph()
    pen = TTGlyphPen(None)
    rect(pen, 100, 350, 900, 450)
    glyphs["bar"] = pen.glyph()
    pen = TTGlyphPen(None)
    rect(pen, 150, 50, 850, 750)
    rect(pen, 250, 650, 750, 150)  # counter-wound inner contour: a hole
    glyphs["box"] = pen.glyph()
    fb = FontBuilder(1024, isTTF=True)
    fb.setupGlyphOrder(list(glyphs))
    fb.setupCharacterMap({ord("一"): "bar", ord("口"): "box"})
    fb.setupGlyf(glyphs)
    fb.setupHorizontalMetrics(dict.fromkeys(glyphs, (1024, 0)))
    fb.setupHorizontalHeader(ascent=900, descent=-124)
    fb.setupNameTable({"familyName": "CalliTest", "styleName": "Regular"})
    fb.setupOS2(sTypoAscender=900, sTypoDescender=-124, usWinAscent=900, usWinDescent=124)
    fb.setupPost()
    fb.save(str(path))
    return path


def test_font_batch_text_and_charset(tmp_path):
    fonts = tmp_path / "fonts"
    fonts.mkdir()
    _tiny_font(fonts / "a.ttf")
    _tiny_font(fonts / "b.ttf")
    out = tmp_path / "out"
    res = run(
        "decompose",
        "--font",
        str(fonts / "a.ttf"),
        "--text",
        "一口永",
        "-m",
        "skeleton",
        "-o",
        str(out),
    )
    assert res.exit_code == 1  # 永 is not in the font: reported, the others written
    assert "has no glyph for '永'" in res.stderr
    assert (out / "U+4E00.json").exists() and (out / "U+53E3.json").exists()
    bar = F.load(out / "U+4E00.json")
    assert len(bar.strokes) == 1 and bar.provenance.source == "a.ttf:一"
    # a folder of fonts, every glyph each covers: one sub-folder per font
    res = run(
        "decompose",
        "--font",
        str(fonts),
        "--charset",
        "all",
        "-m",
        "skeleton",
        "-o",
        str(out / "all"),
    )
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in (out / "all").iterdir()) == ["a", "b"]
    assert len(list((out / "all" / "b").glob("*.json"))) == 2


def test_font_single_char_to_stdout(tmp_path):
    font = _tiny_font(tmp_path / "t.ttf")
    res = run("decompose", "--font", str(font), "--text", "口", "-m", "skeleton")
    assert res.exit_code == 0, res.output
    assert len(F.loads(res.stdout).strokes) >= 1


def test_model_batch_chunk_with_a_bad_image_fails_it_alone(tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    for name in ("a", "b"):
        shutil.copy(YONG, src / f"{name}.png")
    Image.fromarray(np.full((40, 40), 255, np.uint8)).save(src / "blank.png")
    r = run("decompose", str(src), "-o", str(tmp_path / "out"), "-m", "model", "--no-fit")
    assert r.exit_code == 1 and "1 of 3 glyphs failed" in r.stderr
    assert "blank.png" in r.stderr
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["a.json", "b.json"]


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["-m", "skeleton", "--order", "drawn"], "needs -m model"),
        (["-m", "model", "--order", "x"], "unknown order"),
    ],
)
def test_order_option_errors(args, needle):
    res = run("decompose", str(YONG), *args)
    assert res.exit_code != 0 and needle in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and not res.stdout


def test_model_rerun_logs_every_step_and_every_stroke(tmp_path):
    from rerun.chunk import RrdReader

    rrd, out = tmp_path / "d.rrd", tmp_path / "s.json"
    res = run("decompose", str(YONG), "-m", "model", "--rerun", str(rrd), "-o", str(out))
    assert res.exit_code == 0, res.output
    rows: dict[str, int] = {}
    reader = RrdReader(str(rrd))
    for chunk in reader.stream():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    n_steps = rows["/steps/window"]
    assert n_steps > 5 and rows["/steps/canvas"] == rows["/steps/round"] == n_steps
    assert 0 < rows["/steps/curve"] <= n_steps  # one curve per pen-down step
    assert rows["/canvas"] == len(F.load(out).strokes)  # then one canvas per final stroke
    assert "step" in reader.store().summary()
