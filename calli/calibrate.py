"""Stage 4: calibrate a robot and a tool, producing a calli.calibration v1 file.

Three independent steps, in the order a user meets them:

(a) **Ladder.** :func:`ladder_plan` draws parallel lines, each at one z height, with the pen
    lifted between them; the user measures the width of each line.
(b) **Fit.** :func:`read_measurements` reads those (z, width) pairs from a CSV file and
    :func:`fit_width_to_z` fits the width→z map the writer uses: a straight line, or a
    continuous piecewise-linear curve whose breakpoints are searched over a grid (see there).
    :func:`plot_fit` draws the points and the fits so a bad measurement stands out.
(c) **Page.** The page's placement is an affine map page mm → robot mm, made from entered
    coordinates (:func:`page_from_entry`) or from two corners the arm was jogged to
    (:func:`jog_corner`, :func:`page_from_corners`); :func:`check_page` refuses a page that
    is not reachable everywhere at every height the writer will use.

Conventions: page mm have their origin at the page's top-left corner, x right, y down, seen
from above; robot mm are the Magician's Cartesian frame (origin at the shoulder, z up).
"""

from __future__ import annotations

import csv
import itertools
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from calli.errors import InputError, UnreachableError
from calli.formats import Calibration, Limits, WidthToZ
from calli.robot.workspace import MAGICIAN, Workspace

if TYPE_CHECKING:
    from calli.robot.client import DobotClient
    from calli.robot.motion import MotionPlan

Affine = tuple[tuple[float, float, float], tuple[float, float, float]]
MeasurementList = list[tuple[float, float]]  # (z_mm, width_mm)

#: A page straight in front of the arm, its top edge 290 mm out, centred on the x axis:
#: page +x runs along robot −y and page +y (down the page) toward the base.
#: The page upright for a person facing the robot across the table: its top edge nearest the
#: base, page +x along robot +y (the person's right), page +y (down the page) along robot +x,
#: top-left corner at robot (210, −40). ``calibrate page --angle 90`` (the default) gives it.
DEFAULT_PAGE: Affine = ((0.0, 1.0, 210.0), (1.0, 0.0, -40.0))
#: The same page upright for someone behind the robot (``--angle -90 --origin 290,40``).
BEHIND_PAGE: Affine = ((0.0, -1.0, 290.0), (-1.0, 0.0, 40.0))
MAX_KNOTS = 8


# --------------------------------------------------------------------------- (a) ladder


def ladder_levels(touch_mm: float, depth_mm: float = 6.0, steps: int = 7) -> list[float]:
    """``steps`` z heights from the touch height down to ``depth_mm`` below it."""
    if steps < 2:
        raise InputError("a ladder needs at least 2 steps")
    return [round(touch_mm - depth_mm * i / (steps - 1), 3) for i in range(steps)]


def ladder_plan(
    calibration: Calibration | None,
    z_levels_mm: Sequence[float],
    line_mm: float = 50.0,
    spacing_mm: float = 4.0,
    *,
    at_mm: tuple[float, float] = (5.0, 5.0),
    workspace: Workspace | None = None,
) -> MotionPlan:
    """A checked plan of lines along the page's +x axis, one per z level, ``spacing_mm`` apart
    down the page from ``at_mm``, with the pen lifted between them. Without a calibration,
    :func:`make_calibration`'s defaults place the page. The z levels are used as given (they
    are what is being measured), but every point is still checked against the workspace."""
    from calli.robot.motion import plan_runs

    cal = calibration or make_calibration(check=False)
    if not z_levels_mm:
        raise InputError("the ladder needs at least one z level")
    if line_mm <= 0 or spacing_mm <= 0:
        raise InputError("the ladder's line length and spacing must be positive")
    x0, y0 = at_mm
    last_y = y0 + spacing_mm * (len(z_levels_mm) - 1)
    if x0 + line_mm > cal.page_width_mm or last_y > cal.page_height_mm:
        raise InputError(
            f"the ladder ({line_mm:g} × {last_y - y0:g} mm from {x0:g}, {y0:g}) does not fit "
            f"the {cal.page_width_mm:g} × {cal.page_height_mm:g} mm page"
        )
    runs = []
    for i, z in enumerate(z_levels_mm):
        n = max(2, math.ceil(line_mm / 5.0) + 1)  # a point every 5 mm or less
        page = np.column_stack([np.linspace(x0, x0 + line_mm, n), np.full(n, y0 + i * spacing_mm)])
        xy = cal.page_to_robot_xy(page)
        runs.append(np.column_stack([xy, np.full(n, float(z)), np.zeros(n)]))
    return plan_runs(runs, cal, workspace=workspace, source="calibration ladder")


