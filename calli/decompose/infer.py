"""The learned method's proposals: load the paper's CNN-LSTM and let it draw glyphs.

The model draws each glyph in rounds of steps (:mod:`calli.decompose.draw`). Its pen-down runs
become strokes: a stroke ends where the pen goes elsewhere, after a lift or a new round, unless
the next drawn step starts within ``join_px`` of where the last one stopped (a round that ran
out of steps and restarts right there, or a lift over a corner, is no new stroke for a writer).
The strokes are scaled from the model's canvas to the working canvas and handed to the shared
finish (:mod:`calli.decompose.finish`) with this method's recipe: snap onto the medial axis,
prune strokes adding fewer than ``prune_px`` (model px) glyph pixels of their own, join false
breaks, then the ink guarantee, the fit and the order.

Every constant of this recipe is an :class:`InferenceConfig`, stored in the weights' card, so
the recipe behind a benchmark row travels with the weights it was measured with. The shipped
card's values were chosen on 25 benchmark glyphs (every 8th); README gives the figures on the
other 175 too.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from functools import cache
from pathlib import Path

import numpy as np
import torch

from calli.decompose.finish import FinishRecipe
from calli.decompose.model import Decomposer
from calli.decompose.preprocess import Prepared
from calli.errors import ModelError
from calli.formats import Segment, Stroke
from calli.geometry import transform_stroke

DEFAULT_WEIGHTS = "decomposer-v1.safetensors"
INFERENCE_FORMAT, INFERENCE_VERSION = "calli.decompose.inference", 1
SMALL_BATCH = 8  # below this many glyphs, inference runs on one thread


@dataclass(frozen=True)
class InferenceConfig:
    """How the model draws at inference and how its strokes are finished (model px unless
    said). Stored in the weights' card as ``"inference"``, with ``format`` and ``version``."""

    prep_size: int = 256  # preprocess at this size, then area-average to the model's canvas
    coverage: float = 0.95  # stop drawing a glyph once this share of its ink is drawn
    join_px: float = 6.0  # a round starting this close to the last stroke's end continues it
    prune_px: int = 20  # a stroke adding fewer glyph pixels than this alone is dropped
    later_window: float = 48.0  # the first window of every round after the first (0: model's)
    lift_run: int = 3  # this many idle steps in a row end a round
    lift_run_start: int = 3  # ... or, before the round's first pen-down step, this many
    max_rounds: int = 40  # rounds of cfg.steps steps at most
    stuck_rounds: int = 4  # rounds in a row without gain before a glyph is given up
    prefix_stroke_div: float = 1000.0  # a stroke costs (ink px) / this in the prefix rule
    min_gain: float = 0.002  # a round adding less than this share of the ink counts as stuck
    stall_px: float = 1.0  # a step moving less than this is idle
    off_ink_lift: float = 0.5  # a pen-down step with less of its centreline on ink is a lift
    ink_sigma_px: float = 0.5  # edge softness of the drawn steps, canvas px
    ink_samples: int = 5  # points along each step's curve when drawing it
    small_box_px: float = 24.0  # steps needing a box at most this wide are drawn together

    def recipe(self, canvas_px: int) -> FinishRecipe:
        """The shared finish's steps for this method, in working px."""
        k = self.prep_size / canvas_px
        return FinishRecipe(snap=True, prune_px=round(self.prune_px * k * k), join=True)

    def to_dict(self) -> dict:
        return {"format": INFERENCE_FORMAT, "version": INFERENCE_VERSION, **asdict(self)}

    @classmethod
    def from_dict(cls, d: dict) -> InferenceConfig:
        if d.get("format") != INFERENCE_FORMAT or d.get("version") != INFERENCE_VERSION:
            raise ModelError(
                f"inference config {d.get('format')!r} v{d.get('version')}: this calli reads "
                f"{INFERENCE_FORMAT} v{INFERENCE_VERSION}"
            )
        from calli.errors import InputError
        from calli.settings import settings_from

        body = {k: v for k, v in d.items() if k not in ("format", "version")}
        try:
            return settings_from(cls, body, strict=True)
        except InputError as e:
            raise ModelError(f"inference config: {e}") from None


def _weights_path(weights: str | Path | None) -> Path:
    if weights is None:
        from calli.resources import weights_dir

        return weights_dir() / DEFAULT_WEIGHTS
    p = Path(weights)
    return p / DEFAULT_WEIGHTS if p.is_dir() else p


@cache
def _load_cached(path: str, mtime: float) -> Decomposer:
    from calli.decompose.checkpoint import load_checkpoint

    try:
        model, meta = load_checkpoint(Path(path))
    except (KeyError, RuntimeError, ValueError, TypeError, json.JSONDecodeError) as e:
        raise ModelError(f"{path}: not compatible with this calli's decomposer ({e})") from None
    model.eval()
    # A training run's checkpoint has no inference section yet: it gets the default recipe.
    raw = meta.get("inference")
    model.inference = InferenceConfig.from_dict(raw) if raw else InferenceConfig()  # type: ignore[attr-defined]
    digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()[:8]
    model.weights_id = f"{Path(path).stem}@{digest}"  # type: ignore[attr-defined]
    return model


