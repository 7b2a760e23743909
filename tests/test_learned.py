"""The learned order: decoding, antisymmetry, the shipped weights, and the spec that uses them."""

import numpy as np
import pytest

from calli.decompose import learned
from calli.decompose.spec import DecomposeSpec
from calli.errors import UsageError


def test_decode_finds_the_order_the_scores_say():
    rng = np.random.default_rng(1)
    truth = rng.permutation(7)
    s = np.zeros((7, 7))
    for a in range(7):
        for b in range(7):
            if a != b:
                s[truth[a], truth[b]] = 3.0 if a < b else -3.0
    assert learned.decode(s, start=list(range(7))) == truth.tolist()


def test_decode_keeps_the_start_without_an_opinion():
    assert learned.decode(np.zeros((5, 5)), start=[4, 2, 0, 1, 3]) == [4, 2, 0, 1, 3]


def test_shipped_weights_antisymmetric_and_reorder_keeps_strokes():
    w = learned.load()
    lines = [np.array([[10.0, 20 + 30 * k], [200, 25 + 30 * k]]) for k in range(4)]
    s = learned.pair_logits(w, lines, 256.0)
    assert np.allclose(s, -s.T)
    # Four 横 top to bottom, given bottom-up: the model puts the top one first.
    order = learned.decode(learned.pair_logits(w, lines[::-1], 256.0))
    assert order[0] == 3


def test_spec_learned():
    s = DecomposeSpec.parse("skeleton+fit+learned")
    assert s.order == "learned" and str(s) == "skeleton+fit+learned"
    with pytest.raises(UsageError):
        DecomposeSpec.parse("reference+fit+learned")


def test_learned_decomposer_on_a_kaiti_glyph():
    from calli.bench.groundtruth import load_set
    from calli.decompose.methods import make

    g = load_set("kaiti200", limit=3)[2]
    a = make("skeleton+fit")(g.image, char=g.char)
    b = make("skeleton+fit+learned")(g.image, char=g.char)
    assert b.provenance.method == "skeleton+fit+learned"
    assert sorted(map(id, a.strokes)) != [] and len(a.strokes) == len(b.strokes)