def measurement_template(z_levels_mm: Sequence[float]) -> str:
    """A CSV for the user to fill: one row per ladder line, the width left blank."""
    return "z_mm,width_mm\n" + "".join(f"{z:g},\n" for z in z_levels_mm)


# --------------------------------------------------------------------------- (b) fit


def read_measurements(csv_path: str | Path) -> MeasurementList:
    """(z_mm, width_mm) pairs from a CSV with a header naming ``z_mm`` and ``width_mm`` (or
    ``z`` and ``width``), in any column order. Blank lines and lines starting with ``#`` are
    skipped; any other bad row is an :class:`InputError` naming its line."""
    path = Path(csv_path)
    try:
        text = path.read_text("utf-8-sig")
    except FileNotFoundError:
        raise InputError(f"{path}: no such measurements file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: cannot read the measurements ({type(e).__name__})") from None
    rows = [
        (n, row)
        for n, row in enumerate(csv.reader(text.splitlines()), start=1)
        if row and any(c.strip() for c in row) and not row[0].lstrip().startswith("#")
    ]
    if not rows:
        raise InputError(f"{path}: the measurements file is empty")
    line, header = rows[0]
    names = [c.strip().lower() for c in header]
    cols = {}
    for key, aliases in (("z", ("z_mm", "z")), ("width", ("width_mm", "width"))):
        found = [i for i, name in enumerate(names) if name in aliases]
        if not found:
            raise InputError(
                f"{path}:{line}: the header must name z_mm and width_mm (or z and width); "
                f"found {', '.join(names) or 'nothing'}"
            )
        cols[key] = found[0]
    out = []
    for n, row in rows[1:]:
        values = {}
        for key, i in cols.items():
            cell = row[i].strip() if i < len(row) else ""
            if not cell:
                raise InputError(f"{path}:{n}: the {key} is missing")
            try:
                values[key] = float(cell)
            except ValueError:
                raise InputError(f"{path}:{n}: {key} {cell!r} is not a number") from None
            if not math.isfinite(values[key]):
                raise InputError(f"{path}:{n}: {key} {cell!r} is not a finite number")
        if values["width"] < 0:
            raise InputError(f"{path}:{n}: width {values['width']:g} mm is negative")
        out.append((values["z"], values["width"]))
    if len(out) < 2:
        raise InputError(f"{path}: at least two measurements are needed, found {len(out)}")
    return out


def _usable(measurements: Sequence[tuple[float, float]]) -> np.ndarray:
    """(M, 2) z, width rows the fit can use. Lines of width 0 were drawn above the paper and
    say nothing about the slope; only the lowest of them (nearest the touch height) is kept."""
    a = np.asarray(measurements, float).reshape(-1, 2)
    zero = a[:, 1] <= 0.0
    if zero.sum() > 1:
        keep = np.flatnonzero(zero)[np.argmin(a[zero, 0])]
        a = a[~zero | (np.arange(len(a)) == keep)]
    return a


def _hat_basis(w: np.ndarray, knots: np.ndarray) -> np.ndarray:
    """(M, K) design matrix of a continuous piecewise-linear function with knots at ``knots``."""
    eye = np.eye(len(knots))
    return np.column_stack([np.interp(w, knots, eye[k]) for k in range(len(knots))])


