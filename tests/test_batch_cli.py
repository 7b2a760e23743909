"""The decompose command's batch plumbing: early output checks, executors, Ctrl-C in a pool."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from calli.cli import app
from calli.resources import data_dir

runner = CliRunner()
YONG = data_dir() / "examples" / "yong.png"
BENCH = data_dir() / "bench" / "kaiti200"


def run(*args):
    return runner.invoke(app, [str(a) for a in args], prog_name="calli")


def _lines(res) -> list[str]:
    return [ln for ln in res.stderr.splitlines() if ln.strip()]


@pytest.mark.parametrize(
    "args, message",
    [
        (["{tmp}/nope.png"], "{tmp}/nope.png: no such file"),
        (["{tmp}/nope.png", "-o", "{tmp}/s.json"], "{tmp}/nope.png: no such file"),
        (["{tmp}/g.png", "-o", "{tmp}/g.png"], "refusing to overwrite the input file"),
        (["{tmp}/g.png", "-o", "{tmp}/no/such/s.json"], "the folder {tmp}/no/such does not exist"),
        (["{tmp}", "-o", "{tmp}"], "refusing to overwrite the input folder"),
    ],
)
def test_bad_paths_get_one_line_before_any_work(tmp_path, args, message):
    shutil.copy(YONG, tmp_path / "g.png")
    before = (tmp_path / "g.png").read_bytes()
    res = run("decompose", *(a.format(tmp=tmp_path) for a in args), "-m", "skeleton")
    assert res.exit_code == 1
    (line,) = _lines(res)  # one line, not a batch's three
    assert line.startswith("calli: error: ") and message.format(tmp=tmp_path) in line
    assert (tmp_path / "g.png").read_bytes() == before
    assert not list(tmp_path.rglob("*.json"))


def test_executor_options_are_usage_errors(tmp_path):
    res = run("decompose", YONG, "-o", tmp_path / "s.json", "--executor", "spark")
    assert res.exit_code == 2 and "choose one of local, ray" in res.output
    res = run("decompose", YONG, "-o", tmp_path / "s.json", "--ray-address", "auto")
    assert res.exit_code == 2 and "--ray-address goes with --executor ray" in res.stderr


def test_a_font_batch_renders_at_the_given_size(tmp_path):
    font = Path("/usr/share/fonts/truetype/arphic/ukai.ttc")
    if not font.exists():
        pytest.skip("needs Debian's fonts-arphic-ukai")
    res = run(
        "decompose",
        "--font",
        font,
        "--text",
        "永口",
        "--size",
        64,
        "-o",
        tmp_path / "o",
        "-m",
        "skeleton",
        "--no-fit",
    )
    assert res.exit_code == 0, res.output
    from calli import formats

    strokes = formats.load(tmp_path / "o" / "U+6C38.json")
    assert (strokes.canvas.width_px, strokes.canvas.height_px) == (64, 64)


def test_ctrl_c_in_a_two_worker_batch_stops_it_in_one_line(tmp_path):
    """SIGINT to the whole process group, as a terminal's Ctrl-C does, once glyphs appear."""
    src, out = tmp_path / "in", tmp_path / "out"
    src.mkdir()
    for f in sorted(BENCH.glob("*.png"))[:80]:
        shutil.copy(f, src / f.name)
    cmd = [sys.executable, "-m", "calli", "decompose", str(src), "-o", str(out), "-j", "2"]
    p = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    t0 = time.monotonic()
    while not list(out.glob("*.json")) and time.monotonic() - t0 < 120 and p.poll() is None:
        time.sleep(0.05)
    os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=60)
    lines = [ln for ln in err.decode().splitlines() if ln.strip()]
    assert p.returncode == 130, err.decode()
    assert len(lines) == 1 and "Traceback" not in err.decode()
    assert "interrupted after" in lines[0] and "run the same command again" in lines[0]
    done = len(list(out.glob("*.json")))
    assert 0 < done < 80
    leftover = subprocess.run(["pgrep", "-g", str(p.pid)], capture_output=True, text=True)
    assert not leftover.stdout.split()  # no worker outlives the driver
