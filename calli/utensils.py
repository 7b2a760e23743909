"""The three writing tools: their footprint geometry and how their orientation moves.

Every parameter of every tool lives in this file, in canvas-normalised units (a fraction of the
canvas width W), so that a tool means the same thing on a 256 px canvas and on a 2048 px one.
The models follow CalliRewrite §III-B and its supplement, without two bugs of the authors' code:
their brush disc was stamped with a radius in normalised units (< 1 px, so only the tip showed),
and their brush always took the "turn" branch. Here the disc is stamped in pixels and the tip
turns towards its target direction with a first-order lag.

Conventions (also in formats/calli.trajectory.v1.schema.json):
- a pose is (x, y, r, theta): centre in px, size r in px, theta in degrees from +x toward +y;
- brush: r is the radius of the pressed disc; the tip, of length l = a + b·r from the centre,
  points along theta. The hairs trail behind the motion, so theta lags toward the direction
  opposite to the motion;
- fude pen: an ellipse with semi-minor axis r and semi-major axis 1.2·r along theta; the wrist
  sets theta;
- flat marker: a fixed rectangle, long side along theta; the wrist sets theta; r is half the
  short side and never changes. Written unrefined, the nib is turned at every point so that its
  trace across the motion is as wide as the coarse stroke (Marker.nib_angle): the one choice a
  flat nib has, made as a writer makes it.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Protocol

import numpy as np


def wrap_deg(a: float | np.ndarray) -> float | np.ndarray:
    """Angle (degrees, float or array) wrapped into (-180, 180]."""
    return -((180.0 - a) % 360.0 - 180.0)


_COUNTS: dict[int, np.ndarray] = {}
_UNIT: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _count(n: int) -> np.ndarray:
    """0, 1, …, n − 1 as floats (cached: read only)."""
    out = _COUNTS.get(n)
    if out is None:
        out = _COUNTS[n] = np.arange(n, dtype=float)
    return out


def _circle(
    cx: float, cy: float, r: float, a0: float, a1: float, n: int, extra: int = 0
) -> np.ndarray:
    """n points of the arc a0 → a1 (both included) of the circle (cx, cy, r), then ``extra``
    rows left for the caller. The angles are np.linspace(a0, a1, n)'s, computed as it
    computes them, bit for bit, without its overhead (a footprint is drawn per pose)."""
    t = _count(n)
    if n > 1:
        step = (a1 - a0) / (n - 1)
        t = t * step if step != 0 else t / (n - 1) * (a1 - a0)
        t += a0
        t[-1] = a1
    else:
        t = t * (a1 - a0) + a0
    out = np.empty((n + extra, 2))
    out[:n, 0] = cx + r * np.cos(t)
    out[:n, 1] = cy + r * np.sin(t)
    return out


def _unit_circle(n: int) -> tuple[np.ndarray, np.ndarray]:
    """cos and sin of np.linspace(0, 2π, n, endpoint=False) (cached: read only)."""
    out = _UNIT.get(n)
    if out is None:
        t = _count(n) * (2 * math.pi / n)
        out = _UNIT[n] = (np.cos(t), np.sin(t))
    return out


@dataclass(frozen=True)
class Brush:
    """Chinese calligraphy brush: a pressed disc plus a triangular tip."""

    r_max: float = 0.0576  # largest disc radius / W (0.9 × the 0.064 of the authors' JSON)
    tip_a: float = 0.003  # tip length l = tip_a + tip_b · r, both / W (the authors' linear fit)
    tip_b: float = 2.021
    lag: float = 0.35  # fraction of the angle error theta closes per pose
    max_turn_deg: float = 165.0  # the most theta may turn in one pose

    name = "brush"
    controls_theta = False
    has_size = True  # the policy may press harder or lighter than the coarse width asks
    residual_turn_deg = 0.0  # the tip trails by itself

    def tip_length_px(self, r_px: float, canvas_w: float) -> float:
        return self.tip_a * canvas_w + self.tip_b * r_px

    def polygon(
        self, x: float, y: float, r_px: float, theta_deg: float, canvas_w: float
    ) -> np.ndarray:
        """Convex outline (K, 2) in px: the disc's far arc, closed by two tangents to the tip."""
        r = max(float(r_px), 0.5)
        length = max(self.tip_length_px(r, canvas_w), r * 1.0001)
        th = math.radians(theta_deg)
        half = math.acos(min(r / length, 1.0))  # tangent points sit at theta ± acos(r / l)
        n = max(8, int(2 * math.pi * r / 1.5))
        out = _circle(x, y, r, th + half, th + 2 * math.pi - half, n, extra=1)
        out[n] = (x + length * math.cos(th), y + length * math.sin(th))  # the tip
        return out

    def width_px(self, r_px: float) -> float:
        """Line width when the tip trails straight behind the motion."""
        return 2.0 * r_px

    def r_for_width(self, width_px: float, canvas_w: float) -> float:
        return min(width_px / 2.0, self.r_max * canvas_w)

    def next_theta(self, theta_deg: float, motion_deg: float, action_deg: float = 0.0) -> float:
        """The tip trails: it turns toward motion + 180°, closing ``lag`` of the error per pose."""
        err = wrap_deg(motion_deg + 180.0 - theta_deg)
        step = float(np.clip(self.lag * err, -self.max_turn_deg, self.max_turn_deg))
        return float(wrap_deg(theta_deg + step))

    def initial_theta(self, motion_deg: float) -> float:
        return float(wrap_deg(motion_deg + 180.0))

    def unrefined_theta(
        self, theta_deg: float, motion_deg: float, width_px: float = 0.0, canvas_w: float = 256
    ) -> float:
        return self.next_theta(theta_deg, motion_deg)

    def cap_px(self, canvas_w: float) -> float:
        return self.r_max * canvas_w

    def reach_px(self, cap_px: float, canvas_w: float) -> float:
        return self.tip_length_px(cap_px, canvas_w) + 1

    def length_ratio(self, r_px: float, cap_px: float, canvas_w: float) -> float:
        tip = self.tip_length_px
        return tip(max(r_px, 0.5), canvas_w) / tip(cap_px, canvas_w)

    def pose_size(self, r_px: float, canvas_w: float) -> float:
        return max(r_px, 0.5)

    def params(self) -> dict[str, float]:
        return asdict(self)


