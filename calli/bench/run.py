"""Run decompose methods over a benchmark set: metrics, cost, a JSON report and a contact sheet.

A method is any ``fn(image, glyph) -> Strokes``: ``image`` is the glyph's float grey picture
(what a user would give), ``glyph`` the ground truth (only the ``gt`` rows may look at it).
``gt`` and ``sorted-gt`` are built in, ``register(name, fn)`` adds another, and every other name
is a decompose spec (:mod:`calli.decompose.spec`: ``skeleton+fit``, ``model+fit+rules``,
``model+fit:WEIGHTS`` …): the row is named by the spec's canonical form, which is also what the
provenance of its strokes says. A spec's decomposer gets the glyph's character, as a font
converter would (methods that do not use it ignore it).

Cost is measured warm and in-process: each method first runs once on the first glyph, untimed
(imports, caches, JIT), then every glyph is timed with ``time.perf_counter`` around the call
alone (metrics excluded). Peak memory is ``tracemalloc``'s peak of Python and NumPy allocations
over the first ``MEM_GLYPHS`` glyphs, in a separate pass so that tracing does not slow the timing;
memory allocated outside Python's allocators (a GPU, some C libraries) is not in it.

This module never imports rich: the CLI prints :func:`table_rows`.
"""

from __future__ import annotations

import math
import time
import tracemalloc
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from calli.bench import groundtruth as gt
from calli.bench import percharacter
from calli.bench.metrics import aggregate, evaluate
from calli.errors import InputError
from calli.formats import Strokes

Method = Callable[[np.ndarray, "gt.Glyph"], Strokes]
METHODS: dict[str, Method] = {}
MEM_GLYPHS = 3

COLUMNS = (
    ("method", "method"),
    ("n", "n"),
    ("count_exact", "count-exact"),
    ("glyph_exact", "glyph-exact"),
    ("f1", "stroke F1"),
    ("snr", "SNR"),
    ("abs_log_snr", "|log SNR|"),
    ("cd", "CD"),
    ("cd2", "CD²"),
    ("iou", "IoU"),
    ("tau", "τ"),
    ("coverage", "coverage"),
    ("ms_per_glyph", "ms/glyph"),
    ("peak_mb", "peak MB"),
)


def register(name: str, fn: Method) -> None:
    """Make ``fn(image, glyph) -> Strokes`` available as ``calli bench --method name``."""
    METHODS[name] = fn


register("gt", lambda image, glyph: gt.gt_strokes(glyph))
register("sorted-gt", lambda image, glyph: gt.sorted_strokes(glyph))


def default_methods() -> list[str]:
    """What ``calli bench`` runs without ``--method``: the default for an image first, the
    default for a known character, the other decomposers that need no torch, the ground truth
    (``model+fit``, ~2 s a glyph, only when asked for)."""
    from calli.decompose.spec import DEFAULT

    rest = ["skeleton+fit+learned", "learned+fit", "skeleton+fit", "skeleton", "gt"]
    return [DEFAULT, "reference+fit", *(m for m in rest if m != DEFAULT)]


def resolve(name: str) -> tuple[str, Method]:
    """A row's canonical name and its method: a registered one, or a decompose spec."""
    if name in METHODS:
        return name, METHODS[name]
    from calli.decompose.methods import make
    from calli.decompose.spec import DecomposeSpec

    spec = DecomposeSpec.parse(name)
    run = make(spec)

    def fn(image: np.ndarray, glyph: gt.Glyph) -> Strokes:
        return run(image, source=f"{glyph.set_name}/{glyph.path.name}", char=glyph.char)

    return str(spec), fn


@dataclass
class MethodResult:
    method: str
    row: dict  # aggregated metrics and cost
    glyphs: list[dict]  # per-glyph metrics, with "ms"
    strokes: list[Strokes] = field(repr=False, default_factory=list)


@dataclass
class Report:
    set_name: str
    n_glyphs: int
    methods: list[MethodResult]
    glyphs: list[gt.Glyph] = field(repr=False, default_factory=list)

    @property
    def rows(self) -> list[dict]:
        return [m.row for m in self.methods]


