"""The soft rasteriser: gradients match finite differences, and coverage is where it should be."""

from __future__ import annotations

import torch

from calli.decompose.model import crop, paste
from calli.decompose.raster import rasterise


def _params():
    g = torch.Generator().manual_seed(3)
    p0 = torch.tensor([[-0.5, -0.2]], dtype=torch.float64)
    p1 = torch.tensor([[0.1, 0.6]], dtype=torch.float64)
    p2 = torch.tensor([[0.6, -0.1]], dtype=torch.float64)
    r0 = torch.tensor([0.25], dtype=torch.float64)
    r2 = torch.tensor([0.15], dtype=torch.float64)
    noise = [
        torch.randn(x.shape, generator=g, dtype=torch.float64) * 0.01 for x in (p0, p1, p2, r0, r2)
    ]
    return [(x + n).requires_grad_(True) for x, n in zip((p0, p1, p2, r0, r2), noise, strict=True)]


def test_gradcheck_tiny_patch():
    def f(p0, p1, p2, r0, r2):
        return rasterise(p0, p1, p2, r0, r2, size=6, n_samples=5, sigma_px=1.0)

    assert torch.autograd.gradcheck(f, tuple(_params()), eps=1e-6, atol=1e-6, rtol=1e-4)


def test_gradients_point_toward_ink():
    # a target dot to the right of the stroke: moving the stroke right must lower the loss
    p0, p1, p2, r0, r2 = (x.detach().float().requires_grad_(True) for x in _params())
    target = torch.zeros(1, 16, 16)
    target[0, 6:10, 13:16] = 1
    out = rasterise(p0, p1, p2, r0, r2, size=16)
    ((out - target) ** 2).sum().backward()
    assert p2.grad[0, 0] < 0  # descent moves the end point right (+x)


def test_coverage_shape_and_range():
    p = torch.zeros(2, 2)
    q = torch.tensor([[0.5, 0.0], [0.0, 0.5]])
    cov = rasterise(p, (p + q) / 2, q, torch.full((2,), 0.2), torch.full((2,), 0.2), size=32)
    assert cov.shape == (2, 32, 32)
    assert float(cov.min()) >= 0 and float(cov.max()) <= 1
    assert cov[0, 16, 20] > 0.9 and cov[0, 2, 2] < 0.01  # on the first stroke, far corner
    assert cov[1, 20, 16] > 0.9


def test_paste_inverts_crop():
    img = torch.zeros(1, 1, 64, 64)
    img[0, 0, 20:30, 34:40] = 1
    cursor, window = torch.tensor([[36.0, 25.0]]), torch.tensor([32.0])
    win = crop(img, cursor, window, 32)  # 1 window px = 1 canvas px
    back = paste(win, cursor, window, 64)
    assert torch.allclose(back[0, 0, 20:30, 34:40], img[0, 0, 20:30, 34:40], atol=1e-5)
