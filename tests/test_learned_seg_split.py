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


def _bar(horizontal: bool):
    """A 256-px render (white paper) of one thick bar and its median, in px."""
    import numpy as np

    img = np.ones((256, 256))
    if horizontal:
        img[118:138, 40:216] = 0
        return img, [np.array([[45.0, 128.0], [211.0, 128.0]])]
    img[40:216, 118:138] = 0
    return img, [np.array([[128.0, 45.0], [128.0, 211.0]])]


def _on_ink(grey, medians) -> float:
    import numpy as np

    from calli.geometry import resample_polyline

    pts = np.vstack([resample_polyline(m, 1.0) for m in medians])
    rows, cols = np.clip(pts[:, 1].astype(int), 0, 255), np.clip(pts[:, 0].astype(int), 0, 255)
    return float((grey[rows, cols] < 0.5).mean())


def test_a_compound_puts_each_part_in_its_box_with_its_medians_on_the_ink():
    import numpy as np

    from calli.bench.train_seg import LAYOUTS, compose

    for layout in {*LAYOUTS[2], *LAYOUTS[3]}:
        parts = [_bar(k % 2 == 0) for k in range(2 if layout in LAYOUTS[2] else 3)]
        grey, medians = compose(parts, layout, np.random.default_rng(3))
        assert grey.shape == (256, 256) and len(medians) == len(parts)
        assert _on_ink(grey, medians) > 0.97, layout
        first, second = (np.asarray(m) for m in medians[:2])
        axis = 1 if layout.startswith("t") else 0  # the first part is above, or left of, the next
        assert first[:, axis].max() < second[:, axis].min(), layout
        again, _ = compose(parts, layout, np.random.default_rng(3))
        assert np.array_equal(grey, again)


def test_a_compound_thickens_squeezed_parts_and_leaves_their_medians():
    import numpy as np

    from calli.bench.train_seg import compose

    frame = np.ones((256, 256))  # a 口-like frame of 20-px bars: squeezed to a third, it thins
    frame[40:216, 40:216] = 0
    frame[60:196, 60:196] = 1
    meds = [np.array([[50.0, 50.0], [50.0, 206.0]]), np.array([[50.0, 50.0], [206.0, 50.0]])]
    parts = [(frame, meds)] * 3
    grey, medians = compose(parts, "lmr", np.random.default_rng(0))
    plain, same = compose(parts, "lmr", np.random.default_rng(0), r_ink=0.0)  # no thickening
    assert all(np.array_equal(a, b) for a, b in zip(medians, same, strict=True))
    assert (grey < 0.5).sum() > 1.2 * (plain < 0.5).sum()
