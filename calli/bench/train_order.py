"""Training the learned order (:mod:`calli.decompose.learned`) from labelled stroke data.

Data: the characters of ``manifests/train_5000.txt`` only (disjoint from every benchmark set by
construction), less a fixed validation slice (``val_start`` … ``val_start + val_n``, which no
model trains on), drawn in AR PL KaitiM GB, and in AR PL UKai where the rendering overlaps the
hanzi-writer-data outlines by IoU ≥ 0.97 (so the medians were drawn on that very font). Each
render is augmented (a random affine map applied to the image and the medians alike, stroke
width jitter by a 3×3 min/max filter, contrast, blur, noise). Every character gives three
glyphs' strokes: the rules' skeleton (``skeleton+fit``, the default's strokes when order-v3
was trained), the learned segmentation (``learned+fit+rules``), each on its own augmented
render, and the GT medians themselves under an affine map, put in the rules' order.
Decomposed strokes are matched one-to-one to the GT medians
(:func:`calli.bench.percharacter.match`); every pair of matched strokes gives a label: which
one the GT writes first.

The raw strokes are kept (``raw-K.safetensors``, one per ``CHUNK`` characters, resumed chunk by
chunk), so the features of :func:`calli.decompose.learned.features` are computed from
them at training time. An MLP learns the labels with a logistic loss on the antisymmetric
score. Checkpoints every epoch; ``resume`` picks up the chunks and the last checkpoint.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

CHUNK = 200
KINDS = ("skeleton+fit", "learned+fit+rules", "gt")


@dataclass(frozen=True)
class OrderConfig:
    manifest: str = "train_5000"
    glyphs: int = 4000  # characters taken from the manifest, in its order (less the val slice)
    val_start: int = 4000  # the validation slice no model trains on
    val_n: int = 300
    segmenters: tuple[str, ...] = KINDS  # the strokes the order model learns to re-order
    ukai_share: float = 0.3  # of those, also drawn in UKai (when the outlines agree)
    seed: int = 0
    blocks: int = 3  # self-attention blocks over the strokes (0: a pairwise MLP)
    width: int = 96
    heads: int = 4
    hidden: int = 128  # the pair head
    layers: int = 2
    epochs: int = 12
    batch: int = 32  # glyphs
    lr: float = 2e-3
    weight_decay: float = 1e-4

    def characters(self) -> list[str]:
        from calli.resources import data_dir

        chars = (data_dir() / "manifests" / f"{self.manifest}.txt").read_text("utf-8").split()
        chars = chars[: self.glyphs]
        return chars[: self.val_start] + chars[self.val_start + self.val_n :]


def _affine(size: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A random affine map (2×2 matrix, shift) about the canvas centre."""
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
    return a, t


def _augment(img: np.ndarray, medians: list[np.ndarray], rng: np.random.Generator):
    """(grey float image, medians) under one random affine map and ink jitter."""
    import cv2
    from scipy.ndimage import gaussian_filter, maximum_filter, minimum_filter

    size = img.shape[0]
    a, t = _affine(size, rng)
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


def _glyph_strokes(kind, run, img, meds, rng, augment: bool = True):
    """(strokes as 1-px polylines in their input order, GT index of each or -1, exact) for one
    glyph: decomposed by ``run`` on a render (augmented unless ``augment`` is False), or the GT
    medians (``kind`` "gt", under a random affine map)."""
    from calli.bench import percharacter
    from calli.decompose.order import order_strokes
    from calli.geometry import resample_polyline, sample_stroke

    if kind == "gt":
        a, t = _affine(img.shape[0], rng)
        lines = [resample_polyline(p @ a.T + t, 1.0) if len(p) > 1 else p @ a.T + t for p in meds]
        ordered = order_strokes(lines, float(img.shape[0]))
        pos = {id(p): k for k, p in enumerate(lines)}
        return ordered, np.array([pos[id(p)] for p in ordered]), True
    grey, meds = _augment(img / 255.0, meds, rng) if augment else (img / 255.0, meds)
    pred = run(grey, char=None)
    pairs = percharacter.match(pred, meds, grey.shape)
    lines = [sample_stroke(st, 1.0)[:, :2] for st in pred.strokes]
    lines = [ln if len(ln) else np.zeros((1, 2)) for ln in lines]
    gt = np.full(len(lines), -1)
    for g, p in pairs:
        gt[p] = g
    return lines, gt, len(pairs) == len(meds) == len(lines)