@dataclass(frozen=True)
class Fude:
    """Fude pen: a soft elliptical tip whose orientation the wrist controls."""

    r_max: float = 0.064  # largest semi-minor axis / W
    aspect: float = 1.2  # semi-major = aspect · r
    turn_step_deg: float = 10.0  # most theta changes per pose under control

    name = "fude"
    controls_theta = True
    has_size = True
    residual_turn_deg = 30.0  # the most the policy turns theta away from the unrefined pose

    def polygon(
        self, x: float, y: float, r_px: float, theta_deg: float, canvas_w: float
    ) -> np.ndarray:
        r = max(float(r_px), 0.5)
        a = self.aspect * r
        th = math.radians(theta_deg)
        n = max(12, int(2 * math.pi * a / 1.5))
        cos_t, sin_t = _unit_circle(n)
        ex, ey = a * cos_t, r * sin_t
        c, s = math.cos(th), math.sin(th)
        out = np.empty((n, 2))
        out[:, 0] = x + c * ex - s * ey
        out[:, 1] = y + s * ex + c * ey
        return out

    def width_px(self, r_px: float) -> float:
        return 2.0 * r_px  # major axis along the motion

    def r_for_width(self, width_px: float, canvas_w: float) -> float:
        return min(width_px / 2.0, self.r_max * canvas_w)

    def next_theta(self, theta_deg: float, motion_deg: float, action_deg: float = 0.0) -> float:
        """Held along the motion unless the action turns it (action in units of turn_step_deg)."""
        return float(wrap_deg(theta_deg + np.clip(action_deg, -1, 1) * self.turn_step_deg))

    def initial_theta(self, motion_deg: float) -> float:
        return float(wrap_deg(motion_deg))

    def unrefined_theta(
        self, theta_deg: float, motion_deg: float, width_px: float = 0.0, canvas_w: float = 256
    ) -> float:
        return motion_deg  # an unrefined fude pen is held along the stroke

    def cap_px(self, canvas_w: float) -> float:
        return self.r_max * canvas_w

    def reach_px(self, cap_px: float, canvas_w: float) -> float:
        return self.aspect * cap_px + 1

    def length_ratio(self, r_px: float, cap_px: float, canvas_w: float) -> float:
        return max(r_px, 0.5) / cap_px

    def pose_size(self, r_px: float, canvas_w: float) -> float:
        return max(r_px, 0.5)

    def params(self) -> dict[str, float]:
        return asdict(self)


