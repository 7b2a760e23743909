"""The decoder's batched features (:mod:`calli.decompose.learned_seg_rows`) are the training
labels' per-candidate features (:mod:`calli.decompose.learned_seg`), bit for bit."""

import numpy as np
import pytest

from calli.decompose import learned_seg
from calli.decompose import learned_seg_rows as rows
from calli.decompose.skeleton import decompose_skeleton, skeleton_graph_of, split_by_grammar
from calli.decompose.skeleton_graph import MAX_TURN_DEG, pair_branches

# Validation characters (train_5000 4000-4099, never trained on): spurs, crossings, boxes.
CHARS = ["劳", "寄", "谊", "饩", "琵"]


def _synthetic():
    m = np.zeros((256, 256), bool)
    m[40:54, 40:216] = True  # a 横 on past the corner of a 折
    m[40:220, 176:190] = True
    m[54:90, 100:114] = True  # a short 竖 hanging from the 横
    m[120:134, 20:236] = True  # a 横 crossing both
    m[150:230, 30:44] = True  # a box: 口
    m[150:164, 30:110] = True
    m[216:230, 30:110] = True
    m[150:230, 96:110] = True
    return m


def _masks():
    out = [_synthetic()]
    from calli.bench import build as kb
    from calli.decompose.preprocess import prepare
    from calli.errors import CalliError
    from calli.sources import ensure_font

    try:
        font = ensure_font("kaiti")
    except CalliError:  # no font here: the synthetic glyph alone
        return out
    return out + [prepare(kb.render_char(font, ch, kb.SIZE_PX) / 255.0).mask for ch in CHARS]


@pytest.mark.parametrize("k", range(1 + len(CHARS)))
def test_batched_rows_are_the_reference_features(k):
    masks = _masks()
    if k >= len(masks):
        pytest.skip("no AR PL KaitiM GB")
    _m, dt, _polys, _skel, g = skeleton_graph_of(masks[k])
    table = rows.junction_table(g, dt)
    # spurs, before any is dropped
    ref = learned_seg.spur_candidates(g, dt)
    hes, x = rows.spur_rows(table, dt, g.degrees(), learned_seg.SPUR_MAX_K)
    assert hes == [he for he, _ in ref]
    assert np.array_equal(
        np.array(x).reshape(-1, learned_seg.N_SPUR),
        np.array([r for _, r in ref]).reshape(-1, learned_seg.N_SPUR),
    )
    learned_seg.drop_spurs(g, dt, learned_seg.load(), table=table)
    # junctions, after: the rules' pairs and every pair's features
    deg = g.degrees()
    alive = [J for J in (J.alive(g) for J in table) if J is not None]
    reference = learned_seg.junctions(g, dt)
    assert [J.node for J in alive] == [n for n, *_ in reference]
    rule = pair_branches(g, dt)
    n_pairs = 0
    for J, (node, hes, dirs, r, _rule) in zip(alive, reference, strict=True):
        assert J.hes == hes and J.r == r
        pairs = rows.rule_pairs(J, MAX_TURN_DEG)
        assert {J.hes[i]: J.hes[j] for i, j in pairs.items()} == {
            he: rule[he] for he in hes if he in rule
        }
        cand, x = rows.junction_rows(J, deg, pairs)
        want = [
            learned_seg.junction_features(g, dt, node, hes, dirs, r, rule, i, j) for i, j in cand
        ]
        assert np.array_equal(np.array(x), np.array(want))
        n_pairs += len(cand)
    # corners, on every chain the skeleton splits
    seen = []

    def split(pts, eps, min_piece, dt=None):
        seen.append((pts, eps, min_piece, dt))
        return split_by_grammar(pts, eps, min_piece)

    decompose_skeleton(masks[k], split=split)
    n_corners = 0
    for pts, eps, min_piece, dt in seen:
        if len(pts) < 3:
            continue
        vs, x, rule_cut = rows.corner_rows(pts, eps, min_piece, dt)
        ref_vs, arc, ref_cuts, r_med = learned_seg.corner_candidates(pts, eps, min_piece)
        assert list(vs) == list(ref_vs)
        assert rule_cut == [v in ref_cuts for v in vs[1:-1]]
        want = [
            learned_seg.corner_features(pts, vs, c, arc, ref_cuts, r_med, dt)
            for c in range(1, len(vs) - 1)
        ]
        assert np.array_equal(x, np.array(want).reshape(-1, learned_seg.N_CORNER))
        n_corners += len(want)
    assert n_pairs and n_corners  # the glyph had candidates of both kinds
