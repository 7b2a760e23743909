"""The recipe behind the README's table, pinned: a change to any method's recipe fails here.

Five benchmark glyphs (every 40th of kaiti200, 1 to 24 strokes), every shipped method, and the
figures they gave when the recipe was last changed on purpose. SNR moves in steps of a whole
stroke; CD and τ move with any change to snapping, pruning, joining, the ink guarantee, the fit
or the order. When a change is meant, re-measure with ``calli bench`` and update both the
README and these numbers in the same commit.
"""

from __future__ import annotations

import pytest

from calli.bench.groundtruth import load_set
from calli.bench.metrics import aggregate, evaluate
from calli.decompose.methods import make

PINNED = {  # spec: (SNR, CD px, τ, IoU)
    "skeleton": (0.9683, 1.097, 0.8315, 0.9078),
    "skeleton+fit": (0.9683, 0.6599, 0.8315, 0.9424),
    "model": (1.0146, 0.922, 0.400, 0.9177),
    "model+fit": (1.0146, 0.7031, 0.5175, 0.9374),
}
TOL = {"snr": 0.005, "cd": 0.02, "tau": 0.02, "iou": 0.004}


@pytest.fixture(scope="module")
def glyphs():
    return load_set()[::40][:5]


@pytest.mark.parametrize("spec", list(PINNED))
def test_method_figures_are_pinned(spec, glyphs):
    run = make(spec)
    row = aggregate([evaluate(run(g.image), g) for g in glyphs])
    for key, want in zip(("snr", "cd", "tau", "iou"), PINNED[spec], strict=True):
        assert row[key] == pytest.approx(want, abs=TOL[key]), (spec, key, row[key])
