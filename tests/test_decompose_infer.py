"""The shipped decomposer: it loads, decomposes a glyph into valid strokes, and refuses blanks."""

from __future__ import annotations

import numpy as np
import pytest

from calli import formats as F
from calli.decompose.infer import InferenceConfig, load_model
from calli.decompose.methods import make
from calli.errors import InputError, ModelError
from calli.io import read_image
from calli.resources import data_dir, weights_dir

YONG = data_dir() / "examples" / "yong.png"


@pytest.fixture(scope="module")
def fitted():
    return make("model+fit")


def test_shipped_weights_load_with_their_recipe():
    model = load_model()
    assert model.cfg.canvas == 128
    assert model.weights_id.startswith("decomposer-v1@")
    assert (weights_dir() / "decomposer-v1.json").exists()
    assert isinstance(model.inference, InferenceConfig)
    assert model.inference.later_window == 48.0 and model.inference.prune_px == 20


def test_inference_config_round_trips_and_refuses_strangers():
    ic = InferenceConfig()
    assert InferenceConfig.from_dict(ic.to_dict()) == ic
    with pytest.raises(ModelError, match="v2"):
        InferenceConfig.from_dict({**ic.to_dict(), "version": 2})
    with pytest.raises(ModelError, match="unknown settings snap_axis"):
        InferenceConfig.from_dict({**ic.to_dict(), "snap_axis": False})


def test_glyph_decomposes_into_valid_strokes(fitted):
    grey = read_image(YONG)
    s = fitted(grey, source="yong.png")
    doc = F.to_dict(s)  # validates against the schema
    assert doc["format"] == "calli.strokes"
    assert s.canvas == F.Canvas(grey.shape[1], grey.shape[0])
    assert s.provenance.method == "model+fit" and s.provenance.source == "yong.png"
    assert s.provenance.weights.startswith("decomposer-v1@")
    assert s.provenance.ink_coverage > 0.97
    assert s.strokes and s.glyph_png
    pts = np.array([p for st in s.strokes for g in st.segments for p in (g.p0, g.p2)])
    assert (pts > -5).all() and (pts < 261).all()  # strokes stay on the 256-px glyph


def test_any_polarity_size_and_channels(fitted):
    grey = read_image(YONG)
    light_on_dark = 1 - grey
    rgba = np.dstack(
        [
            np.repeat((grey * 255).astype(np.uint8)[:, :, None], 3, 2),
            np.full(grey.shape, 255, np.uint8),
        ]
    )
    small = grey[::2, ::2]
    out = fitted.batch([light_on_dark, rgba, small])
    assert all(o.strokes for o in out)
    assert out[2].canvas == F.Canvas(128, 128)


@pytest.mark.parametrize("img", [np.ones((64, 64)), np.zeros((64, 64))], ids=["blank", "all-ink"])
def test_blank_or_all_ink_refused(fitted, img):
    with pytest.raises(InputError, match="blank|all ink"):
        fitted(img)


def test_missing_weights_are_a_model_error(tmp_path):
    with pytest.raises(ModelError):
        load_model(tmp_path / "nope.safetensors")


def test_box_ink_lands_on_the_right_pixels():
    import torch

    from calli.decompose.draw import box_ink

    rec = {
        "window": torch.tensor([16.0]),
        "cursor": torch.tensor([[64.5, 64.5]]),
        "p0": torch.zeros(1, 2),
        "p1": torch.tensor([[0.5, 0.0]]),
        "p2": torch.tensor([[1.0, 0.0]]),  # to (72.5, 64.5): a horizontal stroke 8 px long
    }
    r = torch.tensor([1.8])
    cov, origin = box_ink(rec, torch.tensor([True]), r, r, 8, 0.5)
    box = (cov[0] > 0.5).numpy()
    ys, xs = np.nonzero(box)
    ys, xs = ys + int(origin[0, 1]), xs + int(origin[0, 0])
    assert set(ys.tolist()) == {63, 64, 65}  # pixel centres within 1.8 px of y = 64.5
    assert xs.min() == 63 and xs.max() == 73
    off, _ = box_ink(rec, torch.tensor([False]), r, r, 8, 0.5)
    assert off.abs().max() == 0  # a lifted pen draws nothing


def test_fit_is_optional_and_keeps_the_stroke_count(fitted):
    grey = read_image(YONG)
    raw = make("model")(grey)
    out = fitted(grey)
    assert len(raw.strokes) == len(out.strokes) > 0
    assert (raw.provenance.method, out.provenance.method) == ("model", "model+fit")
    assert raw.strokes != out.strokes


def test_rules_order_is_a_permutation_of_the_drawn_strokes():
    grey = read_image(YONG)
    drawn = make("model")(grey)
    rules = make("model+rules")(grey)
    assert rules.provenance.method == "model+rules"
    assert sorted(map(repr, drawn.strokes)) == sorted(map(repr, rules.strokes))
    with pytest.raises(InputError, match="unknown or repeated part"):
        make("model+random")


def test_trace_gives_the_steps_that_drew_the_strokes(fitted):
    strokes, steps = fitted.trace(read_image(YONG))
    assert steps and all({"window", "round", "segment"} <= set(s) for s in steps)
    assert sum(s["segment"] is not None for s in steps) >= len(strokes.strokes)
