"""write / calibrate / emulate from the command line, against the in-process pty emulator."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from calli import formats as F
from calli.cli import app
from calli.robot.emulator import DobotEmulator

runner = CliRunner()


def run(*args):
    return runner.invoke(app, [str(a) for a in args], prog_name="calli")


@pytest.fixture
def emulator():
    emu = DobotEmulator(paper_z_mm=0.0)
    port = emu.start()
    yield emu, port
    emu.stop()


def test_dry_run_prints_plan_and_preview(tmp_path, trajectory_example, calibration_example):
    prev = tmp_path / "p.png"
    res = run(
        "write",
        trajectory_example,
        "-c",
        calibration_example,
        "--size",
        "60mm",
        "--dry-run",
        "--preview",
        prev,
    )
    assert res.exit_code == 0, res.output
    assert res.stdout.startswith("5 strokes") and "stroke 5:" in res.stdout
    assert prev.read_bytes().startswith(b"\x89PNG")


def test_write_over_pty(tmp_path, emulator, trajectory_example, calibration_example):
    emu, port = emulator
    res = run(
        "write",
        trajectory_example,
        "-c",
        calibration_example,
        "--size",
        "60mm",
        "--port",
        port,
        "--journal",
        tmp_path / "j.json",
    )
    assert res.exit_code == 0, res.output
    emu.finish()
    assert len(emu.touches) == 5
    assert json.loads((tmp_path / "j.json").read_text())["completed"] == [0, 1, 2, 3, 4]


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--size", "400mm"], "287.2 mm past the right edge"),
        (["--size", "100mm", "--at", "5,5"], "past the right edge"),
        (["--size", "40mm", "--at", "-20,0"], "past the left edge"),
        (["--size", "40mm", "--at", "0,60"], "past the bottom edge"),
    ],
)
def test_off_page_refused_before_motion(
    tmp_path, emulator, trajectory_example, calibration_example, args, needle
):
    emu, port = emulator
    res = run("write", trajectory_example, "-c", calibration_example, *args, "--port", port)
    assert res.exit_code == 1
    err = res.stderr.strip()
    assert (
        err.startswith("calli: error: the drawing leaves the 80×80 mm page: ") and "\n" not in err
    )
    assert needle in err and "--at" in err
    assert emu.commands_received == 0 and emu.touches == []  # not a byte, nothing moved


def test_out_of_reach_refused_before_motion(tmp_path, emulator, trajectory_example):
    from calli import formats
    from calli.calibrate import make_calibration

    emu, port = emulator
    # a page that reaches past the arm: on the page, but not all of it reachable
    cal = make_calibration(
        page_width_mm=400.0,
        page_height_mm=400.0,
        page_to_robot=((0, -1, 200), (-1, 0, 60)),
        check=False,
    )
    path = tmp_path / "far.json"
    path.write_text(formats.dumps(cal))
    res = run("write", trajectory_example, "-c", path, "--size", "380mm", "--port", port)
    assert res.exit_code == 1
    err = res.stderr.strip()
    assert "stroke " in err and "out of reach" in err and "\n" not in err
    assert emu.commands_received == 0 and emu.touches == []  # nothing moved


def test_missing_port_and_calibration(trajectory_example, calibration_example):
    res = run("write", trajectory_example, "-c", calibration_example, "--port", "/dev/calli-nope")
    assert res.exit_code == 1 and "does not exist" in res.stderr
    res = run("write", trajectory_example, "--port", "/dev/calli-nope")
    assert res.exit_code == 1 and "--calibration" in res.stderr
    res = run("write", trajectory_example, "-c", calibration_example)
    assert res.exit_code == 1 and "--port" in res.stderr


def test_write_gcode_z_comes_from_the_plotter(tmp_path, strokes_example, calibration_example):
    out = tmp_path / "a.gcode"
    res = run("write", strokes_example, "-c", calibration_example, "--size", "60mm", "--gcode", out)
    assert res.exit_code == 0, res.output
    g = out.read_text()
    assert g.count("; stroke ") == 5 and "G0 Z5.000" in g and "G1 Z0.000" in g
    cal = F.load(calibration_example)
    assert f"Z{cal.touch_mm:.3f}" not in g and f"Z{cal.pen_up_mm:.3f}" not in g
    res = run("write", strokes_example, "--plotter", "grbl-servo", "--gcode", out)
    assert res.exit_code == 0 and "M3 S1000" in out.read_text()
    res = run("write", strokes_example, "-c", calibration_example, "--size", "90mm", "--gcode", out)
    assert res.exit_code == 1 and "leaves the 80×80 mm page" in res.stderr


def test_an_interrupted_run_names_resume_and_refuses_a_silent_redraw(
    tmp_path, trajectory_example, calibration_example
):
    emu = DobotEmulator(paper_z_mm=0.0)
    port = emu.start()
    args = ["write", trajectory_example, "-c", calibration_example, "--size", "60mm"]
    args += ["--journal", tmp_path / "j.json", "--port", port]
    try:
        emu.set_faults(type(emu.faults)(disconnect_after=60))
        res = run(*args)
        assert res.exit_code == 1
        err = res.stderr.strip().splitlines()[-1]  # (above it: the progress bars)
        assert err.startswith("calli: error: lost the serial connection") and "--resume" in err
        port = emu.reconnect()
        args[-1] = port
        res = run(*args)  # forgetting --resume: refused, nothing sent
        assert res.exit_code == 1 and "--resume" in res.stderr and "--restart" in res.stderr
        received = emu.commands_received
        assert run(*args, "--resume", "--restart").exit_code == 2
        res = run(*args, "--resume")
        assert res.exit_code == 0, res.output
        assert "already done" in res.stderr and emu.commands_received > received
        res = run(*args)  # the journal is complete: a new run needs no flag
        assert res.exit_code == 0, res.output
    finally:
        emu.stop()


def test_calibrate_fit_and_page(tmp_path, calibration_example):
    csv = tmp_path / "m.csv"
    csv.write_text("z_mm,width_mm\n-4,0\n-5,1.1\n-6,2.4\n-7,4.1\n-8,6.0\n-9,8.1\n")
    out, plot = tmp_path / "cal.json", tmp_path / "fit.png"
    res = run("calibrate", "fit", "-m", csv, "-o", out, "--plot", plot, "-c", calibration_example)
    assert res.exit_code == 0, res.output
    assert "linear" in res.stdout and "piecewise-linear" in res.stdout and "rms" in res.stdout
    cal = F.load(out)
    assert cal.width_to_z.kind == "piecewise-linear" and len(cal.measurements) == 6
    assert plot.read_bytes().startswith(b"\x89PNG")
    page = tmp_path / "page.json"
    res = run(
        "calibrate",
        "page",
        "-o",
        page,
        "-c",
        out,
        "--origin",
        "290,40",
        "--angle",
        "-90",
        "--width",
        "80mm",
        "--height",
        "80mm",
    )
    assert res.exit_code == 0, res.output
    res = run("calibrate", "page", "-o", tmp_path / "bad.json", "-c", out, "--origin", "500,0")
    assert res.exit_code == 1 and "corner" in res.stderr and not (tmp_path / "bad.json").exists()


def test_calibrate_bad_csv(tmp_path):
    csv = tmp_path / "m.csv"
    csv.write_text("z_mm,width_mm\n-4,abc\n")
    res = run("calibrate", "fit", "-m", csv, "-o", tmp_path / "c.json")
    assert res.exit_code == 1 and "m.csv:2" in res.stderr


def test_calibrate_ladder_dry_run(tmp_path, calibration_example):
    tpl = tmp_path / "ladder.csv"
    res = run(
        "calibrate", "ladder", "--dry-run", "-c", calibration_example, "-o", tpl, "--steps", "5"
    )
    assert res.exit_code == 0, res.output
    assert len(tpl.read_text().strip().splitlines()) == 6  # header + 5 levels


def test_emulate_prints_port(tmp_path):
    res = run("emulate", "--seconds", "0.2", "--preview", tmp_path / "e.png")
    assert res.exit_code == 0, res.output
    assert res.stdout.strip().startswith("/dev/")


@pytest.mark.parametrize(
    "args",
    [
        ["write", "{t}", "--dry-run", "-c", "{c}", "--size", "abc"],
        ["write", "{t}", "--dry-run", "-c", "{c}", "--size", "1e300mm"],
        ["write", "{t}", "--dry-run", "-c", "{c}", "--at", "x,y"],
        ["calibrate", "ladder", "--dry-run", "--at", "1;2"],
        ["calibrate", "page", "-o", "x.json", "--width", "eighty", "--origin", "1,2"],
        ["compose", "--font", "f.ttf", "--text", "永", "--page", "80xmm"],
        ["compose", "--font", "f.ttf", "--text", "永", "--page", "80x80", "--margin", "-1mm"],
    ],
)
def test_bad_option_values_are_usage_errors(args, trajectory_example, calibration_example):
    args = [a.format(t=trajectory_example, c=calibration_example) for a in args]
    res = run(*args)
    assert res.exit_code == 2, res.output
    assert "internal error" not in res.output and "Invalid value" in res.output
