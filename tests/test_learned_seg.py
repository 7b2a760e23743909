"""Learned segmentation: labels from the ground truth, features, and decoding hooks."""

import numpy as np
import pytest

from calli.decompose import learned_seg, learned_seg_labels, learned_seg_rows
from calli.decompose.skeleton import decompose_skeleton


def _cross_mask():
    m = np.zeros((256, 256), bool)
    m[120:134, 30:226] = True  # 横
    m[30:226, 121:135] = True  # 竖
    return m


def test_recorder_labels_a_crossing():
    medians = [np.array([[30.0, 127], [225, 127]]), np.array([[128.0, 30], [128, 225]])]
    pair, split, rows = learned_seg_labels.recorders(medians, 2.0)
    out = decompose_skeleton(_cross_mask(), pair=pair, split=split)
    assert len(out) == 2  # the hooks record, the rules decide
    labels = [(round(x[0] * 180), y) for x, y in rows["junction"]]
    assert len(labels) == 6  # 4 branches at one junction: 6 pairs
    straight = [y for turn, y in labels if turn < 30]
    bent = [y for turn, y in labels if turn > 60]
    assert straight == [1.0, 1.0] and set(bent) == {0.0}
    assert all(len(x) == learned_seg.N_JUNCTION for x, _ in rows["junction"])


@pytest.mark.parametrize("matched", [False, True])
def test_recorder_labels_a_crossing_either_way(matched):
    medians = [np.array([[30.0, 127], [225, 127]]), np.array([[128.0, 30], [128, 225]])]
    pair, split, rows = learned_seg_labels.recorders(medians, 2.0, matched)
    decompose_skeleton(_cross_mask(), pair=pair, split=split)
    labels = sorted((round(x[0] * 180), y) for x, y in rows["junction"])
    assert [y for _, y in labels] == [1.0, 1.0, 0.0, 0.0, 0.0, 0.0]


def test_matched_paths_follow_their_medians_over_the_skeleton():
    from scipy.spatial import cKDTree

    from calli.decompose.skeleton import skeleton_graph_of

    _, dt, _, _, g = skeleton_graph_of(_cross_mask())
    medians = [np.array([[30.0, 127], [225, 127]]), np.array([[128.0, 30], [128, 225]])]
    paths = learned_seg_labels.matched_paths(g, dt, medians, 2.0)
    for m, p in zip(medians, paths, strict=True):
        assert len(p) > 100
        assert cKDTree(np.linspace(m[0], m[1], 400)).query(p)[0].max() < 4
        assert np.linalg.norm(p[0] - m[0]) < 15 and np.linalg.norm(p[-1] - m[-1]) < 15
    # the two paths share the crossing and nothing else
    shared = cKDTree(paths[0]).query(paths[1])[0] < 1.0
    assert 0 < shared.sum() < 15


def test_corner_rows_label_a_turn_between_two_strokes():
    m = np.zeros((256, 256), bool)
    m[40:54, 40:200] = True  # a 横 …
    m[40:220, 186:200] = True  # … and a 竖 from its right end: two GT strokes
    medians = [np.array([[40.0, 47], [190, 47]]), np.array([[193.0, 47], [193, 219]])]
    pair, split, rows = learned_seg_labels.recorders(medians, 2.0)
    decompose_skeleton(m, pair=pair, split=split)
    assert rows["corner"], "the corner was seen"
    assert all(len(x) == learned_seg.N_CORNER for x, _ in rows["corner"])
    assert max(y for _, y in rows["corner"]) == 1.0


def _shoulder_mask():
    """A 横折 whose 横 overshoots the corner (the brush's shoulder), and a short 竖 hanging from
    the middle of the 横 (a stroke of its own)."""
    m = np.zeros((256, 256), bool)
    m[40:54, 40:216] = True  # 横, on past the corner
    m[40:220, 176:190] = True  # 折, down from x = 183
    m[54:90, 100:114] = True  # a short 竖 from the 横's middle
    return m


_SHOULDER_GT = [
    np.array([[40.0, 47], [183, 47], [183, 219]]),  # 横折
    np.array([[107.0, 47], [107, 89]]),  # the short 竖
]


def test_spur_labels_an_overshoot_and_keeps_a_stroke():
    pair, split, rows = learned_seg_labels.recorders(_SHOULDER_GT, 2.0)
    decompose_skeleton(_shoulder_mask(), pair=pair, split=split)
    assert all(len(x) == learned_seg.N_SPUR for x, _ in rows["spur"])
    # the candidates' lengths (column 0: length / (SPUR_MAX_K radii)) and labels
    by_len = sorted((x[0], y) for x, y in rows["spur"])
    assert [y for _, y in by_len] == [1.0, 0.0]  # the overshoot is short, the 竖 is a stroke


