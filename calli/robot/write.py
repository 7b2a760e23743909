"""Stage 5: write a drawing with the Magician, safely, resumably.

Two halves that meet in a frozen :class:`MotionPlan`:

- :func:`plan_motion` maps page strokes to robot points (x, y, z, r mm/deg): the calibration's
  affine for x, y; its width→z map for z, clamped to [lowest z of the map, touch] and rate
  limited so the pen never plunges; r follows the tool angle for the flat marker. Every point
  the arm will be sent, and every straight line between them (approach, descent, stroke, lift,
  pen-up travel) is checked against the calibration's limits and the arm's kinematics *before*
  anything is sent. A stroke is never reversed or reordered.
- :func:`execute` sends a plan through a :class:`~calli.robot.client.DobotClient`, stroke by
  stroke, waiting for each stroke's last queue index (alarms polled) before recording it as
  done in a :class:`Journal`. Ctrl-C force-stops and lifts the pen; after a disconnect,
  ``resume=True`` restarts the interrupted stroke from its start with the pen lifted and never
  redraws a finished one.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from calli.errors import InputError, PortError, RobotError, UnreachableError
from calli.robot.workspace import MAGICIAN, Workspace

if TYPE_CHECKING:
    from calli.formats import Calibration, WidthToZ
    from calli.plan import Drawing
    from calli.robot.client import DobotClient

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
    Raises :class:`UnreachableError` naming the first stroke and point the arm cannot reach.
    """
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
    return plan_runs(
        runs,
        calibration,
        workspace=workspace,
        source=drawing.source,
        tool=drawing.tool,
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
) -> MotionPlan:
    """A checked plan from pen-down runs already in robot coordinates ((N, 4) x, y, z, r).

    The calibration ladder uses this directly, with z levels of its own.
    """
    ws = workspace or MAGICIAN
    lim = calibration.workspace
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
        stroke = StrokeMotion(i, approach, pts, lift, turns)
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


def preview_png(plan: MotionPlan, path: str | Path | None = None, px_per_mm: float = 4.0) -> bytes:
    """PNG of what the arm will draw, on the page (x right, y down), black on white: each
    pen-down run as a line whose width is what its z draws (the inverse of width→z). Writes
    the file atomically when ``path`` is given; returns the PNG bytes either way."""
    from calli.io import write_atomic
    from calli.robot.emulator import png_bytes, stamp_discs

    w_mm, h_mm = plan.page_size_mm
    shape = (max(1, math.ceil(h_mm * px_per_mm)), max(1, math.ceil(w_mm * px_per_mm)))
    lines, widths = [], []
    for s in plan.strokes:
        lines.append(robot_to_page(plan, s.points_mm[:, :2]) * px_per_mm)
        z = s.points_mm[:, 2]
        w = np.full(len(z), 0.5) if plan.width_to_z is None else width_from_z(plan.width_to_z, z)
        widths.append(w * px_per_mm)
    coverage = stamp_discs(shape, lines, widths)
    data = png_bytes(np.round(255.0 * (1.0 - coverage)).astype(np.uint8), "the preview")
    if path is not None:
        write_atomic(path, data)
    return data


# --------------------------------------------------------------------------- journal


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file, for the journal's record of what was being written."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _ranges(indices: list[int]) -> list[list[int]]:
    out: list[list[int]] = []
    for i in indices:
        if out and i == out[-1][1] + 1:
            out[-1][1] = i
        else:
            out.append([i, i])
    return out