def load_model(weights: str | Path | None = None) -> Decomposer:
    """The decomposer from a ``.safetensors`` file and its ``.json`` card; None = shipped.

    The model carries ``inference`` (its :class:`InferenceConfig`) and ``weights_id``.
    """
    path = _weights_path(weights)
    if not path.exists() or not path.with_suffix(".json").exists():
        raise ModelError(f"{path}: no such weights (needs the .safetensors and its .json)")
    return _load_cached(str(path.resolve()), path.stat().st_mtime)


def to_strokes(steps: list[dict], join_px: float) -> list[Stroke]:
    """Steps (window-relative) → strokes in model-canvas px (see the module)."""
    strokes, segs = [], []
    for s in steps:
        if not s["down"]:
            continue
        if segs and np.hypot(*(np.asarray(segs[-1].p2) - s["cursor"])) > join_px:
            strokes.append(Stroke(tuple(segs)))  # the pen went elsewhere: a new stroke
            segs = []
        c, half = s["cursor"], s["window"] / 2
        p1, p2 = c + s["p1"] * half, c + s["p2"] * half
        segs.append(
            Segment(
                (float(c[0]), float(c[1])),
                (float(p1[0]), float(p1[1])),
                (float(p2[0]), float(p2[1])),
                2 * s["r0"],
                2 * s["r2"],
            )
        )
    if segs:
        strokes.append(Stroke(tuple(segs)))
    return strokes


def _target(prep: Prepared, canvas_px: int) -> np.ndarray:
    """The working mask area-averaged to the model's canvas: soft edges, as in training."""
    import cv2

    return cv2.resize(
        prep.mask.astype(np.float32), (canvas_px, canvas_px), interpolation=cv2.INTER_AREA
    )


def _dt_map(prep: Prepared, canvas_px: int) -> np.ndarray:
    """The glyph's distance to paper (the radius of the widest disc inside), in model px."""
    import cv2

    dt = cv2.distanceTransform(prep.mask.astype(np.uint8), cv2.DIST_L2, 5)  # working px
    k = prep.mask.shape[0] / canvas_px
    return cv2.resize(dt / k, (canvas_px, canvas_px), interpolation=cv2.INTER_AREA)


def steps_in_input(steps: list[dict], prep: Prepared, canvas_px: int) -> list[dict]:
    """Each step as the model took it, in the input's px: its window and, pen down, its curve.

    ``{"window": (x0, y0, x1, y1), "round": r, "segment": Segment or None}`` (None: pen up).
    """
    k = prep.mask.shape[0] / canvas_px
    t = prep.transform
    out = []
    for s in steps:
        c, half = np.asarray(s["cursor"], float), s["window"] / 2
        corners = t.to_input(np.array([c - half, c + half]) * k)
        seg = None
        if s["down"]:
            p = t.to_input(np.array([c, c + s["p1"] * half, c + s["p2"] * half]) * k)
            w0, w1 = 2 * s["r0"] * k * t.scale, 2 * s["r2"] * k * t.scale
            seg = Segment(*(tuple(map(float, q)) for q in p), float(w0), float(w1))
        out.append(
            {"window": tuple(map(float, corners.ravel())), "round": s["round"], "segment": seg}
        )
    return out


def propose_batch(
    model: Decomposer,
    preps: list[Prepared],
    *,
    threads: int = 1,
    steps_out: list | None = None,
) -> list[list[Stroke]]:
    """Per prepared glyph, the model's strokes in working px (one batched drawing run).

    ``threads``: torch threads for batches of ``SMALL_BATCH`` glyphs or more (smaller: one).
    ``steps_out``: a list that receives, per glyph, the model's steps up to the best prefix in
    the input's px (see :func:`steps_in_input`), for logging.
    """
    from calli.decompose.draw import draw

    ic: InferenceConfig = model.inference  # type: ignore[attr-defined]
    canvas = model.cfg.canvas
    target = torch.from_numpy(np.stack([_target(p, canvas) for p in preps])[:, None])
    dt = torch.from_numpy(np.stack([_dt_map(p, canvas) for p in preps])[:, None])
    before = torch.get_num_threads()
    # Each step's tensors are small (B × 128²): on this 2-core machine, with the other core
    # busy, a second torch thread made inference ~10× slower (one glyph 1.0 s → 4.7 s; a batch
    # of 64: 277 → 2631 ms/glyph), so one thread is the default.
    torch.set_num_threads(1 if len(preps) < SMALL_BATCH else threads)
    try:
        runs = draw(model, target, dt, ic)
    finally:
        torch.set_num_threads(before)
    out = []
    for prep, steps in zip(preps, runs, strict=True):
        if steps_out is not None:
            steps_out.append(steps_in_input(steps, prep, canvas))
        k = prep.mask.shape[0] / canvas
        out.append([transform_stroke(s, k) for s in to_strokes(steps, ic.join_px)])
    return out
