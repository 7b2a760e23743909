"""Training the decomposer: a tiny run lowers the loss; configs and checkpoints round-trip."""

from __future__ import annotations

import json

import numpy as np
import torch

from calli.decompose.data import Sampler
from calli.decompose.losses import ImageLoss, stroke_terms, total_loss
from calli.decompose.model import Decomposer, DecomposerConfig
from calli.decompose.train import TrainConfig, latest_checkpoint, load_checkpoint, train

TINY = DecomposerConfig(
    canvas=32,
    crop=16,
    patch=12,
    n_samples=5,
    channels=(8, 16),
    z_dim=16,
    hidden=32,
    steps=3,
    init_window=16.0,
    min_window=8.0,
    max_window=32.0,
)


def test_a_few_seconds_of_training_lower_the_loss():
    torch.manual_seed(0)
    torch.set_num_threads(1)
    model = Decomposer(TINY)
    tgt, dt, cur = (torch.from_numpy(a) for a in Sampler(1, size=32, seed=1).batch(8))
    img_loss = ImageLoss()
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    raw = []
    for it in range(60):
        canvas, rec = model(tgt, cur, pen_floor=1.0 if it < 30 else 0.0)
        loss, _ = total_loss(img_loss(canvas, tgt, dt), stroke_terms(rec), 1, it, 60)
        opt.zero_grad()
        loss.backward()
        opt.step()
        raw.append(float(img_loss.raw(canvas.detach(), tgt, dt)[:4].sum()))
    assert np.mean(raw[-5:]) < 0.8 * np.mean(raw[:5])


def test_configs_round_trip():
    assert DecomposerConfig.from_json(TINY.to_json()) == TINY
    cfg = TrainConfig(iterations=7, use_smo_ang=False, model=TINY)
    assert TrainConfig.from_json(cfg.to_json()) == cfg
    assert json.loads(cfg.to_json())["model"]["channels"] == [8, 16]


def test_checkpoint_save_and_resume(tmp_path):
    cfg = TrainConfig(iterations=4, batch=2, steps=3, eval_at_end=False, log_every=1, model=TINY)
    seen = []
    final = train(1, cfg, seed=0, out_dir=tmp_path, progress=lambda i, n, logs: seen.append(i))
    assert seen == [1, 2, 3, 4]
    model, meta = load_checkpoint(final)
    assert model.cfg == TINY and meta["iteration"] == 4
    ck = latest_checkpoint(tmp_path)
    assert ck is not None and ck.name == "ckpt-0000004.safetensors"
    # resume: a longer schedule continues from iteration 4, with the optimiser state restored
    seen.clear()
    longer = TrainConfig(iterations=6, batch=2, steps=3, eval_at_end=False, log_every=1, model=TINY)
    train(1, longer, seed=0, out_dir=tmp_path, progress=lambda i, n, logs: seen.append(i))
    assert seen == [5, 6]
    resumed, meta = load_checkpoint(latest_checkpoint(tmp_path))
    assert meta["iteration"] == 6
    assert any(
        not torch.equal(a, b)
        for a, b in zip(model.state_dict().values(), resumed.state_dict().values(), strict=True)
    )
