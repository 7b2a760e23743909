"""The complex validation set: held out of the segmentation's training, apart from the benchmark."""

import pytest


def _chars_or_skip():
    from calli.errors import CalliError
    from calli.resources import data_dir

    try:
        from calli.bench.train_seg import _stroke_counts

        chars = (data_dir() / "manifests" / "train_5000.txt").read_text("utf-8").split()
        return chars, _stroke_counts(chars)
    except (CalliError, OSError, KeyError):
        pytest.skip("no hanzi-writer-data")


def test_complex_split_holds_every_kth_complex_training_character_out():
    from calli.bench.train_seg import (
        COMPLEX_EVERY,
        COMPLEX_MIN,
        VALIDATION_START,
        complex_split,
    )

    chars, n = _chars_or_skip()
    held, val = complex_split(chars)
    complex_train = [ch for ch in chars[:VALIDATION_START] if n[ch] >= COMPLEX_MIN]
    assert held == complex_train[::COMPLEX_EVERY]
    assert len(held) > 50 and len(val) > 50
    assert all(n[ch] >= COMPLEX_MIN for ch in held + val)
    assert set(val) <= set(chars[VALIDATION_START:])
    assert not set(held) & set(val)


def test_complex_set_has_no_benchmark_character():
    import re

    from calli.bench.train_seg import validation_chars
    from calli.resources import data_dir

    _chars_or_skip()
    bench = set()
    for name in ("kaiti200", "ukai-trad100"):
        for p in (data_dir() / "bench" / name).iterdir():
            bench |= {chr(int(h, 16)) for h in re.findall(r"U\+([0-9A-F]{4,5})", p.name)}
    assert len(bench) >= 250
    held = validation_chars(complex="all")
    assert held and not set(held) & bench
