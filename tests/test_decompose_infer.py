"""The shipped decomposer: it loads, decomposes a glyph into valid strokes, and refuses blanks."""

from __future__ import annotations

import numpy as np
import pytest

from calli import formats as F
from calli.decompose.infer import decompose, decompose_batch, load_model
from calli.errors import InputError, ModelError
from calli.io import read_image
from calli.resources import data_dir, weights_dir

YONG = data_dir() / "examples" / "yong.png"


@pytest.fixture(scope="module")
def model():
    return load_model()


def test_shipped_weights_load(model):
    assert model.cfg.canvas == 128
    assert model.weights_id.startswith("decomposer-v1@")
    assert (weights_dir() / "decomposer-v1.json").exists()


def test_glyph_decomposes_into_valid_strokes(model):
    grey = read_image(YONG)
    s = decompose(grey, model=model, source="yong.png")
    doc = F.to_dict(s)  # validates against the schema
    assert doc["format"] == "calli.strokes"
    assert s.canvas == F.Canvas(grey.shape[1], grey.shape[0])
    assert s.provenance.method == "model+fit" and s.provenance.source == "yong.png"
    assert s.strokes and s.glyph_png
    pts = np.array([p for st in s.strokes for g in st.segments for p in (g.p0, g.p2)])
    assert (pts > -5).all() and (pts < 261).all()  # strokes stay on the 256-px glyph


def test_any_polarity_size_and_channels(model):
    grey = read_image(YONG)
    light_on_dark = 1 - grey
    rgba = np.dstack(
        [
            np.repeat((grey * 255).astype(np.uint8)[:, :, None], 3, 2),
            np.full(grey.shape, 255, np.uint8),
        ]
    )
    small = grey[::2, ::2]
    out = decompose_batch([light_on_dark, rgba, small], model)
    assert all(o.strokes for o in out)
    assert out[2].canvas == F.Canvas(128, 128)


@pytest.mark.parametrize("img", [np.ones((64, 64)), np.zeros((64, 64))], ids=["blank", "all-ink"])
def test_blank_or_all_ink_refused(model, img):
    with pytest.raises(InputError, match="blank|all ink"):
        decompose(img, model=model)


def test_missing_weights_are_a_model_error(tmp_path):
    with pytest.raises(ModelError):
        load_model(tmp_path / "nope.safetensors")


def test_box_ink_lands_on_the_right_pixels():
    import torch

    from calli.decompose.infer import _box_ink

    rec = {
        "window": torch.tensor([16.0]),
        "cursor": torch.tensor([[64.5, 64.5]]),
        "p0": torch.zeros(1, 2),
        "p1": torch.tensor([[0.5, 0.0]]),
        "p2": torch.tensor([[1.0, 0.0]]),  # to (72.5, 64.5): a horizontal stroke 8 px long
    }
    r = torch.tensor([1.8])
    cov, origin = _box_ink(rec, torch.tensor([True]), r, r, 8)
    box = (cov[0] > 0.5).numpy()
    ys, xs = np.nonzero(box)
    ys, xs = ys + int(origin[0, 1]), xs + int(origin[0, 0])
    assert set(ys.tolist()) == {63, 64, 65}  # pixel centres within 1.8 px of y = 64.5
    assert xs.min() == 63 and xs.max() == 73
    off, _ = _box_ink(rec, torch.tensor([False]), r, r, 8)
    assert off.abs().max() == 0  # a lifted pen draws nothing


def test_fit_is_optional_and_keeps_the_stroke_count(model):
    grey = read_image(YONG)
    raw, fitted = decompose(grey, model=model, fit=False), decompose(grey, model=model)
    assert len(raw.strokes) == len(fitted.strokes) > 0
    assert (raw.provenance.method, fitted.provenance.method) == ("model", "model+fit")
    assert raw.strokes != fitted.strokes


def test_rules_order_is_a_permutation_of_the_drawn_strokes(model):
    grey = read_image(YONG)
    drawn = decompose(grey, model=model, fit=False)
    rules = decompose(grey, model=model, fit=False, order="rules")
    assert sorted(map(repr, drawn.strokes)) == sorted(map(repr, rules.strokes))
    with pytest.raises(InputError, match="unknown order"):
        decompose(grey, model=model, order="random")
