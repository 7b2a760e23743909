"""Batch decomposition: folders of images, or every glyph of a font or a folder of fonts.

A batch goes on past a bad item and reports every failure at the end. With ``resume`` an output
that already exists and reads back as a valid calli.strokes file is skipped, so an interrupted
run over a whole font continues where it stopped.

The jobs are cut into chunks (a font × a run of its characters, or a run of files), and an
executor runs the chunks: in this process, in a local pool of processes, or on Ray
(:mod:`calli.batch_ray`). Whatever runs a chunk returns each glyph's strokes as the file's
bytes; only this process writes files, each atomically and once, in the order results arrive.
So a worker that dies loses nothing but its chunk, which is run again, and nothing is written
twice. A glyph that fails is listed, not retried; a chunk whose worker dies ``TRIES`` times
is listed as failed too.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from calli.errors import CalliError, InputError
from calli.io import IMAGE_SUFFIXES

EXECUTORS = ("local", "ray")
#: Glyphs a worker decomposes together: the model draws a chunk as one batch (several times
#: faster per glyph than one at a time); the skeleton goes glyph by glyph either way.
CHUNK = 16
#: Runs of a chunk before its glyphs are listed as failed, when its worker keeps dying.
TRIES = 3


class Interrupted(CalliError):
    """Ctrl-C during a batch: the workers are stopped; what was written stays."""

    exit_code = 130


@dataclass(frozen=True)
class Job:
    """One glyph to decompose: where it comes from and where its strokes go."""

    name: str  # shown to the user: a path, or font:char
    out: Path
    path: Path | None = None  # an image file …
    font: Path | None = None  # … or a character of a font
    char: str | None = None
    size: int = 256  # a font glyph's size, px


@dataclass
class BatchReport:
    done: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)  # already finished (resume)
    failed: list[tuple[str, str]] = field(default_factory=list)  # (name, one-line reason)


def image_jobs(inputs: list[Path], out_dir: Path) -> list[Job]:
    """Image files and folders (recursively); outputs mirror the names below each folder."""
    jobs = []
    for src in inputs:
        if not src.exists():
            jobs.append(Job(str(src), out_dir / f"{src.stem}.json", path=src))  # fails, reported
        elif src.is_dir():
            for p in sorted(src.rglob("*")):
                if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES:
                    rel = p.relative_to(src).with_suffix(".json")
                    jobs.append(Job(str(p), out_dir / rel, path=p))
        else:
            jobs.append(Job(str(src), out_dir / f"{src.stem}.json", path=src))
    return jobs


def font_jobs(
    fonts: list[Path], chars_for: Callable[[Path], list[str]], out_dir: Path, size: int = 256
) -> list[Job]:
    """Every requested character of every font; one sub-folder per font when there are several."""
    from calli.fonts import glyph_name

    jobs = []
    for font in fonts:
        sub = out_dir / font.stem if len(fonts) > 1 else out_dir
        for ch in chars_for(font):
            out = sub / f"{glyph_name(ch)}.json"
            jobs.append(Job(f"{font.name}:{ch}", out, font=font, char=ch, size=size))
    return jobs


def _finished(out: Path) -> bool:
    if not out.exists():
        return False
    from calli import formats

    try:
        return isinstance(formats.load(out), formats.Strokes)
    except CalliError:
        return False


_FONT_CACHE: dict[tuple[Path, int], object] = {}


def load_job_image(job: Job, size: int | None = None) -> np.ndarray:
    """The job's glyph as float grey [0, 1]."""
    from calli.io import read_image

    if job.path is not None:
        return read_image(job.path)
    from calli.fonts import covers, load_font, render_glyph

    size = job.size if size is None else size
    key = (job.font, size)
    if key not in _FONT_CACHE:
        _FONT_CACHE[key] = load_font(job.font, size)
    font = _FONT_CACHE[key]
    if not covers(job.font, job.char):
        raise InputError(f"{job.font.name} has no glyph for {job.char!r} (U+{ord(job.char):04X})")
    return render_glyph(font, job.char, size)