@dataclass(frozen=True)
class Marker:
    """Flat-tip (chisel) marker: a rigid rectangle; width depends on direction, not pressure."""

    length: float = 0.0858  # long side / W
    thickness: float = 0.0198  # short side / W
    start_theta_deg: float = 45.0  # the classic 45° pen angle of broad-nib writing
    turn_step_deg: float = 10.0

    name = "marker"
    controls_theta = True
    has_size = False  # rigid: its width comes from its angle alone
    residual_turn_deg = 45.0

    def polygon(
        self, x: float, y: float, r_px: float, theta_deg: float, canvas_w: float
    ) -> np.ndarray:
        hl, ht = self.length * canvas_w / 2, max(self.thickness * canvas_w / 2, 0.5)
        th = math.radians(theta_deg)
        u = np.array([math.cos(th), math.sin(th)])
        v = np.array([-u[1], u[0]])
        c = np.array([x, y])
        return np.array(
            [c + hl * u + ht * v, c - hl * u + ht * v, c - hl * u - ht * v, c + hl * u - ht * v]
        )

    def fixed_r_px(self, canvas_w: float) -> float:
        return self.thickness * canvas_w / 2

    def width_px(self, r_px: float) -> float:
        return 2.0 * r_px

    def r_for_width(self, width_px: float, canvas_w: float) -> float:
        return self.fixed_r_px(canvas_w)

    def next_theta(self, theta_deg: float, motion_deg: float, action_deg: float = 0.0) -> float:
        return float(wrap_deg(theta_deg + np.clip(action_deg, -1, 1) * self.turn_step_deg))

    def initial_theta(self, motion_deg: float) -> float:
        return self.start_theta_deg

    def nib_angle(self, width_px: float, canvas_w: float) -> float:
        """The angle φ (degrees, 0..φ_max) between nib and motion whose trace is ``width_px``
        wide: L·sin φ + t·cos φ = w, clipped to the narrowest (φ = 0: the thickness t) and the
        widest trace (φ_max = atan(L / t): sqrt(L² + t²)) the nib can draw."""
        big, small = self.length * canvas_w, self.thickness * canvas_w
        reach = math.hypot(big, small)
        alpha = math.atan2(small, big)
        phi = math.asin(min(max(width_px, 0.0) / reach, 1.0)) - alpha
        return math.degrees(min(max(phi, 0.0), math.pi / 2 - alpha))

    def unrefined_theta(
        self, theta_deg: float, motion_deg: float, width_px: float = 0.0, canvas_w: float = 256
    ) -> float:
        """The nib turned so that its trace across the motion is as wide as the stroke asks;
        of the two such angles (motion ± φ, the nib being the same every 180°), the one
        nearer the present angle, so that the wrist turns as little as it can."""
        phi = self.nib_angle(width_px, canvas_w)
        options = (motion_deg + phi, motion_deg - phi)
        return float(
            wrap_deg(min(options, key=lambda a: abs(wrap_deg(2.0 * (a - theta_deg))) / 2.0))
        )

    def cap_px(self, canvas_w: float) -> float:
        return self.length * canvas_w / 2  # the farthest contour it fills: half its length

    def reach_px(self, cap_px: float, canvas_w: float) -> float:
        return self.length * canvas_w / 2 + 1

    def length_ratio(self, r_px: float, cap_px: float, canvas_w: float) -> float:
        return 1.0

    def pose_size(self, r_px: float, canvas_w: float) -> float:
        return self.fixed_r_px(canvas_w)

    def params(self) -> dict[str, float]:
        return asdict(self)


