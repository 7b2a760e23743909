"""Shared fixtures. ``pytest --regen-golden`` rewrites the golden files instead of comparing."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "formats" / "examples"
GOLDEN = Path(__file__).resolve().parent / "golden"


def pytest_addoption(parser):
    parser.addoption("--regen-golden", action="store_true", help="rewrite golden files")


@pytest.fixture
def regen(request) -> bool:
    return request.config.getoption("--regen-golden")


@pytest.fixture
def golden_image(regen):
    """Compare a uint8 image with tests/golden/NAME, or rewrite it with --regen-golden.

    Anti-aliased edges may move by a level or two across OpenCV builds, so the check allows a
    small mean difference and a small share of differing pixels, and says where they differ.
    """
    from PIL import Image

    def check(name: str, img: np.ndarray) -> None:
        path = GOLDEN / name
        if regen or not path.exists():
            Image.fromarray(img).save(path)
            if not regen:
                pytest.fail(f"golden file {name} was missing and has been written; rerun")
            return
        want = np.asarray(Image.open(path))
        assert want.shape == img.shape, f"{name}: shape {img.shape} != golden {want.shape}"
        diff = np.abs(want.astype(int) - img.astype(int))
        off = diff.max(axis=-1) if diff.ndim == 3 else diff
        bad = off > 48
        if bad.mean() > 0.002 or diff.mean() > 0.5:
            ys, xs = np.nonzero(bad)
            where = (
                f"rows {ys.min()}–{ys.max()}, cols {xs.min()}–{xs.max()}"
                if len(ys)
                else "spread thinly"
            )
            Image.fromarray(img).save(path.with_suffix(".actual.png"))
            pytest.fail(
                f"{name}: {bad.mean():.2%} of pixels differ by > 48 "
                f"(mean diff {diff.mean():.2f}), {where}; "
                f"see {path.with_suffix('.actual.png').name}, or rerun with --regen-golden"
            )

    return check


@pytest.fixture
def strokes_example() -> Path:
    return EXAMPLES / "strokes.v1.json"


@pytest.fixture
def trajectory_example() -> Path:
    return EXAMPLES / "trajectory.v1.json"


@pytest.fixture
def calibration_example() -> Path:
    return EXAMPLES / "calibration.v1.json"
