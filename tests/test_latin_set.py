"""The Latin script benchmark set: readable by the bench, faithful to the Hershey font."""

import numpy as np
import pytest

from calli.bench import hershey
from calli.bench.build_latin import drop_thickenings
from calli.bench.groundtruth import load_set


def test_set_loads_and_gt_lies_on_ink():
    glyphs = load_set("hershey-script104")
    assert len(glyphs) == 104
    assert {g.char for g in glyphs} == set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ")
    for g in glyphs[::7]:
        ink = g.ink
        pts = np.vstack(g.medians)
        r = np.clip(np.round(pts[:, 1]).astype(int), 0, 255)
        c = np.clip(np.round(pts[:, 0]).astype(int), 0, 255)
        assert ink[r, c].mean() > 0.95, g.path.name


def test_parse_record():
    # 'a' of a made-up face: margins, two polylines split by a pen lift.
    rec = "    1  6H]RRSS RRTTU"
    ((left, right, strokes),) = hershey.parse(rec)
    assert (left, right) == (-10.0, 11.0)
    assert [s.tolist() for s in strokes] == [[[0, 0], [1, 1]], [[0, 2], [2, 3]]]


def test_thickening_dropped_only_when_covered():
    long = np.array([[0.0, 0.0], [10.0, 0.0]])
    twin = np.array([[2.0, 0.5], [6.0, 0.5]])
    apart = np.array([[2.0, 5.0], [6.0, 5.0]])
    kept = drop_thickenings([long, twin, apart], pen=1.4)
    assert len(kept) == 2 and kept[1] is apart


@pytest.mark.parametrize("face", ["scripts"])
def test_scripts_gt_is_the_font(face):
    path = hershey.font_dir() / f"{face}.jhf"
    font = hershey.read_face(path)
    glyphs = [g for g in load_set("hershey-script104") if g.path.name.startswith(face + "-")]
    assert all(g.n_strokes == len(font[g.char]) for g in glyphs)