def test_best_matching_takes_the_most_likely_pairs():
    gain = {(0, 1): 1.0, (2, 3): 0.5, (0, 2): 1.2, (1, 3): -1.0}
    assert learned_seg.best_matching(4, gain) == [(0, 1), (2, 3)]  # 1.5 beats 1.2 alone
    assert learned_seg.best_matching(3, {(0, 1): -1.0, (1, 2): 0.5}) == [(1, 2)]
    assert learned_seg.best_matching(3, {(0, 1): -1.0}) == []


@pytest.mark.parametrize(("char", "n_strokes"), [("劳", 7), ("寄", 11), ("谊", 10)])
def test_shipped_model_drops_the_shoulder_of_a_turn(char, n_strokes):
    """Validation characters (train_5000 4000-4099, never trained on) whose 横折 shoulders
    came out as strokes of their own with seg-v1 (no spur model)."""
    from calli.bench import build as kb
    from calli.decompose.methods import make
    from calli.errors import CalliError
    from calli.sources import ensure_font

    try:
        font = ensure_font("kaiti")
    except CalliError:
        pytest.skip("no AR PL KaitiM GB")
    grey = kb.render_char(font, char, kb.SIZE_PX) / 255.0
    assert len(make("learned+fit+rules")(grey, char=char).strokes) == n_strokes


def test_splice_draws_a_dropped_spur_out_and_back_or_on_from_an_end():
    spur = np.array([[10.0, 10], [12, 14], [13, 18]])  # from the node (10, 10) to its tip
    through = np.array([[0.0, 0], [5, 5], [10, 10], [20, 0]])
    out = learned_seg.splice([through], {(10.0, 10.0): spur})
    assert len(out) == 1 and len(out[0]) == len(through) + 4
    assert np.allclose(out[0][2:7], [[10, 10], [12, 14], [13, 18], [12, 14], [10, 10]])
    # cut at the node: the piece the spur continues straightest (heading down) takes it
    a, b = np.array([[10.0, 0], [10, 5], [10, 10]]), np.array([[10.0, 10], [0, 10]])
    left, right = learned_seg.splice([a, b], {(10.0, 10.0): spur})
    assert np.allclose(left[-2:], [[12, 14], [13, 18]]) and len(right) == 2
    b_first = learned_seg.splice([b[::-1].copy(), a[::-1].copy()], {(10.0, 10.0): spur})
    assert np.allclose(b_first[1][:3], [[13, 18], [12, 14], [10, 10]])
    assert learned_seg.splice([through], {}) == [through]  # nothing dropped: unchanged


@pytest.mark.parametrize("char", ["饩", "琵", "谊"])
def test_a_dropped_spur_is_drawn_by_the_turning_stroke(char):
    """Validation characters (train_5000 4000-4099) whose 竖提 or 横钩 overshoots its corner:
    with the detour the turning stroke draws the overshoot's ink, and the decisions stay."""
    from calli.bench import build as kb
    from calli.decompose.finish import ink_coverage
    from calli.decompose.preprocess import prepare
    from calli.errors import CalliError
    from calli.formats import Canvas, Strokes
    from calli.sources import ensure_font

    try:
        font = ensure_font("kaiti")
    except CalliError:
        pytest.skip("no AR PL KaitiM GB")
    m = prepare(kb.render_char(font, char, kb.SIZE_PX) / 255.0).mask
    w = learned_seg.load()
    # without the detours: the same decisions, the dropped spurs' ink lost
    lost = decompose_skeleton(
        m, pair=learned_seg.learned_pair(w), split=learned_seg.learned_split(w)
    )
    drawn = learned_seg.decompose(m)
    canvas = Canvas(m.shape[1], m.shape[0])
    assert len(drawn) == len(lost)
    assert ink_coverage(Strokes(canvas, drawn), m) > ink_coverage(Strokes(canvas, lost), m) + 0.002


def test_prune_with_join_keeps_a_dropped_stubs_ink():
    from calli.decompose.finish import prune
    from calli.formats import Segment, Stroke

    def line(x0, y0, x1, y1, w=8.0):
        return Stroke((Segment((x0, y0), ((x0 + x1) / 2, (y0 + y1) / 2), (x1, y1), w, w),))

    mask = np.zeros((128, 128), bool)
    mask[60:68, 10:118] = True
    bar, stub = line(12, 64, 100, 64), line(104, 64, 116, 64)  # the stub continues the bar
    assert prune([bar, stub], mask, 200) == [bar]  # dropped, its ink lost
    (joined,) = prune([bar, stub], mask, 200, join=True)
    assert joined.segments[0] == bar.segments[0] and joined.segments[-1].p2 == (116, 64)
    across = line(56, 60, 56, 68)  # a stub across the bar continues nothing: simply dropped
    assert prune([bar, across], mask, 200, join=True) == [bar]