def _peak_mb(fn: Method, glyphs: list[gt.Glyph]) -> float:
    tracemalloc.start()
    try:
        for g in glyphs:
            fn(g.image, g)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return peak / 2**20


def run_method(
    name: str, glyphs: list[gt.Glyph], progress: Callable[[str, int, int], None] | None = None
) -> MethodResult:
    """One method over the glyphs: strokes, per-glyph metrics, timing and peak memory."""
    name, fn = resolve(name)
    if glyphs:
        fn(glyphs[0].image, glyphs[0])  # warm-up, untimed
    results, strokes = [], []
    for i, g in enumerate(glyphs):
        image = g.image
        t0 = time.perf_counter()
        pred = fn(image, g)
        ms = (time.perf_counter() - t0) * 1e3
        r = evaluate(pred, g)
        r["ms"] = ms
        r["per_character"] = percharacter.evaluate(pred, g.medians, g.ink.shape)
        results.append(r)
        strokes.append(pred)
        if progress:
            progress(name, i + 1, len(glyphs))
    pcs = [r["per_character"] for r in results]
    pc = percharacter.aggregate(pcs)
    row = {"method": name, **aggregate(results)}
    row.update({k: pc[k] for k in ("count_exact", "glyph_exact", "precision", "recall", "f1")})
    row["census"] = {k: pc[k] for k in percharacter.CENSUS}
    row["by_stroke_count"] = percharacter.by_stroke_count(pcs)
    row["ms_per_glyph"] = float(np.mean([r["ms"] for r in results])) if results else math.nan
    row["peak_mb"] = _peak_mb(fn, glyphs[:MEM_GLYPHS]) if glyphs else math.nan
    return MethodResult(name, row, results, strokes)


def run_bench(
    methods: list[str] | tuple[str, ...] = ("gt", "sorted-gt", "skeleton"),
    set_name: str = gt.DEFAULT_SET,
    limit: int | None = None,
    progress: Callable[[str, int, int], None] | None = None,
) -> Report:
    """Every method over the (first ``limit`` glyphs of the) set. ``progress(method, i, n)``."""
    from calli.decompose.spec import DecomposeSpec

    for m in methods:  # every name checked before any work
        if m not in METHODS:
            DecomposeSpec.parse(m)
    if limit is not None and limit < 1:
        raise InputError("--limit must be at least 1")
    glyphs = gt.load_set(set_name, limit)
    return Report(set_name, len(glyphs), [run_method(m, glyphs, progress) for m in methods], glyphs)


def evaluate_weights(weights: Path, limit: int | None = None) -> dict:
    """Scores of decomposer weights on kaiti200 (``model+fit``), decomposed in one batch: the
    ``evaluate`` callback that ``calli train decompose`` gives the trainer.

    Timing is warm and batched, which is how the model is meant to run on many glyphs;
    per-call figures come from bench/decompose_speed.py.
    """
    from calli.decompose.methods import make
    from calli.decompose.spec import DecomposeSpec

    run = make(DecomposeSpec("model", fit=True, weights=str(weights)))
    glyphs = gt.load_set(limit=limit)
    run.batch([glyphs[0].image])  # warm-up
    t0 = time.perf_counter()
    preds = run.batch([g.image for g in glyphs])
    ms = (time.perf_counter() - t0) / len(glyphs) * 1e3
    row = aggregate([evaluate(p, g) for p, g in zip(preds, glyphs, strict=True)])
    row["ms_per_glyph"] = ms
    return row


# --------------------------------------------------------------------------- output


def _num(x):
    return None if isinstance(x, float) and not math.isfinite(x) else x


def _clean(d):
    """JSON-ready: NaN becomes null, at any depth."""
    if isinstance(d, dict):
        return {k: _clean(v) for k, v in d.items()}
    if isinstance(d, list | tuple):
        return [_clean(v) for v in d]
    return _num(d)


