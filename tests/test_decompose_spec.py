"""One way in: a spec parsed from one string form and printed back; methods behind a protocol."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from calli.decompose.methods import Decomposer, make
from calli.decompose.spec import DEFAULT, DecomposeSpec
from calli.errors import InputError
from calli.io import read_image
from calli.resources import data_dir

YONG = data_dir() / "examples" / "yong.png"


@pytest.mark.parametrize(
    ("text", "spec"),
    [
        ("skeleton", DecomposeSpec("skeleton", fit=False)),
        ("skeleton+fit", DecomposeSpec("skeleton", fit=True)),
        ("model", DecomposeSpec("model", fit=False)),
        ("model+fit+rules", DecomposeSpec("model", fit=True, order="rules")),
        ("model+fit:w/x.safetensors", DecomposeSpec("model", True, None, "w/x.safetensors")),
    ],
)
def test_parse_and_print_back(text, spec):
    assert DecomposeSpec.parse(text) == spec
    assert str(spec) == text
    assert DecomposeSpec.parse(str(spec)) == spec


def test_the_natural_order_is_implied():
    assert str(DecomposeSpec.parse("skeleton+fit+rules")) == "skeleton+fit"
    assert str(DecomposeSpec.parse("model+drawn")) == "model"
    assert DecomposeSpec.parse("model+rules").effective_order == "rules"
    assert DecomposeSpec.parse(DEFAULT) == DecomposeSpec("learned")  # the default
    assert DecomposeSpec() == DecomposeSpec.parse("skeleton+fit")  # the rules, fitted


@pytest.mark.parametrize(
    ("text", "why"),
    [
        ("brush", "unknown method"),
        ("skeleton+drawn", "needs -m model"),
        ("skeleton:w.safetensors", "takes no weights"),
        ("model+fit+fit", "repeated"),
        ("model+zigzag", "unknown or repeated"),
        ("model:", "weights missing"),
        ("+fit", "no method"),
    ],
)
def test_bad_specs_say_why(text, why):
    with pytest.raises(InputError, match=why):
        DecomposeSpec.parse(text)


@given(
    st.sampled_from(["skeleton", "model"]),
    st.booleans(),
    st.sampled_from([None, "drawn", "rules"]),
    st.one_of(st.none(), st.from_regex(r"[a-z0-9_./-]{1,12}", fullmatch=True)),
)
def test_every_valid_spec_round_trips(method, fit, order, weights):
    try:
        spec = DecomposeSpec(method, fit, order, weights)
    except InputError:
        return
    assert DecomposeSpec.parse(str(spec)) == spec


def test_provenance_is_the_spec_name():
    grey = read_image(YONG)
    for text in ("skeleton", "skeleton+fit"):
        run = make(text)
        assert isinstance(run, Decomposer)
        out = run(grey, source="y.png")
        assert out.provenance.method == text and out.provenance.source == "y.png"
        assert out.provenance.ink_coverage is not None


def test_batch_and_trace_agree_with_one_call():
    grey = read_image(YONG)
    run = make("skeleton+fit")
    one = run(grey)
    (two,) = run.batch([grey])
    traced, steps = run.trace(grey)
    assert one.strokes == two.strokes == traced.strokes and steps == []


def test_pipeline_twin_matches_the_decomposer():
    from calli import pipeline

    grey = read_image(YONG)
    a = pipeline.decompose(grey)
    b = pipeline.decomposer("learned", fit=True)(grey)  # the default
    assert a.strokes == b.strokes
    assert np.isclose(a.provenance.ink_coverage, b.provenance.ink_coverage)
