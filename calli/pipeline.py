"""The Python twin of the shell pipe: what ``calli decompose | calli refine | calli render`` does.

from calli import pipeline
strokes = pipeline.decompose("glyph.png")                 # learned+fit, the default
strokes = pipeline.decompose("glyph.png", "model+fit+rules")
traj = pipeline.refine(strokes, "brush")
png = pipeline.render(traj, size=512)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from calli.decompose.spec import DEFAULT, DecomposeSpec
from calli.formats import Strokes, Trajectory

DEFAULT_METHOD = DEFAULT


def spec_of(
    method: str | DecomposeSpec = DEFAULT,
    weights: str | None = None,
    fit: bool | None = None,
    order: str | None = None,
) -> DecomposeSpec:
    """One spec from a spec string (or a spec) and the options that override its parts."""
    spec = method if isinstance(method, DecomposeSpec) else DecomposeSpec.parse(method)
    return spec.with_options(fit=fit, order=order, weights=weights)


def decomposer(
    method: str | DecomposeSpec = DEFAULT,
    weights: str | None = None,
    fit: bool | None = None,
    order: str | None = None,
):
    """The :class:`calli.decompose.methods.Decomposer` a spec names, loaded once.

    ``method`` is a spec string (``skeleton+fit``, ``model+fit+rules``, ``model:w.safetensors``;
    see :mod:`calli.decompose.spec`); ``weights``, ``fit`` and ``order`` override its parts.
    """
    from calli.decompose.methods import make

    return make(spec_of(method, weights, fit, order))


def decompose(
    image: np.ndarray | str | Path,
    method: str | DecomposeSpec = DEFAULT,
    *,
    char: str | None = None,
) -> Strokes:
    """Ordered strokes of a glyph image (a path, ``-`` for stdin, or float grey in [0, 1])."""
    from calli.io import read_image

    source = None if isinstance(image, np.ndarray) else str(image)
    grey = image if isinstance(image, np.ndarray) else read_image(image)
    return decomposer(method)(grey, source=source, char=char)


def refine(strokes: Strokes, tool: str = "brush", *, finetune_steps: int = 0, **kw) -> Trajectory:
    """Adapt coarse strokes to a writing tool with its shipped policy."""
    from calli.refine.infer import refine as _refine

    return _refine(strokes, tool, finetune_steps=finetune_steps, **kw)


def render(obj: Strokes | Trajectory, size: int | None = None, order: bool = False) -> bytes:
    from calli.render import png

    return png(obj, size, order)
