"""Table-driven command-line tests: every bad input gives one line on stderr, exit 1, no output."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest
from typer.testing import CliRunner

from calli.cli import app

runner = CliRunner()


def run(args, input=None):
    return runner.invoke(app, args, input=input, prog_name="calli")


def _variant(src, tmp_path, name, change):
    doc = json.loads(src.read_text())
    change(doc)
    p = tmp_path / name
    p.write_text(json.dumps(doc, allow_nan=True))
    return p


def _set(path, value):
    def change(doc):
        node = doc
        for k in path[:-1]:
            node = node[k]
        node[path[-1]] = value

    return change


BAD = {
    "missing": (None, "no such file"),
    "empty": (b"", "the file is empty"),
    "not-json": (b"hello, world", "not JSON"),
    "png-bytes": (b"\x89PNG\r\n\x1a\n\x00\x00", "UTF-8"),
    "other-format": (b'{"format": "calli.robot", "version": 1}', "not a calli file"),
    "not-object": (b"[1, 2]", "not a calli file"),
}
BAD_EDITS = {
    "version-99": (_set(["version"], 99), "newer calli"),
    "negative-width": (
        _set(["strokes", 0, "segments", 0, "w0"], -3),
        "strokes[0].segments[0].w0: must be >= 0",
    ),
    "nan-coordinate": (
        _set(["strokes", 2, "segments", 0, "p0", 1], math.nan),
        "strokes[2].segments[0].p0[1]",
    ),
    "absurd-canvas": (_set(["canvas", "height"], 10**6), "must be <= 16384"),
}


def _assert_one_line_error(res, needle, out):
    assert res.exit_code == 1, res.output
    err = res.stderr.strip()
    assert "\n" not in err and err.startswith("calli: error:"), err
    assert needle in err, err
    assert "Traceback" not in res.output
    assert not out.exists()
    assert not list(out.parent.glob(".*.part"))


@pytest.mark.parametrize("cmd", ["render", "validate"])
@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_raw_inputs(cmd, case, tmp_path):
    data, needle = BAD[case]
    src = tmp_path / f"{case}.json"
    if data is not None:
        src.write_bytes(data)
    out = tmp_path / "out.png"
    args = [cmd, str(src)] + (["-o", str(out)] if cmd == "render" else [])
    _assert_one_line_error(run(args), needle, out)


@pytest.mark.parametrize("cmd", ["render", "validate"])
@pytest.mark.parametrize("case", sorted(BAD_EDITS))
def test_bad_documents(cmd, case, tmp_path, strokes_example):
    change, needle = BAD_EDITS[case]
    src = _variant(strokes_example, tmp_path, f"{case}.json", change)
    out = tmp_path / "out.png"
    args = [cmd, str(src)] + (["-o", str(out)] if cmd == "render" else [])
    _assert_one_line_error(run(args), needle, out)


def test_missing_output_folder(tmp_path, strokes_example):
    out = tmp_path / "no" / "such" / "out.png"
    res = run(["render", str(strokes_example), "-o", str(out)])
    _assert_one_line_error(res, "does not exist", out)


def test_input_is_never_overwritten(tmp_path, strokes_example):
    src = tmp_path / "s.svg"
    src.write_text(strokes_example.read_text())  # a strokes file that happens to end in .svg
    before = src.read_bytes()
    res = run(["render", str(src), "-o", str(src)])
    assert res.exit_code == 1 and "refusing to overwrite the input" in res.stderr
    assert src.read_bytes() == before


def test_unknown_output_type(tmp_path, strokes_example):
    res = run(["render", str(strokes_example), "-o", str(tmp_path / "x.gif")])
    assert res.exit_code == 1 and "choose png, svg or gcode" in res.stderr


def test_usage_error_exit_code_2(strokes_example):
    assert run(["render", str(strokes_example), "--size", "-5"]).exit_code == 2
    assert run(["no-such-command"]).exit_code == 2


def test_validate_prints_format(strokes_example, trajectory_example, calibration_example):
    for path, fmt in [
        (strokes_example, "calli.strokes v1 (read as v2)"),
        (trajectory_example, "calli.trajectory v1 (read as v2)"),
        (calibration_example, "calli.calibration v1"),
    ]:
        res = run(["validate", str(path)])
        assert res.exit_code == 0 and res.stdout.startswith(f"{fmt}: valid"), res.output


def test_validate_stdin(strokes_example):
    res = run(["validate", "-"], input=strokes_example.read_bytes())
    assert res.exit_code == 0 and "calli.strokes v1 (read as v2)" in res.stdout


def test_pipe_render_from_stdin(tmp_path, strokes_example):
    out = tmp_path / "x.png"
    res = run(["render", "-", "-o", str(out)], input=strokes_example.read_bytes())
    assert res.exit_code == 0, res.output
    assert out.read_bytes().startswith(b"\x89PNG")
    assert res.stdout == ""  # logs go to stderr only


def test_quiet_silences_logs(tmp_path, strokes_example):
    res = run(["--quiet", "render", str(strokes_example), "-o", str(tmp_path / "x.png")])
    assert res.exit_code == 0 and res.stderr == ""


def test_debug_shows_traceback(tmp_path):
    res = run(["--debug", "validate", str(tmp_path / "missing.json")])
    assert res.exit_code == 1 and res.exception is not None


def test_real_shell_pipe(tmp_path, strokes_example):
    """`cat example | calli render - -o x.png` through a real process pipe."""
    out = tmp_path / "x.png"
    cat = subprocess.Popen(["cat", str(strokes_example)], stdout=subprocess.PIPE)
    res = subprocess.run(
        [sys.executable, "-m", "calli", "render", "-", "-o", str(out)],
        stdin=cat.stdout,
        capture_output=True,
        text=True,
    )
    cat.wait()
    assert res.returncode == 0, res.stderr
    assert out.stat().st_size > 1000


def test_help_does_not_import_heavy_modules():
    code = (
        "import sys\n"
        "from calli.cli import app\n"
        "try:\n    app(['--help'], prog_name='calli')\n"
        "except SystemExit as e:\n    assert e.code == 0\n"
        "heavy = {'torch', 'tianshou', 'rerun', 'cv2'} & set(sys.modules)\n"
        "assert not heavy, heavy\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert "decompose" in res.stdout or "render" in res.stdout


def test_every_command_has_help():
    import typer.main

    group = typer.main.get_command(app)
    for name, cmd in group.commands.items():
        assert cmd.help, f"`calli {name}` has no help text"
        assert run([name, "--help"]).exit_code == 0
