import numpy as np
import pytest

from calli import formats as F
from calli import render as R
from calli.errors import InputError
from calli.gcode import GcodeSettings, to_gcode
from calli.plan import load_drawing

FOREIGN_SVG = """<?xml version="1.0"?>
<svg xmlns="http://www.w3.org/2000/svg" width="100mm" height="50mm" viewBox="0 0 200 100">
  <g transform="translate(10,10)">
    <path d="M 0 0 L 100 0" stroke="black" stroke-width="4" fill="none"/>
    <path d="M 100 50 L 0 50 M 20 70 L 40 70" stroke="black" stroke-width="2" fill="none"/>
  </g>
  <rect x="0" y="0" width="5" height="5" fill="none" stroke="none"/>
</svg>"""


def test_foreign_svg_units_transforms_order_direction(tmp_path):
    p = tmp_path / "a.svg"
    p.write_text(FOREIGN_SVG)
    d = load_drawing(p)
    assert (
        len(d.strokes) == 3
    )  # two paths, the second with two subpaths; the invisible rect skipped
    first, second, third = d.strokes
    # viewBox 200 user units over 100 mm: 0.5 mm per unit; the document's own page is kept
    assert d.extent_mm == pytest.approx((100.0, 50.0), abs=1e-3)
    assert first.xy_mm[0] == pytest.approx([5, 5], abs=1e-3)
    assert first.xy_mm[-1] == pytest.approx([55, 5], abs=1e-3)
    assert first.width_mm[0] == pytest.approx(2.0)
    # never reversed: the second path runs right → left as drawn
    assert second.xy_mm[0, 0] > second.xy_mm[-1, 0]
    assert third.xy_mm[0] == pytest.approx([15, 40], abs=1e-3)
    assert len(first.xy_mm) == 2  # a straight line stays one segment
    assert d.notes == ()


CURVES_SVG = """<?xml version="1.0"?>
<svg xmlns="http://www.w3.org/2000/svg" width="80mm" height="60mm" viewBox="0 0 80 60">
  <path d="M 10 30 C 20 0, 40 60, 50 30 S 70 10, 75 30" stroke="black" fill="none"/>
  <circle cx="20" cy="45" r="8" stroke="black" fill="none"/>
  <rect x="55" y="40" width="15" height="10" fill="black"/>
  <polyline points="{dense}" stroke="black" fill="none"/>
  <text x="5" y="10">calli</text>
</svg>"""


def _curves_svg(tmp_path):
    xs = np.linspace(5, 75, 701)  # a straight line sampled every 0.1 mm
    p = tmp_path / "c.svg"
    p.write_text(CURVES_SVG.replace("{dense}", " ".join(f"{x:.2f},55" for x in xs)))
    return p


def test_svg_curves_flattened_to_the_tolerance(tmp_path):
    from calli.plan import FLATTEN_TOL_MM

    d = load_drawing(_curves_svg(tmp_path))
    curve, circle, rect, dense = d.strokes
    assert len(dense.xy_mm) == 2  # the oversampled straight line: one segment
    assert len(rect.xy_mm) == 5  # the filled rectangle's outline
    # the circle's polygon stays within the tolerance of the true circle, with few points
    r = np.linalg.norm(circle.xy_mm - [20, 45], axis=1)
    assert np.abs(r - 8).max() < 1e-3
    mids = (circle.xy_mm[1:] + circle.xy_mm[:-1]) / 2
    assert (8 - np.linalg.norm(mids - [20, 45], axis=1)).max() <= FLATTEN_TOL_MM + 1e-6
    assert len(circle.xy_mm) < 40
    assert 10 < len(curve.xy_mm) < 60
    assert any("filled" in n for n in d.notes) and any("<text>" in n for n in d.notes)


def test_render_reads_a_foreign_svg(tmp_path):
    from typer.testing import CliRunner

    from calli.cli import app

    out = tmp_path / "c.png"
    res = CliRunner().invoke(app, ["render", str(_curves_svg(tmp_path)), "-o", str(out)])
    assert res.exit_code == 0, res.output
    from PIL import Image

    img = np.asarray(Image.open(out).convert("L"))
    assert img.shape == (round(60 / 25.4 * 96), round(80 / 25.4 * 96))
    assert (img < 128).mean() > 0.005


