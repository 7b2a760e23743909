"""What the learned decomposers' trainers share: cached examples, and a small MLP trained with a
logistic loss, checkpointed every epoch, exported as plain arrays for NumPy inference."""

from __future__ import annotations

import itertools
from collections.abc import Callable
from pathlib import Path

import numpy as np


def cached_examples(
    out_dir: Path, resume: bool, build: Callable[[], dict[str, np.ndarray]], log=print
) -> dict[str, np.ndarray]:
    """``out_dir/examples.safetensors`` when resuming and it is there, else ``build()`` saved
    there."""
    from safetensors.numpy import load_file, save_file

    out_dir.mkdir(parents=True, exist_ok=True)
    cache = out_dir / "examples.safetensors"
    if resume and cache.is_file():
        log(f"examples from {cache}")
        return load_file(str(cache))
    data = build()
    save_file(data, str(cache))
    return data


def fit_mlp(
    x: np.ndarray,
    y: np.ndarray,
    val: np.ndarray,
    cfg,
    rng: np.random.Generator,
    ckpt: Path,
    resume: bool,
    log=print,
    name: str = "",
    log_every: int = 1,
) -> tuple[dict[str, np.ndarray], list[int], float]:
    """An MLP (``cfg``: hidden, layers, lr, weight_decay, batch, epochs, seed) fitted to the rows
    not in ``val``: its arrays (``mean``, ``scale``, ``w0``, ``b0``, …), its layer sizes and its
    accuracy on the ``val`` rows. ``ckpt`` is written every epoch and resumed from."""
    import torch

    mean, scale = x[~val].mean(0), x[~val].std(0) + 1e-6
    torch.manual_seed(cfg.seed)
    dims = [x.shape[1]] + [cfg.hidden] * cfg.layers + [1]
    mods: list = []
    for a, b in itertools.pairwise(dims):
        mods += [torch.nn.Linear(a, b), torch.nn.ReLU()]
    net = torch.nn.Sequential(*mods[:-1])
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    start = 0
    if resume and ckpt.is_file():
        state = torch.load(ckpt)
        net.load_state_dict(state["net"])
        opt.load_state_dict(state["opt"])
        start = state["epoch"]
        log(f"{name} resumed at epoch {start}".strip())
    xt, yt = torch.from_numpy((x - mean) / scale), torch.from_numpy(y)
    tr, va = np.nonzero(~val)[0], torch.from_numpy(np.nonzero(val)[0])
    acc = float("nan")
    for epoch in range(start, cfg.epochs):
        perm = rng.permutation(tr)
        total = 0.0
        for k in range(0, len(perm), cfg.batch):
            idx = torch.from_numpy(perm[k : k + cfg.batch])
            loss = torch.nn.functional.binary_cross_entropy_with_logits(net(xt[idx])[:, 0], yt[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        with torch.no_grad():
            acc = float(((net(xt[va])[:, 0] > 0).float() == yt[va]).float().mean())
        if (epoch + 1) % log_every == 0:
            log(
                f"{name} epoch {epoch + 1}: loss {total / len(tr):.4f}, held-out accuracy {acc:.4f}"
            )
        torch.save({"net": net.state_dict(), "opt": opt.state_dict(), "epoch": epoch + 1}, ckpt)
    with torch.no_grad():  # the final net's, also when a resumed run had no epoch left to train
        acc = float(((net(xt[va])[:, 0] > 0).float() == yt[va]).float().mean())
    arrays = {"mean": mean.astype(np.float64), "scale": scale.astype(np.float64)}
    for k, lin in enumerate(m for m in net if isinstance(m, torch.nn.Linear)):
        arrays[f"w{k}"] = lin.weight.detach().numpy().astype(np.float64)
        arrays[f"b{k}"] = lin.bias.detach().numpy().astype(np.float64)
    return arrays, dims, acc