def census_rows(report: Report) -> tuple[list[str], list[list[str]]]:
    """The error census per method (totals over the glyphs), for a second table."""
    headers = ["method", *percharacter.CENSUS]
    return headers, [
        [m.method, *(str(m.row.get("census", {}).get(k, "–")) for k in percharacter.CENSUS)]
        for m in report.methods
    ]


def report_json(report: Report) -> dict:
    """The report as JSON-ready data (NaN becomes null)."""
    from calli import __version__

    return {
        "format": "calli.bench-report",
        "version": 1,
        "calli_version": __version__,
        "set": report.set_name,
        "n_glyphs": report.n_glyphs,
        "definitions": "see calli.bench.metrics (module docstring)",
        "rows": [_clean(m.row) for m in report.methods],
        "glyphs": {m.method: [_clean(r) for r in m.glyphs] for m in report.methods},
    }


def _fmt(key: str, value) -> str:
    if isinstance(value, str):
        return value
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    if key == "n":
        return str(value)
    if key in ("count_exact", "glyph_exact"):
        return f"{100 * value:.1f}%"
    if key == "cd2":
        return f"{value:.1f}"
    if key in ("ms_per_glyph", "peak_mb"):
        return f"{value:.1f}"
    return f"{value:.3f}"


def table_rows(report: Report) -> tuple[list[str], list[list[str]]]:
    """Column headers and formatted cells, ready for a rich table or plain text."""
    headers = [h for _, h in COLUMNS]
    return headers, [[_fmt(k, m.row.get(k)) for k, _ in COLUMNS] for m in report.methods]


def text_table(report: Report) -> str:
    headers, rows = table_rows(report)
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(headers)]
    line = lambda cells: "  ".join(c.rjust(w) for c, w in zip(cells, widths, strict=True))  # noqa: E731
    return "\n".join([line(headers), *(line(r) for r in rows)])


def _label(img: np.ndarray, text: str, org: tuple[int, int], scale: float = 0.4) -> None:
    import cv2

    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 3, cv2.LINE_AA)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (40, 40, 40), 1, cv2.LINE_AA)


def contact_sheet(
    report: Report, path: str | Path, tile: int = 128, per_row: int | None = None
) -> Path:
    """A PNG: per glyph, its input beside each method's strokes coloured blue → red by order.

    Each cell is labelled with the code point and GT stroke count, each tile with the method
    and its stroke count (cv2's fonts have no hanzi; the input tile shows the character).
    """
    import cv2

    from calli.io import png_bytes, write_atomic
    from calli.render import picture

    n = report.n_glyphs
    cols = 1 + len(report.methods)
    cell_w, cell_h = cols * tile + 8, tile + 18
    per_row = per_row or max(1, min(n, round(math.sqrt(n * cell_h / cell_w) * 1.2)))
    n_rows = math.ceil(n / per_row) if n else 1
    sheet = np.full((n_rows * cell_h, per_row * cell_w, 3), 255, np.uint8)
    for i, g in enumerate(report.glyphs):
        y, x = (i // per_row) * cell_h, (i % per_row) * cell_w
        inp = cv2.resize(
            (g.image * 255).astype(np.uint8), (tile, tile), interpolation=cv2.INTER_AREA
        )
        sheet[y + 18 : y + 18 + tile, x : x + tile] = inp[:, :, None]
        _label(sheet, f"{g.codepoint} ({g.n_strokes})", (x + 2, y + 13))
        for j, m in enumerate(report.methods):
            st = m.strokes[i]
            pic = (
                picture(st, size=tile, order=True)
                if st.strokes
                else np.full((tile, tile, 3), 255, np.uint8)
            )
            pic = pic[:tile, :tile]
            x0 = x + (j + 1) * tile
            sheet[y + 18 : y + 18 + pic.shape[0], x0 : x0 + pic.shape[1]] = pic
            cv2.rectangle(sheet, (x0, y + 18), (x0 + tile - 1, y + 17 + tile), (210, 210, 210), 1)
            _label(sheet, f"{m.method} {len(st.strokes)}", (x0 + 2, y + 13 + 0), 0.35)
    path = Path(path)
    write_atomic(path, png_bytes(sheet))
    return path
