"""The emulated pen: the motion a queued command makes, the record of where the pen touched
the paper, and that record drawn as a picture the way :func:`calli.render.ink` draws strokes."""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from calli.robot.workspace import Joints, Point

if TYPE_CHECKING:
    import numpy as np


class PenRecorder:
    """Turns the pen tip's path into polylines of the parts at or below the paper height."""

    def __init__(self, paper_z_mm: float, start: Point) -> None:
        self.paper_z_mm = paper_z_mm
        self.strokes: list[list[Point]] = []
        self._last = start
        if start[2] <= paper_z_mm:
            self.strokes.append([start])

    def move(self, p: Point) -> None:
        a, pz = self._last, self.paper_z_mm
        if p == a:
            return
        down_a, down_b = a[2] <= pz, p[2] <= pz
        if down_a != down_b:
            t = (pz - a[2]) / (p[2] - a[2])
            crossing = (a[0] + t * (p[0] - a[0]), a[1] + t * (p[1] - a[1]), pz)
            if down_a:
                self.strokes[-1].append(crossing)
            else:
                self.strokes.append([crossing, p])
        elif down_a:
            self.strokes[-1].append(p)
        self._last = p


@dataclass
class Motion:
    """One queued command being executed: its path (x, y, z, r) and how long it takes."""

    index: int
    path: list[Joints]
    duration_s: float
    start_s: float = 0.0
    lengths: list[float] = field(default_factory=list)

    def __post_init__(self) -> None:
        total, self.lengths = 0.0, [0.0]
        for a, b in itertools.pairwise(self.path):
            total += math.dist(a[:3], b[:3])
            self.lengths.append(total)

    def split(self, fraction: float) -> list[Joints]:
        """The path travelled up to ``fraction`` of the length, ending at the exact spot."""
        if len(self.path) < 2 or self.lengths[-1] == 0.0:
            return self.path[:1]
        goal = fraction * self.lengths[-1]
        out = [self.path[0]]
        for i in range(1, len(self.path)):
            if self.lengths[i] >= goal:
                a, b = self.path[i - 1], self.path[i]
                span = self.lengths[i] - self.lengths[i - 1]
                t = 0.0 if span == 0 else (goal - self.lengths[i - 1]) / span
                out.append(tuple(u + t * (v - u) for u, v in zip(a, b, strict=True)))  # type: ignore[arg-type]
                return out
            out.append(self.path[i])
        return out


def render_touches(
    strokes: Sequence[Sequence[Point]],
    here_mm: Point,
    path: str | Path | None,
    *,
    px_per_mm: float = 4.0,
    pen_width_mm: float = 0.5,
    margin_mm: float = 5.0,
    bounds_mm: tuple[float, float, float, float] | None = None,
    width_mm: Callable[[np.ndarray], np.ndarray] | None = None,
) -> np.ndarray:
    """Draw a touch record (polylines of x, y, z mm), seen from above with the robot below the
    picture (+x points up the image, +y to the left), black on white. ``bounds_mm`` is (x_min,
    y_min, x_max, y_max); by default the drawing's extent (or ``here_mm``) plus ``margin_mm``.
    ``width_mm`` maps an array of pen z (mm) to line widths (mm), e.g. the inverse of a
    calibration's width→z map, so a pressed brush shows as a wide line; without it every line
    is ``pen_width_mm`` wide. Writes a PNG when ``path`` is given; returns the uint8 image
    (0 = ink)."""
    import numpy as np

    if bounds_mm is None:
        pts = [p for s in strokes for p in s] or [tuple(here_mm)]
        xs, ys = [p[0] for p in pts], [p[1] for p in pts]
        bounds_mm = (min(xs) - margin_mm, min(ys) - margin_mm)
        bounds_mm += (max(xs) + margin_mm, max(ys) + margin_mm)
    x_min, y_min, x_max, y_max = bounds_mm
    height = max(1, math.ceil((x_max - x_min) * px_per_mm))
    width = max(1, math.ceil((y_max - y_min) * px_per_mm))
    lines, widths = [], []
    for stroke in strokes:
        xyz = np.asarray(stroke, dtype=float).reshape(-1, 3)
        # Column from y, row from x, in continuous px (pixel j covers [j, j+1)), then moved to
        # stamp_discs' grid of pixel centres at integers, as calli.render draws.
        cols = (y_max - xyz[:, 1]) * px_per_mm - 0.5
        rows = (x_max - xyz[:, 0]) * px_per_mm - 0.5
        lines.append(np.column_stack([cols, rows]))
        w = pen_width_mm if width_mm is None else width_mm(xyz[:, 2])
        widths.append(np.broadcast_to(np.asarray(w, dtype=float), len(xyz)) * px_per_mm)
    coverage = stamp_discs((height, width), lines, widths)
    image = np.round(255.0 * (1.0 - coverage)).astype(np.uint8)
    if path is not None:
        Path(path).write_bytes(png_bytes(image, str(path)))
    return image


def stamp_discs(
    shape_hw: tuple[int, int],
    polylines_px: Sequence[np.ndarray],
    widths_px: Sequence[np.ndarray],
    supersample: int = 4,
) -> np.ndarray:
    """Ink coverage in [0, 1] (H, W) of variable-width lines: discs of the local width every
    quarter pixel along each polyline (N, 2: column, row; pixel centres at integers), drawn on a
    supersampled canvas and box-filtered, the way :func:`calli.render.ink` draws strokes, so the
    two can be compared pixel for pixel."""
    import cv2
    import numpy as np

    ss, one = max(1, int(supersample)), 16  # cv2 takes 4 fractional bits
    h, w = shape_hw
    big = np.zeros((h * ss, w * ss), np.uint8)
    for xy, wd in zip(polylines_px, widths_px, strict=True):
        xy, wd = np.asarray(xy, float).reshape(-1, 2), np.asarray(wd, float).reshape(-1)
        if len(xy) > 1:
            seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
            along = np.concatenate([[0.0], np.cumsum(seg)])
            t = np.linspace(0.0, along[-1], max(2, int(np.ceil(along[-1] * 4)) + 1))
            xy = np.column_stack([np.interp(t, along, xy[:, 0]), np.interp(t, along, xy[:, 1])])
            wd = np.interp(t, along, wd)
        for (x, y), d in zip((xy + 0.5) * ss - 0.5, wd * ss, strict=True):
            radius = max(d / 2.0, 0.5 * ss)
            centre = (round(x * one), round(y * one))
            cv2.circle(big, centre, round(radius * one), 255, -1, cv2.LINE_8, 4)
    if ss > 1:
        big = cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA)
    return big.astype(np.float32) / 255.0


def png_bytes(image: np.ndarray, name: str = "image") -> bytes:
    """PNG encoding of a uint8 image."""
    import cv2

    ok, png = cv2.imencode(".png", image)
    if not ok:
        raise OSError(f"could not encode {name} as PNG")
    return png.tobytes()
