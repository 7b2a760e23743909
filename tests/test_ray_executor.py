"""The Ray executor against a local Ray with 2 CPUs: the local pool's files, a killed worker."""

from __future__ import annotations

import logging
import os
import signal
from pathlib import Path

import pytest

from calli.batch import font_jobs, image_jobs, run_batch
from calli.resources import data_dir

ray = pytest.importorskip("ray")

BENCH = data_dir() / "bench" / "kaiti200"
UKAI = Path("/usr/share/fonts/truetype/arphic/ukai.ttc")  # Debian fonts-arphic-ukai


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    """One local Ray for the module (starting one costs seconds); the executor keeps it."""
    ray.init(num_cpus=2, include_dashboard=False, logging_level=logging.ERROR, log_to_driver=False)
    yield
    ray.shutdown()


def _glyphs(tmp_path: Path, n: int) -> Path:
    src = tmp_path / "in"
    src.mkdir()
    files = sorted(BENCH.glob("*.png"))
    for i in range(n):
        f = files[i * len(files) // n]
        (src / f.name).write_bytes(f.read_bytes())
    (src / "bad.png").write_bytes(b"not a png")
    return src


def _outputs(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*.json"))}


def test_ray_writes_the_local_pools_files_and_the_same_failures(tmp_path):
    src = _glyphs(tmp_path, 10)
    local = run_batch(image_jobs([src], tmp_path / "local"), "skeleton", workers=2)
    far = run_batch(image_jobs([src], tmp_path / "ray"), "skeleton", workers=2, executor="ray")
    assert sorted(far.done) == sorted(local.done) and len(far.done) == 10
    assert far.failed == local.failed and len(far.failed) == 1
    assert _outputs(tmp_path / "ray") == _outputs(tmp_path / "local")
    again = run_batch(image_jobs([src], tmp_path / "ray"), "skeleton", executor="ray")
    assert len(again.skipped) == 10 and not again.done  # the same resume rule


@pytest.mark.skipif(not UKAI.exists(), reason="needs Debian's fonts-arphic-ukai")
def test_a_font_batch_ships_the_font_and_matches_the_local_pool(tmp_path):
    def chars(font: Path) -> list[str]:
        return list("永字八法\U0010fffd")  # the last one is not in the font: listed

    local = run_batch(font_jobs([UKAI], chars, tmp_path / "local"), "skeleton")
    far = run_batch(font_jobs([UKAI], chars, tmp_path / "ray"), "skeleton", executor="ray")
    assert len(far.done) == 4 and far.failed == local.failed and len(far.failed) == 1
    assert "has no glyph" in far.failed[0][1]
    assert _outputs(tmp_path / "ray") == _outputs(tmp_path / "local")


def _busy_ray_workers() -> list[int]:
    """Ray worker processes running a chunk now (their process title names the task)."""
    pids = []
    for proc in Path("/proc").iterdir():
        if proc.name.isdigit():
            try:
                if b"ray::_chunk_task" in (proc / "cmdline").read_bytes():
                    pids.append(int(proc.name))
            except OSError:
                continue
    return pids


def test_a_ray_worker_killed_mid_run_loses_nothing_and_writes_nothing_twice(tmp_path):
    src = _glyphs(tmp_path, 24)
    out = tmp_path / "ray"
    first: dict[Path, int] = {}
    killed: list[int] = []

    def progress(name: str) -> None:
        busy = _busy_ray_workers()
        if not killed and busy:
            for p in out.rglob("*.json"):
                first[p] = p.stat().st_ino
            os.kill(busy[0], signal.SIGKILL)
            killed.append(busy[0])

    jobs = image_jobs([src], out)
    report = run_batch(jobs, "skeleton", workers=2, executor="ray", progress=progress)
    assert killed and first
    good = sorted(j.name for j in jobs if not j.name.endswith("bad.png"))
    assert sorted(report.done) == good and len(report.failed) == 1
    for p, inode in first.items():
        assert p.stat().st_ino == inode  # written once
    run_batch(image_jobs([src], tmp_path / "local"), "skeleton", workers=2)
    assert _outputs(out) == _outputs(tmp_path / "local")
