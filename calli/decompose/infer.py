"""Decompose glyph images into ordered strokes with a trained model, as in the paper.

The model draws in rounds of at most ``cfg.steps`` steps (the LSTM state is reset each round,
as the authors do every 48 steps). A round ends after ``LIFT_RUN`` pen-ups (or steps that move
less than a pixel) in a row; the glyph's next round starts at once, where the most ink is still
undrawn, at the top-left end of that region (see ``_start_points``; the authors pick the 128-px
cell with the most undrawn pixels). Each glyph runs its own rounds, so a batched step takes
every glyph still drawing. Drawing stops when ``coverage`` of the ink is drawn, after
``STUCK_ROUNDS`` rounds in a row without gain, or after ``MAX_ROUNDS``. A pen-down step whose
centreline lies mostly off the ink is taken as a pen-up move (our rule, not the paper's: this
CPU-trained model rarely lifts its pen, and a jump drawn across the paper would count as ink
and join two strokes into one). Each step is stamped at least as wide as the glyph around its
ends (``DT_STAMP``), so that what the model sees as drawn, the coverage and the start points
count the ink the final strokes will draw; the stamp is rasterised straight onto a box of
canvas pixels around the window (``_box_ink``), not onto a patch resampled over the whole
canvas as in training. Every round after the first opens with a ``LATER_WINDOW``-px window:
what is left is small. Then the best prefix is kept: the number of drawn segments minimising
Σ|canvas − target| + (#ink px)·(#strokes)/``PREFIX_STROKE_DIV`` (the authors divide by 120;
with this CPU-trained model that price cut complex glyphs short, and the divisor was chosen on
training images).

Strokes are pen-down runs; a round that starts within ``JOIN_PX`` of where the previous stroke
ended continues it. In the 256-px working space of ``preprocess`` every stroke is then moved
onto the glyph's medial axis with the glyph's widths (calli.decompose.fit.snap_to_axis),
strokes adding fewer than ``PRUNE_PX`` (model px) glyph pixels of their own are dropped,
consecutive strokes are joined across a gap that lies in the ink when their directions agree
(calli.geometry.join_false_breaks), and with ``fit`` the geometry is optimised against the
glyph (calli.decompose.fit.fit_strokes). All of that after the prefix is ours. The snapping,
pruning and windows were chosen on 25 benchmark glyphs (every 8th); README gives the figures
on the other 175 too. The strokes are mapped back to the input's pixels.
"""

from __future__ import annotations

import hashlib
from dataclasses import replace
from functools import cache
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from calli.decompose.model import Decomposer, State
from calli.decompose.preprocess import map_strokes_back
from calli.decompose.raster import bezier_points, rasterise
from calli.errors import InputError, ModelError
from calli.formats import Canvas, Provenance, Segment, Stroke, Strokes, encode_glyph
from calli.geometry import join_false_breaks

DEFAULT_WEIGHTS = "decomposer-v1.safetensors"
ORDERS = ("drawn", "rules")
SMALL_BATCH = 8  # below this many glyphs, inference runs on one thread
JOIN_PX = 6.0  # a round starting this close (model px) to the last stroke's end continues it
SNAP_AXIS = True  # move strokes onto the glyph's medial axis (calli.decompose.fit.snap_to_axis)
PRUNE_PX = 20  # a stroke adding fewer glyph pixels (model px) than this alone is dropped
LATER_WINDOW = 48.0  # model px: the first window of every round after the first (0: the model's)
LIFT_RUN = 3  # this many idle steps in a row end a round
LIFT_RUN_START = 3  # ... or, before the round's first pen-down step, this many
MAX_ROUNDS = 40  # rounds of cfg.steps steps at most
STUCK_ROUNDS = 4  # rounds in a row without gain before a glyph is given up
PREFIX_OFF = False  # keep every step instead of the best prefix (for experiments)
PREFIX_STROKE_DIV = 1000.0  # a stroke costs (ink px) / this in the prefix rule (authors: 120)
MIN_GAIN = 0.002  # a round adding less than this share of the ink counts as stuck
STALL_PX = 1.0  # a step moving less than this (model px) is idle; lift_run idle steps end a round
OFF_INK_LIFT = 0.5  # a pen-down step with less of its centreline on ink is drawn as a lift
JOIN_BREAKS = True  # join consecutive strokes across a gap inside the ink (calli.geometry)
DT_STAMP = True  # stamp steps at least as wide as the glyph's own ink (see _draw)
INK_SIGMA_PX = 0.5  # edge softness of the drawn steps, canvas px
INK_SAMPLES = 5  # points along each step's curve when drawing it (training: cfg.n_samples)
SMALL_BOX_PX = 24.0  # steps needing a box at most this wide are drawn together, the rest apart
BOX_KEYS = ("window", "cursor", "p0", "p1", "p2")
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