class Journal:
    """What has been written, in a JSON file rewritten atomically after every stroke.

    It records the checksums of the source and of the plan (a resume of anything else is
    refused), the strokes finished, and the queue indices the robot returned for each stroke
    sent, so that after a disconnect the robot's current index tells whether the interrupted
    stroke in fact finished.
    """

    FORMAT = "calli.journal"

    def __init__(self, path: str | Path, doc: dict) -> None:
        self.path, self.doc = Path(path), doc

    @classmethod
    def create(
        cls, path: str | Path, plan: MotionPlan, *, source_sha256: str | None = None
    ) -> Journal:
        """A fresh journal for ``plan`` (replacing any old one), saved at once."""
        doc = {
            "format": cls.FORMAT,
            "version": 1,
            "source": plan.source,
            "source_sha256": source_sha256,
            "plan_sha256": plan.checksum(),
            "strokes": len(plan.strokes),
            "completed": [],
            "sent": {},
            "interrupted": None,
        }
        journal = cls(path, doc)
        journal.save()
        return journal

    @classmethod
    def load(cls, path: str | Path) -> Journal:
        try:
            doc = json.loads(Path(path).read_text("utf-8"))
        except FileNotFoundError:
            raise InputError(f"{path}: no journal to resume from") from None
        except (OSError, ValueError) as e:
            raise InputError(f"{path}: not a readable journal ({type(e).__name__})") from None
        if not isinstance(doc, dict) or doc.get("format") != cls.FORMAT:
            raise InputError(f"{path}: not a calli journal")
        return cls(path, doc)

    @classmethod
    def open(
        cls,
        path: str | Path,
        plan: MotionPlan,
        *,
        resume: bool,
        source_sha256: str | None = None,
    ) -> Journal:
        """The journal to run ``plan`` with: the existing one, verified, when resuming."""
        if not resume:
            return cls.create(path, plan, source_sha256=source_sha256)
        journal = cls.load(path)
        journal.verify(plan, source_sha256)
        return journal

    def verify(self, plan: MotionPlan, source_sha256: str | None = None) -> None:
        """Refuse to resume a different plan (another file, size, place or calibration)."""
        if self.doc.get("plan_sha256") != plan.checksum():
            raise InputError(
                f"{self.path}: the journal was written for a different plan (file, --size, "
                "--at or calibration changed); start again without --resume"
            )
        known = self.doc.get("source_sha256")
        if source_sha256 and known and known != source_sha256:
            raise InputError(f"{self.path}: the journal was written for a different file")

    @property
    def completed(self) -> frozenset[int]:
        return frozenset(int(i) for i in self.doc["completed"])

    @property
    def interrupted(self) -> int | None:
        return self.doc.get("interrupted")

    def indices(self, stroke: int) -> list[int]:
        ranges = self.doc["sent"].get(str(stroke), {}).get("indices", [])
        return [i for a, b in ranges for i in range(a, b + 1)]

    def fully_sent(self, stroke: int) -> bool:
        return bool(self.doc["sent"].get(str(stroke), {}).get("complete", False))

    def note_sent(self, stroke: int, indices: list[int], *, complete: bool) -> None:
        """The queue indices of a stroke's commands; ``complete`` once its lift is queued."""
        self.doc["sent"][str(stroke)] = {"indices": _ranges(indices), "complete": complete}
        self.doc["interrupted"] = stroke
        self.save()

    def note_completed(self, stroke: int) -> None:
        if stroke not in self.completed:
            self.doc["completed"] = sorted([*self.doc["completed"], stroke])
        if self.doc.get("interrupted") == stroke:
            self.doc["interrupted"] = None
        self.save()

    def save(self) -> None:
        from calli.io import write_atomic

        self.doc["updated"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        write_atomic(self.path, json.dumps(self.doc, indent=1) + "\n")


# --------------------------------------------------------------------------- execution


@dataclass(frozen=True)
class Progress:
    """One step of :func:`execute`, for a progress bar per stroke."""

    stroke: int  # 0-based index in the plan's drawing
    strokes: int  # strokes in the plan
    sent: int  # commands of this stroke queued so far
    commands: int  # commands this stroke needs
    phase: str  # "skip" (already done), "send", "wait" (all queued), "done"


@dataclass(frozen=True)
class ExecuteReport:
    drawn: tuple[int, ...]  # strokes finished in this run
    skipped: tuple[int, ...]  # strokes a journal already had
    commands: int  # queued commands sent in this run
    elapsed_s: float
    stopped: bool  # should_stop asked for a stop; the pen was lifted
    resends: int  # requests the client had to send again (lost or corrupt replies)
    indices: dict[int, tuple[int, int]] = field(default_factory=dict)  # stroke → first, last


class _StopRequested(Exception):
    pass


def execute(
    plan: MotionPlan,
    client: DobotClient,
    *,
    journal: Journal | None = None,
    resume: bool = False,
    home: bool = False,
    progress: Callable[[Progress], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    wait_timeout_s: float | None = None,
) -> ExecuteReport:
    """Send ``plan`` to the arm, stroke by stroke. See the module docstring.

    A fresh run clears the robot's queue; a resume never does (it may still hold the
    interrupted stroke, which is then allowed to finish before the stroke is restarted from its
    start with the pen lifted). ``home`` homes first (needed after power-up: the base encoder
    is incremental). ``should_stop()`` is polled between commands; when it returns true the
    arm is stopped and the pen lifted, and the report says ``stopped``. KeyboardInterrupt does
    the same and is re-raised. Flow control (the queue's free space) is the client's.
    """
    if resume and journal is None:
        raise InputError("resuming needs the journal of the interrupted run")
    if resume:
        journal.verify(plan)
    t0, start_resends = time.monotonic(), client.resends
    done = set(journal.completed) if (journal is not None and resume) else set()
    drawn, sent_total, indices = [], 0, {}
    n = len(plan.strokes)
    current, sent, sent_all = None, [], False

    def report(stopped: bool) -> ExecuteReport:
        return ExecuteReport(
            tuple(drawn),
            tuple(sorted(done - set(drawn))),
            sent_total,
            time.monotonic() - t0,
            stopped,
            client.resends - start_resends,
            indices,
        )

    try:
        client.clear_alarms()
        if resume:
            _settle_interrupted(plan, client, journal, done, wait_timeout_s)
        else:
            client.clear_queue()
        _set_speeds(client, plan)
        client.start_queue()
        _lift_if_down(client, plan)  # before homing too: never drag the pen across the page
        if home:
            client.wait_for_index(client.home(), wait_timeout_s or 60.0)
        todo = [s for s in plan.strokes if s.index not in done]
        for s in plan.strokes:
            if s.index in done and progress:
                progress(Progress(s.index, n, 0, s.commands, "skip"))
        if todo:
            _check_travel(client, plan, todo[0])
        for s in todo:
            current, sent, sent_all = s.index, [], False
            for send in _commands(client, plan, s):
                if should_stop is not None and should_stop():
                    raise _StopRequested
                sent.append(send())
                sent_total += 1
                if progress:
                    progress(Progress(s.index, n, len(sent), s.commands, "send"))
            indices[s.index] = (sent[0], sent[-1])
            sent_all = True
            if journal is not None:
                journal.note_sent(s.index, sent, complete=True)
            if progress:
                progress(Progress(s.index, n, len(sent), s.commands, "wait"))
            limit = wait_timeout_s or 10.0 + 4.0 * _stroke_s(plan, s)
            client.wait_for_index(sent[-1], limit)
            if journal is not None:
                journal.note_completed(s.index)
            drawn.append(s.index)
            done.add(s.index)
            current = None
            if progress:
                progress(Progress(s.index, n, len(sent), s.commands, "done"))
    except _StopRequested:
        _note_partial(journal, current, sent, sent_all)
        _emergency_lift(client, plan)
        return report(stopped=True)
    except KeyboardInterrupt:
        _note_partial(journal, current, sent, sent_all)
        _emergency_lift(client, plan)
        raise
    except PortError:
        _note_partial(journal, current, sent, sent_all)  # the link is gone: send nothing more
        raise
    except RobotError:
        _note_partial(journal, current, sent, sent_all)
        _emergency_lift(client, plan)  # e.g. an alarm paused the queue with the pen down
        raise
    return report(stopped=False)


def _note_partial(
    journal: Journal | None, stroke: int | None, sent: list[int], sent_all: bool
) -> None:
    """Record the indices of a stroke cut short while being sent (one whose every command
    was queued is already recorded as such, and stays so)."""
    if journal is not None and stroke is not None and not sent_all:
        journal.note_sent(stroke, sent, complete=False)


def _stroke_s(plan: MotionPlan, s: StrokeMotion) -> float:
    return replace(plan, strokes=(s,)).estimate_s()


def _set_speeds(client: DobotClient, plan: MotionPlan) -> None:
    """The calibration's conservative limits, for point-to-point and continuous moves."""
    v, a = plan.speed_mm_s, plan.accel_mm_s2
    client.set_ptp_coordinate_params(v, a, 100.0, 100.0)
    client.set_ptp_common_params(100.0, 100.0)
    client.set_ptp_jump_params(plan.pen_up_mm - plan.touch_mm, plan.pen_up_mm)
    client.set_cp_params(a, v, a, False)


def _commands(client: DobotClient, plan: MotionPlan, s: StrokeMotion) -> Iterator[Callable]:
    """One callable per queued command of a stroke, each returning its queue index."""
    from calli.robot.commands import PTPMode

    def ptp(p) -> Callable[[], int]:
        return lambda: client.ptp(*(float(v) for v in p[:4]), mode=PTPMode.MOVL_XYZ)

    def cp(p) -> Callable[[], int]:
        return lambda: client.cp(float(p[0]), float(p[1]), float(p[2]), plan.speed_mm_s)

    yield ptp(s.approach_mm)
    yield ptp(s.points_mm[0])
    for p in s.points_mm[1:]:
        yield ptp(p) if s.turns_r else cp(p)
    yield ptp(s.lift_mm)


def _lift_if_down(client: DobotClient, plan: MotionPlan) -> None:
    """Lift the pen straight up if it is below pen-up height (e.g. after a disconnect)."""
    pose = client.get_pose()
    if pose.z_mm >= plan.pen_up_mm - 0.5:
        return
    up = (pose.x_mm, pose.y_mm, plan.pen_up_mm, pose.r_deg)
    why = point_problem(up, plan.workspace, plan.limits)
    if why:
        raise UnreachableError(f"lifting the pen from the arm's position: {why}")
    client.wait_for_index(client.ptp(*up), 30.0)


def _check_travel(client: DobotClient, plan: MotionPlan, first: StrokeMotion) -> None:
    """Check the straight travel from wherever the arm is to the first stroke's approach,
    which the plan could not know (home, or where an interrupted run left it)."""
    pose = client.get_pose()
    here = (pose.x_mm, pose.y_mm, pose.z_mm, pose.r_deg)
    for p in [*_segment(here, first.approach_mm), first.approach_mm]:
        why = point_problem(p, plan.workspace, plan.limits)
        if why:
            at = f"({p[0]:.1f}, {p[1]:.1f}, {p[2]:.1f}) mm"
            raise UnreachableError(
                f"pen-up travel from the arm's position to stroke {first.index + 1} at {at}: {why}"
            )


def _settle_interrupted(
    plan: MotionPlan, client: DobotClient, journal: Journal, done: set, timeout_s: float | None
) -> None:
    """Decide what became of the stroke a disconnect interrupted, without clearing the queue:
    if the robot executed all its commands it is finished; if it still holds some of them it
    is allowed to finish those (it is the same stroke, drawn along the same path) and the
    stroke is then restarted. A robot whose counter is behind the stroke was restarted."""
    k = journal.interrupted
    logged = journal.indices(k) if k is not None else []
    if k is None or k in done or not logged:
        return
    stroke = next((s for s in plan.strokes if s.index == k), None)
    reached, first, last = client.current_index(), logged[0], logged[-1]
    if stroke is None or reached < first - 1:
        return
    if reached < last:
        client.start_queue()
        client.wait_for_index(last, timeout_s or 10.0 + 4.0 * _stroke_s(plan, stroke))
        reached = client.current_index()
    # Every command of the stroke executed (a lost reply may have hidden the lift's index),
    # and the arm stands where the lift ends.
    pose = client.get_pose()
    at_lift = _dist((pose.x_mm, pose.y_mm, pose.z_mm), stroke.lift_mm) < 0.5
    if journal.fully_sent(k) or (at_lift and reached >= first + stroke.commands - 1):
        journal.note_completed(k)
        done.add(k)


def _emergency_lift(client: DobotClient, plan: MotionPlan) -> None:
    """Force-stop, discard the rest of the queue and lift the pen straight up. Best effort:
    when the link itself is gone there is nothing to send, and the original error matters."""
    import contextlib

    with contextlib.suppress(RobotError, OSError):
        client.force_stop()
        client.clear_queue()
        client.clear_alarms()
        pose = client.get_pose()
        up = (pose.x_mm, pose.y_mm, plan.pen_up_mm, pose.r_deg)
        if pose.z_mm < plan.pen_up_mm and point_problem(up, plan.workspace, plan.limits) is None:
            client.start_queue()
            client.wait_for_index(client.ptp(*up), 30.0)


__all__ = [
    "ExecuteReport",
    "Journal",
    "MotionPlan",
    "PlanSummary",
    "Progress",
    "StrokeMotion",
    "execute",
    "file_sha256",
    "follow_r",
    "limit_dz",
    "plan_motion",
    "plan_runs",
    "point_problem",
    "preview_png",
    "robot_to_page",
    "width_from_z",
]
