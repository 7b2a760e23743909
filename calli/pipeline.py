"""The Python twin of the shell pipe: what ``calli decompose | calli refine | calli render`` does.

from calli import pipeline
strokes = pipeline.decompose("glyph.png")
traj = pipeline.refine(strokes, "brush")
png = pipeline.render(traj, size=512)
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from calli.errors import InputError
from calli.formats import Strokes, Trajectory

METHODS = ("model", "skeleton")
DEFAULT_METHOD = "skeleton"


def decomposer(
    method: str = DEFAULT_METHOD,
    weights: str | None = None,
    fit: bool | None = None,
    order: str | None = None,
) -> Callable[..., Strokes]:
    """A function grey image → Strokes for a method, with its model loaded once.

    ``fit``: optimise the strokes' geometry against the glyph (calli.decompose.fit); None
    (the default) fits: for the skeleton it lowers the benchmark's CD from 1.13 to 0.66 px for
    ~55 ms a glyph, and the refined brush writing's IoU from 0.905 to 0.932.
    ``order`` (the model only): "drawn" (the default, the paper's) or "rules"; the skeleton
    always orders its strokes by the writing rules.
    """
    if method == "skeleton":
        if weights:
            raise InputError("the skeleton method takes no weights")
        if order == "drawn":
            raise InputError("the skeleton has no drawing order: --order drawn needs -m model")
        from calli.decompose.skeleton import decompose as skeleton

        def run_skeleton(grey: np.ndarray, *, source: str | None = None) -> Strokes:
            return skeleton(grey, source=source, fit=fit is not False)

        return run_skeleton
    if method == "model":
        from calli.decompose import infer

        model = infer.load_model(weights)
        fit_model = True if fit is None else fit
        how = order or "drawn"
        infer.check_order(how)  # before any work, not at the first glyph

        def run(grey: np.ndarray, *, source: str | None = None) -> Strokes:
            return infer.decompose(grey, model=model, source=source, fit=fit_model, order=how)

        run.batch = lambda greys, sources=None: infer.decompose_batch(  # type: ignore[attr-defined]
            greys, model, sources=sources, fit=fit_model, order=how
        )

        def trace(grey: np.ndarray, *, source: str | None = None) -> tuple[Strokes, list[dict]]:
            """The strokes and the model's steps that drew them (for a Rerun recording)."""
            steps: list = []
            out = infer.decompose_batch(
                [grey], model, sources=[source], fit=fit_model, order=how, steps_out=steps
            )
            return out[0], steps[0]

        run.trace = trace  # type: ignore[attr-defined]
        return run
    raise InputError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")


def decompose(
    image: np.ndarray | str | Path,
    method: str = DEFAULT_METHOD,
    weights: str | None = None,
    fit: bool | None = None,
    order: str | None = None,
) -> Strokes:
    """Ordered strokes of a glyph image (a path, ``-`` for stdin, or float grey in [0, 1])."""
    from calli.io import read_image

    source = None if isinstance(image, np.ndarray) else str(image)
    grey = image if isinstance(image, np.ndarray) else read_image(image)
    return decomposer(method, weights, fit, order)(grey, source=source)


def refine(strokes: Strokes, tool: str = "brush", *, finetune_steps: int = 0, **kw) -> Trajectory:
    """Adapt coarse strokes to a writing tool with its shipped policy."""
    from calli.refine.infer import refine as _refine

    return _refine(strokes, tool, finetune_steps=finetune_steps, **kw)


def render(obj: Strokes | Trajectory, size: int | None = None, order: bool = False) -> bytes:
    from calli.render import png

    return png(obj, size, order)
