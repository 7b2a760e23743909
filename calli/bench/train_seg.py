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
WEIGHTS = "seg-v5"
#: Characters with at least this many GT strokes are complex (kaiti200's merges come from them).
COMPLEX_MIN = 16
#: Every this-th complex character of 0–3999 is held out of training too (seg-v3 on).
COMPLEX_EVERY = 4
#: The seed of the validation compounds (``--compounds``).
COMPOUND_VAL_SEED = 2026
#: The layouts of a compound (:func:`compose`): its parts side by side (``lr``), stacked
#: (``tb``), three in a row or a column, or one beside (above) two stacked (side by side).
LAYOUTS = {2: ("lr", "lr", "tb"), 3: ("lmr", "tmb", "l|tb", "t|lr")}


def _manifest_chars(name: str = "train_5000") -> list[str]:
    """The characters of a training manifest, in its order."""
    from calli.resources import data_dir

    return (data_dir() / "manifests" / f"{name}.txt").read_text("utf-8").split()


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
    ap.add_argument(
        "--compounds", type=int, default=0, help="N synthetic compounds of 4000-4999 instead"
    )


def selected_chars(args) -> list:
    """:func:`validation_chars` of the options :func:`add_selection_options` added."""
    return validation_chars(args.start, args.n, args.spread, args.complex)


def selected_glyphs(args, font: str = "kaiti") -> list[tuple[str, np.ndarray, list]]:
    """The glyphs of the options :func:`add_selection_options` added, drawn in ``font``
    without augmentation: (name, grey 0–1, GT medians in px). With ``--compounds N``, N
    synthetic compounds (:func:`compose`) of validation characters (4000–4999, which no model
    trains on), the same N for the same seed."""
    from calli.bench import build as kb
    from calli.sources import FONTS, ensure_font, hanzi_writer_dir

    if args.compounds:
        chars = _manifest_chars()[VALIDATION_START:]
        hw = kb.read_hanzi_writer(hanzi_writer_dir(), chars)
        made = composite_glyphs(
            chars, args.compounds, COMPOUND_VAL_SEED, {font: ensure_font(font)}, hw, 0.0, font
        )
        return [(f"{layout}:{name}", grey, meds) for grey, meds, layout, name in made]
    chars = selected_chars(args)
    hw = kb.read_hanzi_writer(hanzi_writer_dir(), chars)
    path, index = ensure_font(font), FONTS[font].index
    return [
        (
            ch,
            kb.render_char(path, ch, kb.SIZE_PX, index=index) / 255.0,
            [kb.to_px(m) for m in hw[ch]["medians"]],
        )
        for ch in chars
    ]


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
    from calli.sources import hanzi_writer_dir

    chars = _manifest_chars()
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
    """The recipe of the learned segmentation; the defaults are seg-v5's (see
    :func:`train` for seg-v2, seg-v3 and seg-v4's)."""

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
    #: anew (seg-v3's second member and seg-v4's print member: 3).
    complex_renders: int = 1
    #: Hold every COMPLEX_EVERY-th complex character of the training range out (seg-v3's
    #: second member and seg-v4's print member: yes).
    hold_out_complex: bool = False
    #: Brush members trained here, seeds ``seed``, ``seed + 1``, …, each on its own renders,
    #: the mean of their logits deciding (seg-v5: 2); with 1, the one model of earlier recipes.
    members: int = 2
    #: Weights shipped beside this run's model. With ``members`` ≥ 2: the face gate and print
    #: member of these (seg-v5: seg-v4's). With ``print_faces``: these decide brush glyphs and
    #: this model print ones (seg-v4: seg-v3's). Otherwise: the mean of this model's logits and
    #: theirs (seg-v3: seg-v2's).
    ensemble_with: str = "seg-v4"
    #: Synthetic compounds of training characters (:func:`compose`) added to the plain glyphs
    #: (seg-v3: none).
    composites: int = 0
    #: Print faces (keys of :data:`calli.sources.FONTS`) added with ``print_glyphs`` training
    #: characters each, labelled by the reference strokes registered onto them (seg-v4).
    print_faces: tuple[str, ...] = ()
    print_glyphs: int = 800
    #: Label pieces by each median's path over the skeleton graph
    #: (:func:`calli.decompose.learned_seg_labels.matched_paths`; seg-v5) instead of the
    #: nearest median (seg-v1…v4).
    matched_labels: bool = True
    #: Junction and corner models read the ink around the decision too
    #: (:func:`calli.decompose.learned_seg.ink_grid`; seg-v5); without, only the columns
    #: before it (seg-v1…v4).
    context_grid: bool = True


