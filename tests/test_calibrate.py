"""Calibration: the ladder, reading and fitting measured widths, the plot, placing the page."""

from __future__ import annotations

import numpy as np
import pytest

from calli import formats
from calli.calibrate import (
    BEHIND_PAGE,
    DEFAULT_PAGE,
    check_page,
    fit_width_to_z,
    jog_corner,
    ladder_levels,
    ladder_plan,
    make_calibration,
    measurement_template,
    page_from_corners,
    page_from_entry,
    plot_fit,
    read_measurements,
    save_calibration,
    with_fit,
)
from calli.errors import InputError, UnreachableError
from calli.robot.client import DobotClient
from calli.robot.emulator import DobotEmulator
from calli.robot.execute import execute
from calli.robot.motion import width_from_z


def write_csv(tmp_path, text: str, name: str = "m.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


# --------------------------------------------------------------------------- ladder


def test_ladder_draws_one_line_per_level_with_the_pen_lifted_between() -> None:
    levels = ladder_levels(0.0, 6.0, 7)
    assert levels == [0.0, -1.0, -2.0, -3.0, -4.0, -5.0, -6.0]
    plan = ladder_plan(None, levels, line_mm=50, spacing_mm=4)
    assert len(plan.strokes) == 7
    for s, z in zip(plan.strokes, levels, strict=True):
        assert (s.points_mm[:, 2] == z).all()
        assert s.approach_mm[2] == s.lift_mm[2] == plan.pen_up_mm
        assert np.linalg.norm(s.points_mm[-1, :2] - s.points_mm[0, :2]) == pytest.approx(50)
    emu = DobotEmulator(paper_z_mm=0.0)
    execute(plan, DobotClient(emu.serial()))
    assert len(emu.touches) == 7  # seven separate lines: the pen was up in between
    assert measurement_template(levels[:2]) == "z_mm,width_mm\n0,\n-1,\n"


def test_ladder_points_are_checked() -> None:
    behind = make_calibration(page_to_robot=BEHIND_PAGE)  # the page's top edge far out
    with pytest.raises(UnreachableError, match=r"^stroke 3, .*below the z limit"):
        ladder_plan(behind, [0.0, -50.0, -95.0])
    with pytest.raises(UnreachableError, match=r"^stroke 2, .*joint J3"):  # near the base
        ladder_plan(None, [0.0, -50.0, -95.0])
    with pytest.raises(InputError, match="does not fit"):
        ladder_plan(None, ladder_levels(0.0, 6.0, 30), spacing_mm=4)


# --------------------------------------------------------------------------- measurements


def test_read_measurements_accepts_both_headers(tmp_path) -> None:
    a = write_csv(tmp_path, "z_mm,width_mm\n0,0\n-1, 1.5\n\n# a comment\n-2,3.1\n")
    assert read_measurements(a) == [(0.0, 0.0), (-1.0, 1.5), (-2.0, 3.1)]
    b = write_csv(tmp_path, "\ufeffWidth , Z\n1.5,-1\n3,-2\n", "b.csv")  # any order, BOM
    assert read_measurements(b) == [(-1.0, 1.5), (-2.0, 3.0)]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "empty"),
        ("height,size\n1,2\n", r"m.csv:1: the header must name z_mm and width_mm"),
        ("z,width\n0,0\n-1,abc\n", r"m.csv:3: width 'abc' is not a number"),
        ("z,width\n0,0\n-1\n", r"m.csv:3: the width is missing"),
        ("z,width\n0,0\n-1,-2\n", r"m.csv:3: width -2 mm is negative"),
        ("z,width\n0,0\nnan,1\n", r"m.csv:3: z 'nan' is not a finite number"),
        ("z,width\n0,0\n", "at least two measurements"),
    ],
)
def test_read_measurements_names_the_bad_row(tmp_path, text, message) -> None:
    with pytest.raises(InputError, match=message):
        read_measurements(write_csv(tmp_path, text))


def test_missing_measurements_file(tmp_path) -> None:
    with pytest.raises(InputError, match="no such measurements file"):
        read_measurements(tmp_path / "nope.csv")


# --------------------------------------------------------------------------- fits


def test_linear_fit_recovers_a_known_line() -> None:
    rng = np.random.default_rng(1)
    w = np.linspace(0.5, 8.0, 12)
    z = -4.0 - 0.75 * w
    fit, res = fit_width_to_z(list(zip(z, w, strict=True)), "linear")
    assert fit.kind == "linear" and fit.domain_mm == (0.5, 8.0)
    assert fit.z_mm(np.array([0.5, 8.0])) == pytest.approx([-4.375, -10.0], abs=1e-3)
    assert np.abs(res).max() < 1e-3 and fit.residual_rms_mm == pytest.approx(0.0, abs=1e-3)
    noisy = z + rng.normal(0, 0.1, len(z))
    fit, res = fit_width_to_z(list(zip(noisy, w, strict=True)), "linear")
    assert fit.residual_rms_mm == pytest.approx(float(np.sqrt(np.mean(res**2))), abs=1e-4)
    assert 0.04 < fit.residual_rms_mm < 0.2


def test_piecewise_fit_finds_the_breakpoint() -> None:
    # A soft brush: 2 mm of z for the first 1 mm of width, then 0.5 mm per mm.
    w = np.array([0.0, 0.25, 0.5, 0.75, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0])
    z = np.where(w <= 1.0, -2.0 * w, -2.0 - 0.5 * (w - 1.0))
    pairs = list(zip(z, w, strict=True))
    fit, res = fit_width_to_z(pairs, "piecewise-linear", knots=3)
    want = [[0.0, 0.0], [1.0, -2.0], [7.0, -5.0]]
    assert np.array(fit.knots) == pytest.approx(np.array(want), abs=1e-3)
    assert np.abs(res).max() < 1e-3
    line, _ = fit_width_to_z(pairs, "linear")
    assert line.residual_rms_mm > 10 * fit.residual_rms_mm
    # the writer's inverse recovers the widths from the fitted map
    assert width_from_z(fit, fit.z_mm(w)) == pytest.approx(w, abs=1e-2)
    four, _ = fit_width_to_z(pairs, "piecewise-linear", knots=4)
    assert len(four.knots) == 4 and four.residual_rms_mm <= fit.residual_rms_mm + 1e-9