def _raw_chunk(cfg: OrderConfig, chars: list[str], first: int, rng) -> dict[str, np.ndarray]:
    """The raw strokes of ``chars`` (see the module): points, per-stroke lengths and GT index,
    per-glyph stroke count, kind (index in KINDS), character index and exactness."""
    from calli.bench import build as kb
    from calli.decompose.methods import make
    from calli.decompose.spec import DecomposeSpec
    from calli.sources import FONTS, ensure_font, hanzi_writer_dir

    hw = kb.read_hanzi_writer(hanzi_writer_dir(), chars)
    runs = {
        k: make(DecomposeSpec.parse(k).with_options(script="hanzi"))
        for k in cfg.segmenters
        if k != "gt"
    }
    fonts = {k: ensure_font(k) for k in ("kaiti", "ukai")}
    pts, slen, sgt, gn, gkind, gchar, gexact = [], [], [], [], [], [], []
    for c, ch in enumerate(chars):
        meds = [kb.to_px(m) for m in hw[ch]["medians"]]
        jobs = [("kaiti", k) for k in cfg.segmenters]
        if rng.random() < cfg.ukai_share:
            jobs.append(("ukai", cfg.segmenters[int(rng.integers(len(cfg.segmenters)))]))
        for font, kind in jobs:
            img = kb.render_char(fonts[font], ch, kb.SIZE_PX, index=FONTS[font].index)
            if font == "ukai" and kb.outline_iou(img, hw[ch]["strokes"]) < 0.97:
                continue
            lines, gt, exact = _glyph_strokes(kind, runs.get(kind), img, meds, rng)
            if len(lines) < 2 or (gt >= 0).sum() < 2:
                continue
            pts += lines
            slen += [len(p) for p in lines]
            sgt.append(gt)
            gn.append(len(lines))
            gkind.append(KINDS.index(kind))
            gchar.append(first + c)
            gexact.append(exact)
    return {
        "pts": np.vstack(pts).astype(np.float32),
        "slen": np.array(slen, np.int32),
        "sgt": np.concatenate(sgt).astype(np.int32),
        "gn": np.array(gn, np.int32),
        "gkind": np.array(gkind, np.int32),
        "gchar": np.array(gchar, np.int32),
        "gexact": np.array(gexact, np.int32),
    }


def raw_examples(cfg: OrderConfig, out_dir: Path, resume: bool = True, log=print) -> list[Path]:
    """The raw chunks under ``out_dir`` (built where missing; each resumed as a whole)."""
    from safetensors.numpy import save_file

    out_dir.mkdir(parents=True, exist_ok=True)
    chars = cfg.characters()
    paths, t0 = [], time.time()
    for k in range(0, len(chars), CHUNK):
        path = out_dir / f"raw-{k // CHUNK:03d}.safetensors"
        paths.append(path)
        if resume and path.is_file():
            continue
        rng = np.random.default_rng([cfg.seed, k])
        tmp = path.with_suffix(".tmp")
        save_file(_raw_chunk(cfg, chars[k : k + CHUNK], k, rng), str(tmp))
        tmp.replace(path)
        log(f"{min(k + CHUNK, len(chars))}/{len(chars)} characters, {time.time() - t0:.0f} s")
    return paths


def load_raw(paths: list[Path]) -> list[dict]:
    """Per glyph: {"lines", "gt", "kind", "char", "exact"} from the raw chunks."""
    from safetensors.numpy import load_file

    glyphs = []
    for path in paths:
        d = load_file(str(path))
        cut = np.cumsum(d["slen"])[:-1]
        strokes = np.split(d["pts"].astype(np.float64), cut)
        s = 0
        for g, n in enumerate(d["gn"].tolist()):
            glyphs.append(
                {
                    "lines": strokes[s : s + n],
                    "gt": d["sgt"][s : s + n],
                    "kind": int(d["gkind"][g]),
                    "char": int(d["gchar"][g]),
                    "exact": bool(d["gexact"][g]),
                }
            )
            s += n
    return glyphs


def glyph_pairs(g: dict):
    """The glyph's stroke tokens and, for every pair i < j of its matched strokes, i, j, the
    features of (i, j) and of (j, i) and the label (i written first)."""
    from calli.decompose import learned

    gt = g["gt"]
    n = len(gt)
    tok, _, _, x = learned.features(g["lines"], 256.0)
    i, j = np.nonzero(np.triu((gt[:, None] >= 0) & (gt[None, :] >= 0), 1))
    row = lambda a, b: a * (n - 1) + np.where(b < a, b, b - 1)  # noqa: E731  (features' rows)
    return tok, i, j, x[row(i, j)], x[row(j, i)], (gt[i] < gt[j]).astype(np.float32)


