"""The decomposers behind one protocol: a small class per method, built from a spec.

Every method turns a prepared glyph (:mod:`calli.decompose.preprocess`) into *proposed*
strokes and hands them to the one shared finish (:mod:`calli.decompose.finish`). A new method
is a class with ``propose`` (or ``propose_batch``) and an entry in ``_CLASSES``.

``make(spec)`` loads what the method needs (a model's weights) once; the object is then called
per glyph, or given a batch, from a notebook, the CLI, a batch worker or the benchmark alike.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Protocol, runtime_checkable

import numpy as np

from calli.decompose.finish import FinishRecipe, finish
from calli.decompose.preprocess import Prepared, prepare
from calli.decompose.spec import DecomposeSpec
from calli.formats import Stroke, Strokes


@runtime_checkable
class Decomposer(Protocol):
    """Glyph images → ordered strokes in the images' own pixels."""

    spec: DecomposeSpec

    def __call__(
        self, grey: np.ndarray, *, source: str | None = None, char: str | None = None
    ) -> Strokes: ...

    def batch(
        self,
        greys: Sequence[np.ndarray],
        sources: Sequence[str | None] | None = None,
        chars: Sequence[str | None] | None = None,
    ) -> list[Strokes]: ...

    def trace(
        self, grey: np.ndarray, *, source: str | None = None, char: str | None = None
    ) -> tuple[Strokes, list[dict]]:
        """The strokes and the steps that drew them, for a Rerun recording ([] if none)."""
        ...


class _Method:
    """What every method shares: one glyph at a time through ``propose`` and the finish."""

    recipe = FinishRecipe()
    weights_id: str | None = None

    def __init__(self, spec: DecomposeSpec) -> None:
        self.spec = spec

    def propose(self, prep: Prepared, char: str | None = None) -> list[Stroke]:
        raise NotImplementedError

    def _finish(
        self,
        proposed: list[Stroke],
        prep: Prepared,
        source: str | None,
        recipe: FinishRecipe | None = None,
    ) -> Strokes:
        return finish(
            proposed,
            prep,
            self.spec,
            self.recipe if recipe is None else recipe,
            weights_id=self.weights_id,
            source=source,
        )

    def __call__(
        self, grey: np.ndarray, *, source: str | None = None, char: str | None = None
    ) -> Strokes:
        prep = prepare(grey)
        return self._finish(self.propose(prep, char), prep, source)

    def batch(self, greys, sources=None, chars=None) -> list[Strokes]:
        n = len(greys)
        sources, chars = sources or [None] * n, chars or [None] * n
        return [self(g, source=s, char=c) for g, s, c in zip(greys, sources, chars, strict=True)]

    def trace(self, grey, *, source=None, char=None) -> tuple[Strokes, list[dict]]:
        return self(grey, source=source, char=char), []

    def __repr__(self) -> str:
        return f"<decomposer {self.spec}>"


class SkeletonDecomposer(_Method):
    """The classical method (:mod:`calli.decompose.skeleton`): strokes already on the axis,
    already in the writing rules' order, so the finish only guarantees the ink and fits."""

    def __init__(self, spec: DecomposeSpec) -> None:
        super().__init__(spec)
        if spec.effective_order == "learned":
            from calli.decompose import learned

            learned.load(spec.weights)  # fail early on missing weights
            self.weights_id = learned.WEIGHTS_NAME if spec.weights is None else spec.weights

    def propose(self, prep: Prepared, char: str | None = None) -> list[Stroke]:
        from calli.decompose.latin import detect

        return self._propose(prep, detect(self.spec.script, prep.mask, char))

    def _propose(self, prep: Prepared, script: str) -> list[Stroke]:
        from calli.decompose.latin import decompose_pen
        from calli.decompose.skeleton import decompose_skeleton

        if script == "hanzi":
            return list(decompose_skeleton(prep.mask))
        return list(decompose_pen(prep.mask, script))

    def __call__(
        self, grey: np.ndarray, *, source: str | None = None, char: str | None = None
    ) -> Strokes:
        """With ``+learned``, hanzi strokes are re-ordered by :mod:`calli.decompose.learned`
        (trained on hanzi only: other scripts keep the pen order)."""
        from calli.decompose.latin import detect

        prep = prepare(grey)
        script = detect(self.spec.script, prep.mask, char)
        recipe = self.recipe if script == "hanzi" else replace(self.recipe, fit_corners=False)
        out = self._finish(self._propose(prep, script), prep, source, recipe)
        if self.spec.effective_order == "learned" and script == "hanzi":
            from calli.decompose.learned import reorder

            out = reorder(out, self.spec.weights)
        return out


