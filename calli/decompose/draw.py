"""The model's drawing loop at inference: rounds of steps over a batch of glyphs.

The model draws in rounds of at most ``cfg.steps`` steps (the LSTM state is reset each round, as
the authors do every 48 steps). A round ends after ``lift_run`` idle steps in a row (pen up, or
a step moving less than ``stall_px``); the glyph's next round starts at once, where the most
ink is still undrawn, at the top-left end of that region (:func:`start_points`; the authors pick
the 128-px cell with the most undrawn pixels). Each glyph runs its own rounds, so a batched step
takes every glyph still drawing. Drawing stops when ``coverage`` of the ink is drawn, after
``stuck_rounds`` rounds in a row without gain, or after ``max_rounds``.

Ours, not the paper's:

* a pen-down step whose centreline lies mostly off the ink (``off_ink_lift``) is taken as a
  pen-up move: this CPU-trained model rarely lifts its pen, and a jump drawn across the paper
  would count as ink and join two strokes into one;
* each step is stamped at least as wide as the glyph around its ends (its distance transform),
  so that what the model sees as drawn, the coverage and the start points count the ink the
  final strokes will draw; the stamp is rasterised straight onto a box of canvas pixels around
  the window (:func:`box_ink`), not onto a patch resampled over the whole canvas;
* every round after the first opens with a ``later_window``-px window: what is left is small;
* the best prefix is kept: the number of drawn segments minimising Σ|canvas − target| +
  (#ink px)·(#strokes)/``prefix_stroke_div`` (the authors divide by 120).

The constants live in :class:`calli.decompose.infer.InferenceConfig`, stored with the weights.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from calli.decompose.model import Decomposer, State
from calli.decompose.raster import bezier_points, rasterise

BOX_KEYS = ("window", "cursor", "p0", "p1", "p2")
LOG_KEYS = ("cursor", "window", "p1", "p2", "r0_px", "r2_px")


def start_points(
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


def sample_at(img: torch.Tensor, px: torch.Tensor) -> torch.Tensor:
    """Bilinear value of (B, 1, H, W) at (B, 2) px (x, y; pixel centres at i + 0.5): (B,)."""
    grid = (2 * px / img.shape[-1] - 1).view(-1, 1, 1, 2)
    return F.grid_sample(img, grid, align_corners=False).view(-1)


def on_ink(target: torch.Tensor, rec: dict) -> torch.Tensor:
    """Share of the step's centreline (9 samples) that lies on target ink: (B,)."""
    t = torch.linspace(0, 1, 9)
    pts = bezier_points(rec["p0"], rec["p1"], rec["p2"], t)  # (B, 9, 2) window units
    px = rec["cursor"].unsqueeze(1) + pts * (rec["window"] / 2).view(-1, 1, 1)  # (B, 9, 2)
    grid = (2 * px / target.shape[-1] - 1).unsqueeze(1)  # (B, 1, 9, 2)
    on = F.grid_sample(target, grid, align_corners=False)  # (B, 1, 1, 9)
    return (on > 0.5).float().mean(dim=(1, 2, 3))


def box_ink(
    rec: dict,
    down: torch.Tensor,
    r0: torch.Tensor,
    r2: torch.Tensor,
    n_samples: int,
    sigma_px: float,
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
        sigma_px,
    )  # (A, c, c)
    return cov * down.float().view(-1, 1, 1), origin.long()


class _Canvases:
    """The canvases of a batch, padded by ``pad`` px on every side and flattened, so that each
    step's box is read and written in place by one index (no box ever leaves the padding)."""

    def __init__(self, target: torch.Tensor, pad: int) -> None:
        bsz, _, h, w = target.shape
        self.pad, self.hp, self.wp = pad, h + 2 * pad, w + 2 * pad
        soft = target.new_zeros(bsz, 1, self.hp, self.wp)  # fed back, as soft as in training
        hard = target.new_zeros(bsz, 1, self.hp, self.wp)  # crisp: coverage, the prefix cost
        self.soft = soft[:, :, pad : pad + h, pad : pad + w]  # views of the canvases proper
        self.hard = hard[:, :, pad : pad + h, pad : pad + w]
        self.soft_f, self.hard_f = soft.view(-1), hard.view(-1)
        self.target_f = F.pad(target, (pad, pad, pad, pad)).view(-1)
        self.err = target.flatten(1).sum(1)  # (B,) Σ|hard − target| of the empty canvas

    def stamp(self, glyphs: torch.Tensor, ink: torch.Tensor, origin: torch.Tensor) -> None:
        """Draw (G, c, c) boxes at their top-left pixels onto glyphs G; update the error."""
        c = ink.shape[-1]
        ar = torch.arange(c)
        rows = (origin[:, 1, None] + self.pad + ar) * self.wp  # (G, c)
        cols = origin[:, 0, None] + self.pad + ar  # (G, c)
        at = (glyphs * self.hp * self.wp).view(-1, 1, 1) + rows.unsqueeze(2) + cols.unsqueeze(1)
        old = self.hard_f[at]  # (G, c, c)
        now = torch.maximum(old, ink)
        self.hard_f[at] = now
        self.soft_f[at] = 1 - (1 - self.soft_f[at]) * (1 - ink)
        t_box = self.target_f[at]
        gain = ((old > 0.5).float() - t_box).abs() - ((now > 0.5).float() - t_box).abs()
        self.err[glyphs] -= gain.flatten(1).sum(1)