def test_svg_size_and_placement(tmp_path):
    p = tmp_path / "a.svg"
    p.write_text(FOREIGN_SVG)
    d = load_drawing(p, size_mm=25.0, at_mm=(100.0, 20.0))
    assert d.bbox_mm()[0] == pytest.approx(100.0) and d.bbox_mm()[2] == pytest.approx(125.0)
    assert d.bbox_mm()[1] == pytest.approx(20.0)


def test_calli_svg_is_read_losslessly(tmp_path, strokes_example):
    s = F.load(strokes_example)
    p = tmp_path / "s.svg"
    p.write_text(R.svg(s, 80.0))
    a = load_drawing(p, size_mm=80.0)
    b = load_drawing(strokes_example, size_mm=80.0)
    assert len(a.strokes) == len(b.strokes)
    for x, y in zip(a.strokes, b.strokes, strict=True):
        assert np.allclose(x.xy_mm, y.xy_mm) and np.allclose(x.width_mm, y.width_mm)


def test_trajectory_widths_come_from_the_tool(trajectory_example):
    d = load_drawing(trajectory_example, size_mm=256.0)  # 1 px = 1 mm
    t = F.load(trajectory_example)
    assert d.tool == "brush"
    assert d.strokes[0].width_mm == pytest.approx(2 * t.strokes[0][:, 2])


def test_bad_svg_and_calibration_refused(tmp_path, calibration_example):
    p = tmp_path / "b.svg"
    p.write_text("<svg><path d='M 0 0' ")
    with pytest.raises(InputError):
        load_drawing(p)
    empty = tmp_path / "e.svg"
    empty.write_text('<svg xmlns="http://www.w3.org/2000/svg"></svg>')
    with pytest.raises(InputError, match="no paths"):
        load_drawing(empty)
    with pytest.raises(InputError, match="calibration"):
        load_drawing(calibration_example)


def _moves(gcode):
    pts, down = [], False
    for line in gcode.splitlines():
        if line.startswith("G1 Z") or line.startswith("M3 S1000"):
            down = True
        elif line.startswith("G0 Z") or line.startswith("M3 S0"):
            down = False
        if line.startswith("G1 X") or (line.startswith("G0 X") and "Y" in line):
            parts = {w[0]: float(w[1:]) for w in line.split()[1:] if w[0] in "XY"}
            pts.append((down, parts["X"], parts["Y"]))
    return pts


@pytest.mark.parametrize("pen", ["z", "servo"])
def test_gcode_keeps_order_and_direction(strokes_example, pen):
    d = load_drawing(strokes_example, size_mm=80.0)
    g = to_gcode(d, GcodeSettings(pen=pen))
    assert g.startswith("; calli G-code") and "G21" in g and "G90" in g
    assert g.count("; stroke ") == len(d.strokes)
    travel = [(x, y) for down, x, y in _moves(g) if not down]
    height = d.extent_mm[1]
    for (x, y), st in zip(travel, d.strokes, strict=False):  # each stroke starts where it started
        assert (x, height - y) == pytest.approx(tuple(st.xy_mm[0]), abs=1e-3)
    if pen == "servo":
        assert "M3 S1000" in g and "G4 P" in g
    else:
        assert "G1 Z0.000" in g and "G0 Z5.000" in g


def test_gcode_width_to_z(strokes_example, calibration_example):
    cal = F.load(calibration_example)
    d = load_drawing(strokes_example, size_mm=80.0)
    g = to_gcode(d, GcodeSettings(width_to_z=cal.width_to_z))
    zs = [
        float(w[1:])
        for line in g.splitlines()
        if line.startswith("G1 X")
        for w in line.split()
        if w[0] == "Z"
    ]
    assert zs and min(zs) >= -9.0 and max(zs) <= -4.0 and len(set(zs)) > 3


def test_render_gcode_cli(tmp_path, strokes_example):
    from typer.testing import CliRunner

    from calli.cli import app

    out = tmp_path / "x.gcode"
    res = CliRunner().invoke(
        app, ["render", str(strokes_example), "--width", "80mm", "-o", str(out)]
    )
    assert res.exit_code == 0, res.output
    assert out.read_text().count("; stroke ") == 5
