"""Stage 5: write a drawing with the Magician, safely, resumably.

Two halves that meet in a frozen :class:`MotionPlan`:

- :func:`plan_motion` maps page strokes to robot points (x, y, z, r mm/deg): the calibration's
  affine for x, y; its width→z map for z, clamped to [lowest z of the map, touch] and rate
  limited so the pen never plunges; r follows the tool angle for the flat marker. Every point
  the arm will be sent, and every straight line between them (approach, descent, stroke, lift,
  pen-up travel) is checked against the calibration's limits and the arm's kinematics *before*
  anything is sent. A stroke is never reversed or reordered.
- :func:`calli.robot.execute.execute` sends a plan through a
  :class:`~calli.robot.client.DobotClient`, stroke by stroke, waiting for each stroke's last
  queue index (alarms polled) before recording it as done in a
  :class:`calli.robot.journal.Journal`. Ctrl-C force-stops and lifts the pen; after a disconnect,
  ``resume=True`` restarts the interrupted stroke from its start with the pen lifted and never
  redraws a finished one.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from calli.errors import InputError, UnreachableError
from calli.robot.workspace import MAGICIAN, Workspace

if TYPE_CHECKING:
    from calli.formats import Calibration, WidthToZ
    from calli.plan import Drawing

Point4 = tuple[float, float, float, float]  # x_mm, y_mm, z_mm, r_deg

#: Straight lines between planned points are checked at least this often (mm).
CHECK_STEP_MM = 2.0
#: The r range (deg) along a stroke below which CP is used although r "follows" theta.
R_TOLERANCE_DEG = 0.5


@dataclass(frozen=True)
class StrokeMotion:
    """One stroke as the arm moves it: pen-up above the start, pen-down run, lift."""

    index: int  # 0-based position in the drawing (messages say "stroke index+1")
    approach_mm: Point4  # pen-up above the first point; reached by a straight pen-up travel
    points_mm: np.ndarray  # (N, 4) x_mm, y_mm, z_mm, r_deg of the pen-down run
    lift_mm: Point4  # pen-up above the last point
    turns_r: bool  # r changes along the run: sent as PTP moves, since CP carries no r
    glyph: int | None = None  # on a page: the glyph the stroke belongs to

    @property
    def length_mm(self) -> float:
        return float(np.linalg.norm(np.diff(self.points_mm[:, :3], axis=0), axis=1).sum())

    @property
    def commands(self) -> int:
        """Queued commands: approach, descent to the first point, one per further point, lift."""
        return 3 + max(0, len(self.points_mm) - 1)


@dataclass(frozen=True)
class PlanSummary:
    strokes: int
    points: int
    commands: int
    draw_mm: float  # pen-down path length
    travel_mm: float  # pen-up path length, approaches and lifts included
    estimate_s: float

    def text(self) -> str:
        m, s = divmod(round(self.estimate_s), 60)
        return (
            f"{self.strokes} strokes, {self.points} points, {self.commands} queued commands; "
            f"{self.draw_mm:.0f} mm drawn, {self.travel_mm:.0f} mm pen-up; about {m} min {s:02d} s"
        )


@dataclass(frozen=True)
class MotionPlan:
    """Everything :func:`execute` sends, already checked. Robot millimetres and degrees."""

    strokes: tuple[StrokeMotion, ...]
    pen_up_mm: float
    touch_mm: float
    speed_mm_s: float
    accel_mm_s2: float
    page_to_robot: tuple[tuple[float, float, float], tuple[float, float, float]]
    page_size_mm: tuple[float, float]
    width_to_z: WidthToZ | None = None  # for the preview; None draws fixed-width lines
    source: str = ""
    tool: str | None = None
    workspace: Workspace = field(default=MAGICIAN, repr=False)
    limits: tuple[float, float, float, float] = (80.0, 320.0, -90.0, 150.0)  # r, r, z, z
    glyph_chars: tuple[str | None, ...] = ()  # on a page: each glyph's character

    def checksum(self) -> str:
        """SHA-256 of what the arm would do: the journal refuses to resume another plan."""
        h = hashlib.sha256()
        head = (self.pen_up_mm, self.touch_mm, self.speed_mm_s, self.accel_mm_s2)
        h.update(json.dumps([round(v, 4) for v in head]).encode())
        for s in self.strokes:
            h.update(np.round(np.asarray(s.points_mm, np.float64), 3).tobytes())
            h.update(b"|")
        return h.hexdigest()

    def estimate_s(self) -> float:
        """Motion time from speed and acceleration (trapezoidal profiles): a CP run blends its
        points and so accelerates once, a PTP move stops at its end. Serial time is not
        counted; the queue hides it whenever the link outpaces the arm."""
        v, a = self.speed_mm_s, self.accel_mm_s2
        total, here = 0.0, None
        for s in self.strokes:
            if here is not None:
                total += _move_s(_dist(here, s.approach_mm), v, a)
            first, last = tuple(s.points_mm[0]), tuple(s.points_mm[-1])
            total += _move_s(_dist(s.approach_mm, first), v, a)
            if s.turns_r:
                steps = np.linalg.norm(np.diff(s.points_mm[:, :3], axis=0), axis=1)
                total += sum(_move_s(float(d), v, a) for d in steps)
            else:
                total += _move_s(s.length_mm, v, a)
            total += _move_s(_dist(last, s.lift_mm), v, a)
            here = s.lift_mm
        return total

    def lines(self) -> list[str]:
        """One line per stroke, for ``--dry-run``: points, length, z range, how it is sent."""
        out = []
        for s in self.strokes:
            z = s.points_mm[:, 2]
            how = "PTP (r turns)" if s.turns_r else "CP"
            x0, y0 = s.points_mm[0, :2]
            out.append(
                f"stroke {s.index + 1}: {len(s.points_mm)} points, {s.length_mm:.1f} mm from "
                f"({x0:.1f}, {y0:.1f}), z {z.max():.2f}..{z.min():.2f} mm, {how}"
            )
        return out

    def summary(self) -> PlanSummary:
        travel, here = 0.0, None
        for s in self.strokes:
            travel += 0.0 if here is None else _dist(here, s.approach_mm)
            travel += _dist(s.approach_mm, s.points_mm[0]) + _dist(s.points_mm[-1], s.lift_mm)
            here = s.lift_mm
        return PlanSummary(
            strokes=len(self.strokes),
            points=sum(len(s.points_mm) for s in self.strokes),
            commands=sum(s.commands for s in self.strokes),
            draw_mm=sum(s.length_mm for s in self.strokes),
            travel_mm=travel,
            estimate_s=self.estimate_s(),
        )


def _dist(a, b) -> float:
    return math.dist(tuple(a)[:3], tuple(b)[:3])


def _move_s(length_mm: float, v: float, a: float) -> float:
    """Duration of a rest-to-rest move with speed ``v`` and acceleration ``a``."""
    if length_mm <= 0:
        return 0.0
    if length_mm >= v * v / a:
        return length_mm / v + v / a
    return 2.0 * math.sqrt(length_mm / a)


# --------------------------------------------------------------------------- planning


def plan_motion(
    drawing: Drawing,
    calibration: Calibration,
    *,
    workspace: Workspace | None = None,
    follow_theta: bool | None = None,
    r_offset_deg: float = 0.0,
    max_dz_per_mm: float = 1.0,
) -> MotionPlan:
    """Map a placed drawing onto the robot and check every point before anything moves.

    ``follow_theta`` turns the r axis with the tool angle; by default only for the flat
    marker, whose line width depends on it (the brush's angle is a consequence of motion, not
    something the wrist sets). ``r_offset_deg`` is r when the marker's long side lies along the
    page's +x axis. ``max_dz_per_mm`` bounds how fast z changes per mm travelled; the limiter
    only ever raises z, so it can lighten a stroke but never press harder than asked.
    Raises :class:`InputError` naming the page and by how much when the ink (widths
    included) leaves the calibrated page, and :class:`UnreachableError` naming the first
    stroke and point the arm cannot reach.
    """
    check_on_page(drawing, calibration)
    wz = calibration.width_to_z
    if calibration.pen_up_mm <= calibration.touch_mm:
        raise InputError(
            f"pen-up z {calibration.pen_up_mm:g} mm must be above the touch z "
            f"{calibration.touch_mm:g} mm"
        )
    tool = drawing.tool or calibration.tool
    follow = (tool == "marker") if follow_theta is None else follow_theta
    z_floor = min(min(z for _, z in wz.knots), calibration.touch_mm)
    linear = np.asarray(calibration.page_to_robot, float)[:, :2]
    runs = []
    for s in drawing.strokes:
        xy = calibration.page_to_robot_xy(s.xy_mm)
        z = np.clip(wz.z_mm(s.width_mm), z_floor, calibration.touch_mm)
        z = limit_dz(xy, z, max_dz_per_mm)
        r = (
            follow_r(s.theta_deg, linear, xy, r_offset_deg, workspace or MAGICIAN)
            if follow
            else np.full(len(xy), float(r_offset_deg))
        )
        runs.append(np.column_stack([xy, z, r]))
    plan = plan_runs(
        runs,
        calibration,
        workspace=workspace,
        source=drawing.source,
        tool=drawing.tool,
        glyph_of=drawing.glyph_of,
    )
    return replace(plan, glyph_chars=drawing.glyph_chars)


#: Ink may overhang the page edge by this much (mm) before a drawing is refused.
PAGE_SLACK_MM = 0.05


def check_on_page(drawing: Drawing, calibration: Calibration) -> None:
    """Refuse a drawing whose ink leaves the calibrated page, naming the page and by how much
    on each side, before anything is planned or sent."""
    if not drawing.strokes:
        return
    xy = np.concatenate([s.xy_mm for s in drawing.strokes])
    half = np.concatenate([np.asarray(s.width_mm, float) / 2.0 for s in drawing.strokes])
    w, h = calibration.page_width_mm, calibration.page_height_mm
    over = {
        "left": float(np.max(half - xy[:, 0])),
        "right": float(np.max(xy[:, 0] + half - w)),
        "top": float(np.max(half - xy[:, 1])),
        "bottom": float(np.max(xy[:, 1] + half - h)),
    }
    sides = [f"{v:.1f} mm past the {k} edge" for k, v in over.items() if v > PAGE_SLACK_MM]
    if sides:
        x0, y0 = (xy - half[:, None]).min(axis=0)
        x1, y1 = (xy + half[:, None]).max(axis=0)
        raise InputError(
            f"the drawing leaves the {w:g}×{h:g} mm page: {', '.join(sides)} (ink spans "
            f"x {x0:.1f}..{x1:.1f}, y {y0:.1f}..{y1:.1f} mm); move it with --at or shrink it "
            "with --size"
        )


def limit_dz(xy: np.ndarray, z: np.ndarray, max_dz_per_mm: float) -> np.ndarray:
    """The lowest-pressure-change version of ``z`` whose slope along the path is bounded: the
    smallest k-Lipschitz function above ``z`` (a forward and a backward pass)."""
    z = np.array(z, dtype=float)
    if len(z) < 2 or not math.isfinite(max_dz_per_mm):
        return z
    ds = np.linalg.norm(np.diff(np.asarray(xy, float), axis=0), axis=1) * max_dz_per_mm
    for i in range(1, len(z)):
        z[i] = max(z[i], z[i - 1] - ds[i - 1])
    for i in range(len(z) - 2, -1, -1):
        z[i] = max(z[i], z[i + 1] - ds[i])
    return z


def follow_r(
    theta_deg: np.ndarray,
    linear: np.ndarray,
    xy_robot: np.ndarray,
    r_offset_deg: float = 0.0,
    workspace: Workspace = MAGICIAN,
) -> np.ndarray:
    """Robot r (deg) that keeps a flat tip at the page angle ``theta_deg`` (from page +x
    toward +y). Angles go through the page→robot map, are unwrapped so r never jumps, and,
    since a flat tip looks the same turned by 180°, are shifted by the multiple of 180° that
    keeps J4 (= r − J1) nearest its centre. A NaN angle keeps the previous one."""
    th = np.radians(np.asarray(theta_deg, float))
    th = _fill_nan(th)
    u = np.column_stack([np.cos(th), np.sin(th)]) @ linear.T  # (N, 2) robot directions
    r = np.degrees(np.unwrap(np.arctan2(u[:, 1], u[:, 0]))) + r_offset_deg
    j1 = np.degrees(np.arctan2(xy_robot[:, 1], xy_robot[:, 0]))
    lo, hi = workspace.j4_limits_deg
    centre = (lo + hi) / 2.0
    shifts = [k * 180.0 for k in range(-3, 4)]
    best = min(shifts, key=lambda k: np.abs(r + k - j1 - centre).max())
    return r + best


def _fill_nan(a: np.ndarray) -> np.ndarray:
    if not np.isnan(a).any():
        return a
    good = np.flatnonzero(~np.isnan(a))
    if not len(good):
        return np.zeros_like(a)
    idx = np.maximum.accumulate(np.where(~np.isnan(a), np.arange(len(a)), 0))
    out = a[idx]
    out[: good[0]] = a[good[0]]
    return out


def plan_runs(
    runs: list[np.ndarray],
    calibration: Calibration,
    *,
    workspace: Workspace | None = None,
    source: str = "",
    tool: str | None = None,
    glyph_of: tuple[int | None, ...] = (),
) -> MotionPlan:
    """A checked plan from pen-down runs already in robot coordinates ((N, 4) x, y, z, r);
    ``glyph_of`` gives each run's glyph on a page.

    The calibration ladder uses this directly, with z levels of its own.
    """
    ws = workspace or MAGICIAN
    lim = calibration.limits
    limits = (lim.r_min_mm, lim.r_max_mm, lim.z_min_mm, lim.z_max_mm)
    up = calibration.pen_up_mm
    strokes, prev = [], None
    for i, run in enumerate(runs):
        pts = np.array(run, dtype=float).reshape(-1, 4)  # a copy, made read-only below
        pts.setflags(write=False)
        if not len(pts):
            continue
        if not np.isfinite(pts).all():
            raise InputError(f"stroke {i + 1}: has a non-finite coordinate")
        approach = (float(pts[0, 0]), float(pts[0, 1]), up, float(pts[0, 3]))
        lift = (float(pts[-1, 0]), float(pts[-1, 1]), up, float(pts[-1, 3]))
        turns = bool(np.ptp(pts[:, 3]) > R_TOLERANCE_DEG)
        glyph = glyph_of[i] if i < len(glyph_of) else None
        stroke = StrokeMotion(i, approach, pts, lift, turns, glyph)
        _check_stroke(stroke, prev, ws, limits)
        strokes.append(stroke)
        prev = lift
    return MotionPlan(
        strokes=tuple(strokes),
        pen_up_mm=up,
        touch_mm=calibration.touch_mm,
        speed_mm_s=calibration.speed_mm_s,
        accel_mm_s2=calibration.accel_mm_s2,
        page_to_robot=calibration.page_to_robot,
        page_size_mm=(calibration.page_width_mm, calibration.page_height_mm),
        width_to_z=calibration.width_to_z,
        source=source,
        tool=tool,
        workspace=ws,
        limits=limits,
    )


def point_problem(p, workspace: Workspace, limits: tuple[float, float, float, float]) -> str | None:
    """Why the arm must not be sent to ``p`` (x, y, z[, r]), or None. The calibration's
    limits come first (they are the user's), then the arm's reach and joint limits."""
    x, y, z = float(p[0]), float(p[1]), float(p[2])
    r_deg = float(p[3]) if len(p) > 3 else None
    radius = math.hypot(x, y)
    r_min, r_max, z_min, z_max = limits
    if radius > r_max:
        return f"out of reach (r {radius:.1f} > {r_max:g} mm)"
    if radius < r_min:
        return f"too close to the base (r {radius:.1f} < {r_min:g} mm)"
    if z < z_min:
        return f"below the z limit (z {z:.1f} < {z_min:g} mm)"
    if z > z_max:
        return f"above the z limit (z {z:.1f} > {z_max:g} mm)"
    why = workspace.check(x, y, z, r_deg)
    return None if why is None else f"out of reach ({why})"


def _segment(a, b, step_mm: float = CHECK_STEP_MM) -> Iterator[np.ndarray]:
    """Points every ``step_mm`` strictly inside the straight line a → b."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    n = math.ceil(math.dist(a[:3], b[:3]) / step_mm)
    for k in range(1, n):
        yield a + (b - a) * (k / n)


def _check_stroke(s: StrokeMotion, prev: Point4 | None, ws: Workspace, limits) -> None:
    def bad(where: str, p) -> UnreachableError:
        at = f"({p[0]:.1f}, {p[1]:.1f}, {p[2]:.1f}) mm"
        return UnreachableError(f"{where} at {at}: {point_problem(p, ws, limits)}")

    name = f"stroke {s.index + 1}"
    if prev is not None:
        for p in _segment(prev, s.approach_mm):
            if point_problem(p, ws, limits):
                raise bad(f"pen-up travel to {name}", p)
    checks = [(f"{name}, approach", s.approach_mm)]
    checks += [(f"{name}, descent", p) for p in _segment(s.approach_mm, s.points_mm[0])]
    for j, p in enumerate(s.points_mm):
        if j:
            between = f"{name}, between points {j} and {j + 1}"
            checks += [(between, q) for q in _segment(s.points_mm[j - 1], p)]
        checks.append((f"{name}, point {j + 1}", p))
    checks += [(f"{name}, lift", p) for p in _segment(s.points_mm[-1], s.lift_mm)]
    checks.append((f"{name}, lift", s.lift_mm))
    for where, p in checks:
        if point_problem(p, ws, limits):
            raise bad(where, p)


# --------------------------------------------------------------------------- preview


def width_from_z(width_to_z: WidthToZ, z_mm: np.ndarray | float) -> np.ndarray:
    """The inverse of a width→z map: the line width (mm) a pen height draws. The map is
    sampled over its domain and inverted by interpolation, which needs it monotone (a fit from
    :mod:`calli.calibrate` is); heights above the map's top draw its narrowest line."""
    w = np.linspace(*width_to_z.domain_mm, 513)
    z = np.asarray(width_to_z.z_mm(w), float)
    order = np.argsort(z, kind="stable")
    return np.interp(np.asarray(z_mm, float), z[order], w[order])


def robot_to_page(plan: MotionPlan, xy_robot: np.ndarray) -> np.ndarray:
    """(N, 2) robot mm → page mm, through the inverse of the calibration's affine."""
    m = np.asarray(plan.page_to_robot, float)
    inv = np.linalg.inv(m[:, :2])
    return (np.asarray(xy_robot, float) - m[:, 2]) @ inv.T


def draw_on_page(
    plan: MotionPlan, runs_xyz: list[np.ndarray], px_per_mm: float = 4.0
) -> np.ndarray:
    """Robot pen-down runs ((N, 3) x, y, z mm: the plan's, or an emulator's touch record) drawn
    on the page (x right, y down), black on white (uint8, 0 = ink): each run a line whose
    width is what its z draws (the inverse of width→z)."""
    from calli.robot.emulator import stamp_discs

    w_mm, h_mm = plan.page_size_mm
    shape = (max(1, math.ceil(h_mm * px_per_mm)), max(1, math.ceil(w_mm * px_per_mm)))
    lines, widths = [], []
    for run in runs_xyz:
        run = np.asarray(run, float).reshape(-1, 3)
        # page mm → continuous px (x right, y down), then to stamp_discs' pixel-centre grid
        lines.append(robot_to_page(plan, run[:, :2]) * px_per_mm - 0.5)
        z = run[:, 2]
        w = np.full(len(z), 0.5) if plan.width_to_z is None else width_from_z(plan.width_to_z, z)
        widths.append(w * px_per_mm)
    coverage = stamp_discs(shape, lines, widths)
    return np.round(255.0 * (1.0 - coverage)).astype(np.uint8)


def preview_png(plan: MotionPlan, path: str | Path | None = None, px_per_mm: float = 4.0) -> bytes:
    """PNG of what the arm will draw, on the page (see :func:`draw_on_page`). Writes the file
    atomically when ``path`` is given; returns the PNG bytes either way."""
    from calli.io import write_atomic
    from calli.robot.emulator import png_bytes

    image = draw_on_page(plan, [s.points_mm[:, :3] for s in plan.strokes], px_per_mm)
    data = png_bytes(image, "the preview")
    if path is not None:
        write_atomic(path, data)
    return data