def pair_examples(raw: list[Path], resume: bool = True, log=print) -> dict[str, np.ndarray]:
    """The training examples of every raw chunk (cached beside it as ``pairs-K.safetensors``):
    stroke tokens ``tok`` with their glyph ``tok_glyph``; per pair its glyph ``glyph``, strokes
    ``i``, ``j``, features ``ab``, ``ba``, label ``y``, weight ``w`` (1 / (n − 1) for a glyph of
    n strokes, so glyphs weigh about alike), character index ``char`` and glyph ``kind``."""
    from safetensors.numpy import load_file, save_file

    from calli.decompose.learned import FEATURES

    parts, t0 = [], time.time()
    for path in raw:
        cache = path.with_name(path.name.replace("raw-", "pairs-"))
        if resume and cache.is_file():
            d = load_file(str(cache))
            if int(d.pop("features", np.zeros(1))[0]) == FEATURES:
                parts.append(d)
                continue
        cols: dict[str, list] = {k: [] for k in ("tok", "tok_glyph", "glyph", "i", "j")}
        cols |= {k: [] for k in ("ab", "ba", "y", "w", "char", "kind")}
        for gi, g in enumerate(load_raw([path])):
            tok, i, j, a, b, lab = glyph_pairs(g)
            m = len(lab)
            for k, v in zip(
                ("tok", "i", "j", "ab", "ba", "y"), (tok, i, j, a, b, lab), strict=True
            ):
                cols[k].append(v)
            cols["tok_glyph"].append(np.full(len(tok), gi))
            cols["glyph"].append(np.full(m, gi))
            cols["w"].append(np.full(m, 1.0 / (len(tok) - 1)))
            cols["char"].append(np.full(m, g["char"]))
            cols["kind"].append(np.full(m, g["kind"]))
        d = {k: np.concatenate(v) for k, v in cols.items()}
        d = {k: v.astype(np.float32 if v.dtype.kind == "f" else np.int32) for k, v in d.items()}
        save_file(d | {"features": np.array([FEATURES])}, str(cache))
        parts.append(d)
        log(f"features of {path.name}: {len(d['y'])} pairs, {time.time() - t0:.0f} s")
    out = {k: np.concatenate([d[k] for d in parts]) for k in parts[0]}
    shift = np.cumsum([0] + [int(d["tok_glyph"].max()) + 1 for d in parts[:-1]])
    out["tok_glyph"] = np.concatenate(
        [d["tok_glyph"] + s for d, s in zip(parts, shift, strict=True)]
    )
    out["glyph"] = np.concatenate([d["glyph"] + s for d, s in zip(parts, shift, strict=True)])
    return out