def examples(cfg: SegConfig, log=print) -> dict[str, np.ndarray]:
    from calli.bench import build as kb
    from calli.bench.train_order import _augment
    from calli.errors import UsageError
    from calli.sources import FONTS, ensure_font, hanzi_writer_dir

    chars = _manifest_chars(cfg.manifest)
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
            _label(*_augment(img / 255.0, meds, rng), rows, cfg.matched_labels)
            n_glyphs += 1
        if (k + 1) % 250 == 0:
            log(f"{k + 1}/{len(chars)} characters, {n_glyphs} glyphs, {time.time() - t0:.0f} s")
    # the compounds after the plain glyphs, from their own generator: the plain rows stay
    # those of a run without them
    rng = np.random.default_rng(cfg.seed + 1)
    made = composite_glyphs(chars, cfg.composites, cfg.seed + 2, fonts, hw, cfg.ukai_share)
    for k, (grey, meds, _, _) in enumerate(made):
        _label(*_augment(grey, meds, rng), rows, cfg.matched_labels)
        n_glyphs += 1
        if (k + 1) % 250 == 0:
            log(f"{k + 1}/{cfg.composites} compounds, {time.time() - t0:.0f} s")
    # print faces last, from their own generator too
    if cfg.print_faces:
        from calli.refdata import lookup

        rng = np.random.default_rng(cfg.seed + 3)
        skipped = 0
        for face in cfg.print_faces:
            path, index = ensure_font(face), FONTS[face].index
            for ch in rng.choice(chars, cfg.print_glyphs, replace=False):
                img = kb.render_char(path, ch, kb.SIZE_PX, index=index)
                grey, _ = _augment(img / 255.0, [], rng)
                ok = _label_registered(grey, lookup(ch), rows, cfg.matched_labels)
                n_glyphs += ok
                skipped += not ok
            log(f"{face}: {n_glyphs} glyphs, {skipped} untrusted, {time.time() - t0:.0f} s")
    out = {"stats": np.array([n_glyphs, time.time() - t0, len(chars)])}
    for kind, rr in rows.items():
        out[f"{kind}.x"] = np.array([r[0] for r in rr], np.float32)
        out[f"{kind}.y"] = np.array([r[1] for r in rr], np.float32)
    return out


def _boxes(layout: str, lo: float, hi: float, rng) -> list[tuple[float, float, float, float]]:
    """The parts' boxes (x0, y0, x1, y1) of a compound in the square [lo, hi]²: the split
    fractions and the gaps between parts (−3 to 6 px: parts may touch) drawn at random."""

    def cut(a: float, b: float, k: int) -> list[tuple[float, float]]:
        f = np.sort(rng.uniform(0.3, 0.7, k - 1)) if k == 2 else np.array([0.33, 0.67])
        f = f + (rng.uniform(-0.06, 0.06, k - 1) if k == 3 else 0)
        edges = [a, *(a + (b - a) * f), b]
        gap = rng.uniform(-3, 6, k - 1) / 2
        return [
            (edges[i] + (gap[i - 1] if i else 0), edges[i + 1] - (gap[i] if i < k - 1 else 0))
            for i in range(k)
        ]

    if layout in ("lr", "lmr"):
        return [(x0, lo, x1, hi) for x0, x1 in cut(lo, hi, len(layout))]
    if layout in ("tb", "tmb"):
        return [(lo, y0, hi, y1) for y0, y1 in cut(lo, hi, len(layout))]
    (a0, a1), (b0, b1) = cut(lo, hi, 2)
    if layout == "l|tb":
        return [(a0, lo, a1, hi)] + [(b0, y0, b1, y1) for y0, y1 in cut(lo, hi, 2)]
    return [(lo, a0, hi, a1)] + [(x0, b0, x1, b1) for x0, x1 in cut(lo, hi, 2)]