def fit_width_to_z(
    measurements: Sequence[tuple[float, float]],
    kind: str = "linear",
    knots: int = 3,
) -> tuple[WidthToZ, np.ndarray]:
    """Fit z as a function of width to measured (z_mm, width_mm) pairs.

    ``linear``: least squares z = a + b·w, stored as two knots at the ends of the measured
    width range. ``piecewise-linear``: a continuous curve through ``knots`` knots (the first
    and last at the ends of the range), least squares for the knot heights, with the interior
    breakpoints chosen exhaustively over candidate widths (23 evenly spaced, plus the measured
    widths when there are at most 20 of them). Only monotone fits are accepted (a wider line
    never asks for a higher pen, which the writer and the preview's inverse rely on); if none
    is, the measurements are refused. Returns the map and the residuals (fit − measured z, mm)
    of the rows used, in input order.
    """
    if kind not in ("linear", "piecewise-linear"):
        raise InputError(f"unknown fit {kind!r}; choose linear or piecewise-linear")
    a = _usable(measurements)
    z, w = a[:, 0], a[:, 1]
    lo, hi = float(w.min()), float(w.max())
    if hi - lo < 1e-6:
        raise InputError("the measured widths are all the same; measure lines at several z")
    k = 2 if kind == "linear" else int(knots)
    if not 2 <= k <= MAX_KNOTS:
        raise InputError(f"a piecewise-linear fit takes 2 to {MAX_KNOTS} knots, not {knots}")
    if len(np.unique(w)) < k:
        raise InputError(f"{k} knots need at least {k} distinct widths, found {len(np.unique(w))}")
    # Candidate breakpoints: an even grid, plus the measured widths when there are few.
    grid = np.linspace(lo, hi, 25)[1:-1]
    if len(np.unique(w)) <= 20:
        grid = np.union1d(grid, np.unique(w))
    grid = grid[(grid > lo + 1e-6) & (grid < hi - 1e-6)]
    best = None
    for inner in itertools.combinations(grid, k - 2):
        ks = np.array([lo, *inner, hi])
        design = _hat_basis(w, ks)
        coef, _, rank, _ = np.linalg.lstsq(design, z, rcond=None)
        if rank < k or np.any(np.diff(coef) > 1e-9):
            continue
        sse = float(((design @ coef - z) ** 2).sum())
        if best is None or sse < best[0] - 1e-12:
            best = (sse, ks, coef)
    if best is None:
        raise InputError(
            "the measured widths do not grow as the pen goes down; check the measurements "
            "(z and width columns swapped?)"
        )
    _, ks, coef = best
    residuals = _hat_basis(w, ks) @ coef - z
    rms = float(np.sqrt(np.mean(residuals**2)))
    fit = WidthToZ(
        kind,
        tuple((_mm(a), _mm(b)) for a, b in zip(ks, coef, strict=True)),
        (_mm(lo), _mm(hi)),
        round(rms, 4),
    )
    return fit, residuals


def _mm(v: float) -> float:
    return round(float(v), 4) + 0.0  # + 0.0 turns -0.0 into 0.0