def source_name(job: Job) -> str:
    """What the strokes' provenance names as their source."""
    return str(job.path) if job.path else f"{job.font.name}:{job.char}"


# ----------------------------------------------------------------------------- a worker's side

#: (method, weights, fit, order): what a worker needs to build its decomposer.
Spec = str  # a decompose spec's canonical form (calli.decompose.spec): what workers build
#: One glyph's outcome: (its index in the chunk, the strokes file's bytes, or the reason).
Result = tuple[int, bytes | None, str | None]

# A worker process keeps its own decomposer (and its model weights) between chunks.
_WORKER: dict = {}


def _decomposer(spec: Spec):
    if spec not in _WORKER:
        from calli.decompose.methods import make

        _WORKER.clear()
        _WORKER[spec] = make(spec)
    return _WORKER[spec]


def _why(e: Exception) -> str:
    return str(e) if isinstance(e, CalliError) else f"{type(e).__name__}: {e}"


def decompose_chunk(
    spec: Spec, jobs: list[Job], images: list[np.ndarray | Exception] | None = None
) -> list[Result]:
    """Decompose one chunk: each job's strokes as file bytes, or why it failed.

    ``images`` are the jobs' glyphs when the caller has them (Ray ships them), else each job
    loads its own.
    """
    from calli import formats

    try:
        run = _decomposer(spec)
    except CalliError as e:
        return [(i, None, str(e)) for i in range(len(jobs))]
    results: dict[int, Result] = {}
    loaded: list[tuple[int, np.ndarray]] = []
    for i, job in enumerate(jobs):
        try:
            grey = load_job_image(job) if images is None else images[i]
            if isinstance(grey, Exception):
                raise grey
            loaded.append((i, grey))
        except Exception as e:  # one bad glyph must not stop a font's worth of work
            results[i] = (i, None, _why(e))

    def one(i: int, grey: np.ndarray) -> Result:
        try:
            strokes = run(grey, source=source_name(jobs[i]), char=jobs[i].char)
            return i, formats.dumps(strokes).encode("utf-8"), None
        except Exception as e:
            return i, None, _why(e)

    batch = getattr(run, "batch", None)
    if batch is not None and len(loaded) > 1:
        try:
            out = batch(
                [g for _, g in loaded],
                sources=[source_name(jobs[i]) for i, _ in loaded],
                chars=[jobs[i].char for i, _ in loaded],
            )
            for (i, _), strokes in zip(loaded, out, strict=True):
                results[i] = (i, formats.dumps(strokes).encode("utf-8"), None)
        except Exception:  # a bad image in the chunk: go one by one, so only it fails
            results.update((i, one(i, g)) for i, g in loaded)
    else:
        results.update((i, one(i, g)) for i, g in loaded)
    return [results[i] for i in range(len(jobs))]


# ----------------------------------------------------------------------------- the driver


