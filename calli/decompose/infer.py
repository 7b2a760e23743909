"""Decompose glyph images into ordered strokes with a trained model, as in the paper.

The model draws in rounds of ``cfg.steps`` steps (the LSTM state is reset each round, as the
authors do every 48 steps). A round ends early after ``lift_run`` pen-ups (or steps that
move less than a pixel) in a row; the next starts where the most ink is still undrawn, at the
top-left end of that region (see ``_start_points``; the authors pick the 128-px cell with the
most undrawn pixels). Drawing stops when ``coverage`` of the ink is drawn or after
``max_rounds``. A pen-down step whose centreline lies mostly off the ink is taken as a pen-up
move (our rule, not the paper's: this CPU-trained model rarely lifts its pen, and a jump drawn
across the paper would count as ink and join two strokes into one). Then the best prefix is
kept: the number of drawn segments minimising Σ|canvas − target| + (#ink px)·(#strokes)/1000.
The authors divide by 120; with this CPU-trained model that price cut complex glyphs short
(on 16 of the most complex training glyphs, self-IoU 0.717 at 120, 0.758 at 400, 0.771 at 1000
and at 3000; the divisor was chosen there, on training images, never on the benchmark).
Strokes are pen-down runs; a round that starts within ``JOIN_PX`` of where
the previous stroke ended continues it, and strokes adding fewer than ``PRUNE_PX`` glyph pixels
of their own are dropped, and consecutive strokes are joined across a gap that lies in the ink
when their directions agree (calli.geometry.join_false_breaks, the refine stage's repair; all
ours). They are mapped back to the input's pixels through
``preprocess``. Only the glyphs still drawing go through the model at each step.
"""

from __future__ import annotations

import hashlib
from functools import cache
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from calli.decompose.model import Decomposer, State, paste
from calli.decompose.raster import bezier_points, rasterise
from calli.errors import ModelError
from calli.formats import Provenance, Segment, Stroke, Strokes, encode_glyph
from calli.geometry import join_false_breaks

DEFAULT_WEIGHTS = "decomposer-v1.safetensors"
SMALL_BATCH = 8  # below this many glyphs, inference runs on one thread
JOIN_PX = 6.0  # a round starting this close (model px) to the last stroke's end continues it
SNAP_WIDTHS = True  # take widths from the glyph's distance transform (see _snap_widths)
PRUNE_PX = 20  # a stroke adding fewer glyph pixels (model px) than this alone is dropped
STUCK_ROUNDS = 4  # rounds in a row without gain before a glyph is given up
PREFIX_OFF = False  # keep every step instead of the best prefix (for experiments)
PREFIX_STROKE_DIV = 1000.0  # a stroke costs (ink px) / this in the prefix rule (authors: 120)
MIN_GAIN = 0.002  # a round adding less than this share of the ink counts as stuck
STALL_PX = 1.0  # a step moving less than this (model px) is idle; lift_run idle steps end a round
OFF_INK_LIFT = 0.5  # a pen-down step with less of its centreline on ink is drawn as a lift
JOIN_BREAKS = True  # join consecutive strokes across a gap inside the ink (calli.geometry)
PREP_SIZE = (
    256  # preprocess at 256 then area-average to the model's canvas: soft edges as in training
)


def _weights_path(weights: str | Path | None) -> Path:
    if weights is None:
        from calli.resources import weights_dir

        return weights_dir() / DEFAULT_WEIGHTS
    p = Path(weights)
    if p.is_dir():
        p = p / DEFAULT_WEIGHTS
    return p


@cache
def _load_cached(path: str, mtime: float) -> Decomposer:
    from calli.decompose.train import load_checkpoint

    try:
        model, _ = load_checkpoint(Path(path))
    except (KeyError, RuntimeError, ValueError, TypeError) as e:
        raise ModelError(f"{path}: not compatible with this calli's decomposer ({e})") from None
    model.eval()
    digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()[:8]
    model.weights_id = f"{Path(path).stem}@{digest}"  # type: ignore[attr-defined]
    return model


