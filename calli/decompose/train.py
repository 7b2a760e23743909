"""Progressive training of the decomposer: phase 1 on line drawings, phase 2 on glyph images.

Nothing here is specific to one run: ``train`` takes a phase, a ``TrainConfig``, a seed and an
output folder, checkpoints every few minutes (safetensors for tensors, a JSON sidecar for the
configs, the step and the metrics), resumes from the latest checkpoint, appends the loss curve
to ``loss.csv``, logs sample reconstructions to Rerun, and at the end scores the final weights
with the ``evaluate`` callback it is given (the CLI passes the benchmark's; this module never
imports it).
"""

from __future__ import annotations

import json
import platform
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import torch

from calli.decompose.checkpoint import latest_checkpoint, load_checkpoint, save_checkpoint
from calli.decompose.model import Decomposer, DecomposerConfig, n_params


@dataclass(frozen=True)
class TrainConfig:
    """One training run. Schedules (LR decay, λ ramps) run over ``iterations``."""

    iterations: int = 2000
    batch: int = 16
    steps: int = 24  # T during training (inference draws rounds of model.steps)
    lr: float = 5e-4
    lr_min: float = 1e-5
    grad_clip: float = 1.0
    pen_warmup: int = 300  # iterations over which the rendered pen is forced down, fading out
    use_smo_ang: bool = True  # False for the ablation
    attract: float = 1.0  # weight of the shaping term pulling stroke ends onto undrawn ink
    n_chars: int = 1000  # phase-2 manifest size
    checkpoint_every_s: float = 180.0
    log_every: int = 10
    sample_every: int = 100
    threads: int = 1
    eval_at_end: bool = True
    eval_limit: int | None = None  # glyphs of the benchmark to evaluate (None = all)
    model: DecomposerConfig = field(default_factory=DecomposerConfig)

    def to_json(self) -> str:
        d = asdict(self)
        d["model"] = json.loads(self.model.to_json())
        return json.dumps(d, sort_keys=True)

    @classmethod
    def from_json(cls, text: str | dict) -> TrainConfig:
        from calli.settings import settings_from

        return settings_from(cls, text)


# --------------------------------------------------------------------------- training


def _lr(cfg: TrainConfig, it: int) -> float:
    frac = min(1.0, it / max(1, cfg.iterations))
    return (cfg.lr - cfg.lr_min) * (1 - frac) ** 0.9 + cfg.lr_min


def _log_samples(recorder, it: int, target: torch.Tensor, canvas: torch.Tensor) -> None:
    if recorder is None:
        return
    recorder.set_step("iteration", it)
    k = min(4, target.shape[0])
    tgt = torch.cat(list(target[:k, 0]), 1)  # (H, k·W)
    out = torch.cat(list(canvas[:k, 0].detach()), 1)  # (H, k·W)
    both = torch.cat([tgt, out], 0)  # (2H, k·W): targets above, reconstructions below
    recorder.image("train/samples", (255 * (1 - both.clamp(0, 1))).byte().numpy())


