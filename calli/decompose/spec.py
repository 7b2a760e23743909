"""One way to name a decomposer: a frozen spec, parsed from one string form and printed back.

The string form is ``METHOD[+fit][+ORDER][+SCRIPT][:WEIGHTS]``:

* ``skeleton`` — the classical method, strokes as the skeleton proposes them;
* ``skeleton+fit`` — the same, its geometry fitted to the glyph, in the writing rules' order;
* ``model+fit`` — the paper's CNN-LSTM, in the order it drew the strokes;
* ``model+fit+rules`` — the same strokes, put in the writing rules' order;
* ``model+fit:path/to/weights.safetensors`` — another model's weights;
* ``reference+fit`` — a known character's reference strokes (hanzi-writer-data) registered onto
  the glyph, in the reference's count and order (falls back to the default);
* ``skeleton+fit+learned`` — the skeleton's strokes re-ordered by the learned
  pairwise order (:mod:`calli.decompose.learned`, trained on hanzi-writer-data; ``:WEIGHTS``
  names its file);
* ``learned+fit`` (the default) — the skeleton's pieces joined and cut by learned decisions,
  in the learned order (:mod:`calli.decompose.learned_seg`, trained on hanzi-writer-data);
  ``learned+fit+rules`` keeps the learned strokes in the rules' order;
* ``skeleton+fit+latin`` — the skeleton read for one script (``hanzi``, ``latin``, ``other``;
  :mod:`calli.decompose.latin`); without one the script is ``auto``: the character's when it is
  known, else detected from the image.

``str(DecomposeSpec.parse(text))`` gives the canonical form back (``skeleton+rules`` prints as
``skeleton``: the rules are the skeleton's own order). The CLI options, batch workers, ``calli
bench`` rows and every stroke file's provenance go through this one class, so a benchmark row's
name and the provenance of the files it wrote always agree.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from calli.errors import UsageError

#: Methods and the order each draws its strokes in when no order is asked for.
NATURAL_ORDER = {
    "skeleton": "rules",
    "learned": "learned",
    "model": "drawn",
    "reference": "reference",
}
#: Methods that take weights.
WEIGHTED = {"model"}
#: Methods whose strokes the learned order (:mod:`calli.decompose.learned`) may re-order.
LEARNED_ORDER = {"skeleton"}
ORDERS = ("drawn", "rules", "learned")
#: Scripts a decomposer can be told the glyph is in; "auto" detects it (the default).
SCRIPTS = ("auto", "hanzi", "latin", "other")
#: What a user gets without -m (and the reference method's fallback): the learned segmentation
#: and order, fitted. It wins on glyph-exact by far (61.5 % of kaiti200 against the rules'
#: strokes in the learned order, 35 %) with CD and IoU within the issue's bar (0.66 px, 0.944;
#: docs/learned.md).
DEFAULT_METHOD = "learned"
DEFAULT_ORDER = "learned"
DEFAULT = f"{DEFAULT_METHOD}+fit"
FORMS = (
    "METHOD[+fit][+rules|+drawn][+hanzi|+latin|+other][:WEIGHTS], e.g. skeleton+fit, "
    "model+fit+rules, skeleton+fit+latin"
)


@dataclass(frozen=True)
class DecomposeSpec:
    """Which decomposer, and how it finishes its strokes.

    ``method``: a key of ``NATURAL_ORDER``. ``fit``: optimise the strokes' geometry against the
    glyph (:mod:`calli.decompose.fit`). ``order``: "drawn" (the model's own), "rules" (the hanzi
    writing rules of :mod:`calli.decompose.order`), or None for the method's natural order.
    ``weights``: a weights file for a learned method (None: the shipped ones). ``script``: one
    of ``SCRIPTS``; the skeleton reads the glyph by it (the model ignores it).
    """

    method: str = "skeleton"
    fit: bool = True
    order: str | None = None
    weights: str | None = None
    script: str = "auto"

    def __post_init__(self) -> None:
        if self.script not in SCRIPTS:
            raise UsageError(f"unknown script {self.script!r}; choose one of {', '.join(SCRIPTS)}")
        if self.method not in NATURAL_ORDER:
            known = ", ".join(NATURAL_ORDER)
            raise UsageError(f"unknown method {self.method!r}; choose one of {known}")
        if self.order is not None and self.order not in ORDERS:
            raise UsageError(f"unknown order {self.order!r}; choose one of {', '.join(ORDERS)}")
        natural = NATURAL_ORDER[self.method]
        if self.order == natural:
            object.__setattr__(self, "order", None)  # canonical: the natural order is implied
        elif self.order == "learned" and self.method not in LEARNED_ORDER:
            raise UsageError("the learned order re-orders skeleton strokes: skeleton+fit+learned")
        elif self.order not in (None, "learned") and natural not in ("drawn", "learned"):
            raise UsageError(
                f"{self.method} strokes come in their own order; --order {self.order} needs "
                "-m model"
            )
        if self.weights is not None and self.method not in WEIGHTED and self.order != "learned":
            raise UsageError(f"the {self.method} method takes no weights")

    @classmethod
    def parse(cls, text: str) -> DecomposeSpec:
        """``skeleton+fit``, ``model+fit+rules``, ``model:w.safetensors`` … (see the module)."""
        body, sep, weights = text.strip().partition(":")
        if sep and not weights:
            raise UsageError(f"{text!r}: weights missing after ':' ({FORMS})")
        method, *flags = body.split("+")
        fit, order, script = False, None, None
        for f in flags:
            if f == "fit" and not fit:
                fit = True
            elif f in ORDERS and order is None:
                order = f
            elif f in SCRIPTS and script is None:
                script = f
            else:
                raise UsageError(f"{text!r}: unknown or repeated part {f!r} ({FORMS})")
        if not method:
            raise UsageError(f"{text!r}: no method ({FORMS})")
        return cls(method, fit, order, weights or None, script or "auto")

    @property
    def effective_order(self) -> str:
        """The order the strokes come out in: the one asked for, or the method's own."""
        return self.order or NATURAL_ORDER[self.method]

    @property
    def name(self) -> str:
        """The canonical form without weights: what a stroke file's provenance says."""
        return (
            self.method
            + ("+fit" if self.fit else "")
            + (f"+{self.order}" if self.order else "")
            + (f"+{self.script}" if self.script != "auto" else "")
        )

    def __str__(self) -> str:
        return self.name + (f":{self.weights}" if self.weights else "")

    def with_options(
        self,
        *,
        fit: bool | None = None,
        order: str | None = None,
        weights: str | None = None,
        script: str | None = None,
    ) -> DecomposeSpec:
        """A copy with the options that were given (None: keep)."""
        changes: dict = {}
        if script is not None:
            changes["script"] = script
        if fit is not None:
            changes["fit"] = fit
        if order is not None:
            changes["order"] = order
        if weights is not None:
            changes["weights"] = weights
        return replace(self, **changes)
