"""StrokeWriter: an agent writes one coarse stroke with a tool, pose by pose (CalliEnv's core).

Stage 2 of CalliRewrite (§III-B). The coarse strokes are sampled into points P_i; at every
step the agent places the tool at P_i + offset and the tool's footprint is stamped on a local
canvas. Nothing here imports tianshou: the env is usable with any RL library.

Episode = one stroke (not one glyph, as the authors did). Why: with the authors' whole-glyph
episodes of several hundred steps and γ = 0.9, the terminal IoU reward is discounted to nothing
before it reaches the first strokes (0.9^100 ≈ 3e-5), so early strokes learn from shaping
alone. A stroke has 5–60 points, so with γ = 0.95 the IoU signal reaches every step, episodes
are many and short (better for a replay buffer mixed over glyphs), and a policy trained on
strokes generalises to any glyph. What the IoU measures is the ``scope``:

- ``"territory"``: the stroke's *territory*, the glyph pixels closer to this stroke's
  centreline than to any other coarse stroke's;
- ``"glyph"``: the whole glyph inside the stroke's window, with the other strokes already
  written by the zero action (their ink is computed once per glyph). This is the stroke's
  marginal share of what the benchmark measures. The territory IoU is not: covering its own
  pixels that a neighbour inks anyway counts there, so a fude policy that raised held-out
  territory IoU from 0.884 to 0.892 lowered the glyph IoU from 0.905 to 0.897.

State (14 floats, all in [-1, 1]): the paper's (h, r, l, θ, ρ, δx, δy, vx, vy), then what
the residual action and the tool need:
    h      progress along the stroke of the point about to be written, i / (N - 1);
    r      contour distance at the last placed position (the authors' r), capped by the tool
           and divided by that cap (brush/fude: the pressed size; marker: half its long side);
    l      tool length of the last pose over its largest value (brush tip length, fude
           semi-major axis; the rigid marker: 1);
    θ      last tool angle relative to the stroke direction at the next point, wrapped, / 180°:
           relative, because the footprint's width across the motion depends only on that;
    ρ      curvature at the next point: sin(turn / 2) of the polyline there, signed (positive
           when the stroke turns toward +δ_across, so that a policy knows which side of a
           corner is outside), 0 at stroke ends (h tells those);
    δx,δy  the previous action's offset (the raw action, along and across the stroke);
    vx,vy  unit direction of the stroke at the next point, (P_{i+1} - P_{i-1}) normalised;
    w      half the width the coarse stroke asks at the next point over the cap, minus 1
           (clipped to [-1, 1]: above 0 the stroke is wider than the tool can write);
    d      contour distance at the next coarse point over the cap (is the point on the ink);
    lag    the unrefined angle at the next point less the last angle, wrapped, / 180° (the
           fude's angle lag; for the marker, the turn the width asks; 0 for the brush);
    δr,δθ  the previous action's size and angle offsets (0 where the tool has none).

Action (Box [-1, 1]), a *residual* from the unrefined pose (calli.utensils.poses_along of the
same points), so that the zero action writes exactly the unrefined trajectory for every tool:
(δ_along, δ_across) × ``max_offset`` · W, an offset of P_i in the stroke's frame (a policy is
then rotation-invariant); for tools whose size follows pressure (brush, fude), δr ×
``size_offset`` · W added to the coarse size; for tools whose angle the wrist sets (fude,
marker), δθ × the tool's ``residual_turn_deg`` added to the unrefined angle.

Rewards, per step t of a T-point stroke (the paper's eq. 1–3, with the sum split over steps):
    shape    R_ada / T, where for h in [0.2, 0.8]
             R_ada = -sqrt(1/ρ_t) · |1/ρ_t - 1/ρ_{t-1}|, ρ = r / r_cap (the width-smoothness
             term in dimensionless units), and at the ends R_ada = (o_in - o_out) / o_tool,
             o_* counted over the pixels of this step's footprint;
    IoU      80 · IoU(I', I) in the scope. With ``dense_iou`` (default) it is paid as
             80 · (IoU_t - IoU_{t-1}) every step, a potential-based shaping whose undiscounted
             sum is exactly the terminal 80 · IoU; with ``dense_iou=False`` it is paid once, at
             the end, as in the paper.
Territory IoU is |I' ∩ T| / (|T| + |I' \\ G|): ink on other strokes' glyph pixels is neither
rewarded nor penalised, ink outside the glyph is. Glyph IoU is (|O ∩ G| + |I' ∩ G \\ O|) /
(|O ∪ G| + |I' \\ (G ∪ O)|) over the window, O the other strokes' ink; it starts above 0, so
the dense increments sum to 80 · (IoU − IoU_0), the terminal reward less a constant per stroke.

r comes from the distance to the glyph contour, the cheap equivalent (cv2.distanceTransform of
the mask, bilinear) of the authors' pointPolygonTest, capped by the tool. Stamping uses the
foundation tool models (calli.utensils) and draws, exactly as calli.render does, each footprint
plus the convex hull of consecutive footprints on a 4× supersampled grid, a pixel counting as ink
when at least half covered, inside a window around the stroke only. (A plain 1× fill marks every
pixel the polygon touches: 5% more ink than the render, which taught policies to thin strokes.)
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np

from calli.formats import Strokes
from calli.refine.glyphs import (
    Glyph,
    bilinear,
    directions,
    synthetic_glyphs,
)
from calli.utensils import Utensil, get_tool, poses_along, wrap_deg

OBS_DIM = 14
#: Version of the state's meaning; 2: signed curvature; 3: residual action from the unrefined
#: pose and the state's w, d, lag, δr, δθ. A policy card records the one it saw.
OBS_VERSION = 3
IOU_SCALE = 80.0
_SHIFT = 4
_ONE = 1 << _SHIFT
_SS = 4  # supersampling, as calli.render


def action_dim(tool: str | Utensil) -> int:
    """2 offsets, plus a size offset for tools pressed harder or lighter, plus an angle offset
    for tools whose angle the wrist sets."""
    t = get_tool(tool) if isinstance(tool, str) else tool
    return 2 + int(t.has_size) + int(t.controls_theta)


def r_cap_px(tool: Utensil, canvas_w: float) -> float:
    """The largest contour distance the tool can fill: its size cap (marker: half its length)."""
    return tool.cap_px(canvas_w)


class StrokeWriter:
    """One stroke of one glyph at a time, written pose by pose; see the module docstring for
    state, action and rewards. No RL library here: calli.refine.env wraps it for gymnasium,
    and refinement uses it as it is (``start``, then ``step`` until terminated).

    ``glyphs`` are coarse Strokes carrying their glyph image; None gives synthetic glyphs
    (random Béziers and perturbed coarse strokes), enough for tests.
    """

    def __init__(
        self,
        tool: str = "brush",
        glyphs: Sequence[Strokes] | None = None,
        *,
        max_offset: float = 0.025,
        size_offset: float = 0.01,
        step_px: float | None = None,
        extend: int = 0,
        dense_iou: bool = True,
        scope: str = "territory",
        n_synthetic: int = 16,
        synthetic_seed: int = 0,
    ) -> None:
        self.tool: Utensil = get_tool(tool)
        if glyphs is None:
            glyphs = synthetic_glyphs(n_synthetic, seed=synthetic_seed)
        self.glyphs = [
            g if isinstance(g, Glyph) else Glyph.from_strokes(g, step_px, extend) for g in glyphs
        ]
        self.glyphs = [g for g in self.glyphs if g.points]
        if not self.glyphs:
            raise ValueError("no glyph with strokes to train on")
        if scope not in ("territory", "glyph"):
            raise ValueError(f"scope is 'territory' or 'glyph', not {scope!r}")
        self.max_offset = max_offset
        self.size_offset = size_offset
        self.dense_iou = dense_iou
        self.scope = scope
        self.ctx_key = (self.tool.name, max_offset, size_offset)
        self.act_dim = action_dim(self.tool)
        self.poses: np.ndarray = np.zeros((0, 4))
        if scope == "glyph":  # once per glyph object: the envs of a run share their glyphs
            for g in self.glyphs:
                if self.ctx_key not in g.context:
                    g.context[self.ctx_key] = self._context(g)

    # ------------------------------------------------------------------ episode set-up

    def start(self, glyph: int, stroke: int) -> np.ndarray:
        """Begin writing stroke ``stroke`` of glyph ``glyph``; the first observation."""
        self._start(self.glyphs[glyph], stroke)
        return self._obs()

    def _begin(self, g: Glyph, k: int) -> None:
        """The episode's points and pose state: everything the state and ``place`` read."""
        self.g, self.k = g, k
        w = g.canvas_w
        self.P = g.points[k]
        self.V, self.RHO = directions(self.P)
        self.cap = r_cap_px(self.tool, w)
        self.off_px = self.max_offset * w
        self.size_px = self.size_offset * w
        widths = g.widths[k] if g.widths else np.zeros(len(self.P))
        self.W = widths
        self.base = poses_along(self.tool, np.column_stack([self.P, widths]), w)
        self.i = 0
        self.prev_act = np.zeros((self.act_dim,), np.float32)
        self.r = min(bilinear(g.dist, *self.P[0]), self.cap)
        self.size = float(self.base[0, 2])
        self.theta = float(self.base[0, 3])
        self.poses = np.zeros((len(self.P), 4))

    def _start(self, g: Glyph, k: int) -> None:
        self._begin(g, k)
        w = g.canvas_w
        # The window holds every footprint this stroke can stamp.
        reach = self.off_px + self._reach_px(w) + 2
        h_img, w_img = g.mask.shape
        x0 = max(int(self.P[:, 0].min() - reach), 0)
        y0 = max(int(self.P[:, 1].min() - reach), 0)
        x1 = min(int(self.P[:, 0].max() + reach) + 1, w_img)
        y1 = min(int(self.P[:, 1].max() + reach) + 1, h_img)
        self.x0, self.y0 = x0, y0
        self.G = g.mask[y0:y1, x0:x1]
        if self.scope == "glyph" and self.ctx_key in g.context:
            count, own = g.context[self.ctx_key]
            others = count[y0:y1, x0:x1] > own[k]  # the other strokes' zero-action ink
            self.T = self.G & ~others  # glyph pixels left for this stroke
            self.free = ~others  # new ink elsewhere adds nothing to the union
            self.a0 = int((others & self.G).sum())
            self.u0 = max(int((others | self.G).sum()), 1)
        else:
            self.T = g.territory[y0:y1, x0:x1] == k
            self.free = np.ones(self.G.shape, bool)
            self.a0, self.u0 = 0, max(int(self.T.sum()), 1)
        self.ink = np.zeros(self.G.shape, bool)
        self.ink4 = np.zeros((self.G.shape[0] * _SS, self.G.shape[1] * _SS), np.uint8)
        self.n_hit = 0  # |I' ∩ T|
        self.n_out = 0  # |I' \ G|, where free
        self.prev_poly: np.ndarray | None = None

    def follow(self, glyph: int, stroke: int, act) -> np.ndarray:
        """The poses (N, 4) that ``act(obs) -> action`` writes stroke ``stroke`` of glyph
        ``glyph`` with, stamping nothing: the state never reads the ink, so these are the
        poses ``start`` and ``step`` would place, at a fraction of the cost (no reward)."""
        self._begin(self.glyphs[glyph], stroke)
        while self.i < len(self.P):
            action = act(self._obs())
            x, y, size, theta, r = self.place(action)
            self.poses[self.i] = (x, y, size, theta)
            self.r, self.size, self.theta = r, size, theta
            self.prev_act = np.clip(np.asarray(action, np.float32), -1, 1)
            self.i += 1
        return self.poses

    def _reach_px(self, w: float) -> float:
        return self.tool.reach_px(self.cap, w)

    def _length_ratio(self, r: float) -> float:
        return self.tool.length_ratio(r, self.cap, self.g.canvas_w)

    def _obs(self) -> np.ndarray:
        n = len(self.P)
        j = min(self.i, n - 1)
        v = self.V[j]
        rel = wrap_deg(self.theta - math.degrees(math.atan2(v[1], v[0]))) / 180.0
        lag = wrap_deg(self.base[j, 3] - self.theta) / 180.0 if self.tool.controls_theta else 0.0
        d = self._split(self.prev_act)
        x, y = self.P[j].tolist()
        state = [
            j / max(n - 1, 1),
            self.r / self.cap,
            self._length_ratio(self.size),
            rel,
            float(self.RHO[j]),
            d[0],
            d[1],
            float(v[0]),
            float(v[1]),
            float(self.W[j]) / 2 / self.cap - 1.0,
            bilinear(self.g.dist, x, y) / self.cap,
            lag,
            d[2],
            d[3],
        ]
        # clipped before the float32 rounding: the same values as np.clip after it
        return np.array([min(max(s, -1.0), 1.0) for s in state], np.float32)

    def _split(self, action: np.ndarray) -> tuple[float, float, float, float]:
        """(δ_along, δ_across, δr, δθ) of an action, 0 where the tool has no such dimension."""
        # np.clip's values, without its overhead (an action is split at every step)
        a = [min(max(v, -1.0), 1.0) for v in np.asarray(action, dtype=float).tolist()]
        k = 2
        dr = dt = 0.0
        if self.tool.has_size:
            dr, k = a[k], k + 1
        if self.tool.controls_theta:
            dt = a[k]
        return a[0], a[1], dr, dt

    # ------------------------------------------------------------------ one step

    def place(self, action: np.ndarray) -> np.ndarray:
        """The pose (x, y, size, θ, r) the action gives at the current point (no stamping): the
        unrefined pose moved by the residual action; r is the contour distance there."""
        da, dx, dr, dt = self._split(action)
        bx, by, bsize, btheta = self.base[self.i].tolist()
        vx, vy = self.V[self.i].tolist()
        # the offset (da·v + dx·n) · off_px with n = (−v_y, v_x), coordinate by coordinate
        x = bx + self.off_px * (da * vx + dx * -vy)
        y = by + self.off_px * (da * vy + dx * vx)
        r = min(bilinear(self.g.dist, x, y), self.cap)
        size = min(max(bsize + dr * self.size_px, 0.5), self.cap) if dr else bsize
        theta = float(wrap_deg(btheta + dt * self.tool.residual_turn_deg)) if dt else btheta
        return np.array([x, y, size, theta, r])

    def step(self, action) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Write the current point with ``action``: (obs, reward, terminated, False, info)."""
        x, y, size, theta, r = self.place(action)
        iou_before = self.iou
        reward = self._stamp(x, y, size, theta, r)
        self.prev_act = np.clip(np.asarray(action, np.float32), -1, 1)
        terminated = self.i >= len(self.P)
        if self.dense_iou:
            reward += IOU_SCALE * (self.iou - iou_before)
        elif terminated:
            reward += IOU_SCALE * self.iou
        info = {"iou": self.iou} if terminated else {}
        return self._obs(), float(reward), terminated, False, info

    def _stamp(
        self, x: float, y: float, size: float, theta: float, r: float, shape: bool = True
    ) -> float:
        """Stamp one pose (footprint + hull with the previous one); returns the shape reward."""
        # In window px on the 4× grid, drawn exactly as calli.render draws (pixel centres at
        # +0.5, the polygon built at the supersampled size: a disc's vertex count depends on it).
        poly = self.tool.polygon(
            (x - self.x0) * _SS - 0.5,
            (y - self.y0) * _SS - 0.5,
            size * _SS,
            theta,
            self.g.canvas_w * _SS,
        )
        n = len(self.P)
        h = self.i / max(n - 1, 1)
        middle = 0.2 <= h <= 0.8
        # The footprint alone is rasterised only where it is needed: first pose, or an end.
        foot = self._fill(poly) if self.prev_poly is None or (shape and not middle) else None
        if self.prev_poly is None:
            hull = foot
        else:
            pts = np.vstack([self.prev_poly, poly]).astype(np.float32)
            hull = self._fill(cv2.convexHull(pts)[:, 0])
        reward = 0.0
        # Adaptive shape reward (eq. 1), divided by T as in eq. 3.
        if not shape:
            pass
        elif middle:
            if self.i > 0:
                now, last = (size, self.size) if self.tool.has_size else (r, self.r)
                q, q0 = max(now, 0.5) / self.cap, max(last, 0.5) / self.cap
                reward -= math.sqrt(1 / q) * abs(1 / q - 1 / q0) / n
        else:
            sl, m4 = foot
            if m4 is not None:
                m = _downsample(m4)
                o_tool = int(m.sum())
                o_in = int((m & self.G[sl]).sum())
                reward += (2 * o_in - o_tool) / max(o_tool, 1) / n
        sl, m4 = hull
        if m4 is not None:
            sl4 = (
                slice(sl[0].start * _SS, sl[0].stop * _SS),
                slice(sl[1].start * _SS, sl[1].stop * _SS),
            )
            np.bitwise_or(self.ink4[sl4], m4, out=self.ink4[sl4])
            covered = _downsample(self.ink4[sl4])
            new = covered & ~self.ink[sl]
            self.ink[sl] |= covered
            self.n_hit += int((new & self.T[sl]).sum())
            self.n_out += int((new & ~self.G[sl] & self.free[sl]).sum())
        if self.i < len(self.poses):
            self.poses[self.i] = (x, y, size, theta)
        self.prev_poly, self.r, self.size, self.theta = poly, r, size, theta
        self.i += 1
        return reward

    def replay(self, glyph: int, stroke: int, poses: np.ndarray) -> float:
        """The territory IoU that given poses (M, 4) of a stroke reach; no policy involved.

        Used to compare a policy's poses with other candidates, e.g. the unrefined ones.
        """
        self._start(self.glyphs[glyph], stroke)
        for x, y, size, theta in np.asarray(poses, float):
            r = min(bilinear(self.g.dist, x, y), self.cap)
            self._stamp(x, y, size, theta, r, shape=False)
        return self.iou

    @property
    def iou(self) -> float:
        """Territory scope: IoU of this stroke's ink and its territory (ink on other strokes'
        glyph pixels is neutral). Glyph scope: the window's IoU of the whole glyph, the other
        strokes written with the zero action."""
        return (self.a0 + self.n_hit) / (self.u0 + self.n_out)

    def zero_action_iou(self) -> float:
        """The IoU the zero action (the unrefined poses) ends this stroke's episode at, from the
        glyph's context where it has one (no stamping), else by writing it."""
        g, k = self.g, self.k
        if self.scope == "glyph" and self.ctx_key in g.context:
            own = g.context[self.ctx_key][1][k]
            hit = int((own & self.T).sum())
            out = int((own & ~self.G & self.free).sum())
            return (self.a0 + hit) / (self.u0 + out)
        gi = next(i for i, h in enumerate(self.glyphs) if h is g)
        value = self.replay(gi, k, self.base)
        self._start(g, k)  # the episode starts again, as before the call
        return value

    def _context(self, g: Glyph) -> tuple[np.ndarray, list[np.ndarray]]:
        """Every stroke written with the zero action: the count of strokes inking each pixel
        (H, W) and each stroke's own ink over its window."""
        count = np.zeros(g.mask.shape, np.int16)
        own = []
        zero = np.zeros((self.act_dim,), np.float32)
        for k in range(len(g.points)):
            self._start(g, k)  # g has no context yet, so this scores by territory
            while self.i < len(self.P):
                self._stamp(*self.place(zero), shape=False)
            count[self.y0 : self.y0 + self.ink.shape[0], self.x0 : self.x0 + self.ink.shape[1]] += (
                self.ink
            )
            own.append(self.ink.copy())
        return count, own

    def _fill(self, poly: np.ndarray) -> tuple[tuple[slice, slice] | None, np.ndarray | None]:
        """Rasterise a convex polygon (4× window px) as calli.render does. Returns the 1× slice
        of the whole pixels it touches and the 4× mask (0/255) over them."""
        hh, ww = self.G.shape
        p4 = poly
        lo = np.floor(p4.min(0)).astype(int) // _SS
        hi = -(-(np.ceil(p4.max(0)).astype(int) + 1) // _SS)
        bx0, by0 = max(lo[0], 0), max(lo[1], 0)
        bx1, by1 = min(hi[0], ww), min(hi[1], hh)
        if bx1 <= bx0 or by1 <= by0:
            return None, None
        buf = np.zeros(((by1 - by0) * _SS, (bx1 - bx0) * _SS), np.uint8)
        pts = np.round((p4 - [bx0 * _SS, by0 * _SS]) * _ONE).astype(np.int32)
        cv2.fillConvexPoly(buf, pts, 255, cv2.LINE_8, _SHIFT)
        return (slice(by0, by1), slice(bx0, bx1)), buf


def _downsample(m4: np.ndarray) -> np.ndarray:
    """Whole pixels at least half covered by a 4× mask (0/255): calli.render.ink > 0.5."""
    h, w = m4.shape[0] // _SS, m4.shape[1] // _SS
    return cv2.resize(m4, (w, h), interpolation=cv2.INTER_AREA) >= 128