def _sample(img: torch.Tensor, px: torch.Tensor) -> torch.Tensor:
    """Bilinear value of (B, 1, H, W) at (B, 2) px (x, y; pixel centres at i + 0.5): (B,)."""
    grid = (2 * px / img.shape[-1] - 1).view(-1, 1, 1, 2)
    return F.grid_sample(img, grid, align_corners=False).view(-1)


def _on_ink(target: torch.Tensor, rec: dict) -> torch.Tensor:
    """Share of the step's centreline (9 samples) that lies on target ink: (B,)."""
    t = torch.linspace(0, 1, 9)
    pts = bezier_points(rec["p0"], rec["p1"], rec["p2"], t)  # (B, 9, 2) window units
    px = rec["cursor"].unsqueeze(1) + pts * (rec["window"] / 2).view(-1, 1, 1)  # (B, 9, 2)
    grid = (2 * px / target.shape[-1] - 1).unsqueeze(1)  # (B, 1, 9, 2)
    on = F.grid_sample(target, grid, align_corners=False)  # (B, 1, 1, 9)
    return (on > 0.5).float().mean(dim=(1, 2, 3))


def _box_ink(
    rec: dict, down: torch.Tensor, r0: torch.Tensor, r2: torch.Tensor, n_samples: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """The steps' strokes on a c × c box of canvas pixels around each window: (A, c, c), (A, 2).

    The second tensor is each box's top-left pixel (x, y), possibly off the canvas. Drawing
    straight onto canvas pixels, on the box alone, is what makes inference cheap: most windows
    are 16 px, and the training path rasterises a 32² patch and resamples it onto all 128².
    """
    win, cur = rec["window"], rec["cursor"]
    c = int(torch.ceil((win + 2 * torch.maximum(r0, r2)).max())) + 2  # the window and its caps
    origin = torch.floor(cur - c / 2)  # (A, 2)
    centre = origin + c / 2
    half = (win / 2).unsqueeze(1)

    def to_box(p: torch.Tensor) -> torch.Tensor:  # window units → box units ([-1, 1])
        return (cur + p * half - centre) / (c / 2)

    cov = rasterise(
        to_box(rec["p0"]),
        to_box(rec["p1"]),
        to_box(rec["p2"]),
        r0 / (c / 2),
        r2 / (c / 2),
        c,
        n_samples,
        INK_SIGMA_PX,
    )  # (A, c, c)
    return cov * down.float().view(-1, 1, 1), origin.long()


@torch.no_grad()
def _draw(
    model: Decomposer,
    target: torch.Tensor,
    max_rounds: int | None = None,
    coverage: float = 0.95,
    lift_run: int | None = None,
    dt: torch.Tensor | None = None,
) -> list[list[dict]]:
    """Run the model over a batch; per glyph, the list of steps up to the best prefix.

    ``dt`` (B, 1, H, W): the glyph's distance to paper in model px. With it (and ``DT_STAMP``),
    a step is stamped at least as wide as the ink around its ends, so that the canvas the model
    sees, the coverage, the start points and the prefix cost all count the ink that the final
    strokes (snapped to the glyph, widths from it) will draw.

    The canvases live padded by ``pad`` px on every side, flattened, so that each step's box is
    read and written in place by one index (no box ever leaves the padded canvas).
    """
    cfg = model.cfg
    max_rounds = max_rounds or MAX_ROUNDS
    lift_run = lift_run or LIFT_RUN
    bsz, _, h, w = target.shape
    # The widest a box gets: the largest window and twice the largest radius (model or glyph).
    r_max = max(
        cfg.max_radius * cfg.max_window / 2 + cfg.min_radius_px,
        float(dt.max()) if dt is not None else 0.0,
    )
    pad = int(cfg.max_window / 2 + r_max) + 4
    hp, wp = h + 2 * pad, w + 2 * pad
    target_small = F.adaptive_avg_pool2d(target, cfg.crop)  # (B, 1, s, s)
    tbin = target > 0.5  # (B, 1, H, W)
    n_ink = tbin.flatten(1).sum(1).clamp_min(1).float()  # (B,)
    canvas_p = target.new_zeros(bsz, 1, hp, wp)  # fed back to the model, as soft as in training
    hard_p = target.new_zeros(bsz, 1, hp, wp)  # crisp, for coverage and the prefix cost
    target_p = F.pad(target, (pad, pad, pad, pad))
    canvas = canvas_p[:, :, pad : pad + h, pad : pad + w]  # views of the canvases proper
    hard = hard_p[:, :, pad : pad + h, pad : pad + w]
    canvas_f, hard_f, target_f = canvas_p.view(-1), hard_p.view(-1), target_p.view(-1)
    err = target.flatten(1).sum(1)  # (B,) Σ|hard − target| of the empty canvas
    log: list[dict] = []  # one entry per step, tensors over the glyphs that took it
    best_cost = torch.full((bsz,), float("inf"))
    best_len = torch.zeros(bsz, dtype=torch.long)
    n_steps = torch.zeros(bsz, dtype=torch.long)
    n_strokes = torch.zeros(bsz)
    last_drawn = torch.zeros(bsz)
    stuck = torch.zeros(bsz, dtype=torch.long)
    tried = torch.zeros(target.shape, dtype=torch.bool)  # (B, 1, H, W)
    yy, xx = torch.meshgrid(torch.arange(h) + 0.5, torch.arange(w) + 0.5, indexing="ij")
    # Each glyph runs its own rounds: when one ends, that glyph starts the next at once, so
    # every step takes all the glyphs still drawing (a step costs much the same for 1 or 16).
    rnd = torch.zeros(bsz, dtype=torch.long)
    in_round = torch.zeros(bsz, dtype=torch.long)  # steps taken in the current round
    lifts = torch.zeros(bsz, dtype=torch.long)
    prev_down = torch.zeros(bsz, dtype=torch.bool)
    has_drawn = torch.zeros(bsz, dtype=torch.bool)
    active = torch.ones(bsz, dtype=torch.bool)
    start = _start_points(target, hard, tried)  # (B, 2) where each glyph's round began
    st = model.initial_state(start, canvas)

    def restart(r: torch.Tensor) -> None:
        """Glyphs r begin a new round where the most ink is still undrawn."""
        start[r] = _start_points(target[r], hard[r], tried[r])
        st.cursor[r] = start[r]
        st.window[r] = LATER_WINDOW or cfg.init_window
        st.radius[r] = cfg.init_radius_px
        st.h[r] = 0.0
        st.c[r] = 0.0
        for t in (in_round, lifts):
            t[r] = 0
        for t in (prev_down, has_drawn):
            t[r] = False

    while active.any():
        idx = torch.nonzero(active).flatten()  # (A,)
        every = len(idx) == bsz  # all still drawing: no need to gather whole canvases

        def take(t: torch.Tensor, idx: torch.Tensor = idx, every: bool = every) -> torch.Tensor:
            return t if every else t[idx]

        tgt = take(target)  # (A, 1, H, W)
        sub = State(
            take(canvas), st.cursor[idx], st.window[idx], st.radius[idx], st.h[idx], st.c[idx]
        )
        new, rec = model.step(tgt, take(target_small), sub, render=False)
        down = (rec["pen"] > 0.5) & (_on_ink(tgt, rec) >= OFF_INK_LIFT)  # (A,)
        r0, r2 = rec["r0_px"], rec["r2_px"]
        if dt is not None and DT_STAMP:
            end = rec["cursor"] + rec["p2"] * (rec["window"] / 2).unsqueeze(1)
            dt_a = take(dt)
            r0 = torch.maximum(r0, _sample(dt_a, rec["cursor"]))
            r2 = torch.maximum(r2, _sample(dt_a, end))
        # One soft rendering serves both canvases: its 0.5 level set is the stroke's edge.
        # Boxes are drawn in two sizes: a round's first steps have wide windows, most 16 px.
        need = rec["window"] + 2 * torch.maximum(r0, r2)  # (A,) px
        small = need <= SMALL_BOX_PX
        for sel in (small, ~small):
            if not bool(sel.any()):
                continue
            part = {k: rec[k][sel] for k in BOX_KEYS}
            gi = idx[sel]
            ink, origin = _box_ink(part, down[sel], r0[sel], r2[sel], INK_SAMPLES)  # (G, c, c)
            c = ink.shape[-1]
            ar = torch.arange(c)
            rows = (origin[:, 1, None] + pad + ar) * wp  # (G, c)
            cols = origin[:, 0, None] + pad + ar  # (G, c)
            at = (gi * hp * wp).view(-1, 1, 1) + rows.unsqueeze(2) + cols.unsqueeze(1)
            old = hard_f[at]  # (G, c, c)
            now = torch.maximum(old, ink)
            hard_f[at] = now
            canvas_f[at] = 1 - (1 - canvas_f[at]) * (1 - ink)
            t_box = target_f[at]
            gain = ((old > 0.5).float() - t_box).abs() - ((now > 0.5).float() - t_box).abs()
            err[gi] -= gain.flatten(1).sum(1)
        for name in ("cursor", "window", "radius", "h", "c"):
            getattr(st, name)[idx] = getattr(new, name)
        n_strokes[idx] += (down & ~prev_down[idx]).float()
        n_steps[idx] += 1
        cost = err[idx] + n_ink[idx] * n_strokes[idx] / PREFIX_STROKE_DIV  # (A,)
        better = down & ((cost < best_cost[idx]) | PREFIX_OFF)
        best_cost[idx] = torch.where(better, cost, best_cost[idx])
        best_len[idx] = torch.where(better, n_steps[idx], best_len[idx])
        keys = ("cursor", "window", "p1", "p2", "r0_px", "r2_px")
        log.append({"idx": idx, "down": down, "round": rnd[idx], **{k: rec[k] for k in keys}})
        # A step that moves the cursor less than a pixel counts as idle, like a lift: the
        # model marks time at the end of a stroke, and the round should end there.
        idle = ~down | (rec["p2"].norm(dim=1) * rec["window"] / 2 < STALL_PX)  # (A,)
        lifts[idx] = torch.where(idle, lifts[idx] + 1, torch.zeros_like(lifts[idx]))
        prev_down[idx] = down
        has_drawn[idx] |= down
        in_round[idx] += 1
        # Before its first stroke a round may take a few idle steps to get going.
        limit = torch.where(has_drawn[idx], lift_run, max(lift_run, LIFT_RUN_START))
        e = idx[(lifts[idx] >= limit) | (in_round[idx] >= cfg.steps)]  # rounds that ended
        if len(e) == 0:
            continue
        drawn = ((hard[e] > 0.5) & tbin[e]).flatten(1).sum(1).float() / n_ink[e]  # (E,)
        # Stop at coverage, or when rounds in a row add almost nothing (a glyph's last specks
        # that the model cannot hit are not worth another stroke each).
        failed = drawn - last_drawn[e] < MIN_GAIN  # (E,)
        stuck[e] = torch.where(failed, stuck[e] + 1, torch.zeros_like(stuck[e]))
        sx, sy = start[e, 0, None, None], start[e, 1, None, None]
        near = (xx - sx) ** 2 + (yy - sy) ** 2 < 36  # (E, H, W)
        tried[e] |= (failed.view(-1, 1, 1) & near).unsqueeze(1)  # do not start there again
        last_drawn[e] = drawn
        rnd[e] += 1
        go = (drawn < coverage) & (stuck[e] < STUCK_ROUNDS) & (rnd[e] < max_rounds)
        active[e] = go
        if go.any():
            restart(e[go])
    out: list[list[dict]] = [[] for _ in range(bsz)]
    for e in log:
        for j, b in enumerate(e["idx"].tolist()):
            if len(out[b]) < int(best_len[b]):
                out[b].append(
                    {
                        "down": bool(e["down"][j]),
                        "round": int(e["round"][j]),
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


def _prepare(grey: np.ndarray, canvas_px: int):
    """(prepared, float target (canvas, canvas)); the model canvas is PREP_SIZE area-averaged."""
    import cv2

    from calli.decompose.preprocess import prepare

    prep = prepare(grey, size=PREP_SIZE)
    target = cv2.resize(
        prep.mask.astype(np.float32), (canvas_px, canvas_px), interpolation=cv2.INTER_AREA
    )
    return prep, target


def _dt_map(prep, canvas_px: int) -> np.ndarray:
    """The glyph's distance to paper (the radius of the widest disc inside), in model px."""
    import cv2

    dt = cv2.distanceTransform(prep.mask.astype(np.uint8), cv2.DIST_L2, 5)  # PREP_SIZE px
    k = prep.mask.shape[0] / canvas_px
    return cv2.resize(dt / k, (canvas_px, canvas_px), interpolation=cv2.INTER_AREA)


def _scaled(strokes: list[Stroke], k: float) -> list[Stroke]:
    """Model-canvas px → working px (both continuous, centres at i + 0.5): × k."""

    def pt(p):
        return (float(p[0] * k), float(p[1] * k))

    return [
        Stroke(tuple(Segment(pt(g.p0), pt(g.p1), pt(g.p2), g.w0 * k, g.w1 * k) for g in s.segments))
        for s in strokes
    ]


def _finish(steps: list[dict], prep, cfg, fit: bool) -> Strokes:
    """One glyph's steps → strokes in working px, snapped, pruned, joined and fitted."""
    from scipy.ndimage import distance_transform_edt

    from calli.decompose.fit import fit_strokes, snap_to_axis

    k = PREP_SIZE / cfg.canvas
    strokes = _scaled(_to_strokes(steps, cfg), k)
    mask = prep.mask
    if SNAP_AXIS:
        dt = distance_transform_edt(mask)
        strokes = [t for t in (snap_to_axis(s, mask, dt) for s in strokes) if t is not None]
    strokes = _prune(strokes, mask, round(PRUNE_PX * k * k))
    work = Strokes(canvas=Canvas(PREP_SIZE, PREP_SIZE), strokes=tuple(strokes))
    if JOIN_BREAKS:
        work = join_false_breaks(work, mask)
    return fit_strokes(work, mask) if fit else work


def _steps_in_input(steps: list[dict], prep, cfg) -> list[dict]:
    """Each step as the model took it, in the input's px: its window and, pen down, its curve.

    ``{"window": (x0, y0, x1, y1), "round": r, "segment": Segment or None}`` (None: pen up).
    """
    k = PREP_SIZE / cfg.canvas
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


def check_order(order: str) -> None:
    """InputError unless ``order`` is one of ORDERS."""
    if order not in ORDERS:
        raise InputError(f"unknown order {order!r}; choose one of {', '.join(ORDERS)}")


def _by_rules(work: Strokes) -> Strokes:
    """The strokes in the skeleton method's writing order (see decompose_batch's ``order``)."""
    from calli.decompose.order import order_strokes
    from calli.geometry import sample_stroke

    polys = [sample_stroke(s, 1.0)[:, :2] for s in work.strokes]
    where = {id(p): i for i, p in enumerate(polys)}
    ys = [y for p in polys for y in (p[:, 1].min(), p[:, 1].max())]
    height = float(max(ys) - min(ys) + 1) if ys else 1.0
    ordered = order_strokes(polys, height)
    return replace(work, strokes=tuple(work.strokes[where[id(p)]] for p in ordered))


def decompose_batch(
    greys: list[np.ndarray],
    model: Decomposer | None = None,
    *,
    sources: list[str | None] | None = None,
    threads: int = 1,
    fit: bool = True,
    order: str = "drawn",
    steps_out: list | None = None,
) -> list[Strokes]:
    """Decompose several glyph images at once (one batched model run): any size, grey/RGB/RGBA.

    ``threads``: torch threads for batches of ``SMALL_BATCH`` glyphs or more (smaller: one).
    ``fit``: optimise the strokes' geometry against the glyph (calli.decompose.fit).
    ``order``: "drawn" keeps the order in which the model drew the strokes (the paper's);
    "rules" reorders them by the writing rules of the skeleton method
    (calli.decompose.skeleton.order_strokes: top to bottom, left to right, crossings).
    ``steps_out``: a list that receives, per glyph, the model's steps up to the best prefix in
    the input's px (see ``_steps_in_input``), for logging.
    """
    check_order(order)
    model = model or load_model()
    cfg = model.cfg
    preps, targets = zip(*(_prepare(g, cfg.canvas) for g in greys), strict=True)
    target = torch.from_numpy(np.stack(targets)[:, None])  # (B, 1, H, W)
    dt = torch.from_numpy(np.stack([_dt_map(p, cfg.canvas) for p in preps])[:, None])
    before = torch.get_num_threads()
    # Each step's tensors are small (B × 128²): on this 2-core machine, with the other core
    # busy, a second torch thread made inference ~10× slower (one glyph 1.0 s → 4.7 s; a batch
    # of 64: 277 → 2631 ms/glyph), so one thread is the default.
    torch.set_num_threads(1 if len(greys) < SMALL_BATCH else threads)
    try:
        runs = _draw(model, target, dt=dt)
        wid = getattr(model, "weights_id", None)
        out = []
        for i, (prep, steps) in enumerate(zip(preps, runs, strict=True)):
            if steps_out is not None:
                steps_out.append(_steps_in_input(steps, prep, cfg))
            work = _finish(steps, prep, cfg, fit)
            if order == "rules":
                work = _by_rules(work)
            src = sources[i] if sources else None
            result = map_strokes_back(work, prep.transform, prep.canvas)
            out.append(
                replace(
                    result,
                    glyph_png=encode_glyph(prep.ink),
                    provenance=Provenance(
                        method="model+fit" if fit else "model", weights=wid, source=src
                    ),
                )
            )
    finally:
        torch.set_num_threads(before)
    return out


def decompose(
    grey: np.ndarray,
    *,
    model: Decomposer | None = None,
    source: str | None = None,
    fit: bool = True,
    order: str = "drawn",
) -> Strokes:
    """One glyph image → ordered strokes in its own pixels; blank or all-ink images: InputError."""
    return decompose_batch([grey], model, sources=[source], fit=fit, order=order)[0]


__all__ = ["State", "decompose", "decompose_batch", "load_model"]