def test_an_ensembles_logit_is_its_members_mean():
    rng = np.random.default_rng(0)

    def member(prefix):
        return {
            f"{prefix}corner.mean": np.zeros(3),
            f"{prefix}corner.scale": np.ones(3),
            f"{prefix}corner.w0": rng.normal(size=(4, 3)),
            f"{prefix}corner.b0": rng.normal(size=4),
            f"{prefix}corner.w1": rng.normal(size=(1, 4)),
            f"{prefix}corner.b1": rng.normal(size=1),
        }

    a, b = member(""), member("")
    both = {**{f"m0.{k}": v for k, v in a.items()}, **{f"m1.{k}": v for k, v in b.items()}}
    x = rng.normal(size=(5, 3))
    one, two = learned_seg.logit(x, a, "corner"), learned_seg.logit(x, b, "corner")
    assert not np.allclose(one, two)
    assert np.allclose(learned_seg.logit(x, both, "corner"), (one + two) / 2)


def test_shipped_segmentation_keeps_seg_v4s_gate_and_print_member():
    """seg-v5: two brush members that read the ink grid, seg-v4's face gate and print member."""
    w = learned_seg.load()
    v4 = learned_seg.load(str(learned_seg.weights_path("seg-v4")))
    kept = {k: v for k, v in v4.items() if k.startswith(("print.", "gate."))}
    assert kept and all(np.array_equal(w[k], v) for k, v in kept.items())
    assert w["gate.w"].shape == w["gate.mu"].shape == (learned_seg.N_FACE,)
    for m in ("m0", "m1"):
        assert w[f"{m}.junction.mean"].shape == (learned_seg.N_JUNCTION,)
        assert w[f"{m}.corner.mean"].shape == (learned_seg.N_CORNER,)
        assert w[f"{m}.spur.mean"].shape == (learned_seg.N_SPUR,)
    assert not any(k.startswith("m2.") for k in w)
    assert w["print.corner.mean"].shape == (16,)  # seg-v4's member reads the columns before


def test_the_face_gate_hands_a_glyph_to_one_member_set():
    brush = {"m0.corner.w0": np.ones(1), "m1.corner.w0": np.zeros(1)}
    printed = {"print.corner.w0": np.full(1, 2.0)}
    k = learned_seg.N_FACE - 1  # the last feature: the ink's share of the canvas
    gate = {
        "gate.w": np.eye(learned_seg.N_FACE)[k],
        "gate.b": np.array([-0.3]),  # print when more than 30 % of the canvas is ink
        "gate.mu": np.zeros(learned_seg.N_FACE),
        "gate.sd": np.ones(learned_seg.N_FACE),
    }
    w = {**brush, **printed, **gate}
    heavy, light = np.zeros((64, 64), bool), np.zeros((64, 64), bool)
    heavy[:, :40] = True
    light[10:20, 10:20] = True
    assert learned_seg.for_face(w, heavy) == {"corner.w0": printed["print.corner.w0"]}
    assert learned_seg.for_face(w, light) is w
    assert learned_seg.for_face(brush, heavy) is brush  # no gate: one set for every glyph


def test_the_shipped_gate_tells_kai_from_print_faces():
    from calli.bench import build as kb
    from calli.decompose.preprocess import prepare
    from calli.errors import CalliError
    from calli.sources import FONTS, ensure_font

    try:
        fonts = {k: (ensure_font(k), FONTS[k].index) for k in ("kaiti", "noto-serif", "uming")}
    except CalliError:
        pytest.skip("the fonts are not in the cache and cannot be fetched")
    w = learned_seg.load()
    chars = "永和书国"  # common simplified characters, in all three faces
    said = {
        face: [
            learned_seg.is_print(w, prepare(kb.render_char(p, ch, 256, index=i)).mask)
            for ch in chars
        ]
        for face, (p, i) in fonts.items()
    }
    assert said == {"kaiti": [False] * 4, "noto-serif": [True] * 4, "uming": [True] * 4}


def test_ink_grid_reads_the_ink_around_a_point():
    from scipy.ndimage import distance_transform_edt

    m = np.zeros((64, 64), bool)
    m[30:35, :] = True  # a 横 five pixels thick through y = 32
    dt = distance_transform_edt(m)
    grid = learned_seg.ink_grid(dt, (32.0, 32.0), 4.0).reshape(learned_seg_rows.GRID, -1)
    mid = learned_seg_rows.GRID // 2
    assert (grid[mid] > 0).all()  # the row through the point lies on the ink
    assert not np.delete(grid, mid, axis=0).any()  # the others, 5 px and more away, do not
    assert grid.max() <= 1.0
    # off the canvas reads as no ink; without a distance transform, no ink at all
    assert not learned_seg.ink_grid(dt, (-100.0, -100.0), 2.0).any()
    assert not learned_seg.ink_grid(None, (32.0, 32.0), 2.0).any()
