"""Analytic soft rasteriser for variable-width quadratic Béziers, on a small local patch.

Why analytic and not a neural renderer: no pretrained renderer can be downloaded, and training
one (the authors' Learning-to-Paint FCN, ~11 M parameters, 300 k steps) would eat the whole CPU
budget before the decomposer learns anything. A distance field is exact, has no parameters and
its gradients point the right way everywhere near the stroke.

How: the curve is sampled at ``n_samples`` values of t, giving a polyline; every patch pixel
takes its distance to each polyline segment (projection clamped to the segment), the radius is
interpolated linearly along t, and coverage is ``sigmoid((r - d) / sigma)``; the patch takes the
max over segments. Everything is one batched tensor expression, so the cost is
``B × P² × (n_samples - 1)`` and local support comes from rasterising on the window patch only
(the model pastes the patch into the canvas, see ``model.paste``).

Coordinates are window-relative: the patch spans [-1, 1] on both axes (x right, y down), pixel
centres at ``-1 + (2 i + 1) / P``. Radii are in the same units.

Measured on this machine (2 shared cores, torch 2.13 CPU, one thread, other jobs running),
``python -m calli.decompose.raster``: B = 16, P = 32, 10 samples: forward 5.6 ms, forward +
backward 10 ms; B = 128: 48 ms / 100 ms. The model uses 8 samples (7 segments), about 20% less.
Pasting the patch into the 128² canvas (``model.paste``, grid_sample) costs another ~5.5 ms
forward + backward at B = 16; one training iteration (B = 16, T = 24) is ~0.6–1.3 s depending
on the load. Gradient check (float64, central differences with step 1e-6, a 6 × 6 patch,
5 samples, all 8 parameters): max relative error 3e-10 against autograd, see
``tests/test_decompose_raster.py``. Gradient quality: the sigmoid edge gives a non-zero
gradient within ~3 σ of the stroke's edge (σ = 1 patch px in training), so a stroke far from
any ink is pulled by the coarse levels of the image pyramid and by the attraction term
(``losses``), not by this function; a stroke of zero length centred on a line gets zero
gradient along the line (a saddle), which is why the model starts with a common heading.
"""

from __future__ import annotations

import torch

from calli.geometry import quad_bezier


def bezier_points(
    p0: torch.Tensor, p1: torch.Tensor, p2: torch.Tensor, t: torch.Tensor
) -> torch.Tensor:
    """Points of B quadratic Béziers at S parameters: (B, 2) ×3, (S,) → (B, S, 2)."""
    t = t.view(1, -1, 1)  # (1, S, 1)
    return quad_bezier(p0.unsqueeze(1), p1.unsqueeze(1), p2.unsqueeze(1), t)  # (B, S, 2)


def pixel_grid(size: int, dtype=torch.float32) -> torch.Tensor:
    """Centres of a size² patch spanning [-1, 1]: (size², 2) as (x, y), row-major."""
    c = (torch.arange(size, dtype=dtype) * 2 + 1) / size - 1
    yy, xx = torch.meshgrid(c, c, indexing="ij")
    return torch.stack([xx.reshape(-1), yy.reshape(-1)], dim=-1)  # (P², 2)


def rasterise(
    p0: torch.Tensor,
    p1: torch.Tensor,
    p2: torch.Tensor,
    r0: torch.Tensor,
    r2: torch.Tensor,
    size: int = 32,
    n_samples: int = 10,
    sigma_px: float = 1.0,
) -> torch.Tensor:
    """Soft coverage of B strokes on a size² patch: points (B, 2), radii (B,) → (B, size, size).

    ``sigma_px`` is the edge softness in pixels of this patch; smaller is sharper (inference
    uses ~0.5 for crisp canvases, training 1.0 so that gradients reach a few pixels further).
    """
    bsz = p0.shape[0]
    t = torch.linspace(0, 1, n_samples, dtype=p0.dtype)
    pts = bezier_points(p0, p1, p2, t)  # (B, S, 2)
    rad = r0.unsqueeze(1) + (r2 - r0).unsqueeze(1) * t.unsqueeze(0)  # (B, S)
    a, b = pts[:, :-1], pts[:, 1:]  # (B, S-1, 2) segment ends
    ra, rb = rad[:, :-1], rad[:, 1:]  # (B, S-1)
    ab = b - a  # (B, S-1, 2)
    len2 = (ab * ab).sum(-1).clamp_min(1e-8)  # (B, S-1)
    grid = pixel_grid(size, p0.dtype)  # (P², 2)
    ap = grid.view(1, -1, 1, 2) - a.unsqueeze(1)  # (B, P², S-1, 2)
    u = ((ap * ab.unsqueeze(1)).sum(-1) / len2.unsqueeze(1)).clamp(0, 1)  # (B, P², S-1)
    diff = ap - u.unsqueeze(-1) * ab.unsqueeze(1)  # (B, P², S-1, 2)
    dist = torch.sqrt((diff * diff).sum(-1) + 1e-10)  # (B, P², S-1)
    r = ra.unsqueeze(1) + u * (rb - ra).unsqueeze(1)  # (B, P², S-1)
    sigma = 2.0 * sigma_px / size  # patch units per pixel × softness
    cov = torch.sigmoid((r - dist) / sigma)  # (B, P², S-1)
    return cov.amax(dim=-1).view(bsz, size, size)  # (B, P, P)


def _bench() -> None:
    """Time the rasteriser; the figures in the module docstring come from here."""
    import time

    torch.set_num_threads(1)
    for bsz in (16, 128):
        g = torch.Generator().manual_seed(0)
        args = [torch.rand(bsz, 2, generator=g) * 2 - 1 for _ in range(3)]
        rads = [torch.rand(bsz, generator=g) * 0.2 + 0.02 for _ in range(2)]
        for x in (*args, *rads):
            x.requires_grad_(True)
        for mode in ("fwd", "fwd+bwd"):
            n = 50
            t0 = time.perf_counter()
            for _ in range(n):
                out = rasterise(*args, *rads)
                if mode == "fwd+bwd":
                    out.sum().backward()
            ms = (time.perf_counter() - t0) / n * 1e3
            print(f"B={bsz} P=32 S=10 {mode}: {ms:.2f} ms")


if __name__ == "__main__":
    _bench()
