"""Training the learned order (:mod:`calli.decompose.learned`) from labelled stroke data.

Data: the characters of ``manifests/train_5000.txt`` only (disjoint from every benchmark set by
construction), drawn in AR PL KaitiM GB, and in AR PL UKai where the rendering overlaps the
hanzi-writer-data outlines by IoU ≥ 0.97 (so the medians were drawn on that very font). Each
render is augmented (a random affine map applied to the image and the medians alike, stroke
width jitter by a 3×3 min/max filter, contrast, blur, noise). The skeleton method with its fit
decomposes the picture; its strokes are matched one-to-one to the GT medians
(:func:`calli.bench.percharacter.match`) and every pair of matched strokes gives a label: which
one the GT writes first. An MLP over :func:`calli.decompose.learned.pair_features` learns it
with a logistic loss on the antisymmetric score. Checkpoints every epoch; ``resume`` picks up
the examples cache and the last checkpoint.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class OrderConfig:
    manifest: str = "train_5000"
    segmenter: str = "learned+fit+rules"  # the strokes the order model re-orders
    glyphs: int = 1200  # characters taken from the manifest, in its order
    ukai_share: float = 0.3  # of those, also drawn in UKai (when the outlines agree)
    seed: int = 0
    hidden: int = 64
    layers: int = 2
    epochs: int = 30
    batch: int = 512
    lr: float = 2e-3
    weight_decay: float = 1e-4


def _augment(img: np.ndarray, medians: list[np.ndarray], rng: np.random.Generator):
    """(grey float image, medians) under one random affine map and ink jitter."""
    import cv2
    from scipy.ndimage import gaussian_filter, maximum_filter, minimum_filter

    size = img.shape[0]
    s = rng.uniform(0.85, 1.1)
    rot = np.radians(rng.uniform(-5, 5))
    sh = rng.uniform(-0.12, 0.12)
    a = (
        s
        * np.array([[np.cos(rot), -np.sin(rot)], [np.sin(rot), np.cos(rot)]])
        @ np.array([[1, sh], [0, 1]])
    )
    c = np.array([size / 2, size / 2])
    t = c - a @ c + rng.uniform(-8, 8, 2)
    m = np.hstack([a, t[:, None]])
    g = cv2.warpAffine(
        img.astype(np.float32), m, (size, size), flags=cv2.INTER_LINEAR, borderValue=1.0
    )
    r = rng.random()
    if r < 0.25:
        g = minimum_filter(g, 3)  # thicker
    elif r < 0.45:
        g = maximum_filter(g, 3)  # thinner
    if rng.random() < 0.5:
        g = gaussian_filter(g, rng.uniform(0.3, 1.2))
    lo = rng.uniform(0.0, 0.25)
    g = lo + (1 - lo - rng.uniform(0, 0.1)) * g
    g = np.clip(g + rng.normal(0, rng.uniform(0, 0.04), g.shape), 0, 1)
    meds = [p @ a.T + t for p in medians]
    return g.astype(np.float64), meds


def examples(cfg: OrderConfig, log=print) -> dict[str, np.ndarray]:
    """Pair features and labels from the training glyphs (see the module)."""
    from calli.bench import build as kb
    from calli.bench import percharacter
    from calli.decompose import learned
    from calli.decompose.methods import make
    from calli.decompose.spec import DecomposeSpec
    from calli.geometry import sample_stroke
    from calli.resources import data_dir
    from calli.sources import FONTS, ensure_font, hanzi_writer_dir

    chars = (data_dir() / "manifests" / f"{cfg.manifest}.txt").read_text("utf-8").split()
    chars = chars[: cfg.glyphs]
    hw = kb.read_hanzi_writer(hanzi_writer_dir(), chars)
    rng = np.random.default_rng(cfg.seed)
    run = make(DecomposeSpec.parse(cfg.segmenter).with_options(script="hanzi"))
    fonts = {k: ensure_font(k) for k in ("kaiti", "ukai")}
    xs, ys, gid, pij = [], [], [], []
    n_glyphs = n_exact = 0
    t0 = time.time()
    for k, ch in enumerate(chars):
        jobs = ["kaiti"] + (["ukai"] if rng.random() < cfg.ukai_share else [])
        for key in jobs:
            img = kb.render_char(fonts[key], ch, kb.SIZE_PX, index=FONTS[key].index)
            if key == "ukai" and kb.outline_iou(img, hw[ch]["strokes"]) < 0.97:
                continue
            meds = [kb.to_px(m) for m in hw[ch]["medians"]]
            grey, meds = _augment(img / 255.0, meds, rng)
            pred = run(grey, char=ch)
            pairs = percharacter.match(pred, meds, grey.shape)
            n_glyphs += 1
            n_exact += len(pairs) == len(meds) == len(pred.strokes)
            if len(pred.strokes) < 2 or len(pairs) < 2:
                continue
            lines = [sample_stroke(st, 1.0)[:, :2] for st in pred.strokes]
            lines = [ln if len(ln) else np.zeros((1, 2)) for ln in lines]
            size = grey.shape[0]
            ii, jj, x = learned.pair_features(learned.stroke_features(lines, size), lines, size)
            gt_of = {p: g for g, p in pairs}
            keep = np.array([i in gt_of and j in gt_of for i, j in zip(ii, jj, strict=True)])
            if not keep.any():
                continue
            lab = np.array([gt_of[i] < gt_of[j] for i, j in zip(ii[keep], jj[keep], strict=True)])
            xs.append(x[keep])
            pij.append(np.column_stack([ii[keep], jj[keep]]))
            ys.append(lab.astype(np.float32))
            gid.append(np.full(int(keep.sum()), n_glyphs))
        if (k + 1) % 100 == 0:
            log(f"{k + 1}/{len(chars)} characters, {n_glyphs} glyphs, {time.time() - t0:.0f} s")
    return {
        "x": np.vstack(xs).astype(np.float32),
        "y": np.concatenate(ys),
        "glyph": np.concatenate(gid),
        "pair": np.vstack(pij),
        "stats": np.array([n_glyphs, n_exact, time.time() - t0]),
    }


def train(cfg: OrderConfig, out_dir: Path, resume: bool = True, log=print) -> Path:
    """Build (or reuse) the examples, train, write ``out_dir/<WEIGHTS_NAME>.{safetensors,json}``."""
    import torch
    from safetensors.numpy import save_file

    from calli.bench.mlp import cached_examples, fit_mlp
    from calli.io import write_atomic

    torch.set_num_threads(1)
    data = cached_examples(out_dir, resume, lambda: examples(cfg, log), log)
    x, y, glyph = data["x"], data["y"], data["glyph"]
    n_glyphs, n_exact, t_data = data["stats"].tolist()
    rng = np.random.default_rng(cfg.seed)
    ids = np.unique(glyph)
    held = set(rng.choice(ids, size=max(1, len(ids) // 10), replace=False).tolist())
    val = np.array([g in held for g in glyph])
    t0 = time.time()
    arrays, dims, _ = fit_mlp(x, y, val, cfg, rng, out_dir / "checkpoint.pt", resume, log, "order")
    # The antisymmetric score's accuracy on the held-out glyphs' pairs (what decoding uses).
    anti = _antisymmetric_accuracy(arrays, x, y, glyph, data["pair"], val)
    from calli.decompose.learned import WEIGHTS_NAME

    weights = out_dir / f"{WEIGHTS_NAME}.safetensors"
    save_file(arrays, str(weights))
    card = {
        "format": "calli.order-model",
        "version": 1,
        "config": asdict(cfg),
        "model": {"kind": "MLP over pair features", "dims": dims, "inference": "numpy"},
        "data": {
            "manifest": cfg.manifest,
            "characters": cfg.glyphs,
            "labels": "hanzi-writer-data 2.0.1 medians (stroke order)",
            "fonts": ["AR PL KaitiM GB", "AR PL UKai CN (where outline IoU >= 0.97)"],
            "augmentation": "affine (scale 0.85-1.1, rotation ±5°, shear ±0.12, shift ±8 px), "
            "stroke width (3x3 min/max filter), blur σ 0.3-1.2, contrast, noise σ ≤ 0.04",
            "glyphs_rendered": int(n_glyphs),
            "glyphs_segmented_exactly": int(n_exact),
            "pairs": len(y),
        },
        "steps": {"epochs": cfg.epochs, "batch": cfg.batch, "optimizer": "AdamW"},
        "time_s": {"data": round(t_data, 1), "training": round(time.time() - t0, 1)},
        "scores": {"held_out_pair_accuracy": round(anti, 4)},
    }
    write_atomic(weights.with_suffix(".json"), json.dumps(card, indent=1) + "\n")
    log(f"held-out antisymmetric pair accuracy {anti:.4f}; wrote {weights}")
    return weights


def _antisymmetric_accuracy(w, x, y, glyph, pair, val) -> float:
    """Accuracy of f(a, b) − f(b, a) > 0 over the held-out rows whose reverse row exists."""
    from calli.decompose.learned import mlp

    rows = np.nonzero(val)[0]
    where = {(int(glyph[k]), int(pair[k, 0]), int(pair[k, 1])): k for k in rows}
    both = [(k, where.get((int(glyph[k]), int(pair[k, 1]), int(pair[k, 0])))) for k in rows]
    both = [(k, r) for k, r in both if r is not None]
    if not both:
        return float("nan")
    a, b = np.array(both).T
    f = mlp(x.astype(np.float64), w)
    return float(np.mean(((f[a] - f[b]) > 0) == (y[a] > 0.5)))
