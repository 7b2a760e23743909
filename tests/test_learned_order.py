"""The order model v3: exact decoding, the NumPy port of the torch set model, training rows."""

import itertools

import numpy as np
import pytest

from calli.decompose import learned


def _objective(s, order):
    ls = -np.logaddexp(0.0, -s)
    return sum(ls[order[a], order[b]] for a in range(len(order)) for b in range(a + 1, len(order)))


def test_decode_exact_is_the_best_order():
    rng = np.random.default_rng(3)
    for n in (2, 4, 6, 7):
        r = rng.normal(0, 2, (n, n))
        s = r - r.T
        best = max(_objective(s, list(p)) for p in itertools.permutations(range(n)))
        assert _objective(s, learned.decode_exact(s)) == pytest.approx(best)
        assert sorted(learned.decode_exact(s)) == list(range(n))


def _glyph():
    rng = np.random.default_rng(0)
    lines = [np.array([[20.0, 30 + 40 * k], [220, 35 + 40 * k]]) for k in range(3)]
    lines.append(np.array([[120.0, 10], [118, 240]]))
    lines.append(np.cumsum(rng.normal(2, 3, (40, 2)), axis=0) + 60)
    return lines


def test_numpy_set_model_matches_torch():
    torch = pytest.importorskip("torch")
    from calli.bench import train_order as to

    cfg = to.OrderConfig(blocks=2, width=16, heads=2, hidden=8, layers=2)
    lines = _glyph()
    tok, ii, jj, x = learned.features(lines, 256.0)
    assert tok.shape[1] == learned.N_TOKEN and x.shape[1] == learned.N_PAIR
    torch.manual_seed(0)
    net = to._net(tok.shape[1], x.shape[1], cfg)
    for p in net.parameters():  # move the norms off their identity start
        p.data += 0.1 * torch.randn_like(p)
    norms = ((tok.mean(0), tok.std(0) + 1), (x.mean(0), x.std(0) + 1))
    w = to._export(net, cfg, norms)
    s_np = learned.pair_logits(w, lines, 256.0)
    f = lambda a, m, sd: torch.tensor((a - m) / sd, dtype=torch.float32)  # noqa: E731
    t = f(tok, *norms[0])[None]
    n = len(lines)
    row = {(int(a), int(b)): k for k, (a, b) in enumerate(zip(ii, jj, strict=True))}
    i, j = np.nonzero(np.triu(np.ones((n, n)), 1))
    ab = f(x[[row[p] for p in zip(i, j, strict=True)]], *norms[1])
    ba = f(x[[row[p] for p in zip(j, i, strict=True)]], *norms[1])
    g = torch.zeros(len(i), dtype=torch.long)
    with torch.no_grad():
        pad = torch.zeros(1, n, dtype=torch.bool)
        s_t = net(t, pad, g, torch.tensor(i), torch.tensor(j), ab, ba).numpy()
    assert np.allclose(s_np[i, j], s_t, atol=1e-4)
    assert np.allclose(s_np, -s_np.T)


def test_training_rows_are_the_pairs_of_the_glyph():
    from calli.bench import train_order as to

    lines = _glyph()
    gt = np.array([0, 2, -1, 1, 3])
    tok, i, j, ab, ba, y = to.glyph_pairs({"lines": lines, "gt": gt})
    assert tok.shape == (5, learned.N_TOKEN)
    _, ii, jj, x = learned.features(lines, 256.0)
    row = {(int(a), int(b)): k for k, (a, b) in enumerate(zip(ii, jj, strict=True))}
    assert 2 not in set(i) | set(j) and len(y) == 6
    for k in range(len(y)):
        assert np.array_equal(ab[k], x[row[(i[k], j[k])]])
        assert np.array_equal(ba[k], x[row[(j[k], i[k])]])
        assert y[k] == (gt[i[k]] < gt[j[k]])


def test_shipped_model_on_degenerate_strokes():
    w = learned.load()
    lines = [np.array([[50.0, 50.0]]), np.array([[10.0, 100], [200, 100]]), np.zeros((1, 2))]
    s = learned.pair_logits(w, lines, 256.0)
    assert np.isfinite(s).all() and np.allclose(s, -s.T)
    assert sorted(learned.decode(s)) == [0, 1, 2]
    many = [np.array([[10.0 + 7 * k, 20], [12 + 7 * k, 230]]) for k in range(30)]
    assert sorted(learned.decode(learned.pair_logits(w, many, 256.0))) == list(range(30))


def test_split_head_equals_the_plain_mlp_on_assembled_rows():
    w = learned.load()
    lines = _glyph()
    tok, ii, jj, x = learned.features(lines, 256.0)
    h = learned.encode(w, tok)
    plain = learned.mlp(np.hstack([h[ii], h[jj], x]), w, "head_")
    _, _, _, parts = learned._parts(lines, 256.0)
    split = learned._head(w, h, ii, jj, *parts)
    assert np.allclose(split, plain, rtol=1e-9, atol=1e-9)
    assert not np.allclose(split, 0.0)
