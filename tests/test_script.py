"""Scripts: the spec's script part, detection, and the pen reading of Latin cursive."""

import numpy as np
import pytest

from calli.bench import hershey
from calli.decompose import latin
from calli.decompose.methods import make
from calli.decompose.preprocess import prepare
from calli.decompose.spec import DecomposeSpec
from calli.errors import UsageError


def test_spec_script_round_trip():
    s = DecomposeSpec.parse("skeleton+fit+latin")
    assert s.script == "latin" and str(s) == "skeleton+fit+latin"
    assert str(DecomposeSpec.parse("skeleton+fit+auto")) == "skeleton+fit"
    assert DecomposeSpec.parse("skeleton+fit").with_options(script="other").name.endswith("+other")
    with pytest.raises(UsageError):
        DecomposeSpec.parse("skeleton+latin+hanzi")
    with pytest.raises(UsageError):
        DecomposeSpec(script="klingon")


def test_script_of_char():
    assert latin.script_of_char("永") == "hanzi"
    assert latin.script_of_char("é") == "latin"
    assert latin.script_of_char("க") == "other"


def _letter(face: str, ch: str) -> np.ndarray:
    font = hershey.read_face(hershey.font_dir() / f"{face}.jhf")
    return hershey.render(hershey.to_px(font[ch], 256, None)) / 255.0


def test_detect_from_char_and_image():
    img = _letter("timesi", "e")  # a training face, not a benchmark one
    mask = prepare(img).mask
    assert latin.detect("auto", mask, "永") == "hanzi"
    assert latin.detect("auto", mask, None) == "latin"
    assert latin.detect("hanzi", mask, "e") == "hanzi"


def test_loop_and_cusp_are_traversed():
    # An "l" loop and an "e" loop: one pen stroke each; the hanzi grammar cuts them.
    for ch in "le":
        img = _letter("timesi", ch)
        pen = make("skeleton+fit+latin")(img)
        assert len(pen.strokes) == 1, ch


def test_rings_spliced_into_the_chain_they_touch():
    ring = np.array([[0.0, 0], [4, 0], [4, 4], [0, 4], [0, 0]])
    tail = np.array([[0.0, 0], [-5, 0]])
    out = latin.splice_rings([(ring, True), (tail, False)])
    assert len(out) == 1 and not out[0][1] and len(out[0][0]) == len(ring) + len(tail)


def test_pen_order_left_to_right_dot_last():
    stem = np.array([[10.0, 10], [10, 50]])
    dot = np.array([[9.0, 2], [11, 2]])
    right = np.array([[30.0, 10], [30, 50]])
    out = latin.order_pen([right, dot, stem])
    assert [o[0, 0] for o in out] == [10.0, 9.0, 30.0]


def test_the_bundled_examples_are_read_in_their_script_from_the_ink_alone():
    from calli.io import read_image
    from calli.resources import data_dir

    want = {"cursive-word": "latin", "yong": "hanzi", "long-ukai": "hanzi"}
    for name, script in want.items():
        mask = prepare(read_image(data_dir() / "examples" / f"{name}.png")).mask
        assert latin.detect("auto", mask, None) == script, name
