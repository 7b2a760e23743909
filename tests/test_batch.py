"""The batch runner: chunks, the local pool surviving a dead worker, Ctrl-C, failures listed."""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import struct
from multiprocessing.connection import Connection
from pathlib import Path

import pytest

from calli import batch
from calli.batch import Interrupted, Job, chunk_jobs, image_jobs, run_batch
from calli.resources import data_dir

BENCH = data_dir() / "bench" / "kaiti200"


def _glyphs(tmp_path: Path, n: int, bad: bool = False) -> Path:
    """A folder of n benchmark glyphs spread over the set (and a corrupt one)."""
    src = tmp_path / "in"
    src.mkdir()
    files = sorted(BENCH.glob("*.png"))
    for i in range(n):
        f = files[i * len(files) // n]
        (src / f.name).write_bytes(f.read_bytes())
    if bad:
        (src / "bad.png").write_bytes(b"not a png")
    return src


def _outputs(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.rglob("*.json"))}


def test_chunks_are_runs_of_one_font_that_shrink_towards_the_end():
    a, b = Path("a.ttf"), Path("b.ttf")
    jobs = [Job(f"a:{i}", Path(f"{i}"), font=a, char="x") for i in range(5)]
    jobs += [Job(f"b:{i}", Path(f"{i}"), font=b, char="x") for i in range(3)]
    chunks = chunk_jobs(jobs, workers=2)  # each at most the jobs left / 4
    assert [len(c) for c in chunks] == [2, 2, 1, 1, 1, 1]
    assert all(len({j.font for j in c}) == 1 for c in chunks)
    assert [j for c in chunks for j in c] == jobs
    many = [Job(f"a:{i}", Path(f"{i}"), font=a, char="x") for i in range(200)]
    sizes = [len(c) for c in chunk_jobs(many, workers=2)]
    assert sum(sizes) == 200 and max(sizes) == batch.CHUNK and sizes[:9] == [batch.CHUNK] * 9
    assert sizes == sorted(sizes, reverse=True) and sizes[-1] == 1  # the workers end together


def test_a_pool_batch_writes_what_one_process_writes_and_lists_the_bad_glyph(tmp_path):
    src = _glyphs(tmp_path, 6, bad=True)
    one = run_batch(image_jobs([src], tmp_path / "one"), "skeleton")
    two = run_batch(image_jobs([src], tmp_path / "two"), "skeleton", workers=2)
    assert len(one.done) == len(two.done) == 6
    assert [n for n, _ in two.failed] == [str(src / "bad.png")]
    assert "not an image" in two.failed[0][1]
    assert _outputs(tmp_path / "one") == _outputs(tmp_path / "two")
    again = run_batch(image_jobs([src], tmp_path / "two"), "skeleton", workers=2)
    assert len(again.skipped) == 6 and not again.done  # resume: the bad one is tried again


def test_a_worker_killed_mid_run_loses_nothing_and_writes_nothing_twice(tmp_path):
    src = _glyphs(tmp_path, 24)
    out = tmp_path / "out"
    jobs = image_jobs([src], out)
    first: dict[Path, int] = {}
    killed: list[int] = []

    def progress(name: str) -> None:
        if not killed:  # the first chunk is back; the other worker is busy with its own
            for p in out.rglob("*.json"):
                first[p] = p.stat().st_ino
            victim = mp.active_children()[0]
            os.kill(victim.pid, signal.SIGKILL)
            killed.append(victim.pid)

    report = run_batch(jobs, "skeleton", workers=2, progress=progress)
    assert killed and first
    assert sorted(report.done) == sorted(j.name for j in jobs) and not report.failed
    for p, inode in first.items():  # written once: an atomic rewrite would be a new inode
        assert p.stat().st_ino == inode
    ref = run_batch(image_jobs([src], tmp_path / "ref"), "skeleton")
    assert len(ref.done) == 24
    assert _outputs(out) == _outputs(tmp_path / "ref")


_POISON: list[str] = []
_REAL_CHUNK = batch.decompose_chunk


def _deadly_chunk(spec, jobs, images=None):
    """decompose_chunk, except that a chunk holding the poison glyph kills its worker."""
    if any(j.name in _POISON for j in jobs):
        os._exit(1)
    return _REAL_CHUNK(spec, jobs, images)


