"""Unsupervised losses of the coarse stage: image similarity plus the stroke terms.

Image similarity. The paper uses a VGG-16 perceptual loss; ImageNet VGG weights cannot be had
here and VGG at 256² is far too slow on 2 cores. We use instead, on the 128² canvas:

- L1 between canvas and target over an average-pooled pyramid (128, 64, 32, 16), class-balanced:
  missed ink is weighted 1 + target·(1 − f)/f, f the image's ink share, so ink and paper weigh
  the same in total. Without it an untrained model learns within a few hundred iterations to
  draw dots where it starts and never move (or to lift the pen everywhere), since a random
  stroke covers far more paper than ink; we saw both. The coarse levels give a stroke that
  misses the ink a gradient toward it from far away, which the rasteriser's sigmoid edge
  alone cannot (its support is ~3 px).
- A distance-transform term (weight 0.5), mean(canvas · min(dt/8, 1)) with dt the distance in
  px to the nearest target ink: ink drawn off the glyph is pushed back toward it, harder the
  farther off.

As in the paper, each term is divided by a running mean of itself (an EMA here, not the
cumulative mean, so the balance against the stroke terms stays constant over training) and the
terms are summed.

Stroke terms (p = probability that the pen is down):

- ``reg`` = mean(1 - p): the pen-up penalty of the paper (its equation penalises lifting; the
  authors' code penalises drawing instead; we follow the paper, which is also what lowers the
  stroke count that SNR measures).
- ``smo``: continuity between consecutive drawn segments (the authors' code: cosine of the end
  tangent of one and the start tangent of the next, weighted by both pens) plus the paper's
  within-segment fold term p·(1 + cos(O1O0, O1O2))/2; each in [0, 1].
- ``ang``: after a pen lift, the first drawn segment should not start toward the up-left
  (cos with (-1, -1)/√2 in image coordinates ≥ 0.5 is penalised), ×10 as in the authors' code.
- ``early``: the pen must go down at least once in the first half of the steps.
- ``out``: the cursor leaving the canvas, the window leaving its limits (×10 each).
- ``attract`` (ours, weight 1): each step's end point is pulled toward the nearest undrawn
  ink (see ``attraction``); a shaping term that makes a CPU-sized training budget enough.

Weights: phase 1 ``L = img + λ1·reg + 0.1·early + 10·out`` with λ1 ramping 0 → 0.5; phase 2
``L = img + 0.5·reg + λ2·(0.5·smo + ang) + 0.1·early + 10·out`` with λ2 ramping 0 → 0.5.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

LEVELS = 4


def distance_map(target: np.ndarray, cap_px: float = 8.0) -> np.ndarray:
    """Per-pixel distance to the nearest ink pixel of a (H, W) coverage map, scaled to [0, 1]."""
    import cv2

    free = (target < 0.5).astype(np.uint8)
    if free.all():
        return np.zeros_like(target, dtype=np.float32)
    dt = cv2.distanceTransform(free, cv2.DIST_L2, 3)
    return np.minimum(dt / cap_px, 1.0).astype(np.float32)


class ImageLoss(nn.Module):
    """Pyramid L1 + distance-transform term, each normalised by its running mean."""

    def __init__(self, momentum: float = 0.99, recall: float = 1.0, dt_weight: float = 0.5):
        super().__init__()
        self.momentum, self.recall, self.dt_weight = momentum, recall, dt_weight
        self.register_buffer("running", torch.zeros(LEVELS + 1))

    def raw(self, canvas: torch.Tensor, target: torch.Tensor, dt: torch.Tensor) -> torch.Tensor:
        """The unnormalised terms, (LEVELS + 1,): canvas, target (B, 1, H, W), dt (B, 1, H, W)."""
        terms = []
        a, b = canvas, target
        frac = target.mean(dim=(1, 2, 3), keepdim=True).clamp(1e-3, 0.5)  # (B, 1, 1, 1) ink share
        alpha = self.recall * (1 - frac) / frac  # (B, 1, 1, 1): ink as heavy as paper in total
        for _ in range(LEVELS):
            terms.append(((a - b).abs() * (1 + alpha * b)).mean())
            a, b = F.avg_pool2d(a, 2), F.avg_pool2d(b, 2)
        terms.append((canvas * dt).mean())
        return torch.stack(terms)

    def forward(self, canvas: torch.Tensor, target: torch.Tensor, dt: torch.Tensor) -> torch.Tensor:
        terms = self.raw(canvas, target, dt)
        if self.training:
            with torch.no_grad():
                fresh = self.running == 0
                upd = self.momentum * self.running + (1 - self.momentum) * terms.detach()
                self.running.copy_(torch.where(fresh, terms.detach(), upd))
        weights = torch.ones_like(terms)
        weights[-1] = self.dt_weight
        return (weights * terms / self.running.clamp_min(1e-6)).sum()


def _unit(v: torch.Tensor) -> torch.Tensor:
    return v / (v.norm(dim=-1, keepdim=True) + 1e-6)


def stroke_terms(
    rec: dict[str, torch.Tensor], target: torch.Tensor | None = None
) -> dict[str, torch.Tensor]:
    """The stroke regularisers from the per-step records (each (B, T, ...)) of ``Decomposer``."""
    pen, p0, p1, p2 = rec["pen"], rec["p0"], rec["p1"], rec["p2"]  # (B, T), (B, T, 2) ×3
    bsz, steps = pen.shape
    reg = (1 - pen).mean()
    # continuity across consecutive drawn segments: end tangent of t vs start tangent of t+1
    t_end = _unit(p2 - p1)[:, :-1]  # (B, T-1, 2)
    t_start = _unit(p1 - p0)[:, 1:]  # (B, T-1, 2)
    w = pen[:, :-1] * pen[:, 1:]  # (B, T-1)
    cont = ((1 - (t_end * t_start).sum(-1)) / 2 * w).sum() / (w.sum() + 1e-6)
    fold = (pen * (1 + (_unit(p0 - p1) * _unit(p2 - p1)).sum(-1)) / 2).mean()
    smo = cont + fold
    # starting direction after a lift (the step before the first is a lift)
    lifted = torch.cat([pen.new_ones(bsz, 1), 1 - pen[:, :-1]], dim=1)  # (B, T)
    up_left = pen.new_tensor([-1.0, -1.0]) / math.sqrt(2)
    cos = (_unit(p2 - p0) * up_left).sum(-1)  # (B, T)
    ang = 10 * (torch.where(cos >= 0.5, cos, torch.zeros_like(cos)) * pen * lifted).mean()
    early = (1 - pen[:, : max(1, steps // 2)]).amin(dim=1).mean()
    out = rec["pos_out"].mean() + rec["win_out"].mean()
    terms = {"reg": reg, "smo": smo, "ang": ang, "early": early, "out": out}
    if target is not None:
        terms["attract"] = attraction(target, rec)
    return terms


def attraction(
    target: torch.Tensor, rec: dict[str, torch.Tensor], scale_px: float = 32.0
) -> torch.Tensor:
    """Mean distance from each step's end point to the nearest ink not yet drawn before it.

    A dense shaping term (ours, not the paper's): the image loss only reaches a stroke end a few
    pixels from ink, so an untrained model has little reason to travel along the glyph. Only
    the image is used (no stroke ground truth). Distances come from OpenCV, without gradient;
    the end point gets its gradient by bilinear sampling of the distance map.
    """
    import cv2

    ends = rec["end_px"]  # (B, T, 2) px
    before = rec["canvas_before"]  # (B, T, 1, H, W)
    bsz, steps = ends.shape[:2]
    h = target.shape[-1]
    undrawn = ((target.unsqueeze(1) > 0.5) & (before < 0.5)).numpy()  # (B, T, 1, H, W)
    maps = np.zeros((bsz, steps, h, h), np.float32)
    for b in range(bsz):
        for t in range(steps):
            u = undrawn[b, t, 0]
            if u.any():
                maps[b, t] = cv2.distanceTransform((~u).astype(np.uint8), cv2.DIST_L2, 3)
    dmap = torch.from_numpy(maps).view(bsz * steps, 1, h, h) / scale_px  # (B·T, 1, H, W)
    grid = (2 * ends / h - 1).view(bsz * steps, 1, 1, 2)  # (B·T, 1, 1, 2)
    d = F.grid_sample(dmap, grid, align_corners=False, padding_mode="border")  # (B·T, 1, 1, 1)
    return d.mean()


def ramp(step: int, total: int, top: float = 0.5) -> float:
    """λ rising linearly from 0 to ``top`` over training (the paper's λ1, λ2 schedules)."""
    return top * min(1.0, step / max(1, total))


def total_loss(
    img: torch.Tensor,
    terms: dict[str, torch.Tensor],
    phase: int,
    step: int,
    total: int,
    use_smo_ang: bool = True,
    attract: float = 1.0,
) -> tuple[torch.Tensor, dict[str, float]]:
    """Combine the image loss and the stroke terms with the phase's weights and schedules."""
    lam = ramp(step, total)
    if phase == 1:
        loss = img + lam * terms["reg"]
    else:
        loss = img + 0.5 * terms["reg"]
        if use_smo_ang:
            loss = loss + lam * (0.5 * terms["smo"] + terms["ang"])
    loss = loss + 0.1 * terms["early"] + 10 * terms["out"] + attract * terms.get("attract", 0.0)
    logs = {"loss": float(loss.detach()), "img": float(img.detach()), "lambda": lam}
    logs.update({k: float(v.detach()) for k, v in terms.items()})
    return loss, logs