def test_zero_width_lines_above_the_paper_do_not_bend_the_fit() -> None:
    pairs = [(5.0, 0.0), (2.0, 0.0), (0.0, 0.0), (-1.0, 1.0), (-2.0, 2.0), (-3.0, 3.0)]
    fit, res = fit_width_to_z(pairs, "linear")
    assert len(res) == 4  # only the lowest zero-width line is kept
    assert fit.z_mm(0.0) == pytest.approx(0.0, abs=1e-6)


def test_fits_refuse_what_cannot_be_a_pen() -> None:
    with pytest.raises(InputError, match="do not grow"):
        fit_width_to_z([(0.0, 3.0), (-1.0, 2.0), (-2.0, 1.0), (-3.0, 0.0)], "linear")
    with pytest.raises(InputError, match="all the same"):
        fit_width_to_z([(0.0, 1.0), (-1.0, 1.0)], "linear")
    with pytest.raises(InputError, match="distinct widths"):
        fit_width_to_z([(0.0, 0.0), (-1.0, 1.0)], "piecewise-linear", knots=3)
    with pytest.raises(InputError, match="unknown fit"):
        fit_width_to_z([(0.0, 0.0), (-1.0, 1.0)], "cubic")


def test_plot_and_calibration_file(tmp_path) -> None:
    from PIL import Image

    w = np.linspace(0, 6, 7)
    pairs = list(zip(-w, w, strict=True))
    line, _ = fit_width_to_z(pairs, "linear")
    curve, _ = fit_width_to_z(pairs, "piecewise-linear")
    data = plot_fit(pairs, {"linear": line, "piecewise-linear": curve}, tmp_path / "fit.png")
    assert data[:4] == b"\x89PNG" and (tmp_path / "fit.png").read_bytes() == data
    image = np.asarray(Image.open(tmp_path / "fit.png"))
    assert image.shape == (480, 640, 3) and (image < 100).any()
    cal = with_fit(make_calibration(tool="brush"), curve, pairs)
    save_calibration(cal, tmp_path / "cal.json")
    back = formats.load_as(tmp_path / "cal.json", formats.Calibration)
    assert back.width_to_z == curve and back.measurements == cal.measurements
    assert back.page_to_robot == DEFAULT_PAGE and back.tool == "brush"


# --------------------------------------------------------------------------- page


def test_page_from_entry_and_from_corners_agree() -> None:
    entered = page_from_entry((290.0, 40.0), -90.0)
    assert entered == BEHIND_PAGE
    assert page_from_entry((210.0, -40.0), 90.0) == DEFAULT_PAGE
    jogged = page_from_corners((290.0, 40.0), (290.0, -40.0), 80.0, 80.0)
    assert jogged == entered
    cal = make_calibration(page_to_robot=page_from_entry((250.0, 0.0), 0.0), check=False)
    robot = cal.page_to_robot_xy(np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]]))
    # page +x along robot +x, page +y (down the page) clockwise of it: robot −y
    assert robot == pytest.approx(np.array([[250.0, 0.0], [260.0, 0.0], [250.0, -10.0]]))
    with pytest.raises(InputError, match="only 2.0 mm apart"):
        page_from_corners((200.0, 0.0), (200.0, 2.0), 80.0, 80.0)
    with pytest.raises(InputError, match="page is 80 mm wide"):
        page_from_corners((200.0, 0.0), (200.0, 120.0), 80.0, 80.0)


def test_a_page_partly_out_of_reach_is_refused_naming_the_corner() -> None:
    check_page(make_calibration(check=False))  # the default page is reachable
    too_far = page_from_entry((315.0, 40.0), -90.0)  # far corners at r = 317.5 and beyond
    with pytest.raises(UnreachableError) as e:
        make_calibration(page_to_robot=too_far, page_width_mm=100.0)
    message = str(e.value)
    assert message.startswith("the page's top-right corner (page 100, 0 mm; robot 315.0, -60.0")
    assert "r 320.7 > 320 mm" in message
    near = page_from_entry((250.0, 40.0), -90.0)  # bottom edge 130 mm out: the forearm folds
    with pytest.raises(UnreachableError, match=r"bottom-right corner .*touch height z 0 mm: .*J3"):
        make_calibration(page_to_robot=near, page_height_mm=100.0)


def test_jog_corner_reads_the_pose() -> None:
    emu = DobotEmulator()
    assert jog_corner(DobotClient(emu.serial())) == (200.0, 0.0, 50.0)  # the emulator's home


def test_fit_moves_touch_and_pen_up_to_where_the_fit_draws() -> None:
    """A ladder measured near z −40 mm: touch and pen-up follow it, clearance kept."""
    from calli.calibrate import fit_width_to_z, make_calibration, touch_from_fit, with_fit

    m = [(-38.0, 0.0), (-39.0, 0.8), (-40.0, 1.9), (-41.0, 3.1), (-42.0, 4.0)]
    fit, _ = fit_width_to_z(m, "linear")
    base = make_calibration(check=False)
    cal = with_fit(base, fit, m)
    assert -39.5 < cal.touch_mm == touch_from_fit(fit) < -38.0
    assert cal.pen_up_mm - cal.touch_mm == base.pen_up_mm - base.touch_mm
