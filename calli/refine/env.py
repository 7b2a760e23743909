"""CalliEnv: a gymnasium environment in which an agent writes one coarse stroke with a tool.

Stage 2 of CalliRewrite (§III-B). The writing itself, state, action and rewards are
:class:`calli.refine.writer.StrokeWriter` (its module docstring says what each means); this
module adds gymnasium's spaces, seeded resets and the registration, so that refinement at
inference never imports gymnasium. Nothing here imports tianshou: the env is usable with any
RL library.
"""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
import numpy as np

from calli.formats import Strokes
from calli.refine.glyphs import Glyph, directions, synthetic_glyphs
from calli.refine.writer import (
    IOU_SCALE,
    OBS_DIM,
    OBS_VERSION,
    StrokeWriter,
    action_dim,
    r_cap_px,
)

__all__ = [
    "ENV_ID",
    "IOU_SCALE",
    "OBS_DIM",
    "OBS_VERSION",
    "CalliEnv",
    "Glyph",
    "action_dim",
    "directions",
    "r_cap_px",
    "synthetic_glyphs",
]

ENV_ID = "calli/CalliEnv-v0"


class CalliEnv(StrokeWriter, gym.Env):
    """One stroke of one glyph per episode (see calli.refine.writer for state and rewards).

    ``glyphs`` are coarse Strokes carrying their glyph image; None gives synthetic glyphs
    (random Béziers and perturbed coarse strokes), enough for tests and the env checker.
    ``reset(options={"glyph": g, "stroke": k})`` picks a glyph index and a stroke.
    """

    metadata = {"render_modes": []}  # noqa: RUF012

    def __init__(self, tool: str = "brush", glyphs: Sequence[Strokes] | None = None, **kw) -> None:
        StrokeWriter.__init__(self, tool, glyphs, **kw)
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (OBS_DIM,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (self.act_dim,), np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        gi = options.get("glyph")
        gi = int(self.np_random.integers(len(self.glyphs))) if gi is None else int(gi)
        k = options.get("stroke")
        k = int(self.np_random.integers(len(self.glyphs[gi].points))) if k is None else int(k)
        return self.start(gi, k), {"glyph": gi, "stroke": k}


gym.register(id=ENV_ID, entry_point="calli.refine.env:CalliEnv")