def _net(n_tok: int, n_pair: int, cfg: OrderConfig):
    """The torch model: ``cfg.blocks`` pre-norm self-attention blocks over the glyph's stroke
    tokens (none: a pairwise MLP), then an MLP head f over (h_a, h_b, pair features); the score
    is f(a, b) − f(b, a). Mirrored in NumPy by :func:`calli.decompose.learned.pair_logits`."""
    import itertools

    import torch
    from torch import nn

    class Block(nn.Module):
        def __init__(self, d: int) -> None:
            super().__init__()
            self.ln1, self.ln2 = nn.LayerNorm(d), nn.LayerNorm(d)
            self.qkv, self.o = nn.Linear(d, 3 * d), nn.Linear(d, d)
            self.f1, self.f2 = nn.Linear(d, 2 * d), nn.Linear(2 * d, d)

        def forward(self, h, pad):  # h (B, N, d), pad (B, N) True where no stroke
            b, n, d = h.shape
            q, k, v = self.qkv(self.ln1(h)).view(b, n, 3, cfg.heads, d // cfg.heads).unbind(2)
            att = torch.einsum("bnhc,bmhc->bhnm", q, k) / (d // cfg.heads) ** 0.5
            att = att.masked_fill(pad[:, None, None, :], -1e9).softmax(-1)
            h = h + self.o(torch.einsum("bhnm,bmhc->bnhc", att, v).reshape(b, n, d))
            return h + self.f2(torch.relu(self.f1(self.ln2(h))))

    class SetOrder(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            d = cfg.width if cfg.blocks else 0
            if cfg.blocks:
                self.inp = nn.Linear(n_tok, d)
                self.blocks = nn.ModuleList(Block(d) for _ in range(cfg.blocks))
                self.ln = nn.LayerNorm(d)
            dims = [2 * d + n_pair] + [cfg.hidden] * cfg.layers + [1]
            mods: list = []
            for a, b in itertools.pairwise(dims):
                mods += [nn.Linear(a, b), nn.ReLU()]
            self.head = nn.Sequential(*mods[:-1])

        def forward(self, tok, pad, g, i, j, ab, ba):
            if not cfg.blocks:
                return self.head(ab)[:, 0] - self.head(ba)[:, 0]
            h = self.inp(tok)
            for blk in self.blocks:
                h = blk(h, pad)
            h = self.ln(h)
            hi, hj = h[g, i], h[g, j]
            f = self.head(torch.cat([hi, hj, ab], 1))[:, 0]
            return f - self.head(torch.cat([hj, hi, ba], 1))[:, 0]

    return SetOrder()


def _export(net, cfg: OrderConfig, norms) -> dict[str, np.ndarray]:
    """The model's arrays under the names :func:`calli.decompose.learned.pair_logits` reads."""
    a = lambda t: t.detach().numpy().astype(np.float64)  # noqa: E731
    (tm, ts), (pm, ps) = norms
    d = cfg.width if cfg.blocks else 0
    out = {"mean": pm, "scale": ps}
    if cfg.blocks:
        out = {"head_mean": np.concatenate([np.zeros(2 * d), pm])}
        out["head_scale"] = np.concatenate([np.ones(2 * d), ps])
        out |= {"tok_mean": tm, "tok_scale": ts, "heads": np.array([float(cfg.heads)])}
        out |= {"in_w": a(net.inp.weight), "in_b": a(net.inp.bias)}
        out |= {"ln_g": a(net.ln.weight), "ln_b": a(net.ln.bias)}
        for k, blk in enumerate(net.blocks):
            for name in ("ln1", "ln2", "qkv", "o", "f1", "f2"):
                m = getattr(blk, name)
                g, b = ("g", "b") if name.startswith("ln") else ("w", "b")
                out[f"l{k}_{name}_{g}"], out[f"l{k}_{name}_{b}"] = a(m.weight), a(m.bias)
    prefix = "head_" if cfg.blocks else ""
    for k, lin in enumerate(m for m in net.head if hasattr(m, "weight")):
        out[f"{prefix}w{k}"], out[f"{prefix}b{k}"] = a(lin.weight), a(lin.bias)
    return out


def fit(data: dict, val: np.ndarray, cfg: OrderConfig, ckpt: Path, resume, log):
    """The model of :func:`_net` trained on the pairs not in ``val`` (weighted logistic loss on
    the antisymmetric score), batches of ``cfg.batch`` glyphs, checkpointed every epoch: its
    arrays and the held-out pair accuracy."""
    import torch

    tr_tok = ~np.isin(data["tok_glyph"], np.unique(data["glyph"][val]))
    tm, ts = data["tok"][tr_tok].mean(0), data["tok"][tr_tok].std(0) + 1e-6
    both = np.vstack([data["ab"][~val], data["ba"][~val]])
    pm, ps = both.mean(0), both.std(0) + 1e-6
    del both
    torch.manual_seed(cfg.seed)
    net = _net(data["tok"].shape[1], data["ab"].shape[1], cfg)
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    glyphs = np.unique(data["glyph"])
    train_g = np.unique(data["glyph"][~val])
    steps = cfg.epochs * (len(train_g) // cfg.batch + 1)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, cfg.lr, total_steps=steps, pct_start=0.1)
    start = 0
    if resume and ckpt.is_file():
        state = torch.load(ckpt)
        net.load_state_dict(state["net"])
        opt.load_state_dict(state["opt"])
        sched.load_state_dict(state["sched"])
        start = state["epoch"]
        log(f"order resumed at epoch {start}")
    tok = torch.from_numpy(((data["tok"] - tm) / ts).astype(np.float32))
    ab = torch.from_numpy(((data["ab"] - pm) / ps).astype(np.float32))
    ba = torch.from_numpy(((data["ba"] - pm) / ps).astype(np.float32))
    y, w = torch.from_numpy(data["y"]), torch.from_numpy(data["w"])
    tok_at = np.searchsorted(data["tok_glyph"], np.append(glyphs, glyphs[-1] + 1))
    pair_at = np.searchsorted(data["glyph"], np.append(glyphs, glyphs[-1] + 1))
    where = {int(g): k for k, g in enumerate(glyphs)}

    def batch(ids):
        ks = [where[int(g)] for g in ids]
        n = max(tok_at[k + 1] - tok_at[k] for k in ks)
        t = torch.zeros(len(ks), n, tok.shape[1])
        pad = torch.ones(len(ks), n, dtype=torch.bool)
        rows, gb = [], []
        for b, k in enumerate(ks):
            m = tok_at[k + 1] - tok_at[k]
            t[b, :m], pad[b, :m] = tok[tok_at[k] : tok_at[k + 1]], False
            rows.append(np.arange(pair_at[k], pair_at[k + 1]))
            gb.append(np.full(pair_at[k + 1] - pair_at[k], b))
        r = torch.from_numpy(np.concatenate(rows))
        g = torch.from_numpy(np.concatenate(gb))
        i, j = torch.from_numpy(data["i"])[r].long(), torch.from_numpy(data["j"])[r].long()
        return net(t, pad, g, i, j, ab[r], ba[r]), y[r], w[r]

    rng = np.random.default_rng([cfg.seed, start])
    acc = float("nan")
    held_g = np.unique(data["glyph"][val])
    for epoch in range(start, cfg.epochs):
        perm, total, t0 = rng.permutation(train_g), 0.0, time.time()
        net.train()
        for k in range(0, len(perm), cfg.batch):
            s, yb, wb = batch(perm[k : k + cfg.batch])
            loss = torch.nn.functional.binary_cross_entropy_with_logits(s, yb, weight=wb)
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            total += float(loss.detach())
        net.eval()
        with torch.no_grad():
            hits = [
                ((s > 0).float() == yb).float()
                for s, yb, _ in map(batch, np.array_split(held_g, 20))
            ]
            acc = float(torch.cat(hits).mean())
        log(
            f"order epoch {epoch + 1}: loss {total / (len(perm) / cfg.batch):.4f}, held-out pair "
            f"accuracy {acc:.4f}, {time.time() - t0:.0f} s"
        )
        state = {"net": net.state_dict(), "opt": opt.state_dict(), "sched": sched.state_dict()}
        torch.save(state | {"epoch": epoch + 1}, ckpt)
    return _export(net, cfg, ((tm, ts), (pm, ps))), acc


def train(cfg: OrderConfig, out_dir: Path, resume: bool = True, log=print) -> Path:
    """Build (or reuse) the examples, train, write ``out_dir/<WEIGHTS_NAME>.{safetensors,json}``."""
    import torch
    from safetensors.numpy import save_file

    from calli.decompose.learned import WEIGHTS_NAME
    from calli.io import write_atomic

    torch.set_num_threads(1)
    t0 = time.time()
    raw = raw_examples(cfg, out_dir, resume, log)
    data = pair_examples(raw, resume, log)
    t_data = time.time() - t0
    chars = np.unique(data["char"])
    rng = np.random.default_rng(cfg.seed)
    held = rng.choice(chars, size=max(1, len(chars) // 20), replace=False)
    val = np.isin(data["char"], held)
    t0 = time.time()
    arrays, acc = fit(data, val, cfg, out_dir / "checkpoint.pt", resume, log)
    weights = out_dir / f"{WEIGHTS_NAME}.safetensors"
    save_file(arrays, str(weights))
    counts = np.bincount(data["kind"], minlength=len(KINDS))
    card = {
        "format": "calli.order-model",
        "version": 1,
        "config": asdict(cfg),
        "model": {
            "kind": "self-attention over the glyph's stroke tokens, then an MLP f over "
            "(h_a, h_b, pair features); score f(a, b) − f(b, a)",
            "blocks": cfg.blocks,
            "width": cfg.width,
            "head": [cfg.hidden] * cfg.layers,
            "inference": "numpy",
        },
        "data": {
            "manifest": cfg.manifest,
            "characters": len(cfg.characters()),
            "validation_slice_not_trained_on": [cfg.val_start, cfg.val_start + cfg.val_n],
            "labels": "hanzi-writer-data 2.0.1 medians (stroke order)",
            "strokes": "per character: " + ", ".join(cfg.segmenters) + " (gt: the medians)",
            "fonts": ["AR PL KaitiM GB", "AR PL UKai CN (where outline IoU >= 0.97)"],
            "augmentation": "affine (scale 0.85-1.1, rotation ±5°, shear ±0.12, shift ±8 px), "
            "stroke width (3x3 min/max filter), blur σ 0.3-1.2, contrast, noise σ ≤ 0.04",
            "pairs": len(data["y"]),
            "pairs_by_kind": {k: int(c) for k, c in zip(KINDS, counts, strict=True)},
        },
        "steps": {"epochs": cfg.epochs, "batch": cfg.batch, "optimizer": "AdamW, one-cycle"},
        "time_s": {"data": round(t_data, 1), "training": round(time.time() - t0, 1)},
        "scores": {"held_out_pair_accuracy": round(acc, 4), "held_out_characters": len(held)},
    }
    write_atomic(weights.with_suffix(".json"), json.dumps(card, indent=1) + "\n")
    log(f"held-out antisymmetric pair accuracy {acc:.4f}; wrote {weights}")
    return weights
