"""Checkpoints of the decomposer: tensors as safetensors, configs and metrics in a JSON sidecar.

A checkpoint rebuilds its model alone: the sidecar holds the ``DecomposerConfig`` (and, for
shipped weights, the ``InferenceConfig`` of :mod:`calli.decompose.infer`), never a pickle.
Training (:mod:`calli.decompose.train`) writes them; inference only reads them.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch

from calli.decompose.model import Decomposer, DecomposerConfig


def save_checkpoint(path: Path, model: Decomposer, opt, img_loss, meta: dict) -> None:
    """Tensors → ``path`` (.safetensors); configs, step and metrics → the .json beside it."""
    from safetensors.torch import save_file

    tensors = {f"model.{k}": v.detach().contiguous() for k, v in model.state_dict().items()}
    if img_loss is not None:
        tensors["loss.running"] = img_loss.running.detach().clone()
    if opt is not None:
        names = {id(p): n for n, p in model.named_parameters()}
        for group in opt.param_groups:
            for p in group["params"]:
                for k, v in opt.state.get(p, {}).items():
                    if torch.is_tensor(v):
                        tensors[f"opt.{names[id(p)]}.{k}"] = (
                            v.detach().contiguous().reshape(v.shape)
                        )
    tmp = path.with_suffix(".part")
    save_file(tensors, str(tmp))
    tmp.replace(path)
    meta = {**meta, "model_config": json.loads(model.cfg.to_json())}
    path.with_suffix(".json").write_text(json.dumps(meta, indent=1, sort_keys=True))


def load_checkpoint(path: Path, model: Decomposer | None = None, opt=None, img_loss=None):
    """Rebuild (or fill) a model from a checkpoint; returns (model, meta)."""
    from safetensors.torch import load_file

    path = Path(path)
    meta = json.loads(path.with_suffix(".json").read_text())
    if model is None:
        model = Decomposer(DecomposerConfig.from_json(meta["model_config"]))
    tensors = load_file(str(path))
    model.load_state_dict({k[6:]: v for k, v in tensors.items() if k.startswith("model.")})
    if img_loss is not None and "loss.running" in tensors:
        img_loss.running.copy_(tensors["loss.running"])
    if opt is not None:
        params = dict(model.named_parameters())
        for key, v in tensors.items():
            if key.startswith("opt."):
                name, k = key[4:].rsplit(".", 1)
                state = opt.state[params[name]]
                state[k] = v.clone()
    return model, meta


def latest_checkpoint(out_dir: Path) -> Path | None:
    found = sorted(Path(out_dir).glob("ckpt-*.safetensors"))
    return found[-1] if found else None