def compose(parts: list, layout: str, rng, size: int = 256, r_ink: float = 5.5):
    """A synthetic compound glyph: each part (grey 0–1 render, white paper; its medians in px)
    squeezed into its box of ``layout`` (:data:`LAYOUTS`), its strokes thickened back part of
    the way toward the full glyph's (a compound's parts are drawn with strokes nearly as wide as
    a whole character's: that is what crowds them), all on one sheet: (grey, medians).

    ``r_ink``: the renders' typical stroke radius, px. Only training characters' medians go in
    (:func:`examples`), so the labels stay those of ``train_5000``."""
    import cv2

    margin = rng.uniform(14, 24)
    sheet = np.ones((size, size), np.float32)
    medians: list[np.ndarray] = []
    for (img, meds), (x0, y0, x1, y1) in zip(
        parts, _boxes(layout, margin, size - margin, rng), strict=True
    ):
        ys, xs = np.nonzero(img < 0.5)
        if not len(xs):
            continue
        ix0, ix1, iy0, iy1 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
        sx, sy = (x1 - x0) / (ix1 - ix0), (y1 - y0) / (iy1 - iy0)
        sx, sy = min(sx, 2.0 * sy), min(sy, 2.0 * sx)  # a part keeps its shape within 2×
        tx = (x0 + x1) / 2 - sx * (ix0 + ix1) / 2
        ty = (y0 + y1) / 2 - sy * (iy0 + iy1) / 2
        m = np.array([[sx, 0, tx], [0, sy, ty]], np.float32)
        part = cv2.warpAffine(
            img.astype(np.float32), m, (size, size), flags=cv2.INTER_AREA, borderValue=1.0
        )
        grow = r_ink * (1 - np.sqrt(sx * sy)) * rng.uniform(0.4, 0.8)  # px of radius back
        k = min(round(float(grow)), 2)  # 2 px at most: more closes a small part's gaps
        if k > 0:
            disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * k + 1, 2 * k + 1))
            part = cv2.erode(part, disc)
        sheet = np.minimum(sheet, part)
        medians += [p * [sx, sy] + [tx, ty] for p in meds]
    return sheet.astype(np.float64), medians


def composite_parts(chars: list, counts: dict, rng, n_parts: int) -> list:
    """``n_parts`` characters of ``chars`` drawn at random for one compound: of 3–14 strokes
    for two parts, 2–9 for three (the sizes of real compounds' components)."""
    lo, hi = (3, 14) if n_parts == 2 else (2, 9)
    pool = [ch for ch in chars if lo <= counts[ch] <= hi]
    return [pool[i] for i in rng.choice(len(pool), n_parts, replace=False)]


def composite_glyphs(
    chars: list, n: int, seed: int, fonts: dict, hw: dict, ukai_share: float, base: str = "kaiti"
):
    """``n`` compounds of ``chars`` (:func:`compose`), rendered in ``fonts[base]`` (AR PL
    KaitiM GB) or (a ``ukai_share`` of them) AR PL UKai where its outline agrees with the data:
    yields (grey, medians, layout, characters)."""
    from calli.bench import build as kb
    from calli.sources import FONTS

    rng = np.random.default_rng(seed)
    counts = {ch: len(hw[ch]["medians"]) for ch in chars}
    made = 0
    while made < n:
        k = 2 if rng.random() < 0.6 else 3
        layout = LAYOUTS[k][int(rng.integers(len(LAYOUTS[k])))]
        key = "ukai" if rng.random() < ukai_share else base
        picked = composite_parts(chars, counts, rng, k)
        parts = []
        for ch in picked:
            img = kb.render_char(fonts[key], ch, kb.SIZE_PX, index=FONTS[key].index)
            if key == "ukai" and kb.outline_iou(img, hw[ch]["strokes"]) < 0.97:
                break
            parts.append((img / 255.0, [kb.to_px(m) for m in hw[ch]["medians"]]))
        if len(parts) < k:
            continue
        grey, meds = compose(parts, layout, rng, kb.SIZE_PX)
        made += 1
        yield grey, meds, layout, "".join(picked)


