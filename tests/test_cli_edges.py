"""What a new user runs into at the edges: usage errors, huge images, pipes, bad output paths."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from calli.cli import app
from calli.resources import data_dir

YONG = data_dir() / "examples" / "yong.png"
runner = CliRunner()
COMMANDS = [
    ["decompose"], ["refine"], ["render"], ["write"], ["calibrate", "ladder"], ["emulate"],
    ["bench"], ["validate"], ["example"], ["train", "decompose"], ["train", "refine"],
    ["train", "seg"],
]  # fmt: skip


def run(*args, input=None):
    return runner.invoke(app, list(args), input=input, prog_name="calli")


def calli(*args, **kw) -> subprocess.CompletedProcess:
    exe = Path(sys.executable).with_name("calli")
    return subprocess.run([str(exe), *args], capture_output=True, **kw)


@pytest.mark.parametrize("cmd", COMMANDS, ids=" ".join)
def test_help_names_defaults_and_flags_take_no_type(cmd):
    res = runner.invoke(app, [*cmd, "--help"], prog_name="calli", env={"COLUMNS": "200"})
    assert res.exit_code == 0, res.output
    assert "<bool>" not in res.output
    assert "[default: default]" not in res.output


def test_a_bad_spec_is_a_usage_error():
    res = run("decompose", str(YONG), "-m", "skeleton+zigzag")
    assert res.exit_code == 2 and res.stderr.count("\n") == 1 and "zigzag" in res.stderr


def test_an_option_checked_in_the_command_is_a_usage_error_not_an_internal_one(tmp_path):
    res = run("render", str(YONG), "--width", "eighty", "-o", str(tmp_path / "x.svg"))
    assert res.exit_code in (1, 2) and "internal error" not in res.stderr


def test_an_unknown_print_face_is_one_line_before_any_training(tmp_path):
    res = run("train", "seg", "--out", str(tmp_path / "run"), "--print-faces", "uming,nope")
    assert res.exit_code == 1 and res.stderr.count("\n") == 1 and "'nope'" in res.stderr
    assert not (tmp_path / "run").exists()


def test_print_faces_with_several_brush_members_is_one_line_before_any_training(tmp_path):
    res = run("train", "seg", "--out", str(tmp_path / "run"), "--print-faces", "uming")
    assert res.exit_code == 2 and res.stderr.count("\n") == 1 and "members" in res.stderr
    assert not (tmp_path / "run").exists()


def test_a_huge_image_is_refused_from_its_header(tmp_path):
    from PIL import Image

    big = tmp_path / "big.png"
    Image.new("1", (20000, 20000), 1).save(big)  # 20000² px, a few kB on disk
    res = run("decompose", str(big))
    assert res.exit_code == 1 and "larger than" in res.stderr
    assert "internal error" not in res.stderr and res.stderr.count("\n") == 1


def test_a_missing_input_is_one_line():
    res = run("decompose", "no-such-glyph.png")
    assert res.exit_code == 1 and res.stderr.count("\n") == 1 and "no such file" in res.stderr


def test_output_problems_are_refused_before_the_work(tmp_path):
    res = run("decompose", str(YONG), "-o", str(tmp_path / "missing" / "x.json"))
    assert res.exit_code == 1 and "does not exist" in res.stderr
    copy = tmp_path / "yong.png"
    copy.write_bytes(YONG.read_bytes())
    res = run("decompose", str(copy), "-o", str(copy))
    assert res.exit_code == 1 and "overwrite the input" in res.stderr
    assert copy.read_bytes() == YONG.read_bytes()


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_read_only_folder_names_the_users_file_not_a_temporary_one(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        res = run("decompose", str(YONG), "-o", str(ro / "x.json"))
    finally:
        ro.chmod(0o755)
    assert res.exit_code == 1 and "x.json" in res.stderr and ".part" not in res.stderr


def test_a_write_that_fails_names_the_users_file(tmp_path, monkeypatch):
    from calli import io
    from calli.errors import InputError

    def no_space(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(io.os, "replace", no_space)
    with pytest.raises(InputError, match=r"x\.json: cannot write \(No space left"):
        io.write_atomic(tmp_path / "x.json", "{}")
    assert not list(tmp_path.iterdir())  # no partial, no temporary file left


def test_a_closed_pipe_ends_quietly():
    strokes = calli("decompose", str(YONG), check=True).stdout
    proc = subprocess.Popen(
        [str(Path(sys.executable).with_name("calli")), "render", "-", "-o", "-", "-f", "svg"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    proc.stdout.close()  # the reader is gone, as with `| head -c 0`
    _, err = proc.communicate(strokes)
    assert b"Broken pipe" not in err and b"Traceback" not in err and b"error" not in err


def test_quiet_silences_third_party_warnings():
    from calli.resources import formats_dir

    # a command runs with --quiet; what a library warns or logs afterwards stays off stderr
    code = (
        "import logging, sys, warnings\n"
        "from calli.cli import app\n"
        "sys.argv = ['calli', '--quiet', 'validate', sys.argv[1]]\n"
        "app(prog_name='calli', standalone_mode=False)\n"
        "warnings.warn('third party noise')\n"
        "logging.getLogger('fontTools.ttLib').warning('too much glyf table data')\n"
    )
    src = formats_dir() / "examples" / "strokes.v1.json"
    res = subprocess.run([sys.executable, "-c", code, str(src)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert "noise" not in res.stderr and "glyf" not in res.stderr, res.stderr


def test_the_image_limit_is_calli_s_not_pillow_s(tmp_path):
    # 9000 × 10 px: more than calli's 8192 px side, far fewer pixels than Pillow's bomb limit
    from PIL import Image

    from calli.io import read_image

    p = tmp_path / "wide.png"
    Image.fromarray(np.zeros((10, 9000), np.uint8)).save(p)
    with pytest.raises(Exception, match="larger than the 8192 px limit"):
        read_image(p)
