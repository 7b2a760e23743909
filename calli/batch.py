"""Batch decomposition: folders of images, or every glyph of a font or a folder of fonts.

A batch goes on past a bad item and reports every failure at the end. With ``resume`` an output
that already exists and reads back as a valid calli.strokes file is skipped, so an interrupted
run over a whole font continues where it stopped. Each output is written atomically.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from calli.errors import CalliError, InputError
from calli.io import IMAGE_SUFFIXES


@dataclass(frozen=True)
class Job:
    """One glyph to decompose: where it comes from and where its strokes go."""

    name: str  # shown to the user: a path, or font:char
    out: Path
    path: Path | None = None  # an image file …
    font: Path | None = None  # … or a character of a font
    char: str | None = None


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
    fonts: list[Path], chars_for: Callable[[Path], list[str]], out_dir: Path
) -> list[Job]:
    """Every requested character of every font; one sub-folder per font when there are several."""
    from calli.fonts import glyph_name

    jobs = []
    for font in fonts:
        sub = out_dir / font.stem if len(fonts) > 1 else out_dir
        for ch in chars_for(font):
            jobs.append(
                Job(f"{font.name}:{ch}", sub / f"{glyph_name(ch)}.json", font=font, char=ch)
            )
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


def load_job_image(job: Job, size: int = 256) -> np.ndarray:
    """The job's glyph as float grey [0, 1]."""
    from calli.io import read_image

    if job.path is not None:
        return read_image(job.path)
    from calli.fonts import covered_chars, load_font, render_glyph

    key = (job.font, size)
    if key not in _FONT_CACHE:
        _FONT_CACHE[key] = (load_font(job.font, size), covered_chars(job.font))
    font, have = _FONT_CACHE[key]
    if job.char not in have:
        raise InputError(f"{job.font.name} has no glyph for {job.char!r} (U+{ord(job.char):04X})")
    return render_glyph(font, job.char, size)


def _source(job: Job) -> str:
    return str(job.path) if job.path else f"{job.font.name}:{job.char}"


# A worker process keeps its own decomposer (and its model weights) between jobs.
_WORKER: dict = {}
#: Glyphs a worker decomposes together: the model draws a chunk as one batch (several times
#: faster per glyph than one at a time); the skeleton goes glyph by glyph either way.
CHUNK = 16


def _write(job: Job, strokes) -> None:
    from calli import formats
    from calli.io import write_atomic

    job.out.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(job.out, formats.dumps(strokes))


def _one(run, job: Job, grey: np.ndarray | None = None) -> tuple[str, str | None]:
    try:
        grey = load_job_image(job) if grey is None else grey
        _write(job, run(grey, source=_source(job), char=job.char))
        return job.name, None
    except CalliError as e:
        return job.name, str(e)
    except Exception as e:  # one bad glyph must not stop a font's worth of work
        return job.name, f"{type(e).__name__}: {e}"


def _work(
    args: tuple[str, str | None, bool | None, str | None, list[Job]],
) -> list[tuple[str, str | None]]:
    """One chunk of jobs: (name, error or None) for each."""
    method, weights, fit, order, jobs = args
    from calli.pipeline import decomposer

    key = (method, weights, fit, order)
    try:
        if key not in _WORKER:
            _WORKER.clear()
            _WORKER[key] = decomposer(method, weights, fit, order)
    except CalliError as e:
        return [(j.name, str(e)) for j in jobs]
    run = _WORKER[key]
    batch = getattr(run, "batch", None)
    if batch is None or len(jobs) == 1:
        return [_one(run, j) for j in jobs]
    results: dict[str, str | None] = {}
    loaded: list[tuple[Job, np.ndarray]] = []
    for j in jobs:
        try:
            loaded.append((j, load_job_image(j)))
        except CalliError as e:
            results[j.name] = str(e)
        except Exception as e:
            results[j.name] = f"{type(e).__name__}: {e}"
    try:
        out = batch(
            [g for _, g in loaded],
            sources=[_source(j) for j, _ in loaded],
            chars=[j.char for j, _ in loaded],
        )
        for (j, _), strokes in zip(loaded, out, strict=True):
            _write(j, strokes)
            results[j.name] = None
    except Exception:  # a bad image in the chunk: go one by one, so only it fails
        for j, g in loaded:
            results[j.name] = _one(run, j, g)[1]
    return [(j.name, results[j.name]) for j in jobs]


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
) -> BatchReport:
    """Decompose every job; ``progress`` is called once per finished (or skipped) job."""
    report = BatchReport()
    todo = []
    for job in jobs:
        if resume and _finished(job.out):
            report.skipped.append(job.name)
            if progress:
                progress(job.name)
        else:
            todo.append(job)
    # Chunks small enough that every worker gets some, and progress moves.
    size = max(1, min(CHUNK, -(-len(todo) // max(workers, 1))))
    chunks = [(method, weights, fit, order, todo[i : i + size]) for i in range(0, len(todo), size)]
    if workers > 1 and len(todo) > 1:
        import multiprocessing as mp

        ctx = mp.get_context("fork" if os.name == "posix" else "spawn")
        pool = ctx.Pool(workers)
        try:
            for chunk in pool.imap(_work, chunks):
                for name, err in chunk:
                    _tally(report, name, err, progress)
        finally:
            pool.terminate()
    else:
        for c in chunks:
            for name, err in _work(c):
                _tally(report, name, err, progress)
    return report


def _tally(report: BatchReport, name: str, err: str | None, progress) -> None:
    (report.failed.append((name, err)) if err else report.done.append(name))
    if progress:
        progress(name)
