"""The corner-aware fit (:mod:`calli.decompose.fit_corners`)."""

import itertools

import numpy as np

from calli.decompose.fit_corners import corner_knots, fit_pieces, pieces
from calli.formats import Canvas, Segment, Stroke, Strokes


def _polyline(points, w=12.0):
    segs = []
    for (x0, y0), (x1, y1) in itertools.pairwise(points):
        segs.append(Segment((x0, y0), ((x0 + x1) / 2, (y0 + y1) / 2), (x1, y1), w, w))
    return Stroke(tuple(segs))


def _hengzhe():
    """A 横折: right along y = 40, then down x = 200, in short segments, with a rounded corner."""
    pts = [(40.0 + 16 * k, 40.0) for k in range(10)] + [(190.0, 42.0), (198.0, 50.0)]
    pts += [(200.0, 60.0 + 16 * k) for k in range(10)]
    return _polyline(pts)


def test_a_corner_turned_over_several_segments_is_found_and_cut_there():
    s = _hengzhe()
    ks = corner_knots(s)
    assert ks and all(9 <= k <= 11 for k in ks)  # at the rounded corner, not a gentle joint
    cut = pieces(s)
    assert len(cut) == len(ks) + 1
    assert sum((p.segments for p in cut), ()) == s.segments
    straight = _polyline([(40.0 + 16 * k, 40.0 + k) for k in range(12)])
    assert corner_knots(straight) == [] and pieces(straight) == [straight]


def test_fit_pieces_keeps_count_order_and_continuity_and_covers_the_corner():
    from calli.decompose.fit import fit_strokes
    from calli.geometry import strokes_mask

    mask = np.zeros((256, 256), bool)
    mask[33:48, 33:214] = True  # the 横, with a square outer corner at (213, 33)
    mask[33:224, 193:214] = True  # the 折, wider than the 横
    dot = _polyline([(100.0, 120.0), (110.0, 130.0)])
    work = Strokes(Canvas(256, 256), (_hengzhe(), dot))
    out = fit_pieces(work, mask)
    assert len(out.strokes) == 2 and out.strokes[1].segments[0].p0 != out.strokes[0].segments[0].p0
    for st in out.strokes:  # each stroke one unbroken path
        for a, b in zip(st.segments, st.segments[1:], strict=False):
            assert a.p2 == b.p0
    plain = fit_strokes(work, mask)
    bare = [int((mask & ~strokes_mask(s, mask.shape)).sum()) for s in (plain, out)]
    assert bare[1] < bare[0]  # the corner's outside drawn
