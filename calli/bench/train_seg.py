"""Training the learned segmentation (:mod:`calli.decompose.learned_seg`).

The first ``glyphs`` characters of ``train_5000`` (at most ``VALIDATION_START``: characters
4000–4999 are the fixed validation slice, ``scripts/learned_val.py``, never trained on) in AR PL
KaitiM GB (and AR PL UKai where the outlines agree), each render augmented once (as
:mod:`calli.bench.train_order` does). The skeleton runs with recording hooks that keep, for
every spur candidate, junction branch pair and corner, its features and its label from the GT
medians; three MLPs (one per decision) learn them with a logistic loss. The examples are cached
and every epoch is checkpointed, so ``resume`` continues a stopped run.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

#: train_5000 characters from here on are the validation slice: never trained on.
VALIDATION_START = 4000
WEIGHTS = "seg-v3"
#: Characters with at least this many GT strokes are complex (kaiti200's merges come from them).
COMPLEX_MIN = 16
#: Every this-th complex character of 0–3999 is held out of training too (seg-v3 on).
COMPLEX_EVERY = 4


def _stroke_counts(chars: list) -> dict:
    from calli.bench import build as kb
    from calli.sources import hanzi_writer_dir

    hw = kb.read_hanzi_writer(hanzi_writer_dir(), chars)
    return {ch: len(hw[ch]["medians"]) for ch in chars}


def complex_split(chars: list) -> tuple[list, list]:
    """(held out of training, validation-slice) complex characters of ``chars`` (train_5000 in
    its order): every ``COMPLEX_EVERY``-th character of ≥ ``COMPLEX_MIN`` strokes among the
    first ``VALIDATION_START`` (the first such held out), and all such characters after."""
    n = _stroke_counts(chars)
    train = [ch for ch in chars[:VALIDATION_START] if n[ch] >= COMPLEX_MIN]
    return train[::COMPLEX_EVERY], [ch for ch in chars[VALIDATION_START:] if n[ch] >= COMPLEX_MIN]


def add_selection_options(ap, start: int = VALIDATION_START, n: int = 100) -> None:
    """The validation scripts' choice of characters (``--start``, ``--n``, ``--spread``,
    ``--complex``) on an argparse parser; :func:`selected_chars` reads them back."""
    ap.add_argument("--start", type=int, default=start)
    ap.add_argument("--n", type=int, default=n)
    ap.add_argument("--spread", action="store_true", help="spread over stroke counts")
    ap.add_argument(
        "--complex", choices=("val", "train", "all"), default="", help="the complex set"
    )


def selected_chars(args) -> list:
    """:func:`validation_chars` of the options :func:`add_selection_options` added."""
    return validation_chars(args.start, args.n, args.spread, args.complex)


def validation_chars(
    start: int = VALIDATION_START, n: int = 100, spread: bool = False, complex: str = ""
) -> list:
    """Characters of the validation slice: train_5000 [start, start + n), or with ``spread`` n
    of all 4000–4999 chosen as the benchmark chooses its own (evenly over stroke counts 1–24
    and 25+, :func:`calli.bench.build.select_benchmark`), so that complex glyphs weigh as much
    as in kaiti200 (the plain slice holds mostly 7–13 strokes). ``complex``: the complex set
    (:func:`complex_split`) instead, ``"val"`` its part in 4000–4999 (which no model ever
    trained on), ``"train"`` its part held out of 0–3999 (seg-v2 trained on it, seg-v3 did
    not), ``"all"`` both."""
    from calli.bench import build as kb
    from calli.resources import data_dir
    from calli.sources import hanzi_writer_dir

    chars = (data_dir() / "manifests" / "train_5000.txt").read_text("utf-8").split()
    if complex:
        held, val = complex_split(chars)
        return {"val": val, "train": held, "all": held + val}[complex]
    if not spread:
        return chars[start : start + n]
    pool = chars[VALIDATION_START:]
    hw = kb.read_hanzi_writer(hanzi_writer_dir(), pool)
    return kb.select_benchmark({ch: len(hw[ch]["medians"]) for ch in pool}, n, "calli-seg-val")


@dataclass(frozen=True)
class SegConfig:
    manifest: str = "train_5000"
    glyphs: int = 4000
    ukai_share: float = 0.3
    seed: int = 1
    hidden: int = 128
    layers: int = 2
    epochs: int = 60
    batch: int = 256
    lr: float = 2e-3
    weight_decay: float = 1e-4
    #: Renders of each complex training character (≥ COMPLEX_MIN strokes), each augmented
    #: anew; 1 is seg-v2's recipe.
    complex_renders: int = 3
    #: Hold every COMPLEX_EVERY-th complex character of the training range out (seg-v2: no).
    hold_out_complex: bool = True
    #: Ship the mean of this model's logits and those of these weights (seg-v3: seg-v2's).
    ensemble_with: str = "seg-v2"


def examples(cfg: SegConfig, log=print) -> dict[str, np.ndarray]:
    from calli.bench import build as kb
    from calli.bench.train_order import _augment
    from calli.decompose import learned_seg_labels
    from calli.decompose.preprocess import prepare
    from calli.decompose.skeleton import decompose_skeleton
    from calli.errors import UsageError
    from calli.resources import data_dir
    from calli.sources import FONTS, ensure_font, hanzi_writer_dir

    chars = (data_dir() / "manifests" / f"{cfg.manifest}.txt").read_text("utf-8").split()
    if cfg.glyphs > VALIDATION_START:
        raise UsageError(f"at most {VALIDATION_START} training characters (the rest validate)")
    held = set(complex_split(chars)[0]) if cfg.hold_out_complex else set()
    chars = [ch for ch in chars[: cfg.glyphs] if ch not in held]
    hw = kb.read_hanzi_writer(hanzi_writer_dir(), chars)
    rng = np.random.default_rng(cfg.seed)
    fonts = {k: ensure_font(k) for k in ("kaiti", "ukai")}
    rows: dict[str, list] = {"junction": [], "corner": [], "spur": []}
    n_glyphs, t0 = 0, time.time()
    for k, ch in enumerate(chars):
        renders = cfg.complex_renders if len(hw[ch]["medians"]) >= COMPLEX_MIN else 1
        keys = []
        for _ in range(renders):
            keys += ["kaiti"] + (["ukai"] if rng.random() < cfg.ukai_share else [])
        for key in keys:
            img = kb.render_char(fonts[key], ch, kb.SIZE_PX, index=FONTS[key].index)
            if key == "ukai" and kb.outline_iou(img, hw[ch]["strokes"]) < 0.97:
                continue
            meds = [kb.to_px(m) for m in hw[ch]["medians"]]
            grey, meds = _augment(img / 255.0, meds, rng)
            prep = prepare(grey)
            work = [prep.transform.to_work(m) - 0.5 for m in meds]
            pair, split, got = learned_seg_labels.recorders(work, 2.0)
            decompose_skeleton(prep.mask, pair=pair, split=split)
            for kind in rows:
                rows[kind] += got[kind]
            n_glyphs += 1
        if (k + 1) % 250 == 0:
            log(f"{k + 1}/{len(chars)} characters, {n_glyphs} glyphs, {time.time() - t0:.0f} s")
    out = {"stats": np.array([n_glyphs, time.time() - t0, len(chars)])}
    for kind, rr in rows.items():
        out[f"{kind}.x"] = np.array([r[0] for r in rr], np.float32)
        out[f"{kind}.y"] = np.array([r[1] for r in rr], np.float32)
    return out


def fit_mlp(x, y, cfg, ckpt: Path, resume: bool, log, name: str) -> tuple[dict, dict]:
    """An MLP (logistic loss) on 90 % of the rows; its arrays and held-out scores."""
    from calli.bench.mlp import fit_mlp as fit

    rng = np.random.default_rng(cfg.seed)
    val = rng.random(len(y)) < 0.1
    plain, dims, acc = fit(x, y, val, cfg, rng, ckpt, resume, log, name, log_every=5)
    arrays = {f"{name}.{k}": v for k, v in plain.items()}
    # The rules' own decision is a feature: how often they already agree with the labels (the
    # rules never drop a spur).
    rule = x[val, 11] > 0.5 if name != "spur" else np.zeros(int(val.sum()), bool)
    rule_acc = float(np.mean(rule == (y[val] > 0.5)))
    scores = {"held_out_accuracy": round(acc, 4), "rules_accuracy": round(rule_acc, 4)}
    return arrays, {"dims": dims, "rows": len(y), "positives": float(y.mean()), **scores}


def train(cfg: SegConfig, out_dir: Path, resume: bool = True, log=print) -> Path:
    import torch
    from safetensors.numpy import save_file

    from calli.bench.mlp import cached_examples
    from calli.decompose import learned_seg
    from calli.io import write_atomic

    torch.set_num_threads(1)
    data = cached_examples(out_dir, resume, lambda: examples(cfg, log), log)
    t0 = time.time()
    arrays, info = {}, {}
    for name in ("spur", "junction", "corner"):
        a, i = fit_mlp(
            data[f"{name}.x"], data[f"{name}.y"], cfg, out_dir / f"{name}.pt", resume, log, name
        )
        arrays.update(a)
        info[name] = i
        log(f"{name}: {i}")
    if cfg.ensemble_with:  # ship the mean of this model's logits and the named weights'
        base = learned_seg.load(str(learned_seg.weights_path(cfg.ensemble_with)))
        arrays = {
            **{f"m0.{k}": v for k, v in base.items()},
            **{f"m1.{k}": v for k, v in arrays.items()},
        }
    weights = out_dir / f"{WEIGHTS}.safetensors"
    save_file(arrays, str(weights))
    card = {
        "format": "calli.seg-model",
        "version": 3,
        "config": asdict(cfg),
        "model": {
            "kind": "three MLPs over spur, junction-pair and corner features"
            + (
                f"; the mean of two members' logits (m0: {cfg.ensemble_with}, m1: this run's)"
                if cfg.ensemble_with
                else ""
            ),
            "inference": "numpy",
        },
        "data": {
            "manifest": cfg.manifest,
            "characters": f"the first {cfg.glyphs} (validation: {VALIDATION_START}-4999)"
            + (
                f", less every {COMPLEX_EVERY}th of >= {COMPLEX_MIN} strokes (held out: the"
                " complex validation set with those of 4000-4999)"
                if cfg.hold_out_complex
                else ""
            ),
            "characters_trained": int(data["stats"][2]) if len(data["stats"]) > 2 else cfg.glyphs,
            "complex_renders": f"{cfg.complex_renders} augmented renders of each character of"
            f" >= {COMPLEX_MIN} strokes, 1 of the others",
            "labels": "hanzi-writer-data 2.0.1 medians matched to skeleton pieces",
            "fonts": ["AR PL KaitiM GB", "AR PL UKai CN (where outline IoU >= 0.97)"],
            "augmentation": "as calli.bench.train_order._augment",
            "glyphs_rendered": int(data["stats"][0]),
        },
        "steps": {"epochs": cfg.epochs, "batch": cfg.batch, "optimizer": "AdamW"},
        "time_s": {
            "data": round(float(data["stats"][1]), 1),
            "training": round(time.time() - t0, 1),
        },
        "scores": info,
        "decoding": {
            k: getattr(learned_seg, k)
            for k in ("SURE", "CORNER_SURE", "SPUR_P", "PRUNE_PX", "STUB_K")
        },
    }
    write_atomic(weights.with_suffix(".json"), json.dumps(card, indent=1) + "\n")
    log(f"wrote {weights}")
    return weights
