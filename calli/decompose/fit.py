"""Fit strokes to their glyph: move centrelines onto the ink's axis, then optimise the picture.

Ours, not the paper's. A decomposer decides which strokes there are and in which order; where
exactly each one runs and how wide it is can be read off the image itself. Two steps, both
unsupervised (the glyph image is the only input):

``snap_to_axis``
    Each centreline sample moves along its normal to the nearest ridge of the glyph's distance
    transform (the medial axis), the offsets are smoothed along the stroke, samples off the ink
    at either end are dropped, free ends are continued to the ink's edge, and the polyline is
    refitted with widths 2·DT (:func:`calli.decompose.skeleton.fit`).
``fit_strokes``
    Test-time optimisation: every knot, control point and knot width of the strokes is moved by
    Adam to minimise the squared difference between a soft rendering and the glyph, with a small
    pull toward the start. The rendering is the same variable-width sweep that
    :func:`calli.render.ink` draws, as a signed distance field with a sigmoid edge
    (``sigma_px``), evaluated only in a band of ``BAND_PX`` around each segment's edge: pixels
    deeper inside any stroke are fixed at full ink, and pixels farther out have no gradient.
    The band is recomputed every ``REFRESH`` iterations, which keeps the cost proportional to
    the strokes' outline rather than their area.

On the 200-glyph benchmark (``calli bench``) the fit takes the model's Chamfer distance from
1.05 to 0.80 px (IoU 0.913 → 0.933) and the skeleton's from 1.13 to 0.66 px (IoU 0.906 →
0.944), for ~55 ms per glyph on one thread. Strokes keep their number and order.

Coordinates are the mask's continuous px: pixel (i, j) has its centre at (j + 0.5, i + 0.5).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch

from calli.formats import Segment, Stroke, Strokes
from calli.geometry import sample_stroke

ITERS = 8  # Adam steps
LR_PX = 0.5  # Adam's step size at the start, px
LR_END = 0.2  # ... and at the last iteration (linear in between)
SIGMA_PX = 0.7  # edge softness of the soft rendering, px
BAND_PX = 3.0  # the band around each edge where pixels are evaluated, px
REFRESH = 5  # iterations between recomputing the band
SAMPLES = 5  # points per segment in the soft rendering (the polyline it sweeps)
PULL = 0.0025  # weight of the pull toward the starting points
SNAP_REACH = 1.5  # snap: search the normal this many half-widths (at least 3 px) each way
SNAP_MAX_PX = 8.0  # snap: never farther than this
SNAP_SMOOTH = 5  # snap: moving average of the offsets along the stroke, samples


# --------------------------------------------------------------------------- snap


def snap_to_axis(stroke: Stroke, mask: np.ndarray, dt: np.ndarray) -> Stroke | None:
    """The stroke moved onto the glyph's medial axis and refitted; None when it misses the ink.

    ``mask`` (H, W) bool ink, ``dt`` its Euclidean distance transform (px).
    """
    from scipy.ndimage import map_coordinates, uniform_filter1d

    from calli.decompose.polyline import extend_to_edge, fit_polyline

    xyw = sample_stroke(stroke, step_px=1.0)
    pts = xyw[:, :2].astype(float) - 0.5  # pixel indices, as the skeleton code works
    if len(pts) < 2:
        return None
    tan = np.gradient(uniform_filter1d(pts, 5, axis=0, mode="nearest"), axis=0)
    tan /= np.maximum(np.linalg.norm(tan, axis=1, keepdims=True), 1e-9)
    nrm = np.stack([-tan[:, 1], tan[:, 0]], 1)  # (N, 2)
    offs = np.arange(-SNAP_MAX_PX, SNAP_MAX_PX + 0.01, 0.5)  # (K,)
    cand = pts[:, None, :] + offs[None, :, None] * nrm[:, None, :]  # (N, K, 2)
    val = map_coordinates(
        dt, [cand[..., 1].ravel(), cand[..., 0].ravel()], order=1, mode="constant"
    ).reshape(cand.shape[:2])  # (N, K)
    reach = np.maximum(np.maximum(xyw[:, 2] / 2, 2.0), 3.0) * SNAP_REACH  # (N,)
    score = np.where(np.abs(offs)[None] <= reach[:, None], val - 0.05 * np.abs(offs), -np.inf)
    best = np.where(val.max(1) > 0, offs[np.argmax(score, 1)], 0.0)
    best = uniform_filter1d(best, SNAP_SMOOTH, mode="nearest")
    q = pts + best[:, None] * nrm
    on = map_coordinates(mask.astype(np.float32), [q[:, 1], q[:, 0]], order=0, mode="constant")
    on = on > 0
    if on.sum() < 2:
        return None
    q = q[int(np.argmax(on)) : len(on) - int(np.argmax(on[::-1]))]
    r0 = float(map_coordinates(dt, [[q[0, 1]], [q[0, 0]]], order=1)[0])
    r1 = float(map_coordinates(dt, [[q[-1, 1]], [q[-1, 0]]], order=1)[0])
    q = extend_to_edge(extend_to_edge(q, mask, True, r0), mask, False, r1)
    fitted = fit_polyline(q, dt)
    return Stroke(
        tuple(
            replace(
                g,
                p0=(g.p0[0] + 0.5, g.p0[1] + 0.5),
                p1=(g.p1[0] + 0.5, g.p1[1] + 0.5),
                p2=(g.p2[0] + 0.5, g.p2[1] + 0.5),
            )
            for g in fitted.segments
        )
    )


# --------------------------------------------------------------------------- optimise


def _curve(knots, ctrl, radii, a, b, t):
    """Sample every segment: (N, S, 2) points and (N, S) radii."""
    p0, p2 = knots[a], knots[b]  # (N, 2)
    r0, r2 = radii[a].clamp_min(0.5), radii[b].clamp_min(0.5)  # (N,)
    tt = t.view(1, -1, 1)
    pts = (1 - tt) ** 2 * p0[:, None] + 2 * (1 - tt) * tt * ctrl[:, None] + tt**2 * p2[:, None]
    return pts, r0[:, None] + (r2 - r0)[:, None] * t[None]


def nearest_piece(
    pts: torch.Tensor, rad: torch.Tensor, seg: torch.Tensor, px: torch.Tensor, py: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """For M (segment, pixel) pairs: radius − distance to the segment's swept centreline, and
    which of its S-1 pieces is nearest: (M,), (M,).

    Positive inside the stroke. ``pts`` (N, S, 2), ``rad`` (N, S); ``seg`` (M,) segment index,
    ``px``, ``py`` (M,) pixel centres.
    """
    a, b = pts[seg, :-1], pts[seg, 1:]  # (M, S-1, 2)
    ra, rb = rad[seg, :-1], rad[seg, 1:]
    ax, ay = a[..., 0], a[..., 1]
    abx, aby = b[..., 0] - ax, b[..., 1] - ay
    apx, apy = px[:, None] - ax, py[:, None] - ay
    u = ((apx * abx + apy * aby) / (abx * abx + aby * aby).clamp_min(1e-6)).clamp(0, 1)
    dx, dy = apx - u * abx, apy - u * aby
    sd, piece = (ra + u * (rb - ra) - (dx * dx + dy * dy + 1e-8).sqrt()).max(-1)
    return sd, piece


def signed_distance(
    pts: torch.Tensor, rad: torch.Tensor, seg: torch.Tensor, px: torch.Tensor, py: torch.Tensor
) -> torch.Tensor:
    """Radius − distance to the swept centreline for M (segment, pixel) pairs (M,): see
    :func:`nearest_piece`."""
    return nearest_piece(pts, rad, seg, px, py)[0]


def piece_distance(
    pts: torch.Tensor,
    rad: torch.Tensor,
    seg: torch.Tensor,
    piece: torch.Tensor,
    px: torch.Tensor,
    py: torch.Tensor,
) -> torch.Tensor:
    """Radius − distance to one given piece of each pair's segment (M,): differentiable.

    Between two refreshes of the band the piece nearest a pixel is taken as fixed, so each
    iteration differentiates through one piece per pair instead of all S-1 of them.
    """
    a, b = pts[seg, piece], pts[seg, piece + 1]  # (M, 2)
    ra, rb = rad[seg, piece], rad[seg, piece + 1]  # (M,)
    abx, aby = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    apx, apy = px - a[:, 0], py - a[:, 1]
    u = ((apx * abx + apy * aby) / (abx * abx + aby * aby).clamp_min(1e-6)).clamp(0, 1)
    dx, dy = apx - u * abx, apy - u * aby
    return ra + u * (rb - ra) - (dx * dx + dy * dy + 1e-8).sqrt()


def _pairs(pts, rad, h: int, w: int, margin: float):
    """Every (segment, pixel) pair within the segment's box grown by ``margin``: ragged, flat."""
    lo = (pts.amin(1) - rad.amax(1, keepdim=True) - margin).floor().long()  # (N, 2)
    hi = (pts.amax(1) + rad.amax(1, keepdim=True) + margin).ceil().long()
    lo = torch.maximum(lo, torch.zeros_like(lo))
    hi = torch.minimum(hi, torch.tensor([w - 1, h - 1]))
    bw, bh = (hi[:, 0] - lo[:, 0] + 1).clamp_min(0), (hi[:, 1] - lo[:, 1] + 1).clamp_min(0)
    n = bw * bh  # (N,)
    seg = torch.repeat_interleave(torch.arange(len(n)), n)  # (M,)
    start = torch.cumsum(n, 0) - n
    local = torch.arange(int(n.sum())) - start[seg]
    x = lo[seg, 0] + local % bw[seg]
    y = lo[seg, 1] + local // bw[seg]
    return seg, x, y