def train(
    phase: int,
    config: TrainConfig | None = None,
    seed: int = 0,
    out_dir: str | Path = "runs/decompose",
    resume: bool = True,
    init_from: str | Path | None = None,
    progress: Callable[[int, int, dict], None] | None = None,
    recorder=None,
    max_minutes: float | None = None,
    evaluate: Callable[[Path], dict] | None = None,
) -> Path:
    """Train one phase; returns the path of the final weights (``final.safetensors``).

    ``init_from`` initialises the model from another run's weights (phase 1 → phase 2) unless
    this run already has a checkpoint to resume. ``progress(it, total, logs)`` is called every
    ``log_every`` iterations; ``recorder`` is a calli.record.Recorder for sample images.
    ``evaluate(weights) -> scores``, when given and the run is complete, goes into the card.
    """
    from calli.decompose.data import Sampler
    from calli.decompose.losses import ImageLoss, stroke_terms, total_loss

    if phase not in (1, 2):
        raise ValueError(f"phase must be 1 or 2, not {phase}")
    cfg = config or TrainConfig()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(seed)
    # The model's config records the T it is trained with: inference draws rounds of that many.
    model = Decomposer(replace(cfg.model, steps=cfg.steps))
    img_loss = ImageLoss()
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    start, wall_before, history = 0, 0.0, []
    last = latest_checkpoint(out) if resume else None
    if last is not None:
        # Adam state must exist before it can be filled: one zero step creates it.
        for p in model.parameters():
            p.grad = torch.zeros_like(p)
        opt.step()
        _, meta = load_checkpoint(last, model, opt, img_loss)
        start, wall_before = meta["iteration"], meta.get("wall_s", 0.0)
        history = meta.get("history", [])
    elif init_from is not None:
        load_checkpoint(Path(init_from), model, None, None)
    sampler = Sampler(phase, cfg.model.canvas, cfg.n_chars, seed=seed * 100003 + start)
    meta_base = {
        "phase": phase,
        "seed": seed,
        "train_config": json.loads(cfg.to_json()),
        "init_from": str(init_from) if init_from else None,
        "parameters": n_params(model),
        "machine": f"{platform.machine()} {platform.processor() or ''} torch {torch.__version__}, "
        f"{cfg.threads} thread(s)",
    }
    t0, last_ck = time.time(), time.time()
    csv = out / "loss.csv"
    if not csv.exists():
        csv.write_text("iteration,wall_s,loss,img,reg,smo,ang,early,out,attract,lambda\n")
    it = start
    logs: dict = {}
    model.train()
    while it < cfg.iterations:
        if max_minutes is not None and time.time() - t0 > 60 * max_minutes:
            break
        tgt, dt, cur = (torch.from_numpy(a) for a in sampler.batch(cfg.batch))
        for g in opt.param_groups:
            g["lr"] = _lr(cfg, it)
        floor = max(0.0, 1 - it / cfg.pen_warmup) if cfg.pen_warmup and phase == 1 else 0.0
        canvas, rec = model(tgt, cur, cfg.steps, pen_floor=floor)
        loss, logs = total_loss(
            img_loss(canvas, tgt, dt),
            stroke_terms(rec, tgt if cfg.attract else None),
            phase,
            it,
            cfg.iterations,
            cfg.use_smo_ang,
            cfg.attract,
        )
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        opt.step()
        it += 1
        wall = wall_before + time.time() - t0
        if it % cfg.log_every == 0 or it == cfg.iterations:
            logs["l1_128"] = float(img_loss.raw(canvas.detach(), tgt, dt)[0])
            logs["pen_mean"] = float(rec["pen"].detach().mean())
            history.append({"iteration": it, "wall_s": round(wall, 1), **logs})
            with csv.open("a") as f:
                keys = ("loss", "img", "reg", "smo", "ang", "early", "out", "attract", "lambda")
                f.write(
                    f"{it},{wall:.1f}," + ",".join(f"{logs.get(k, 0):.5f}" for k in keys) + "\n"
                )
            if recorder is not None:
                recorder.set_step("iteration", it)
                for k in ("loss", "img", "reg", "smo", "ang", "attract"):
                    if k in logs:
                        recorder.scalar(f"train/{k}", logs[k])
            if progress is not None:
                progress(it, cfg.iterations, logs)
        if it % cfg.sample_every == 0:
            _log_samples(recorder, it, tgt, canvas)
        if time.time() - last_ck > cfg.checkpoint_every_s:
            meta = {**meta_base, "iteration": it, "wall_s": wall, "history": history[-200:]}
            save_checkpoint(out / f"ckpt-{it:07d}.safetensors", model, opt, img_loss, meta)
            for old in sorted(out.glob("ckpt-*.safetensors"))[:-2]:
                old.unlink()
                old.with_suffix(".json").unlink(missing_ok=True)
            last_ck = time.time()
    wall = wall_before + time.time() - t0
    meta = {**meta_base, "iteration": it, "wall_s": wall, "history": history[-200:]}
    save_checkpoint(out / f"ckpt-{it:07d}.safetensors", model, opt, img_loss, meta)
    final = out / "final.safetensors"
    card = {**meta_base, "iteration": it, "wall_s": round(wall, 1), "final_losses": logs}
    save_checkpoint(final, model, None, None, card)
    if evaluate is not None and cfg.eval_at_end and it >= cfg.iterations:
        scores = evaluate(final)
        card["benchmark"] = scores
        final.with_suffix(".json").write_text(
            json.dumps({**card, "model_config": json.loads(model.cfg.to_json())}, indent=1)
        )
    return final