def test_a_chunk_that_kills_its_worker_every_time_fails_alone(tmp_path, monkeypatch):
    src = _glyphs(tmp_path, 4)
    poison = str(sorted(src.glob("*.png"))[0])
    monkeypatch.setattr(batch, "decompose_chunk", _deadly_chunk)  # the forked workers see it
    monkeypatch.setattr(batch, "CHUNK", 1)
    _POISON[:] = [poison]
    try:
        report = run_batch(image_jobs([src], tmp_path / "out"), "skeleton", workers=2)
    finally:
        _POISON.clear()
    assert len(report.done) == 3
    assert report.failed == [(poison, f"the worker process died ({batch.TRIES} tries)")]


_DYING: list[bool] = []
_REAL_SEND = Connection._send_bytes


def _dying_chunk(spec, jobs, images=None):
    """decompose_chunk, except that the worker of the poison glyph's chunk will die halfway
    through sending its result."""
    if any(j.name in _POISON for j in jobs):
        _DYING.append(True)
    return _REAL_CHUNK(spec, jobs, images)


def _half_send(self, buf):
    """Connection._send_bytes in a dying worker: the length of the whole message, a part of
    it, and death (as a kill or an out-of-memory stop mid-write leaves a pipe)."""
    if _DYING:
        self._send(struct.pack("!i", len(buf)) + bytes(buf[: len(buf) // 3]))
        os._exit(1)
    return _REAL_SEND(self, buf)


def test_a_worker_that_dies_halfway_through_sending_a_result_stalls_nothing(tmp_path, monkeypatch):
    src = _glyphs(tmp_path, 6)
    poison = str(sorted(src.glob("*.png"))[2])
    monkeypatch.setattr(batch, "decompose_chunk", _dying_chunk)  # the forked workers see both
    monkeypatch.setattr(Connection, "_send_bytes", _half_send)
    monkeypatch.setattr(batch, "CHUNK", 1)
    _POISON[:] = [poison]

    def stalled(*_):
        raise TimeoutError("the batch stalled on a worker that died mid-send")

    old = signal.signal(signal.SIGALRM, stalled)
    signal.alarm(120)  # a stall fails the test instead of hanging the suite
    try:
        report = run_batch(image_jobs([src], tmp_path / "out"), "skeleton", workers=2)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
        _POISON.clear()
    assert len(report.done) == 5
    assert report.failed == [(poison, f"the worker process died ({batch.TRIES} tries)")]
    assert not mp.active_children()


@pytest.mark.parametrize("workers", [1, 2])
def test_ctrl_c_stops_the_batch_and_says_how_to_go_on(tmp_path, workers):
    src = _glyphs(tmp_path, 8)
    jobs = image_jobs([src], tmp_path / "out")
    seen: list[str] = []

    def progress(name: str) -> None:
        seen.append(name)
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(Interrupted, match=r"after 2 of 8 glyphs; run the same command again"):
        run_batch(jobs, "skeleton", workers=workers, progress=progress)
    assert Interrupted.exit_code == 130
    assert not mp.active_children()  # the pool's workers are gone
    assert len(_outputs(tmp_path / "out")) == 2
    with pytest.raises(Interrupted, match="run it again with --resume"):
        seen.clear()
        run_batch(jobs, "skeleton", workers=workers, resume=False, progress=progress)


def test_an_unknown_executor_is_refused(tmp_path):
    with pytest.raises(batch.InputError, match="unknown executor"):
        run_batch([], "skeleton", executor="spark")


def test_each_pool_worker_gets_its_share_of_native_threads_and_the_driver_gets_its_own_back():
    import cv2
    from threadpoolctl import threadpool_info

    assert batch.worker_threads(10**6) == 1
    before = (cv2.getNumThreads(), [p["num_threads"] for p in threadpool_info()])
    seen = mp.get_context("fork").Queue()
    with batch._threads_for_fork(1):
        child = mp.get_context("fork").Process(
            target=lambda: seen.put(
                (cv2.getNumThreads(), {p["num_threads"] for p in threadpool_info()})
            )
        )
        child.start()
        child.join(30)
    assert seen.get(timeout=5) == (1, {1})
    assert (cv2.getNumThreads(), [p["num_threads"] for p in threadpool_info()]) == before