def _flatten(strokes: Strokes):
    knots, widths, ctrl, seg_a = [], [], [], []
    for st in strokes.strokes:
        knots.append(st.segments[0].p0)
        widths.append(st.segments[0].w0)
        for g in st.segments:
            seg_a.append(len(knots) - 1)
            ctrl.append(g.p1)
            knots.append(g.p2)
            widths.append(g.w1)
    return knots, widths, ctrl, seg_a


def _adam_step(params, grads, moments, step: int, lr: float, b1=0.9, b2=0.999, eps=1e-8) -> None:
    """One Adam update in place (Kingma & Ba). Written out because constructing
    ``torch.optim.Adam`` imports torch._dynamo, ~0.9 s of a one-glyph CLI call."""
    with torch.no_grad():
        for p, g, (m, v) in zip(params, grads, moments, strict=True):
            m.mul_(b1).add_(g, alpha=1 - b1)
            v.mul_(b2).addcmul_(g, g, value=1 - b2)
            den = (v / (1 - b2**step)).sqrt_().add_(eps)
            p.addcdiv_(m, den, value=-lr / (1 - b1**step))


def fit_strokes(strokes: Strokes, mask: np.ndarray, iters: int = ITERS) -> Strokes:
    """The strokes' geometry optimised against the boolean ink ``mask`` (H, W) in their px.

    A segment's start is taken to be the previous segment's end within a stroke (calli's
    strokes are continuous), so strokes stay unbroken. Number and order are kept. Runs on one
    torch thread: the tensors are small, and a second thread only adds contention (two batch
    workers with two threads each ran ten times slower).
    """
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _fit(strokes, mask, iters)
    finally:
        torch.set_num_threads(before)