@dataclass
class _Rounds:
    """Per-glyph bookkeeping of rounds, strokes and the best prefix: (B,) tensors."""

    rnd: torch.Tensor  # rounds finished
    in_round: torch.Tensor  # steps taken in the current round
    lifts: torch.Tensor  # idle steps in a row
    prev_down: torch.Tensor
    has_drawn: torch.Tensor  # the current round has drawn
    n_steps: torch.Tensor
    n_strokes: torch.Tensor
    best_cost: torch.Tensor
    best_len: torch.Tensor
    last_drawn: torch.Tensor  # share of the ink drawn when the last round ended
    stuck: torch.Tensor  # rounds in a row without gain
    active: torch.Tensor

    @classmethod
    def new(cls, bsz: int) -> _Rounds:
        def z(dtype=torch.long) -> torch.Tensor:
            return torch.zeros(bsz, dtype=dtype)

        return cls(
            z(), z(), z(), z(torch.bool), z(torch.bool), z(), z(torch.float32),
            torch.full((bsz,), float("inf")), z(), z(torch.float32), z(),
            torch.ones(bsz, dtype=torch.bool),
        )  # fmt: skip


@torch.no_grad()
def draw(model: Decomposer, target: torch.Tensor, dt: torch.Tensor, ic) -> list[list[dict]]:
    """Run the model over a batch; per glyph, the list of steps up to the best prefix.

    ``target`` (B, 1, H, W) the glyphs' ink in [0, 1]; ``dt`` (B, 1, H, W) their distance to
    paper in model px; ``ic`` an :class:`~calli.decompose.infer.InferenceConfig`.
    """
    cfg = model.cfg
    bsz, _, h, w = target.shape
    # The widest a box gets: the largest window and twice the largest radius (model or glyph).
    r_max = max(cfg.max_radius * cfg.max_window / 2 + cfg.min_radius_px, float(dt.max()))
    cv = _Canvases(target, int(cfg.max_window / 2 + r_max) + 4)
    target_small = F.adaptive_avg_pool2d(target, cfg.crop)  # (B, 1, s, s)
    tbin = target > 0.5  # (B, 1, H, W)
    n_ink = tbin.flatten(1).sum(1).clamp_min(1).float()  # (B,)
    log: list[dict] = []  # one entry per step, tensors over the glyphs that took it
    rs = _Rounds.new(bsz)
    tried = torch.zeros(target.shape, dtype=torch.bool)  # (B, 1, H, W) failed start points
    yy, xx = torch.meshgrid(torch.arange(h) + 0.5, torch.arange(w) + 0.5, indexing="ij")
    start = start_points(target, cv.hard, tried)  # (B, 2) where each glyph's round began
    st = model.initial_state(start, cv.soft)

    def restart(r: torch.Tensor) -> None:
        """Glyphs r begin a new round where the most ink is still undrawn."""
        start[r] = start_points(target[r], cv.hard[r], tried[r])
        st.cursor[r] = start[r]
        st.window[r] = ic.later_window or cfg.init_window
        st.radius[r] = cfg.init_radius_px
        st.h[r] = 0.0
        st.c[r] = 0.0
        for t in (rs.in_round, rs.lifts):
            t[r] = 0
        for t in (rs.prev_down, rs.has_drawn):
            t[r] = False

    def end_rounds(e: torch.Tensor) -> None:
        """Glyphs e finished a round: stop them, or start their next one."""
        drawn = ((cv.hard[e] > 0.5) & tbin[e]).flatten(1).sum(1).float() / n_ink[e]  # (E,)
        # Stop at coverage, or when rounds in a row add almost nothing (a glyph's last specks
        # that the model cannot hit are not worth another stroke each).
        failed = drawn - rs.last_drawn[e] < ic.min_gain  # (E,)
        rs.stuck[e] = torch.where(failed, rs.stuck[e] + 1, torch.zeros_like(rs.stuck[e]))
        sx, sy = start[e, 0, None, None], start[e, 1, None, None]
        near = (xx - sx) ** 2 + (yy - sy) ** 2 < 36  # (E, H, W)
        tried[e] |= (failed.view(-1, 1, 1) & near).unsqueeze(1)  # do not start there again
        rs.last_drawn[e] = drawn
        rs.rnd[e] += 1
        go = (drawn < ic.coverage) & (rs.stuck[e] < ic.stuck_rounds) & (rs.rnd[e] < ic.max_rounds)
        rs.active[e] = go
        if go.any():
            restart(e[go])

    while rs.active.any():
        idx = torch.nonzero(rs.active).flatten()  # (A,)
        every = len(idx) == bsz  # all still drawing: no need to gather whole canvases

        def take(t: torch.Tensor, idx: torch.Tensor = idx, every: bool = every) -> torch.Tensor:
            return t if every else t[idx]

        tgt = take(target)  # (A, 1, H, W)
        sub = State(
            take(cv.soft), st.cursor[idx], st.window[idx], st.radius[idx], st.h[idx], st.c[idx]
        )
        new, rec = model.step(tgt, take(target_small), sub, render=False)
        down = (rec["pen"] > 0.5) & (on_ink(tgt, rec) >= ic.off_ink_lift)  # (A,)
        end = rec["cursor"] + rec["p2"] * (rec["window"] / 2).unsqueeze(1)
        dt_a = take(dt)
        r0 = torch.maximum(rec["r0_px"], sample_at(dt_a, rec["cursor"]))
        r2 = torch.maximum(rec["r2_px"], sample_at(dt_a, end))
        # One soft rendering serves both canvases: its 0.5 level set is the stroke's edge.
        # Boxes are drawn in two sizes: a round's first steps have wide windows, most 16 px.
        small = rec["window"] + 2 * torch.maximum(r0, r2) <= ic.small_box_px  # (A,)
        for sel in (small, ~small):
            if bool(sel.any()):
                part = {k: rec[k][sel] for k in BOX_KEYS}
                ink, origin = box_ink(
                    part, down[sel], r0[sel], r2[sel], ic.ink_samples, ic.ink_sigma_px
                )  # (G, c, c)
                cv.stamp(idx[sel], ink, origin)
        for name in ("cursor", "window", "radius", "h", "c"):
            getattr(st, name)[idx] = getattr(new, name)
        rs.n_strokes[idx] += (down & ~rs.prev_down[idx]).float()
        rs.n_steps[idx] += 1
        cost = cv.err[idx] + n_ink[idx] * rs.n_strokes[idx] / ic.prefix_stroke_div  # (A,)
        better = down & (cost < rs.best_cost[idx])
        rs.best_cost[idx] = torch.where(better, cost, rs.best_cost[idx])
        rs.best_len[idx] = torch.where(better, rs.n_steps[idx], rs.best_len[idx])
        log.append(
            {"idx": idx, "down": down, "round": rs.rnd[idx], **{k: rec[k] for k in LOG_KEYS}}
        )
        # A step that moves the cursor less than a pixel counts as idle, like a lift: the
        # model marks time at the end of a stroke, and the round should end there.
        idle = ~down | (rec["p2"].norm(dim=1) * rec["window"] / 2 < ic.stall_px)  # (A,)
        rs.lifts[idx] = torch.where(idle, rs.lifts[idx] + 1, torch.zeros_like(rs.lifts[idx]))
        rs.prev_down[idx] = down
        rs.has_drawn[idx] |= down
        rs.in_round[idx] += 1
        # Before its first stroke a round may take a few idle steps to get going.
        limit = torch.where(
            rs.has_drawn[idx], ic.lift_run, max(ic.lift_run, ic.lift_run_start)
        )  # (A,)
        e = idx[(rs.lifts[idx] >= limit) | (rs.in_round[idx] >= cfg.steps)]  # rounds that ended
        if len(e):
            end_rounds(e)
    return _best_prefixes(log, rs.best_len, bsz)


def _best_prefixes(log: list[dict], best_len: torch.Tensor, bsz: int) -> list[list[dict]]:
    """Per glyph, its logged steps up to its best prefix, as plain numbers."""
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