def plot_fit(
    measurements: Sequence[tuple[float, float]],
    fits: Mapping[str, WidthToZ],
    path: str | Path | None,
    *,
    size_px: tuple[int, int] = (640, 480),
) -> bytes:
    """A PNG of the measured points (width across, z up) with each fit drawn over them and its
    residual RMS in the legend, so that a misread line stands out. Written atomically when
    ``path`` is given; returns the PNG bytes."""
    import cv2

    from calli.io import write_atomic

    width, height = size_px
    left, right, top, bottom = 70, 20, 20, 50
    img = np.full((height, width, 3), 255, np.uint8)
    a = np.asarray(measurements, float).reshape(-1, 2)
    ws = [a[:, 1]] + [np.asarray(f.domain_mm) for f in fits.values()]
    zs = [a[:, 0]] + [np.asarray([z for _, z in f.knots]) for f in fits.values()]
    w_lo, w_hi = float(min(v.min() for v in ws)), float(max(v.max() for v in ws))
    z_lo, z_hi = float(min(v.min() for v in zs)), float(max(v.max() for v in zs))
    w_lo, w_hi = (w_lo - 0.5, w_hi + 0.5) if w_hi - w_lo < 1e-6 else (w_lo, w_hi)
    z_lo, z_hi = (z_lo - 0.5, z_hi + 0.5) if z_hi - z_lo < 1e-6 else (z_lo, z_hi)
    pad_w, pad_z = 0.05 * (w_hi - w_lo), 0.08 * (z_hi - z_lo)
    w_lo, w_hi, z_lo, z_hi = w_lo - pad_w, w_hi + pad_w, z_lo - pad_z, z_hi + pad_z

    def px(w_mm, z_mm) -> tuple[int, int]:
        u = left + (w_mm - w_lo) / (w_hi - w_lo) * (width - left - right)
        v = top + (z_hi - z_mm) / (z_hi - z_lo) * (height - top - bottom)
        return round(float(u)), round(float(v))

    grey, black, font = (200, 200, 200), (0, 0, 0), cv2.FONT_HERSHEY_SIMPLEX
    cv2.rectangle(img, (left, top), (width - right, height - bottom), black, 1)
    for t in np.linspace(w_lo, w_hi, 6):
        u, _ = px(t, z_lo)
        cv2.line(img, (u, top), (u, height - bottom), grey, 1)
        cv2.putText(img, f"{t:.1f}", (u - 14, height - bottom + 18), font, 0.4, black, 1)
    for t in np.linspace(z_lo, z_hi, 6):
        _, v = px(w_lo, t)
        cv2.line(img, (left, v), (width - right, v), grey, 1)
        cv2.putText(img, f"{t:.1f}", (8, v + 4), font, 0.4, black, 1)
    cv2.putText(img, "width (mm)", (width // 2 - 40, height - 12), font, 0.5, black, 1)
    cv2.putText(img, "z (mm)", (8, top - 6 if top > 12 else 12), font, 0.4, black, 1)
    colours = [(200, 80, 0), (0, 120, 220), (0, 160, 0), (160, 0, 160)]
    for n, (label, fit) in enumerate(fits.items()):
        colour = colours[n % len(colours)]
        w = np.linspace(*fit.domain_mm, 200)
        pts = np.array([px(a_, b_) for a_, b_ in zip(w, fit.z_mm(w), strict=True)], np.int32)
        cv2.polylines(img, [pts], False, colour, 2, cv2.LINE_AA)
        rms = "" if fit.residual_rms_mm is None else f"  rms {fit.residual_rms_mm:.3f} mm"
        y = top + 20 + 18 * n
        cv2.line(img, (width - right - 230, y - 4), (width - right - 205, y - 4), colour, 2)
        cv2.putText(img, f"{label}{rms}", (width - right - 200, y), font, 0.45, black, 1)
    for z, w in a:
        cv2.circle(img, px(w, z), 4, black, -1, cv2.LINE_AA)
    ok, png = cv2.imencode(".png", img)
    if not ok:
        raise OSError("could not encode the fit plot")
    data = png.tobytes()
    if path is not None:
        write_atomic(path, data)
    return data


# --------------------------------------------------------------------------- (c) page


def page_from_entry(origin_xy: tuple[float, float], angle_deg: float) -> Affine:
    """The page map from where its top-left corner sits on the robot (mm) and the direction of
    its +x edge (degrees from robot +x toward +y). Page +y is that direction turned 90°
    clockwise seen from above, because the page is read from above with y pointing down."""
    a = math.radians(angle_deg)
    return _affine(origin_xy, (math.cos(a), math.sin(a)))


def page_from_corners(
    origin_robot_xy: tuple[float, float],
    x_axis_robot_xy: tuple[float, float],
    width_mm: float,
    height_mm: float,
) -> Affine:
    """The page map from two points the arm was jogged to: the page's top-left corner and a
    point along its top edge (usually the top-right corner). The edge only gives the
    direction, so the two should be well apart; a top-right corner farther than the page is
    wide means the page size or the corner is wrong."""
    if width_mm <= 0 or height_mm <= 0:
        raise InputError("the page width and height must be positive")
    d = np.subtract(x_axis_robot_xy, origin_robot_xy).astype(float)
    length = float(np.hypot(*d))
    if length < 10.0:
        raise InputError(
            f"the two corners are only {length:.1f} mm apart; jog to points at least 10 mm "
            "apart along the page's top edge"
        )
    if length > 1.05 * width_mm + 2.0:
        raise InputError(
            f"the two corners are {length:.1f} mm apart but the page is {width_mm:g} mm wide"
        )
    return _affine(origin_robot_xy, tuple(d / length))


def _affine(origin, u) -> Affine:
    ux, uy = float(u[0]), float(u[1])
    vx, vy = uy, -ux  # clockwise of u: page y runs down the page seen from above
    ox, oy = float(origin[0]), float(origin[1])
    clean = lambda v: round(v, 9) + 0.0  # noqa: E731  (no -0.0 or 1e-17 in the file)
    return ((clean(ux), clean(vx), clean(ox)), (clean(uy), clean(vy), clean(oy)))


def _page_points(w: float, h: float, grid: int) -> list[tuple[str, float, float]]:
    corners = [("top-left corner", 0, 0), ("top-right corner", w, 0)]
    corners += [("bottom-right corner", w, h), ("bottom-left corner", 0, h)]
    inner = [
        ("point", float(x), float(y))
        for y in np.linspace(0, h, grid)
        for x in np.linspace(0, w, grid)
    ]
    return [(n, float(x), float(y)) for n, x, y in corners] + inner


def check_page(calibration: Calibration, workspace: Workspace | None = None, grid: int = 9) -> None:
    """Refuse a page the arm cannot reach everywhere: its corners first, then a grid of
    points over it, each at the pen-up, touch and deepest (fully pressed) heights, against the
    calibration's limits and the arm's kinematics. Raises :class:`UnreachableError` naming
    the first bad point."""
    from calli.robot.motion import point_problem

    ws = workspace or MAGICIAN
    lim = calibration.limits
    limits = (lim.r_min_mm, lim.r_max_mm, lim.z_min_mm, lim.z_max_mm)
    deepest = min(min(z for _, z in calibration.width_to_z.knots), calibration.touch_mm)
    heights = [("pen-up", calibration.pen_up_mm), ("touch", calibration.touch_mm)]
    heights.append(("deepest", deepest))
    w, h = calibration.page_width_mm, calibration.page_height_mm
    for name, x, y in _page_points(w, h, max(2, grid)):
        ((rx, ry),) = calibration.page_to_robot_xy(np.array([[x, y]]))
        for height, z in heights:
            why = point_problem((rx, ry, z), ws, limits)
            if why:
                raise UnreachableError(
                    f"the page's {name} (page {x:g}, {y:g} mm; robot {rx:.1f}, {ry:.1f} mm) "
                    f"at the {height} height z {z:g} mm: {why}"
                )


def jog_corner(client: DobotClient) -> tuple[float, float, float]:
    """Where the pen is now (x_mm, y_mm, z_mm), after the user moved the arm to a page corner
    by hand (the unlock button on the forearm) or by jogging. The z of a corner with the pen
    just touching the paper is the touch height."""
    pose = client.get_pose()
    return (round(pose.x_mm, 2), round(pose.y_mm, 2), round(pose.z_mm, 2))


# --------------------------------------------------------------------------- the file


def make_calibration(
    *,
    page_to_robot: Affine = DEFAULT_PAGE,
    page_width_mm: float = 80.0,
    page_height_mm: float = 80.0,
    pen_up_mm: float = 20.0,
    touch_mm: float = 0.0,
    width_to_z: WidthToZ | None = None,
    speed_mm_s: float = 40.0,
    accel_mm_s2: float = 150.0,
    limits: Limits | None = None,
    tool: str | None = None,
    robot_model: str = "dobot-magician",
    measurements: Sequence[tuple[float, float]] = (),
    created: str | None = None,
    check: bool = True,
    workspace: Workspace | None = None,
) -> Calibration:
    """A validated calibration. Without a fitted ``width_to_z`` the map is a placeholder, one
    mm lower per mm of width from the touch height down to 5 mm: run the ladder and the fit
    before trusting line widths. The defaults are conservative (40 mm/s, 150 mm/s²). With
    ``check`` the page must be reachable (:func:`check_page`)."""
    from calli import formats

    if pen_up_mm <= touch_mm:
        raise InputError(f"pen-up z {pen_up_mm:g} mm must be above the touch z {touch_mm:g} mm")
    wz = width_to_z or WidthToZ("linear", ((0.0, touch_mm), (5.0, touch_mm - 5.0)), (0.0, 5.0))
    cal = Calibration(
        robot_model=robot_model,
        page_width_mm=float(page_width_mm),
        page_height_mm=float(page_height_mm),
        page_to_robot=tuple(tuple(float(v) for v in row) for row in page_to_robot),
        pen_up_mm=float(pen_up_mm),
        touch_mm=float(touch_mm),
        width_to_z=wz,
        speed_mm_s=float(speed_mm_s),
        accel_mm_s2=float(accel_mm_s2),
        limits=limits or Limits(),
        tool=tool,
        created=created or time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        measurements=tuple((float(z), float(w)) for z, w in measurements),
    )
    formats.to_dict(cal)  # schema validation: a bad value fails here, not at save time
    if check:
        check_page(cal, workspace)
    return cal


def with_fit(
    calibration: Calibration, fit: WidthToZ, measurements: Sequence[tuple[float, float]]
) -> Calibration:
    """The calibration with a new width→z map and the measurements it was fitted to. Touch
    and pen-up follow the fit (:func:`touch_from_fit`): the touch height is where the fit
    draws its narrowest measured line, and pen-up keeps its clearance above it, so a fit near
    z −40 mm never leaves touch at 0 and the pen 60 mm up."""
    touch = touch_from_fit(fit)
    clearance = max(calibration.pen_up_mm - calibration.touch_mm, MIN_CLEARANCE_MM)
    return replace(
        calibration,
        width_to_z=fit,
        measurements=tuple((float(z), float(w)) for z, w in measurements),
        touch_mm=touch,
        pen_up_mm=touch + clearance,
    )


#: The least pen-up clearance above the touch height a fit leaves (mm).
MIN_CLEARANCE_MM = 10.0


def touch_from_fit(fit: WidthToZ) -> float:
    """The z (mm) at which the fit draws its narrowest measured line: where the pen touches."""
    return round(float(fit.z_mm(fit.domain_mm[0])), 3)


def save_calibration(calibration: Calibration, path: str | Path) -> None:
    """Write calli.calibration v1 atomically (validated on the way)."""
    from calli import formats
    from calli.io import write_atomic

    write_atomic(path, formats.dumps(calibration))
