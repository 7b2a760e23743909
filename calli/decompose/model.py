"""The coarse decomposer: a windowed CNN-LSTM that draws one quadratic Bézier per step.

At each step the model looks at a window around the cursor (target and canvas, resampled to
``crop``²), at both images downscaled to ``crop``², and at cursor and coordinate planes; a small
CNN encodes these 8 channels, an LSTM cell carries the drawing so far, and a linear head emits
the stroke. The stroke is rasterised on a patch covering the window (``raster.rasterise``) and
pasted into the full canvas with ``affine_grid``/``grid_sample``, both differentiable, so the
image loss reaches the stroke geometry, its width and the window size.

Departures from the paper / the authors' code, all for a 2-core CPU budget:

- Working canvas 128² (the paper: 256² glyphs, 128² windows). Strokes are mapped back to the
  input's pixels by ``infer``.
- Encoder: 4 stride-2 conv3×3 + ReLU (8→32→64→128→128), FC 512→128, about 0.3 M parameters,
  instead of 13 conv layers with instance norm (8.8 M); a plain LSTM cell (256) instead of the
  HyperLSTM; the head reads [h, z] (a skip past the LSTM). Total 0.71 M parameters, 2.8 MB.
- Window inputs at ``crop`` = 32² instead of 128².
- Control point: start + a·chord + b·normal(chord), a ∈ (0.1, 0.9), |b| < 0.5, instead of the
  authors' per-axis interpolation between start and end, which cannot bend a horizontal or
  vertical chord. Either way the control point scales with the chord: with a free control
  point (we tried) the model learns hairpins that come back to where they started, since the
  cursor is detached and nothing rewards ending a stroke farther along the ink.
- Canvas accumulation by soft union ``1 - (1 - c)(1 - p·s)`` instead of a clipped sum, so
  overlapping ink keeps its gradient.
- The network's inputs are detached (as in the authors' code), and so is the cursor.
- A smallest half-width of 1 px and an initial heading (down-right) for every stroke: without
  them an untrained model collapses to dots (see ``raster``: zero-length strokes are saddles).

Coordinates: pixel-continuous, x right, y down, the canvas spans [0, canvas] and pixel i has
its centre at i + 0.5. Window-relative stroke coordinates span [-1, 1] across the window.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import nn

from calli.decompose.raster import rasterise


@dataclass(frozen=True)
class DecomposerConfig:
    """Every architecture setting; stored as JSON beside the weights so a checkpoint rebuilds."""

    canvas: int = 128  # working canvas side, px
    crop: int = 32  # side of each CNN input plane
    patch: int = 32  # side of the stroke patch rasterised per step
    n_samples: int = 8  # curve samples per Bézier in the rasteriser
    channels: tuple[int, ...] = (32, 64, 128, 128)  # stride-2 conv widths
    z_dim: int = 128  # image embedding fed to the LSTM
    hidden: int = 256  # LSTM units
    steps: int = 32  # T, steps per round (LSTM state is reset between rounds)
    init_window: float = 64.0  # first window side, px
    min_window: float = 16.0  # window side limits, px (the authors: 32 and the image, at 256)
    max_window: float = 128.0
    max_radius: float = 0.4  # largest end half-width, in window half-sides
    init_radius_px: float = 1.5  # start half-width of the first stroke, px
    min_radius_px: float = 1.0  # narrowest half-width, px: keeps an untrained model from vanishing
    sigma_px: float = 1.0  # rasteriser edge softness, patch px (training)

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str | dict) -> DecomposerConfig:
        from calli.settings import settings_from

        return settings_from(cls, text)


@dataclass
class State:
    """What carries over between steps. Tensors have batch first."""

    canvas: torch.Tensor  # (B, 1, H, W) soft ink in [0, 1]
    cursor: torch.Tensor  # (B, 2) px, (x, y); detached
    window: torch.Tensor  # (B,) px, window side (differentiable into the paste)
    radius: torch.Tensor  # (B,) px, half-width where the next stroke starts
    h: torch.Tensor  # (B, hidden)
    c: torch.Tensor  # (B, hidden)


def crop(img: torch.Tensor, cursor: torch.Tensor, window: torch.Tensor, size: int) -> torch.Tensor:
    """Resample the ``window``-px square around ``cursor`` to size²: (B, C, H, W) → (B, C, s, s)."""
    bsz, _, h, _ = img.shape
    theta = img.new_zeros(bsz, 2, 3)  # (B, 2, 3) output [-1,1] → input normalised coords
    theta[:, 0, 0] = window / h
    theta[:, 1, 1] = window / h
    theta[:, :, 2] = 2 * cursor / h - 1
    grid = F.affine_grid(
        theta, [bsz, img.shape[1], size, size], align_corners=False
    )  # (B, s, s, 2)
    return F.grid_sample(img, grid, align_corners=False, padding_mode="zeros")


def paste(
    patch: torch.Tensor, cursor: torch.Tensor, window: torch.Tensor, canvas: int
) -> torch.Tensor:
    """Place a window patch into a blank canvas: (B, 1, P, P) → (B, 1, canvas, canvas).

    The inverse map of ``crop``: canvas pixel X lands at window coordinate (X - cursor)/(window/2).
    """
    bsz = patch.shape[0]
    theta = patch.new_zeros(bsz, 2, 3)  # (B, 2, 3) canvas normalised → patch normalised
    theta[:, 0, 0] = canvas / window
    theta[:, 1, 1] = canvas / window
    theta[:, :, 2] = (canvas - 2 * cursor) / window.unsqueeze(1)
    grid = F.affine_grid(theta, [bsz, 1, canvas, canvas], align_corners=False)  # (B, H, W, 2)
    return F.grid_sample(patch, grid, align_corners=False, padding_mode="zeros")


class Decomposer(nn.Module):
    """CNN encoder → LSTM cell → stroke head; ``step`` draws one stroke, ``forward`` T strokes."""

    def __init__(self, cfg: DecomposerConfig):
        super().__init__()
        self.cfg = cfg
        layers: list[nn.Module] = []
        cin = 8
        for cout in cfg.channels:
            layers += [nn.Conv2d(cin, cout, 3, stride=2, padding=1), nn.ReLU(inplace=True)]
            cin = cout
        self.encoder = nn.Sequential(*layers)
        side = cfg.crop // 2 ** len(cfg.channels)
        self.fc = nn.Linear(cin * side * side, cfg.z_dim)
        self.lstm = nn.LSTMCell(cfg.z_dim + 4, cfg.hidden)
        # The head also sees z directly: the reactive part (where does the ink go from here?)
        # then need not pass through the LSTM's gates first, which speeds up early learning.
        self.head = nn.Linear(cfg.hidden + cfg.z_dim, 7)  # pen, end (2), control (2), width, scale
        coords = (torch.arange(cfg.crop, dtype=torch.float32) * 2 + 1) / cfg.crop - 1
        yy, xx = torch.meshgrid(coords, coords, indexing="ij")
        self.register_buffer("coord", torch.stack([xx, yy])[None], persistent=False)  # (1, 2, s, s)
        with torch.no_grad():
            # Start pen down, window ≈ constant, and strokes heading down-right. A stroke of
            # zero length centred on a line is a saddle (both ways along the line are equally
            # good, so the gradient is zero) and training stalls there drawing dots; a common
            # initial heading breaks the tie and the image loss then bends it onto the ink.
            self.head.weight.mul_(0.1)
            self.head.bias.copy_(torch.tensor([2.0, 0.5, 0.5, 0, 0, -1.0, 0.7]))

    def initial_state(self, cursor: torch.Tensor, canvas: torch.Tensor | None = None) -> State:
        cfg, bsz = self.cfg, cursor.shape[0]
        if canvas is None:
            canvas = cursor.new_zeros(bsz, 1, cfg.canvas, cfg.canvas)
        return State(
            canvas=canvas,
            cursor=cursor.detach(),
            window=cursor.new_full((bsz,), cfg.init_window),
            radius=cursor.new_full((bsz,), cfg.init_radius_px),
            h=cursor.new_zeros(bsz, cfg.hidden),
            c=cursor.new_zeros(bsz, cfg.hidden),
        )

    def observe(self, target: torch.Tensor, target_small: torch.Tensor, st: State) -> torch.Tensor:
        """The 8 detached input planes: (B, 8, s, s)."""
        cfg = self.cfg
        canvas = st.canvas.detach()
        win = st.window.detach()
        both = torch.cat([target, canvas], dim=1)  # (B, 2, H, W)
        local = crop(both, st.cursor, win, cfg.crop)  # (B, 2, s, s)
        glob = torch.cat([target_small, F.adaptive_avg_pool2d(canvas, cfg.crop)], 1)  # (B, 2, s, s)
        bsz = target.shape[0]
        cur = (2 * st.cursor / cfg.canvas - 1).view(bsz, 2, 1, 1).expand(-1, -1, cfg.crop, cfg.crop)
        coord = self.coord.expand(bsz, -1, -1, -1)  # (B, 2, s, s)
        return torch.cat([local, glob, cur, coord], dim=1) * 2 - 1  # (B, 8, s, s), like [-1, 1]

    def step(
        self,
        target: torch.Tensor,
        target_small: torch.Tensor,
        st: State,
        sigma_px: float | None = None,
        pen_floor: float = 0.0,
        render: bool = True,
    ):
        """One stroke. Returns (new State, dict of per-step outputs for the losses and inference).

        With ``render=False`` the canvas is left as it is (inference draws with a hard pen).

        ``pen_floor`` > 0 mixes the pen toward down for rendering (a training warm-up: the
        geometry learns to follow the ink before the pen may learn to lift).
        """
        cfg = self.cfg
        bsz = target.shape[0]
        x = self.encoder(self.observe(target, target_small, st))  # (B, C, s/16, s/16)
        z = F.relu(self.fc(x.flatten(1)))  # (B, z_dim)
        win = st.window
        extra = torch.stack(
            [
                2 * st.cursor[:, 0] / cfg.canvas - 1,
                2 * st.cursor[:, 1] / cfg.canvas - 1,
                (2 * st.radius / win).detach(),
                (win / cfg.canvas).detach(),
            ],
            dim=1,
        )  # (B, 4)
        h, c = self.lstm(torch.cat([z, extra], 1), (st.h, st.c))  # (B, hidden) ×2
        out = self.head(torch.cat([h, z], 1))  # (B, 7)
        pen = torch.sigmoid(out[:, 0])  # (B,) probability that the pen is down
        p0 = out.new_zeros(bsz, 2)  # (B, 2) the window centre
        p2 = torch.tanh(out[:, 1:3])  # (B, 2)
        chord = p2 - p0  # (B, 2)
        normal = torch.stack([-chord[:, 1], chord[:, 0]], dim=1)  # (B, 2), |normal| = |chord|
        along = 0.5 + 0.4 * torch.tanh(out[:, 3:4])  # (B, 1) in (0.1, 0.9)
        bend = 0.5 * torch.tanh(out[:, 4:5])  # (B, 1)
        p1 = p0 + along * chord + bend * normal  # (B, 2)
        r2 = (
            cfg.max_radius * torch.sigmoid(out[:, 5]) + 2 * cfg.min_radius_px / win.detach()
        )  # (B,)
        r0 = 2 * st.radius / win  # (B,) previous end half-width, in this window's units
        canvas = st.canvas
        if render:
            stroke = rasterise(
                p0, p1, p2, r0, r2, cfg.patch, cfg.n_samples, sigma_px or cfg.sigma_px
            )
            drawn = pen_floor + (1 - pen_floor) * pen  # (B,)
            ink = paste(
                (drawn.view(-1, 1, 1) * stroke).unsqueeze(1), st.cursor, win, cfg.canvas
            )  # (B, 1, H, W)
            canvas = 1 - (1 - st.canvas) * (1 - ink)
        moved = st.cursor + p2 * (win / 2).unsqueeze(1)  # (B, 2) px, before clipping
        pos_out = (F.relu(-moved) + F.relu(moved - cfg.canvas)).sum(1) / cfg.canvas  # (B,)
        cursor = moved.detach().clamp(0, cfg.canvas)
        want = 2 * torch.sigmoid(out[:, 6]) * win  # (B,) next window side before clipping
        win_out = (
            F.relu(want - cfg.max_window) / cfg.max_window
            + F.relu(cfg.min_window - want) / cfg.min_window
        )
        new_win = want.clamp(cfg.min_window, cfg.max_window)
        radius_px = r2 * win / 2  # (B,)
        new = State(canvas, cursor, new_win, radius_px, h, c)
        rec = {
            "pen": pen,
            "p0": p0,
            "p1": p1,
            "p2": p2,
            "pos_out": pos_out,
            "win_out": win_out,
            "cursor": st.cursor,
            "end_px": moved,  # differentiable through p2: the shaping term pulls it onto ink
            "canvas_before": st.canvas.detach(),
            "window": win,
            "r0_px": st.radius,
            "r2_px": radius_px,
        }
        return new, rec

    def forward(
        self,
        target: torch.Tensor,
        cursor: torch.Tensor,
        steps: int | None = None,
        pen_floor: float = 0.0,
    ):
        """Draw ``steps`` strokes from ``cursor`` over ``target`` (B, 1, H, W): canvas, records."""
        target_small = F.adaptive_avg_pool2d(target, self.cfg.crop)  # (B, 1, s, s)
        st = self.initial_state(cursor)
        recs = []
        for _ in range(steps or self.cfg.steps):
            st, rec = self.step(target, target_small, st, pen_floor=pen_floor)
            recs.append(rec)
        out = {k: torch.stack([r[k] for r in recs], dim=1) for k in recs[0]}  # each (B, T, ...)
        return st.canvas, out


def n_params(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