def _label(grey: np.ndarray, meds: list, rows: dict, matched: bool = False) -> None:
    """One glyph's decision rows (features, label from the GT ``meds`` in px), onto ``rows``."""
    from calli.decompose.preprocess import prepare

    prep = prepare(grey)
    _label_work(prep, [prep.transform.to_work(m) - 0.5 for m in meds], rows, matched)


def _label_registered(grey: np.ndarray, ref, rows: dict, matched: bool = False) -> bool:
    """:func:`_label` for a glyph of a font the medians were not drawn on: the reference strokes
    registered onto it (:mod:`calli.decompose.reference`, as ``--char`` does) are its GT; False
    (and no rows) where the registration is not trusted."""
    from calli.decompose.preprocess import prepare
    from calli.decompose.reference import decompose_reference
    from calli.geometry import sample_stroke

    prep = prepare(grey)
    work, conf = decompose_reference(prep, ref)
    if conf.problem() is not None:
        return False
    _label_work(prep, [sample_stroke(st, 1.0)[:, :2] - 0.5 for st in work.strokes], rows, matched)
    return True


def _label_work(prep, work: list, rows: dict, matched: bool = False) -> None:
    from calli.decompose import learned_seg_labels
    from calli.decompose.skeleton import decompose_skeleton

    pair, split, got = learned_seg_labels.recorders(work, 2.0, matched)
    decompose_skeleton(prep.mask, pair=pair, split=split)
    for kind in rows:
        rows[kind] += got[kind]


#: The faces the gate learns: 0 a brush (the Kai faces the medians were drawn on), 1 print.
GATE_FACES = {"kaiti": 0, "ukai": 0, "uming": 1, "noto-serif": 1, "noto-sans": 1}


def _face_rows(chars: list, rng, augment: bool) -> tuple[np.ndarray, np.ndarray]:
    """:func:`calli.decompose.learned_seg.face_features` of ``chars`` in every gate face (a
    character a face lacks is skipped), and their labels."""
    from calli.bench import build as kb
    from calli.bench.train_order import _augment
    from calli.decompose.learned_seg import face_features
    from calli.decompose.preprocess import prepare
    from calli.sources import FONTS, ensure_font

    x, y = [], []
    for face, label in GATE_FACES.items():
        path, index = ensure_font(face), FONTS[face].index
        for ch in chars:
            img = kb.render_char(path, ch, kb.SIZE_PX, index=index) / 255.0
            if img.min() > 0.5:
                continue
            grey = _augment(img, [], rng)[0] if augment else img
            x.append(face_features(prepare(grey).mask))
            y.append(label)
    return np.array(x), np.array(y, float)