class Utensil(Protocol):
    """What every writing tool answers, so that nothing asks which tool it is.

    Sizes in px on a canvas ``canvas_w`` px wide; angles in degrees (see the module).
    """

    name: str
    controls_theta: bool  # the wrist sets theta (the policy's action turns it)
    has_size: bool  # the size follows pressure (the policy's action changes it)
    residual_turn_deg: float  # the most the policy turns theta from the unrefined pose

    def polygon(
        self, x: float, y: float, r_px: float, theta_deg: float, canvas_w: float
    ) -> np.ndarray: ...
    def width_px(self, r_px: float) -> float: ...
    def r_for_width(self, width_px: float, canvas_w: float) -> float: ...
    def next_theta(self, theta_deg: float, motion_deg: float, action_deg: float = 0.0) -> float: ...
    def initial_theta(self, motion_deg: float) -> float: ...
    def unrefined_theta(
        self, theta_deg: float, motion_deg: float, width_px: float = 0.0, canvas_w: float = 256
    ) -> float:
        """Theta at a point when the coarse stroke is written with no correction (``width_px``
        the width the stroke asks there)."""
        ...

    def cap_px(self, canvas_w: float) -> float:
        """The largest contour distance the tool fills: its size cap."""
        ...

    def reach_px(self, cap_px: float, canvas_w: float) -> float:
        """How far from its centre the footprint can reach at the size cap, plus a pixel."""
        ...

    def length_ratio(self, r_px: float, cap_px: float, canvas_w: float) -> float:
        """The footprint's length at size r relative to its length at the cap."""
        ...

    def pose_size(self, r_px: float, canvas_w: float) -> float:
        """The size written into the pose for a requested size r."""
        ...

    def params(self) -> dict[str, float]: ...


TOOLS: dict[str, type[Utensil]] = {"brush": Brush, "fude": Fude, "marker": Marker}


def get_tool(name: str, params: dict[str, float] | None = None) -> Utensil:
    """A tool by name, optionally with the parameters stored in a trajectory file."""
    try:
        cls = TOOLS[name]
    except KeyError:
        from calli.errors import InputError

        raise InputError(f"unknown tool {name!r}; choose one of {', '.join(TOOLS)}") from None
    if not params:
        return cls()
    known = set(cls.__dataclass_fields__)
    return cls(**{k: float(v) for k, v in params.items() if k in known})


def motion_angles(xy: np.ndarray) -> np.ndarray:
    """Direction of motion at each point (degrees), central differences, ends one-sided."""
    xy = np.asarray(xy, dtype=float)
    if len(xy) < 2:
        return np.zeros(len(xy))
    d = np.gradient(xy, axis=0)
    return np.degrees(np.arctan2(d[:, 1], d[:, 0]))


def poses_along(tool: Utensil, xyw: np.ndarray, canvas_w: float) -> np.ndarray:
    """Unrefined tool poses (N, 4) for a sampled centreline (N, 3: x, y, full width px).

    This is what writing the coarse strokes directly with the tool gives: r from the width
    (capped by the tool), theta from the tool's own dynamics with no corrective action.
    """
    xyw = np.asarray(xyw, dtype=float)
    ang = motion_angles(xyw[:, :2])
    out = np.zeros((len(xyw), 4))
    theta = tool.initial_theta(ang[0]) if len(ang) else 0.0
    for i, (x, y, w) in enumerate(xyw):
        theta = tool.unrefined_theta(theta, ang[i], w, canvas_w)
        out[i] = (x, y, tool.r_for_width(w, canvas_w), theta)
    return out
