"""The tools' footprints: the fast outlines are, bit for bit, the plain np.linspace ones."""

from __future__ import annotations

import math

import numpy as np
import pytest

from calli.utensils import Brush, Fude


def brush_outline(tool: Brush, x, y, r_px, theta_deg, canvas_w) -> np.ndarray:
    """The brush outline as first written, with np.linspace and np.vstack."""
    r = max(float(r_px), 0.5)
    length = max(tool.tip_length_px(r, canvas_w), r * 1.0001)
    th = math.radians(theta_deg)
    half = math.acos(min(r / length, 1.0))
    n = max(8, int(2 * math.pi * r / 1.5))
    t = np.linspace(th + half, th + 2 * math.pi - half, n)
    arc = np.column_stack([x + r * np.cos(t), y + r * np.sin(t)])
    tip = np.array([[x + length * math.cos(th), y + length * math.sin(th)]])
    return np.vstack([arc, tip])


def fude_outline(tool: Fude, x, y, r_px, theta_deg, canvas_w) -> np.ndarray:
    r = max(float(r_px), 0.5)
    a = tool.aspect * r
    th = math.radians(theta_deg)
    n = max(12, int(2 * math.pi * a / 1.5))
    t = np.linspace(0, 2 * math.pi, n, endpoint=False)
    ex, ey = a * np.cos(t), r * np.sin(t)
    c, s = math.cos(th), math.sin(th)
    return np.column_stack([x + c * ex - s * ey, y + s * ex + c * ey])


@pytest.mark.parametrize(("tool", "plain"), [(Brush(), brush_outline), (Fude(), fude_outline)])
def test_outline_is_the_linspace_one_bit_for_bit(tool, plain):
    rng = np.random.default_rng(0)
    for _ in range(3000):
        canvas_w = float(rng.choice([128, 256, 1024, 2048]))
        x, y = rng.uniform(-50, 2100, 2)
        r = float(rng.choice([0.1, 0.5, rng.uniform(0, 3), rng.uniform(0, 150)]))
        theta = float(rng.choice([0.0, 90.0, -180.0, rng.uniform(-400, 400)]))
        got = tool.polygon(x, y, r, theta, canvas_w)
        want = plain(tool, x, y, r, theta, canvas_w)
        assert got.shape == want.shape
        assert got.tobytes() == want.tobytes()