def load_model(weights: str | Path | None = None) -> Decomposer:
    """The decomposer from a ``.safetensors`` file and its ``.json`` sidecar; None = shipped."""
    path = _weights_path(weights)
    if not path.exists() or not path.with_suffix(".json").exists():
        raise ModelError(f"{path}: no such weights (needs the .safetensors and its .json)")
    return _load_cached(str(path.resolve()), path.stat().st_mtime)


def _start_points(
    target: torch.Tensor, canvas: torch.Tensor, tried: torch.Tensor | None = None
) -> torch.Tensor:
    """Where to start a round: (B, 1, H, W) ×2 → (B, 2) px (x, y) of an undrawn ink pixel.

    Among the undrawn ink pixels in regions at least half as dense in undrawn ink as the
    densest (a 15-px box blur), the top-left-most (least x + y). Most ink still to draw, as
    in the paper, and started at its end rather than its middle, since strokes run left to
    right and top to bottom: a round then traces a whole stroke instead of two halves.
    """
    undrawn = ((target > 0.5) & (canvas < 0.5)).float()  # (B, 1, H, W)
    if tried is not None:  # places where a round started and drew nothing
        undrawn = undrawn * (~tried).float()
    density = F.avg_pool2d(undrawn, (15, 1), stride=1, padding=(7, 0))  # separable box blur
    density = F.avg_pool2d(density, (1, 15), stride=1, padding=(0, 7))
    dense = density * undrawn  # (B, 1, H, W)
    peak = dense.flatten(1).amax(1).view(-1, 1, 1, 1)  # (B, 1, 1, 1)
    ok = (dense >= 0.5 * peak) & (undrawn > 0)  # (B, 1, H, W)
    h, w = target.shape[-2:]
    ys = torch.arange(h, dtype=target.dtype).view(1, 1, h, 1)
    xs = torch.arange(w, dtype=target.dtype).view(1, 1, 1, w)
    rank = torch.where(ok, xs + ys, torch.full_like(dense, float("inf")))  # (B, 1, H, W)
    idx = rank.flatten(1).argmin(1)  # (B,)
    return torch.stack([(idx % w).float() + 0.5, (idx // w).float() + 0.5], dim=1)


def _stroke_ink(model: Decomposer, rec: dict, down: torch.Tensor, sigma_px: float) -> torch.Tensor:
    """The step's stroke, drawn with a hard pen, pasted into a blank canvas: (B, 1, H, W)."""
    cfg = model.cfg
    win = rec["window"]
    patch = rasterise(
        rec["p0"],
        rec["p1"],
        rec["p2"],
        2 * rec["r0_px"] / win,
        2 * rec["r2_px"] / win,
        cfg.patch,
        cfg.n_samples,
        sigma_px,
    )  # (B, P, P)
    return paste((down.float().view(-1, 1, 1) * patch).unsqueeze(1), rec["cursor"], win, cfg.canvas)


def _on_ink(target: torch.Tensor, rec: dict) -> torch.Tensor:
    """Share of the step's centreline (9 samples) that lies on target ink: (B,)."""
    t = torch.linspace(0, 1, 9)
    pts = bezier_points(rec["p0"], rec["p1"], rec["p2"], t)  # (B, 9, 2) window units
    px = rec["cursor"].unsqueeze(1) + pts * (rec["window"] / 2).view(-1, 1, 1)  # (B, 9, 2)
    grid = (2 * px / target.shape[-1] - 1).unsqueeze(1)  # (B, 1, 9, 2)
    on = F.grid_sample(target, grid, align_corners=False)  # (B, 1, 1, 9)
    return (on > 0.5).float().mean(dim=(1, 2, 3))


@torch.no_grad()
def _draw(
    model: Decomposer,
    target: torch.Tensor,
    max_rounds: int = 40,
    coverage: float = 0.95,
    lift_run: int = 3,
) -> list[list[dict]]:
    """Run the model over a batch; per glyph, the list of steps up to the best prefix."""
    cfg = model.cfg
    bsz = target.shape[0]
    target_small = F.adaptive_avg_pool2d(target, cfg.crop)  # (B, 1, s, s)
    tbin = target > 0.5  # (B, 1, H, W)
    n_ink = tbin.flatten(1).sum(1).clamp_min(1).float()  # (B,)
    canvas = target.new_zeros(target.shape)  # fed back to the model, as soft as in training
    hard = target.new_zeros(target.shape)  # crisp, for coverage and the prefix cost
    active = torch.ones(bsz, dtype=torch.bool)
    log: list[dict] = []  # one entry per step, tensors over the batch
    best_cost = torch.full((bsz,), float("inf"))
    best_len = torch.zeros(bsz, dtype=torch.long)
    n_steps = torch.zeros(bsz, dtype=torch.long)
    n_strokes = torch.zeros(bsz)
    last_drawn = torch.zeros(bsz)
    tried = torch.zeros(target.shape, dtype=torch.bool)  # (B, 1, H, W)
    h = target.shape[-1]
    yy, xx = torch.meshgrid(torch.arange(h) + 0.5, torch.arange(h) + 0.5, indexing="ij")
    stuck = torch.zeros(bsz, dtype=torch.long)
    for rnd in range(max_rounds):
        act = torch.nonzero(active).flatten()  # (A,) only glyphs still drawing need a start
        cursor = target.new_zeros(bsz, 2)
        cursor[act] = _start_points(target[act], hard[act], tried[act])
        st = model.initial_state(cursor, canvas)
        lifts = torch.zeros(bsz, dtype=torch.long)
        in_round = active.clone()
        prev_down = torch.zeros(bsz, dtype=torch.bool)
        for _ in range(cfg.steps):
            # Only glyphs still drawing this round go through the model: most finish early.
            idx = torch.nonzero(in_round).flatten()  # (A,)
            if len(idx) == 0:
                break
            tgt = target[idx]  # (A, 1, H, W)
            sub = State(
                canvas[idx], st.cursor[idx], st.window[idx], st.radius[idx], st.h[idx], st.c[idx]
            )
            new, rec = model.step(tgt, target_small[idx], sub, render=False)
            down = (rec["pen"] > 0.5) & (_on_ink(tgt, rec) >= OFF_INK_LIFT)  # (A,)
            # One soft rendering serves both canvases: its 0.5 level set is the stroke's edge.
            ink = _stroke_ink(model, rec, down, cfg.sigma_px)  # (A, 1, H, W)
            hard_a = torch.maximum(hard[idx], ink)
            hard[idx] = hard_a
            canvas[idx] = 1 - (1 - canvas[idx]) * (1 - ink)
            for name in ("cursor", "window", "radius", "h", "c"):
                getattr(st, name)[idx] = getattr(new, name)
            n_strokes[idx] += (down & ~prev_down[idx]).float()
            n_steps[idx] += 1
            cost = ((hard_a > 0.5).float() - tgt).abs().flatten(1).sum(1)
            cost = cost + n_ink[idx] * n_strokes[idx] / PREFIX_STROKE_DIV  # (A,)
            better = down & ((cost < best_cost[idx]) | PREFIX_OFF)
            best_cost[idx] = torch.where(better, cost, best_cost[idx])
            best_len[idx] = torch.where(better, n_steps[idx], best_len[idx])
            keys = ("cursor", "window", "p1", "p2", "r0_px", "r2_px")
            log.append({"idx": idx, "down": down, "round": rnd, **{k: rec[k] for k in keys}})
            # A step that moves the cursor less than a pixel counts as idle, like a lift: the
            # model marks time at the end of a stroke, and the round should end there.
            idle = ~down | (rec["p2"].norm(dim=1) * rec["window"] / 2 < STALL_PX)  # (A,)
            lifts[idx] = torch.where(idle, lifts[idx] + 1, torch.zeros_like(lifts[idx]))
            prev_down[idx] = down
            in_round[idx] = lifts[idx] < lift_run
        drawn = ((hard > 0.5) & tbin).flatten(1).sum(1).float() / n_ink  # (B,)
        # Stop at coverage, or when two rounds in a row added almost nothing (a glyph's last
        # specks that the model cannot hit are not worth another stroke each).
        failed = drawn - last_drawn < MIN_GAIN  # (B,)
        stuck = torch.where(failed, stuck + 1, torch.zeros_like(stuck))
        near = (xx - cursor[:, 0, None, None]) ** 2 + (yy - cursor[:, 1, None, None]) ** 2 < 36
        tried |= (failed.view(-1, 1, 1) & near).unsqueeze(1)  # do not start there again
        last_drawn = drawn
        active &= (drawn < coverage) & (stuck < STUCK_ROUNDS)
        if not active.any():
            break
    out: list[list[dict]] = [[] for _ in range(bsz)]
    for e in log:
        for j, b in enumerate(e["idx"].tolist()):
            if len(out[b]) < int(best_len[b]):
                out[b].append(
                    {
                        "down": bool(e["down"][j]),
                        "round": e["round"],
                        "cursor": e["cursor"][j].numpy(),
                        "window": float(e["window"][j]),
                        "p1": e["p1"][j].numpy(),
                        "p2": e["p2"][j].numpy(),
                        "r0": float(e["r0_px"][j]),
                        "r2": float(e["r2_px"][j]),
                    }
                )
    return out


def _to_strokes(steps: list[dict], cfg, join_px: float = JOIN_PX) -> list[Stroke]:
    """Steps (window-relative) → strokes in model-canvas px.

    A stroke ends where the pen goes elsewhere: after a lift or a new round, unless the next
    drawn step starts within ``join_px`` of where the last one stopped (a round that ran out
    of steps and restarts right there, or a lift over a corner, is no new stroke for a writer).
    """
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


def _footprint(stroke: Stroke, size: int) -> np.ndarray:
    """The stroke's discs on a size² mask (model px): (size, size) bool."""
    import cv2

    from calli.geometry import sample_stroke

    img = np.zeros((size, size), np.uint8)
    for x, y, w in sample_stroke(stroke, step_px=1.0)[:, :3]:
        centre = (round((x - 0.5) * 4), round((y - 0.5) * 4))  # cv2: pixel centres at integers
        cv2.circle(img, centre, max(1, round(w * 2)), 1, -1, cv2.LINE_8, 2)
    return img > 0


def _prune(strokes: list[Stroke], target: np.ndarray, min_px: int = PRUNE_PX) -> list[Stroke]:
    """Drop strokes that add fewer than ``min_px`` glyph pixels no other stroke draws.

    Retouches (a short stroke over ink already drawn) cost a stroke in SNR and nothing in the
    picture. Smallest contribution first, one at a time, so two overlapping strokes never both go.
    """
    ink = target > 0.5
    masks = [_footprint(s, target.shape[0]) & ink for s in strokes]
    keep = list(range(len(strokes)))
    while len(keep) > 1:
        count = np.sum([masks[i] for i in keep], axis=0)
        own = [(int((masks[i] & (count == 1)).sum()), i) for i in keep]
        px, worst = min(own)
        if px >= min_px:
            break
        keep.remove(worst)
    return [strokes[i] for i in keep]


def _snap_widths(strokes: list[Stroke], mask: np.ndarray, canvas_px: int) -> list[Stroke]:
    """Widths from the glyph: twice the distance to the nearest paper at each segment end.

    The model learns widths at 128 px and from few iterations, which leaves strokes thinner
    than the glyph; the glyph's own distance transform (at PREP_SIZE) is the better estimate
    wherever the centreline lies on ink. Off the ink the model's width stays.
    """
    import cv2

    dt = cv2.distanceTransform(mask.astype(np.uint8), cv2.DIST_L2, 5)  # PREP_SIZE px
    k = mask.shape[0] / canvas_px

    def width(p, fallback: float) -> float:
        x, y = (np.asarray(p) * k - 0.5).round().astype(int)
        if 0 <= x < dt.shape[1] and 0 <= y < dt.shape[0] and dt[y, x] > 0:
            return float(2 * dt[y, x] / k)
        return fallback

    out = []
    for s in strokes:
        segs = [Segment(g.p0, g.p1, g.p2, width(g.p0, g.w0), width(g.p2, g.w1)) for g in s.segments]
        out.append(Stroke(tuple(segs)))
    return out


def _prepare(grey: np.ndarray, canvas_px: int):
    """(prepared, float target (canvas, canvas)); the model canvas is PREP_SIZE area-averaged."""
    import cv2

    from calli.decompose.preprocess import prepare

    prep = prepare(grey, size=PREP_SIZE)
    target = cv2.resize(
        prep.mask.astype(np.float32), (canvas_px, canvas_px), interpolation=cv2.INTER_AREA
    )
    return prep, target


def _map_back(strokes: list[Stroke], prep, canvas_px: int) -> list[Stroke]:
    """Model-canvas px (continuous, centres at i + 0.5) → the input's px (centres at integers)."""
    k = PREP_SIZE / canvas_px
    t = prep.transform
    out = []
    for s in strokes:
        segs = []
        for g in s.segments:
            pts = t.to_input(np.array([g.p0, g.p1, g.p2]) * k - 0.5)
            segs.append(
                Segment(
                    tuple(map(float, pts[0])),
                    tuple(map(float, pts[1])),
                    tuple(map(float, pts[2])),
                    float(g.w0 * k * t.scale),
                    float(g.w1 * k * t.scale),
                )
            )
        out.append(Stroke(tuple(segs)))
    return out


def decompose_batch(
    greys: list[np.ndarray],
    model: Decomposer | None = None,
    *,
    sources: list[str | None] | None = None,
    threads: int = 1,
) -> list[Strokes]:
    """Decompose several glyph images at once (one batched model run): any size, grey/RGB/RGBA.

    ``threads``: torch threads for batches of ``SMALL_BATCH`` glyphs or more (smaller: one).
    """
    model = model or load_model()
    cfg = model.cfg
    preps, targets = zip(*(_prepare(g, cfg.canvas) for g in greys), strict=True)
    target = torch.from_numpy(np.stack(targets)[:, None])  # (B, 1, H, W)
    before = torch.get_num_threads()
    # Each step's tensors are small (B × 128²): on this 2-core machine, with the other core
    # busy, a second torch thread made inference ~10× slower (one glyph 1.0 s → 4.7 s; a batch
    # of 64: 277 → 2631 ms/glyph), so one thread is the default.
    torch.set_num_threads(1 if len(greys) < SMALL_BATCH else threads)
    try:
        runs = _draw(model, target)
    finally:
        torch.set_num_threads(before)
    wid = getattr(model, "weights_id", None)
    out = []
    for i, (prep, steps) in enumerate(zip(preps, runs, strict=True)):
        strokes = _to_strokes(steps, cfg)
        strokes = _prune(strokes, targets[i])
        if SNAP_WIDTHS:
            strokes = _snap_widths(strokes, prep.mask, cfg.canvas)
        strokes = _map_back(strokes, prep, cfg.canvas)
        src = sources[i] if sources else None
        result = Strokes(
            canvas=prep.canvas,
            strokes=tuple(strokes),
            glyph_png=encode_glyph(prep.ink),
            provenance=Provenance(method="model", weights=wid, source=src),
        )
        out.append(join_false_breaks(result, prep.ink) if JOIN_BREAKS else result)
    return out


def decompose(
    grey: np.ndarray, *, model: Decomposer | None = None, source: str | None = None
) -> Strokes:
    """One glyph image → ordered strokes in its own pixels; blank or all-ink images: InputError."""
    return decompose_batch([grey], model, sources=[source])[0]


__all__ = ["State", "decompose", "decompose_batch", "load_model"]