def chunk_jobs(jobs: list[Job], workers: int) -> list[list[Job]]:
    """Runs of at most ``CHUNK`` jobs, small enough that every worker gets some and progress
    moves, and shrinking towards the end (each at most the jobs left ÷ twice the workers), so
    that the workers finish together instead of one running the last big chunk alone; a chunk
    never spans two fonts."""
    share = 2 * max(workers, 1)
    chunks: list[list[Job]] = []
    size, left = 0, len(jobs)
    for job in jobs:
        if chunks and len(chunks[-1]) < size and chunks[-1][-1].font == job.font:
            chunks[-1].append(job)
        else:
            size = max(1, min(CHUNK, -(-left // share)))
            chunks.append([job])
        left -= 1
    return chunks


def run_batch(
    jobs: list[Job],
    method: str,
    weights: str | None = None,
    *,
    fit: bool | None = None,
    order: str | None = None,
    workers: int = 1,
    resume: bool = True,
    progress: Callable[[str], None] | None = None,
    executor: str = "local",
    ray_address: str | None = None,
) -> BatchReport:
    """Decompose every job; ``progress`` is called once per finished (or skipped) job.

    ``executor`` "local" runs ``workers`` processes on this machine (none beyond this one for
    1); "ray" runs the chunks on a Ray cluster at ``ray_address``, or on a local Ray with
    ``workers`` CPUs when it is None. Ctrl-C stops the workers and raises :class:`Interrupted`.
    """
    if executor not in EXECUTORS:
        raise InputError(f"unknown executor {executor!r}; choose one of {', '.join(EXECUTORS)}")
    report = BatchReport()
    todo = []
    for job in jobs:
        if resume and _finished(job.out):
            report.skipped.append(job.name)
            if progress:
                progress(job.name)
        else:
            todo.append(job)
    from calli.pipeline import spec_of

    spec: Spec = str(spec_of(method, weights, fit, order))  # refused here, before any work
    chunks = chunk_jobs(todo, workers)
    results: Iterator = iter(())
    try:
        if executor == "ray":
            from calli.batch_ray import run_chunks as ray_chunks

            results = ray_chunks(
                decompose_chunk, spec, chunks, tries=TRIES, address=ray_address, cpus=workers
            )
        elif workers > 1 and len(todo) > 1:
            results = _pool_chunks(spec, chunks, workers)
        else:
            results = ((i, decompose_chunk(spec, c)) for i, c in enumerate(chunks))
        for i, chunk_results in results:
            for k, data, err in chunk_results:
                _finish(report, chunks[i][k], data, err, progress)
    except KeyboardInterrupt:
        again = "run the same command again" if resume else "run it again with --resume"
        raise Interrupted(
            f"interrupted after {len(report.done) + len(report.failed)} of {len(todo)} glyphs; "
            f"{again} to go on (finished glyphs are skipped)"
        ) from None
    finally:
        if hasattr(results, "close"):  # an executor stops its workers when closed early
            results.close()
    return report


def _finish(report: BatchReport, job: Job, data: bytes | None, err: str | None, progress) -> None:
    """Write one glyph's result (the only place a batch writes), and count it."""
    from calli.io import write_atomic

    if data is not None:
        try:
            job.out.parent.mkdir(parents=True, exist_ok=True)
            write_atomic(job.out, data)
        except (OSError, CalliError) as e:
            err = f"{job.out}: {e.strerror or e}" if isinstance(e, OSError) else str(e)
    (report.failed.append((job.name, err)) if err else report.done.append(job.name))
    if progress:
        progress(job.name)


def _quiet_worker() -> None:
    """A pool worker leaves Ctrl-C to the driver, which stops it (no traceback per worker)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def worker_threads(workers: int) -> int:
    """Native threads (BLAS, OpenMP, OpenCV) each of ``workers`` pool workers may use: the cores
    this process may run on, shared out, at least one."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return max(1, (cores or 1) // workers)


@contextmanager
def _threads_for_fork(n: int) -> Iterator[None]:
    """Native thread pools of this process set to ``n`` threads while workers fork from it, so
    each worker inherits ``n``: workers that each start a thread per core fight over the cores.
    Set here, in the parent, because resizing OpenBLAS's pool inside a forked child can hang."""
    import cv2
    from threadpoolctl import threadpool_limits

    before = cv2.getNumThreads()
    cv2.setNumThreads(n)
    try:
        with threadpool_limits(limits=n):
            yield
    finally:
        cv2.setNumThreads(before)


def _pool_chunks(
    spec: Spec, chunks: list[list[Job]], workers: int
) -> Iterator[tuple[int, list[Result]]]:
    """Chunks on a local pool of ``workers`` processes, as they finish: (chunk index, results).

    Each worker has its own pipe to this process and runs one chunk at a time, so a worker that
    dies takes only its own chunk with it, whatever it was doing (even halfway through sending
    a result, where a shared result queue would stall every worker): the chunk goes back to the
    front of the queue and a fresh worker takes the dead one's place. A chunk whose worker dies
    ``TRIES`` times is the one listed as failed. Each worker gets its share of the cores'
    native threads (:func:`worker_threads`).
    """
    with _threads_for_fork(worker_threads(workers)):
        yield from _pool_chunks_forked(spec, chunks, workers)


@dataclass(eq=False)
class _Worker:
    process: object  # multiprocessing.Process
    conn: object  # this process's end of its pipe (multiprocessing.connection.Connection)
    chunk: int | None = None  # the chunk it runs, if any


def _worker_main(conn, spec: Spec, others: list) -> None:
    """A pool worker: chunk indices and jobs in, results out, until told to stop (None) or the
    driver goes away."""
    for other in others:  # the driver's ends of the other workers' pipes, inherited by fork
        other.close()
    _quiet_worker()
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        try:
            out = ("ok", decompose_chunk(spec, msg))
        except Exception as e:  # a bug, not a bad glyph (those come back as results): re-raised
            out = ("error", e)
        conn.send(out)


def _pool_chunks_forked(
    spec: Spec, chunks: list[list[Job]], workers: int
) -> Iterator[tuple[int, list[Result]]]:
    import multiprocessing as mp
    from collections import deque
    from multiprocessing.connection import wait

    ctx = mp.get_context("fork" if os.name == "posix" else "spawn")
    queue = deque(range(len(chunks)))
    tries = dict.fromkeys(range(len(chunks)), 0)
    pool: list[_Worker] = []

    def start() -> None:
        mine, theirs = ctx.Pipe()
        proc = ctx.Process(
            target=_worker_main, args=(theirs, spec, [w.conn for w in pool]), daemon=True
        )
        proc.start()
        theirs.close()  # only the worker holds its end: its death is an EOF here
        pool.append(_Worker(proc, mine))

    def bury(worker: _Worker) -> None:
        pool.remove(worker)
        worker.conn.close()
        worker.process.join(5)
        if worker.process.is_alive():
            worker.process.kill()
            worker.process.join(5)

    try:
        for _ in range(min(workers, len(chunks))):
            start()
        while queue or any(w.chunk is not None for w in pool):
            for worker in pool:
                if worker.chunk is None and queue:
                    i = queue.popleft()
                    try:
                        worker.conn.send(chunks[i])
                    except OSError:  # it died idle: the chunk never ran
                        queue.appendleft(i)
                        continue
                    worker.chunk = i
                    tries[i] += 1
            busy = [w for w in pool if w.chunk is not None]
            ready = set(wait([w.conn for w in busy] + [w.process.sentinel for w in busy]))
            for worker in busy:
                if worker.conn not in ready and worker.process.sentinel not in ready:
                    continue
                i, worker.chunk = worker.chunk, None
                try:
                    kind, value = worker.conn.recv()
                except (EOFError, OSError):  # it died, perhaps halfway through sending
                    bury(worker)
                    if tries[i] < TRIES:
                        queue.appendleft(i)
                    else:
                        why = f"the worker process died ({TRIES} tries)"
                        yield i, [(k, None, why) for k in range(len(chunks[i]))]
                    if queue:  # a fresh worker in its place while work is left
                        start()
                    continue
                if kind == "error":
                    raise value
                yield i, value
            for worker in [w for w in pool if w.chunk is None and not w.process.is_alive()]:
                bury(worker)  # died idle: replaced while work is left
                if queue:
                    start()
    except BaseException:  # Ctrl-C above all, or closed early: stop the workers now
        for worker in pool:
            worker.process.kill()
        raise
    finally:
        for worker in list(pool):
            if worker.process.is_alive():
                with suppress(OSError):
                    worker.conn.send(None)
            bury(worker)