def train_gate(chars: list, val: list, seed: int, log=print) -> tuple[dict, dict]:
    """The face gate of :func:`calli.decompose.learned_seg.for_face`: a logistic regression
    (full-batch gradient descent, a little L2) on augmented renders of ``chars`` in the gate
    faces; its arrays and its accuracy per kind of face on ``val`` drawn plain and augmented."""
    rng = np.random.default_rng(seed)
    x, y = _face_rows(chars, rng, augment=True)
    mu, sd = x.mean(0), x.std(0) + 1e-9
    z = (x - mu) / sd
    w, b = np.zeros(z.shape[1]), 0.0
    for _ in range(3000):
        g = 1 / (1 + np.exp(-(z @ w + b))) - y
        w -= 0.5 * (z.T @ g / len(y) + 1e-3 * w)
        b -= 0.5 * float(g.mean())
    arrays = {
        "gate.w": w.astype(np.float64),
        "gate.b": np.array([b]),
        "gate.mu": mu.astype(np.float64),
        "gate.sd": sd.astype(np.float64),
    }
    scores = {"rows": len(y)}
    for name, augment in (("plain", False), ("augmented", True)):
        xv, yv = _face_rows(val, rng, augment)
        said = ((xv - mu) / sd @ w + b) > 0
        scores[name] = {
            "brush_right": round(float((~said[yv == 0]).mean()), 4),
            "print_right": round(float(said[yv == 1].mean()), 4),
        }
    log(f"gate: {scores}")
    return arrays, scores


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


def _plain_columns(name: str) -> int | None:
    """How many of a ``name`` row's columns come before the ink grid (what seg-v1…v4 read);
    None for a spur row, which has no grid."""
    from calli.decompose.learned_seg_rows import N_CORNER, N_GRID, N_JUNCTION

    return {"junction": N_JUNCTION - N_GRID, "corner": N_CORNER - N_GRID}.get(name)


def _fit_members(cfg: SegConfig, out_dir: Path, resume: bool, log) -> tuple[dict, dict, dict]:
    """One model (``members`` = 1, in ``out_dir``) or ``members`` of them (seeds ``seed``, …,
    each with its renders and checkpoints in ``out_dir/m<k>``): (arrays, scores, data stats)."""
    from dataclasses import replace

    from calli.bench.mlp import cached_examples

    runs = (
        [(cfg, out_dir, "")]
        if cfg.members == 1
        else [
            (replace(cfg, seed=cfg.seed + k), out_dir / f"m{k}", f"m{k}.")
            for k in range(cfg.members)
        ]
    )
    arrays, info = {}, {}
    stats = {"glyphs": 0, "data_s": 0.0, "characters": 0, "fit_s": 0.0}
    for sub, folder, prefix in runs:
        data = cached_examples(folder, resume, lambda sub=sub: examples(sub, log), log)
        stats["glyphs"] += int(data["stats"][0])
        stats["data_s"] += float(data["stats"][1])
        stats["characters"] = int(data["stats"][2]) if len(data["stats"]) > 2 else cfg.glyphs
        t0 = time.time()
        for name in ("spur", "junction", "corner"):
            x = data[f"{name}.x"]
            if not cfg.context_grid and _plain_columns(name):
                x = x[:, : _plain_columns(name)]
            a, i = fit_mlp(x, data[f"{name}.y"], sub, folder / f"{name}.pt", resume, log, name)
            arrays.update({prefix + k: v for k, v in a.items()})
            info[prefix + name] = i
            log(f"{prefix}{name}: {i}")
        stats["fit_s"] += time.time() - t0
    return arrays, info, stats


