"""The Ray executor for batches: chunks of glyphs as Ray tasks, on one machine or a cluster.

``pip install 'calli[ray]'``. Each chunk (a font × a run of its characters, or a run of image
files) is one task. The driver sends what a task needs, so the workers need calli installed
but not the inputs: an image file's bytes go with its chunk, a font's bytes go once into Ray's
object store. Tasks return each glyph's strokes as file bytes, and the driver writes them
(:func:`calli.batch.run_batch`), so the outputs need no shared file system either.

A worker process builds its decomposer once and keeps it for every chunk it runs (Ray reuses
a task's worker process). A task whose worker dies is run again by Ray, up to
``calli.batch.TRIES`` runs; a glyph that fails is reported, not retried. At most ``2 ×`` the
cluster's CPUs chunks are in flight, so a font of 20,000 glyphs does not sit in the object
store at once.
"""

from __future__ import annotations

import hashlib
import logging
import tempfile
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

from calli.errors import InputError

# Not importing calli.batch (which imports this module when asked for Ray): run_batch hands
# over the chunk function and the number of tries, and jobs are calli.batch.Job records.

_FONT_DIR = Path(tempfile.gettempdir()) / "calli-ray-fonts"


def _font_here(name: str, data: bytes) -> Path:
    """A font's bytes as a file on this worker (once per font and machine), under its name."""
    path = _FONT_DIR / hashlib.sha256(data).hexdigest()[:16] / name
    if not path.exists():
        from calli.io import write_atomic

        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path, data)
    return path


def _chunk_task(work, spec: str, jobs: list, font: bytes | None, images: list) -> list:
    """What a Ray worker runs for one chunk: ``work`` (calli.batch.decompose_chunk) on glyphs
    that come as bytes (see the module). The task holds one CPU: Ray gives it one OpenMP (and
    so OpenBLAS) thread, and OpenCV gets one too."""
    import cv2

    from calli.io import read_image_bytes

    cv2.setNumThreads(1)

    if font is not None:
        local = _font_here(jobs[0].font.name, font)
        jobs = [replace(j, font=local) for j in jobs]
    greys = None
    if images:
        greys = []
        for job, data in zip(jobs, images, strict=True):
            try:
                greys.append(
                    data if isinstance(data, Exception) else read_image_bytes(data, str(job.path))
                )
            except Exception as e:  # reported for this glyph alone
                greys.append(e)
    return work(spec, jobs, greys)


def _image_bytes(job) -> bytes | Exception:
    """The file's bytes, or the error a worker would have hit reading it."""
    p = job.path
    if not p.exists():
        return InputError(f"{p}: no such file")
    if p.is_dir():
        return InputError(f"{p}: is a folder, expected an image")
    try:
        return p.read_bytes()
    except OSError as e:
        return InputError(f"{p}: {e.strerror or e}")


def run_chunks(
    work, spec: str, chunks: list[list], *, tries: int, address: str | None = None, cpus: int = 1
) -> Iterator[tuple[int, list]]:
    """Run ``work(spec, chunk, images)`` for every chunk on Ray, yielding (chunk index, its
    results) as they finish; a chunk whose worker dies runs up to ``tries`` times.

    ``address``: a running cluster ("auto", "ray://host:10001", "host:6379"); None starts a
    local Ray with ``cpus`` CPUs for this batch and stops it afterwards.
    """
    try:
        import ray
    except ImportError:
        raise InputError("--executor ray needs Ray: pip install 'calli[ray]'") from None
    if not chunks:
        return
    started = not ray.is_initialized()
    if started:
        try:
            ray.init(
                address=address,
                num_cpus=None if address else cpus,
                include_dashboard=False,
                logging_level=logging.ERROR,
                log_to_driver=False,
                configure_logging=True,
            )
        except ConnectionError as e:
            raise InputError(f"cannot reach the Ray cluster at {address}: {e}") from None
    task = ray.remote(num_cpus=1, max_retries=tries - 1, retry_exceptions=False)(_chunk_task)
    running: dict = {}
    try:
        fonts: dict[Path, object] = {}
        limit = 2 * max(int(ray.cluster_resources().get("CPU", cpus)), 1)
        todo = iter(range(len(chunks)))
        for i in todo:
            jobs = chunks[i]
            font = None
            if jobs[0].font is not None:
                if jobs[0].font not in fonts:
                    fonts[jobs[0].font] = _read_font(jobs[0].font)
                if isinstance(fonts[jobs[0].font], str):  # unreadable: every glyph fails
                    yield i, [(k, None, fonts[jobs[0].font]) for k in range(len(jobs))]
                    continue
                if isinstance(fonts[jobs[0].font], bytes):
                    fonts[jobs[0].font] = ray.put(fonts[jobs[0].font])
                font = fonts[jobs[0].font]
            images = [_image_bytes(j) for j in jobs] if jobs[0].path is not None else []
            running[task.remote(work, spec, jobs, font, images)] = i
            while len(running) >= limit:
                yield from _collect(ray, running, chunks, tries)
        while running:
            yield from _collect(ray, running, chunks, tries)
    except BaseException:  # Ctrl-C above all: stop every task still out
        for ref in running:
            ray.cancel(ref, force=True)
        raise
    finally:
        if started:
            ray.shutdown()


def _collect(ray, running: dict, chunks, tries: int) -> Iterator[tuple[int, list]]:
    (ref,), _ = ray.wait(list(running), num_returns=1)
    i = running.pop(ref)
    try:
        results = ray.get(ref)
    except ray.exceptions.RayError as e:  # the worker died on every try, or Ray itself failed
        why = f"the worker died ({tries} tries): {type(e).__name__}"
        results = [(k, None, why) for k in range(len(chunks[i]))]
    yield i, results


def _read_font(path: Path) -> bytes | str:
    """The font file's bytes, or why it cannot be read."""
    try:
        return path.read_bytes()
    except OSError as e:
        return f"{path}: {e.strerror or e}"
