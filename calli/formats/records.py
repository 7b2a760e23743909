"""The frozen records every stage shares. Units are in the names: ``_px`` canvas pixels,
``_mm`` millimetres on paper or at the robot, ``_deg`` degrees."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calli import __version__

STROKES = "calli.strokes"
TRAJECTORY = "calli.trajectory"
CALIBRATION = "calli.calibration"

#: The largest canvas side, and the largest |coordinate| in px, that calli accepts.
MAX_CANVAS_PX = 16384
#: The largest page side (mm) a file may state.
MAX_PAGE_MM = 10000.0


@dataclass(frozen=True)
class Canvas:
    width_px: int
    height_px: int


@dataclass(frozen=True)
class Provenance:
    method: str = "unknown"
    weights: str | None = None
    calli_version: str = __version__
    source: str | None = None
    ink_coverage: float | None = None  # share of the glyph's ink the strokes cover, 0–1
    fallback: str | None = None  # why a method fell back to another, e.g. "reference: low …"


@dataclass(frozen=True)
class Segment:
    """A quadratic Bézier p0 → p2 with control p1 (px) and full widths w0, w1 (px) at its ends."""

    p0: tuple[float, float]
    p1: tuple[float, float]
    p2: tuple[float, float]
    w0: float
    w1: float


@dataclass(frozen=True)
class Stroke:
    """One pen-down run; on a page, ``glyph`` is the index of its glyph in ``Page.glyphs``."""

    segments: tuple[Segment, ...]
    glyph: int | None = None


@dataclass(frozen=True)
class GlyphBox:
    """One character's cell on a page's canvas: (x0, y0, x1, y1) px."""

    box_px: tuple[float, float, float, float]
    char: str | None = None


@dataclass(frozen=True)
class Page:
    """A canvas that is a sheet of paper: its size (the canvas spans it exactly) and its glyphs
    in writing order."""

    width_mm: float
    height_mm: float
    glyphs: tuple[GlyphBox, ...]


@dataclass(frozen=True)
class Strokes:
    """Ordered strokes over a canvas: the output of decompose (a glyph) or compose (a page)."""

    canvas: Canvas
    strokes: tuple[Stroke, ...]
    glyph_png: bytes | None = None  # binarised source glyph, black ink on white
    provenance: Provenance = field(default_factory=Provenance)
    extra: dict = field(default_factory=dict)  # unknown top-level keys, kept verbatim
    page: Page | None = None

    format = STROKES


@dataclass(frozen=True)
class Tool:
    """A writing tool by name, with the geometry parameters it was modelled with."""

    name: str
    params: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Trajectory:
    """Tool poses along each stroke: the output of refine.

    ``strokes`` holds one float array per stroke, shape (N, 4): x_px, y_px, r_px, theta_deg.
    On a page, ``glyph_of`` gives each stroke's glyph index (one entry per stroke).
    """

    canvas: Canvas
    tool: Tool
    strokes: tuple[np.ndarray, ...]
    glyph_png: bytes | None = None
    provenance: Provenance = field(default_factory=Provenance)
    extra: dict = field(default_factory=dict)
    page: Page | None = None
    glyph_of: tuple[int, ...] = ()

    format = TRAJECTORY


@dataclass(frozen=True)
class WidthToZ:
    """Stroke width on paper (mm) → robot z (mm), piecewise linear through ``knots``."""

    kind: str  # "linear" or "piecewise-linear"
    knots: tuple[tuple[float, float], ...]  # (width_mm, z_mm), sorted by width
    domain_mm: tuple[float, float]
    residual_rms_mm: float | None = None

    def z_mm(self, width_mm: np.ndarray | float) -> np.ndarray:
        w = np.clip(np.asarray(width_mm, dtype=float), *self.domain_mm)
        ws, zs = zip(*self.knots, strict=True)
        if self.kind == "linear":
            slope = (zs[1] - zs[0]) / (ws[1] - ws[0])
            return zs[0] + slope * (w - ws[0])
        return np.interp(w, ws, zs)


@dataclass(frozen=True)
class Limits:
    """The user's reach and z limits for the arm (mm), stored in a calibration. The arm's own
    kinematics are :class:`calli.robot.workspace.Workspace`."""

    r_min_mm: float = 80.0
    r_max_mm: float = 320.0
    z_min_mm: float = -90.0
    z_max_mm: float = 150.0


@dataclass(frozen=True)
class Calibration:
    """Page → robot placement and width → z for one robot and tool."""

    robot_model: str
    page_width_mm: float
    page_height_mm: float
    page_to_robot: tuple[tuple[float, float, float], tuple[float, float, float]]
    pen_up_mm: float
    touch_mm: float
    width_to_z: WidthToZ
    speed_mm_s: float = 50.0
    accel_mm_s2: float = 200.0
    limits: Limits = field(default_factory=Limits)
    tool: str | None = None
    created: str | None = None
    measurements: tuple[tuple[float, float], ...] = ()  # (z_mm, width_mm)
    extra: dict = field(default_factory=dict)

    format = CALIBRATION

    def page_to_robot_xy(self, xy_mm: np.ndarray) -> np.ndarray:
        """(N, 2) page mm → (N, 2) robot mm."""
        m = np.asarray(self.page_to_robot, dtype=float)
        return np.asarray(xy_mm, dtype=float) @ m[:, :2].T + m[:, 2]


CalliFile = Strokes | Trajectory | Calibration