class LearnedDecomposer(SkeletonDecomposer):
    """The skeleton's pieces with learned decisions (:mod:`calli.decompose.learned_seg`: which
    branches continue at a junction, which corners start a stroke) and the learned order
    (:mod:`calli.decompose.learned`); trained on hanzi, so other scripts get the pen reading."""

    from calli.decompose.learned_seg import PRUNE_PX

    recipe = FinishRecipe(prune_px=PRUNE_PX, prune_continue=True)

    def __init__(self, spec: DecomposeSpec) -> None:
        from calli.decompose import learned_seg

        super().__init__(spec)
        learned_seg.load()
        order = self.weights_id  # the order model's, when the order is learned
        self.weights_id = learned_seg.WEIGHTS_NAME + (f"+{order}" if order else "")

    def _propose(self, prep: Prepared, script: str) -> list[Stroke]:
        if script != "hanzi":
            return super()._propose(prep, script)
        from calli.decompose import learned_seg

        return list(learned_seg.decompose(prep.mask))


class ModelDecomposer(_Method):
    """The paper's CNN-LSTM (:mod:`calli.decompose.infer`), its inference recipe from its card."""

    def __init__(self, spec: DecomposeSpec) -> None:
        from calli.decompose import infer

        super().__init__(spec)
        self.model = infer.load_model(spec.weights)
        self.config = self.model.inference
        self.weights_id = self.model.weights_id
        self.recipe = self.config.recipe(self.model.cfg.canvas)

    def _run(self, greys, sources, chars, steps_out: list | None = None) -> list[Strokes]:
        from calli.decompose import infer

        n = len(greys)
        sources = sources or [None] * n
        preps = [prepare(g, size=self.config.prep_size) for g in greys]
        proposals = infer.propose_batch(self.model, preps, steps_out=steps_out)
        return [
            self._finish(p, prep, s) for p, prep, s in zip(proposals, preps, sources, strict=True)
        ]

    def __call__(self, grey, *, source=None, char=None) -> Strokes:
        return self._run([grey], [source], [char])[0]

    def batch(self, greys, sources=None, chars=None) -> list[Strokes]:
        return self._run(list(greys), sources, chars)

    def trace(self, grey, *, source=None, char=None) -> tuple[Strokes, list[dict]]:
        steps: list = []
        out = self._run([grey], [source], [char], steps_out=steps)
        return out[0], steps[0]


class ReferenceDecomposer(_Method):
    """Known characters (:mod:`calli.decompose.reference`): the reference's strokes laid onto
    the glyph, fitted there; the finish may lengthen a stroke to cover ink but never adds one.

    A glyph whose character has no reference, or whose registration is not trusted, gets the
    skeleton with the same fit instead; its provenance names that method and says why in
    ``fallback`` ("no reference" is the quiet case), and ``extra["reference"]`` keeps the
    confidence figures.
    """

    recipe = FinishRecipe(add_strokes=False, fitted=True)

    def __init__(self, spec: DecomposeSpec) -> None:
        super().__init__(spec)
        from calli.decompose.spec import DEFAULT_METHOD, DEFAULT_ORDER

        fallback = DecomposeSpec(
            DEFAULT_METHOD, fit=spec.fit, order=DEFAULT_ORDER, script=spec.script
        )
        self.instead = _CLASSES[fallback.method](fallback)

    def __call__(
        self, grey: np.ndarray, *, source: str | None = None, char: str | None = None
    ) -> Strokes:
        from calli.decompose import reference
        from calli.refdata import lookup

        ref = lookup(char) if char else None
        info: dict = {"char": char}
        if ref is not None:
            prep = prepare(grey)
            work, conf = reference.decompose_reference(prep, ref, fit=self.spec.fit)
            info.update(conf.as_dict())
            why = conf.problem()
            if why is None:
                extra = {"reference": {**info, "fallback": None}}
                return finish(
                    list(work.strokes), prep, self.spec, self.recipe, source=source, extra=extra
                )
            info["fallback"] = f"low confidence: {why}"
        else:
            info["fallback"] = "no reference"
        out = self.instead(grey, source=source, char=char)
        prov = replace(out.provenance, fallback=f"reference: {info['fallback']}")
        return replace(out, provenance=prov, extra={**out.extra, "reference": info})


_CLASSES: dict[str, type[_Method]] = {
    "skeleton": SkeletonDecomposer,
    "learned": LearnedDecomposer,
    "model": ModelDecomposer,
    "reference": ReferenceDecomposer,
}


def make(spec: DecomposeSpec | str) -> Decomposer:
    """The decomposer a spec names, with whatever it needs loaded once."""
    spec = DecomposeSpec.parse(spec) if isinstance(spec, str) else spec
    return _CLASSES[spec.method](spec)