def train(cfg: SegConfig, out_dir: Path, resume: bool = True, log=print) -> Path:
    """Train the learned segmentation and write its weights and card into ``out_dir``.

    seg-v5 is the defaults. seg-v4: ``members=1, complex_renders=3, hold_out_complex=True,
    print_faces=("uming", "noto-serif", "noto-sans"), ensemble_with="seg-v3",
    matched_labels=False, context_grid=False``; seg-v3: the same without print faces and with
    ``ensemble_with="seg-v2"``; seg-v2: ``members=1, matched_labels=False, context_grid=False,
    ensemble_with=""``."""
    import torch
    from safetensors.numpy import save_file

    from calli.decompose import learned_seg
    from calli.errors import UsageError
    from calli.io import write_atomic
    from calli.sources import FONTS

    if cfg.members > 1 and cfg.print_faces:
        raise UsageError("print faces train one member (members 1); brush members need none")
    torch.set_num_threads(1)
    arrays, info, stats = _fit_members(cfg, out_dir, resume, log)
    t_gate = time.time()  # the training time: the fits, then the gate
    gate_scores = None
    base = (
        learned_seg.load(str(learned_seg.weights_path(cfg.ensemble_with)))
        if cfg.ensemble_with
        else {}
    )
    if cfg.members > 1:  # the members decide brush glyphs; the named weights' gate, print ones
        arrays.update({k: v for k, v in base.items() if k.startswith(("print.", "gate."))})
        version = 5
    elif cfg.print_faces:  # the named weights decide brush glyphs, this model print ones
        chars = _manifest_chars(cfg.manifest)
        gate, gate_scores = train_gate(
            chars[: min(cfg.glyphs, 3000) : 6], chars[4200:4400], cfg.seed, log
        )
        arrays = {**base, **{f"print.{k}": v for k, v in arrays.items()}, **gate}
        version = 4
    elif cfg.ensemble_with:  # ship the mean of this model's logits and the named weights'
        arrays = {
            **{f"m0.{k}": v for k, v in base.items()},
            **{f"m1.{k}": v for k, v in arrays.items()},
        }
        version = 3
    else:
        version = 2
    weights = out_dir / f"seg-v{version}.safetensors"
    save_file(arrays, str(weights))
    card = {
        "format": "calli.seg-model",
        "version": version,
        "config": asdict(cfg),
        "model": {
            "kind": "three MLPs over spur, junction-pair and corner features"
            + (
                " (the junction and corner ones with the ink grid around the decision)"
                if cfg.context_grid
                else ""
            )
            + (
                f"; {cfg.members} brush members (m0, m1, ...: the mean of their logits, seeds"
                f" {cfg.seed}-{cfg.seed + cfg.members - 1}); {cfg.ensemble_with}'s face gate"
                " (gate.*) sends print glyphs to its print member (print.*)"
                if cfg.members > 1
                else f"; a face gate (logistic, gate.*) sends brush glyphs to {cfg.ensemble_with}'s"
                " members (m0, m1: the mean of their logits) and print glyphs to this run's"
                " (print.*)"
                if cfg.print_faces
                else f"; the mean of two members' logits (m0: {cfg.ensemble_with}, m1: this run's)"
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
            "characters_trained": stats["characters"],
            "complex_renders": f"{cfg.complex_renders} augmented renders of each character of"
            f" >= {COMPLEX_MIN} strokes, 1 of the others",
            "labels": "hanzi-writer-data 2.0.1 medians"
            + (
                ", each matched to its path over the skeleton graph, each piece labelled with"
                " the path it lies on"
                if cfg.matched_labels
                else ", each piece labelled with the nearest"
            )
            + (
                "; in the print faces, the medians registered onto the glyph as the known-"
                "character mode does (calli.decompose.reference), untrusted registrations"
                " skipped"
                if cfg.print_faces
                else ""
            ),
            "fonts": ["AR PL KaitiM GB", "AR PL UKai CN (where outline IoU >= 0.97)"]
            + [f"{FONTS[f].family} ({cfg.print_glyphs} characters)" for f in cfg.print_faces],
            "compounds": cfg.composites,
            "augmentation": "as calli.bench.train_order._augment",
            "glyphs_rendered": stats["glyphs"],
        },
        "steps": {"epochs": cfg.epochs, "batch": cfg.batch, "optimizer": "AdamW"},
        "time_s": {
            "data": round(stats["data_s"], 1),
            "training": round(stats["fit_s"] + time.time() - t_gate, 1),
        },
        "scores": {**info, **({"gate": gate_scores} if gate_scores else {})},
        "decoding": {
            k: getattr(learned_seg, k)
            for k in ("SURE", "CORNER_SURE", "PRINT_CORNER_SURE", "SPUR_P", "PRUNE_PX", "STUB_K")
        },
    }
    write_atomic(weights.with_suffix(".json"), json.dumps(card, indent=1) + "\n")
    log(f"wrote {weights}")
    return weights
