import numpy as np
import pytest
from typer.testing import CliRunner

from calli import formats as F
from calli import render as R
from calli.cli import app

runner = CliRunner()


def _png(path):
    from PIL import Image

    return np.asarray(Image.open(path))


@pytest.mark.parametrize(
    "extra,golden",
    [
        ([], "strokes.png"),
        (["--order"], "strokes-order.png"),
        (["--order", "--overlay", "--size", "384"], "strokes-order-overlay.png"),
    ],
)
def test_render_strokes_golden(tmp_path, strokes_example, golden_image, extra, golden):
    out = tmp_path / "x.png"
    res = runner.invoke(app, ["render", str(strokes_example), "-o", str(out), *extra])
    assert res.exit_code == 0, res.output
    golden_image(golden, _png(out))


def test_render_trajectory_golden(tmp_path, trajectory_example, golden_image):
    out = tmp_path / "t.png"
    assert runner.invoke(app, ["render", str(trajectory_example), "-o", str(out)]).exit_code == 0
    golden_image("trajectory-brush.png", _png(out))


def test_rendering_covers_the_glyph(strokes_example):
    s = F.load(strokes_example)
    ink = R.ink(s) > 0.5
    glyph = F.decode_glyph(s.glyph_png)
    iou = (ink & glyph).sum() / (ink | glyph).sum()
    assert iou > 0.99  # the example's glyph was made by this renderer


def test_width_is_the_full_width():
    """A horizontal stroke of width 10 px renders 10 px tall."""
    s = F.Strokes(
        F.Canvas(100, 60), (F.Stroke((F.Segment((20, 30), (50, 30), (80, 30), 10, 10),)),)
    )
    col = R.ink(s)[:, 50]
    assert col.sum() == pytest.approx(10.0, abs=0.3)


def test_order_colours_run_blue_to_red():
    c = R.order_colours(5).astype(int)
    assert c[0, 2] > c[0, 0] and c[-1, 0] > c[-1, 2]


def test_svg_one_path_per_stroke_in_order(tmp_path, strokes_example):
    from svgelements import SVG, Path

    out = tmp_path / "x.svg"
    res = runner.invoke(app, ["render", str(strokes_example), "-o", str(out), "--width", "80mm"])
    assert res.exit_code == 0, res.output
    text = out.read_text()
    assert 'width="80.000mm"' in text and 'viewBox="0 0 256 256"' in text
    assert 'inkscape:groupmode="layer"' in text
    s = F.load(strokes_example)
    svg = SVG.parse(str(out))
    paths = [e for e in svg.elements() if isinstance(e, Path)]
    assert [p.id for p in paths] == [f"stroke{i + 1}" for i in range(len(s.strokes))]
    scale = 80.0 / 256 * 96 / 25.4  # viewBox px → user px at 80 mm
    for p, st in zip(paths, s.strokes, strict=True):
        start, end = p.first_point, p.current_point
        assert (start.x, start.y) == pytest.approx(
            (st.segments[0].p0[0] * scale, st.segments[0].p0[1] * scale), abs=0.05
        )
        assert (end.x, end.y) == pytest.approx(
            (st.segments[-1].p2[0] * scale, st.segments[-1].p2[1] * scale), abs=0.05
        )
    # nothing is lost: the calli document rides in <metadata>
    assert R.embedded_document(text) == F.to_dict(s)


def test_svg_trajectory(tmp_path, trajectory_example):
    t = F.load(trajectory_example)
    text = R.svg(t, 50.0)
    assert text.count("<path") == len(t.strokes)
    assert R.embedded_document(text)["tool"]["name"] == "brush"


def test_svg_reads_in_vpype(tmp_path, strokes_example):
    vpype = pytest.importorskip("vpype")
    out = tmp_path / "x.svg"
    out.write_text(R.svg(F.load(strokes_example), 80.0))
    doc = vpype.read_multilayer_svg(str(out), quantization=0.5)
    assert len(doc.layers) == 1
    lines = next(iter(doc.layers.values()))
    assert len(lines) == 5


def test_render_rerun_recording(tmp_path, strokes_example):
    from rerun.chunk import RrdReader

    rrd = tmp_path / "r.rrd"
    res = runner.invoke(
        app, ["render", str(strokes_example), "-o", str(tmp_path / "x.png"), "--rerun", str(rrd)]
    )
    assert res.exit_code == 0, res.output
    reader = RrdReader(str(rrd))
    rows = {}
    for chunk in reader.stream():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    assert rows.get("/canvas") == 5  # one canvas per stroke on the `stroke` timeline
    assert "stroke" in reader.store().summary()