def _fit(strokes: Strokes, mask: np.ndarray, iters: int) -> Strokes:
    knots, widths, ctrl, seg_a = _flatten(strokes)
    if not ctrl or iters <= 0:
        return strokes
    h, w = mask.shape
    target = torch.from_numpy(mask.astype(np.float32)).view(-1)  # (H·W,)
    k0 = torch.tensor(knots, dtype=torch.float32)  # (K, 2)
    c0 = torch.tensor(ctrl, dtype=torch.float32)  # (N, 2)
    kk, cc = k0.clone().requires_grad_(), c0.clone().requires_grad_()
    rr = (torch.tensor(widths, dtype=torch.float32) / 2).requires_grad_()  # (K,) radii
    a = torch.tensor(seg_a)
    b = a + 1
    params = [kk, rr, cc]
    moments = [(torch.zeros_like(p), torch.zeros_like(p)) for p in params]
    t = torch.linspace(0, 1, SAMPLES)
    ones = torch.ones(h * w)
    for it in range(iters):
        pts, rad = _curve(kk, cc, rr, a, b, t)
        if it % REFRESH == 0:
            with torch.no_grad():
                seg_all, x_all, y_all = _pairs(pts, rad, h, w, BAND_PX)
                sd, piece_all = nearest_piece(pts, rad, seg_all, x_all + 0.5, y_all + 0.5)
                flat_all = y_all * w + x_all
                solid = torch.zeros(h * w, dtype=torch.bool)
                solid[flat_all[sd > BAND_PX]] = True
                keep = (sd.abs() <= BAND_PX) & ~solid[flat_all]
                seg, flat, piece = seg_all[keep], flat_all[keep], piece_all[keep]
                px, py = x_all[keep] + 0.5, y_all[keep] + 0.5
        cov = torch.sigmoid(piece_distance(pts, rad, seg, piece, px, py) / SIGMA_PX)  # (M,)
        log_free = torch.zeros(h * w).index_add(0, flat, torch.log1p(-cov.clamp(max=1 - 1e-4)))
        union = torch.where(solid, ones, 1 - torch.exp(log_free))
        pull = ((kk - k0) ** 2).mean() + ((cc - c0) ** 2).mean()
        loss = (union - target).pow(2).sum() / (h * w) + PULL * pull
        grads = torch.autograd.grad(loss, params)
        lr = LR_PX + (LR_END - LR_PX) * it / max(iters - 1, 1)
        _adam_step(params, grads, moments, it + 1, lr)
    kn, cn, rn = kk.detach().numpy(), cc.detach().numpy(), rr.detach().clamp_min(0.5).numpy()
    out, i = [], 0
    for st in strokes.strokes:
        segs = []
        for _ in st.segments:
            ia, ib = int(a[i]), int(b[i])
            segs.append(
                Segment(
                    (float(kn[ia, 0]), float(kn[ia, 1])),
                    (float(cn[i, 0]), float(cn[i, 1])),
                    (float(kn[ib, 0]), float(kn[ib, 1])),
                    float(2 * rn[ia]),
                    float(2 * rn[ib]),
                )
            )
            i += 1
        out.append(Stroke(tuple(segs)))
    return replace(strokes, strokes=tuple(out))
