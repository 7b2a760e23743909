"""Soft Actor-Critic on CalliEnv with tianshou 2.x (low-level API), and the policy files.

The settings are one keyword-only dataclass; the wiring is one function, ``train_policy``,
that reads top to bottom: environments → networks → algorithm → collector → loop. The loop is
written out (collect, update, evaluate, checkpoint) rather than handed to tianshou's trainer,
so that a wall-clock limit, a progress callback and resume from a checkpoint stay simple.

α and τ: the paper's table gives α = τ = 0.95, which cannot be meant: τ = 0.95 would make
the target critics follow the online ones almost at once (the usual value is 0.005), and a
fixed α = 0.95 would make the entropy bonus outweigh a shaping reward of order 1/T. The
authors' code used τ = 0.005 and a learnt α; we do the same, with the standard target entropy
−|a| (their +0.98·ln|a| is positive, i.e. asks for more randomness than a uniform action).

The recipe starts from the coarse strokes themselves. The untrained policy is the zero action
(the mean layer is zeroed) with a small, state-independent σ = 0.2, warm-up collects with that
policy rather than uniform actions, α starts at e^-3, and for the first 1000 gradient steps only
the critics learn. Without that, the actor follows an untrained critic's action gradient, which
is noise: in our runs the deterministic policy's held-out IoU fell from 0.882 to 0.844 within
20k steps and took 100k steps to climb back. The shipped policies are the best of the
deterministic evaluations, every 15k steps, on 600 strokes of 50 held-out glyphs.

Files: the actor, both critics and log α go into one safetensors file (no pickles), with a
JSON card beside it that holds everything needed to rebuild the networks and the env.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from calli.formats import Strokes
from calli.refine.env import OBS_DIM, OBS_VERSION, CalliEnv, Glyph, action_dim
from calli.refine.glyphs import training_glyphs as training_glyphs  # re-exported
from calli.utensils import get_tool

CARD_FORMAT = "calli.refine.policy"


@dataclass(kw_only=True)
class SACSettings:
    """Everything that shapes a training run; stored in the policy card."""

    actor_hidden: tuple[int, ...] = (64, 128)
    """Actor hidden layers: the paper's (|s|, 64, 128, |a|)."""
    critic_hidden: tuple[int, ...] = (128, 128, 128)
    """Critic hidden layers: the paper's (|s|+|a|, 128, 128, 128, 1); two critics, not shared."""
    gamma: float = 0.95
    """Discount (paper). A stroke has 5–60 steps, so 0.95 carries the IoU to its first step."""
    actor_lr: float = 1e-4
    """Actor Adam learning rate (paper's policy_lr)."""
    critic_lr: float = 1e-4
    """Critic Adam learning rate (paper's q_lr)."""
    tau: float = 0.005
    """Soft target update rate; the paper's 0.95 is read as a typo (see the module docstring)."""
    alpha: float | None = None
    """Fixed entropy weight, or None to learn it (the authors' code; the paper's 0.95 is a typo)."""
    alpha_lr: float = 3e-4
    """Adam learning rate of log α when it is learnt."""
    init_log_alpha: float = -3.0
    """Starting log α when it is learnt."""
    target_entropy_per_dim: float = -1.0
    """Target entropy per action dimension for the learnt α (−|a| in total by default)."""
    batch_size: int = 256
    """Gradient batch size (the paper's 2^10 costs 4× a step; a short run gains more from
    more steps)."""
    buffer_size: int = 2**20
    """Replay buffer size (paper: 2^20)."""
    n_envs: int = 8
    """Envs stepped together in a DummyVectorEnv: steps are cheap, batching the actor pays."""
    warmup_steps: int = 4096
    """Random-action steps collected before learning."""
    collect_steps: int = 64
    """Env steps collected between two rounds of gradient updates."""
    updates_per_step: float = 1.0
    """Gradient steps per collected env step (the authors' 2 is unaffordable on a CPU core)."""
    total_steps: int = 2_000_000
    """Env steps to train for (a ``max_minutes`` limit may stop earlier)."""
    eval_every: int = 15_000
    """Env steps between deterministic evaluations (and checkpoints)."""
    eval_strokes: int = 600
    """Strokes in the fixed evaluation set."""
    held_out: int = 50
    """Glyphs kept out of training for evaluation (when there are at least 4× as many)."""
    max_offset: float = 0.025
    """Largest offset of the tool from P_i, as a fraction of the canvas width."""
    size_offset: float = 0.01
    """Largest change of the tool's size from the coarse stroke's, as a fraction of the canvas
    width (brush and fude; the marker's size is fixed)."""
    step_frac: float = 4.0 / 256
    """Spacing of the points P_i, as a fraction of the canvas width (4 px at 256)."""
    extend: int = 0
    """Points extrapolated past each end of a coarse stroke (fitted strokes reach the ends)."""
    dense_iou: bool = True
    """Pay 80·IoU as per-step increments (same undiscounted sum) rather than at the end."""
    scope: str = "glyph"
    """What the IoU reward measures: the stroke's "territory", or the whole "glyph" in the
    stroke's window with the other strokes written by the zero action (see calli.refine.env)."""
    zero_init_mean: bool = True
    """Start the actor's mean layer at zero, so the untrained policy is the zero action (the
    coarse point itself): that is already a good refinement, and SAC explores around it."""
    init_log_sigma: float | None = -1.6
    """With ``zero_init_mean``: start the actor's σ head at this log σ (state-independent), and
    warm up with that policy instead of uniform actions, so that exploration starts near the
    coarse points rather than all over the action box."""
    actor_delay: int = 1000
    """Gradient steps at the start in which only the critics (and α) learn. An untrained
    critic's action gradient is noise, and following it drags a good initial policy (see
    ``zero_init_mean``) far from the coarse points before the critic knows better."""
    imitate_glyphs: int = 0
    """Training glyphs on which residual actions are searched to warm-start the actor by
    behaviour cloning before SAC (calli.refine.imitate); 0: none."""
    imitate_steps: int = 3000
    """Gradient steps of that behaviour cloning (per round)."""
    imitate_knots: int = 2
    """Knots of the searched actions per action dimension, evenly spaced along the stroke
    (2: a ramp from start to end)."""
    imitate_dagger: int = 0
    """DAgger rounds after the first fit: the actor writes the glyphs itself and the states it
    reaches are labelled with the searched actions (calli.refine.imitate)."""
    imitate_dims: list[int] = field(default_factory=list)
    """The action dimensions the search moves, in that order (empty: all, in their order)."""
    imitate_min_gain: float = 0.0
    """A searched knot moves only where that raises the glyph's IoU by more than this: the
    teacher then leaves alone what gains next to nothing."""
    threads: int = 1
    """torch threads (the machine is shared)."""
    env_kwargs: dict = field(default_factory=dict)
    """Extra CalliEnv keyword arguments."""

    def env_config(self) -> dict:
        return {
            "max_offset": self.max_offset,
            "size_offset": self.size_offset,
            "extend": self.extend,
            "dense_iou": self.dense_iou,
            "scope": self.scope,
            **self.env_kwargs,
        }


def shipped_settings(tool: str) -> SACSettings:
    """The settings the shipped policy of ``tool`` was trained with (its card's), so that
    ``calli train refine --tool T`` reproduces it; the defaults where no card is shipped."""
    from calli.resources import weights_dir
    from calli.settings import settings_from

    card = weights_dir() / f"refine-{tool}.json"
    if not card.is_file():
        return SACSettings()
    return settings_from(SACSettings, json.loads(card.read_text()).get("settings", {}))


def prepare_glyphs(glyphs: Sequence[Strokes | Glyph], settings: SACSettings) -> list[Glyph]:
    """Decode masks and distances once; every env of a run shares them."""
    out = []
    for g in glyphs:
        if not isinstance(g, Glyph):
            g = Glyph.from_strokes(g, settings.step_frac * g.canvas.width_px, settings.extend)
        if g.points:
            out.append(g)
    return out


def make_env(tool: str, glyphs: Sequence[Glyph], settings: SACSettings) -> CalliEnv:
    return CalliEnv(tool, glyphs, **settings.env_config())


def build_algorithm(tool: str, settings: SACSettings):
    """The tianshou SAC algorithm with the paper's networks."""
    import gymnasium as gym
    import torch
    from tianshou.algorithm import SAC
    from tianshou.algorithm.modelfree.sac import AutoAlpha, SACPolicy
    from tianshou.algorithm.optim import AdamOptimizerFactory
    from tianshou.utils.net.common import Net
    from tianshou.utils.net.continuous import ContinuousActorProbabilistic, ContinuousCritic

    a_dim = action_dim(tool)
    space = gym.spaces.Box(-1.0, 1.0, (a_dim,), np.float32)
    actor = ContinuousActorProbabilistic(
        preprocess_net=Net(state_shape=(OBS_DIM,), hidden_sizes=list(settings.actor_hidden)),
        action_shape=(a_dim,),
        unbounded=True,
        conditioned_sigma=True,
    )

    def critic() -> torch.nn.Module:
        net = Net(
            state_shape=(OBS_DIM,),
            action_shape=(a_dim,),
            hidden_sizes=list(settings.critic_hidden),
            concat=True,
        )
        return ContinuousCritic(preprocess_net=net)

    if settings.zero_init_mean:
        with torch.no_grad():
            for p in actor.mu.parameters():
                p.zero_()
            if settings.init_log_sigma is not None:
                actor.sigma.model[0].weight.zero_()
                actor.sigma.model[0].bias.fill_(settings.init_log_sigma)
    if settings.alpha is None:
        alpha = AutoAlpha(
            settings.target_entropy_per_dim * a_dim,
            settings.init_log_alpha,
            AdamOptimizerFactory(lr=settings.alpha_lr),
        )
    else:
        alpha = float(settings.alpha)
    return SAC(
        policy=SACPolicy(actor=actor, action_space=space, deterministic_eval=True),
        policy_optim=AdamOptimizerFactory(lr=settings.actor_lr),
        critic=critic(),
        critic_optim=AdamOptimizerFactory(lr=settings.critic_lr),
        critic2=critic(),
        critic2_optim=AdamOptimizerFactory(lr=settings.critic_lr),
        tau=settings.tau,
        gamma=settings.gamma,
        alpha=alpha,
    )


@contextmanager
def _actor_frozen(algo):
    """Within: the SAC update computes the actor loss but does not step the actor."""
    algo.policy_optim.step = lambda *a, **k: None  # instance attribute shadows the method
    try:
        yield
    finally:
        del algo.policy_optim.step


def _local_start(settings: SACSettings) -> bool:
    return settings.zero_init_mean and settings.init_log_sigma is not None


def evaluate(
    act: Callable[[np.ndarray], np.ndarray], env: CalliEnv, episodes: list[tuple[int, int]]
) -> dict:
    """Mean return and stroke IoU of a deterministic actor on fixed (glyph, stroke) pairs."""
    rets, ious = [], []
    for gi, k in episodes:
        obs, _ = env.reset(options={"glyph": gi, "stroke": k})
        ret, done, info = 0.0, False, {}
        while not done:
            obs, r, done, _, info = env.step(act(obs))
            ret += r
        rets.append(ret)
        ious.append(info["iou"])
    return {"return": float(np.mean(rets)), "iou": float(np.mean(ious))}


def train_policy(
    tool: str,
    glyphs: Sequence[Strokes | Glyph],
    settings: SACSettings,
    seed: int,
    out_dir: str | Path,
    progress: Callable[[int, int, dict], None] | None = None,
    max_minutes: float | None = None,
    init: str | Path | None = None,
    data_note: str | None = None,
) -> Path:
    """Train one tool's policy on many glyphs; returns the path of its safetensors file.

    ``out_dir`` receives ``refine-{tool}.safetensors`` + ``.json`` (written at every
    evaluation, so a stopped run leaves a usable policy) and a checkpoint that a second call
    with the same ``out_dir`` resumes from. ``init`` warm-starts from a policy file (used by
    per-glyph fine-tuning). ``progress(step, total, scores)`` is called after every round.
    """
    import torch
    from tianshou.data import Collector, CollectStats, VectorReplayBuffer
    from tianshou.env import DummyVectorEnv
    from tianshou.utils.torch_utils import policy_within_training_step

    torch.set_num_threads(settings.threads)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    get_tool(tool)  # fails early on an unknown tool
    t_start = time.monotonic()

    # Environments: every one sees all glyphs, drawing a random stroke per episode.
    data = prepare_glyphs(glyphs, settings)
    # With enough glyphs, the last few are held out: the scores then measure generalisation.
    held = data[-settings.held_out :] if len(data) >= 4 * settings.held_out > 0 else data
    train_data = data[: -settings.held_out] if held is not data else data
    train_envs = DummyVectorEnv(
        [lambda: make_env(tool, train_data, settings) for _ in range(settings.n_envs)]
    )
    train_envs.seed([seed + i for i in range(settings.n_envs)])
    eval_env = make_env(tool, held, settings)
    info = {
        "train_glyphs": len(train_data),
        "train_strokes": sum(len(g.points) for g in train_data),
        "eval_glyphs": len(held),
        "held_out": held is not data,
        "decomposers": sorted({g.provenance.method for g in glyphs if isinstance(g, Strokes)}),
        **({"note": data_note} if data_note else {}),
    }
    rng = np.random.default_rng(seed + 10_000)
    pairs = [
        (int(gi), int(rng.integers(len(held[gi].points))))
        for gi in rng.integers(len(held), size=settings.eval_strokes)
    ]

    # Networks and algorithm; seeded so that a run is reproducible.
    torch.manual_seed(seed)
    algo = build_algorithm(tool, settings)
    ckpt, ckpt_json = out / "checkpoint.safetensors", out / "checkpoint.json"
    state = {"env_steps": 0, "grad_steps": 0, "train_seconds": 0.0, "history": []}
    if ckpt.is_file() and ckpt_json.is_file():
        load_into(algo, ckpt)
        state = json.loads(ckpt_json.read_text())
    elif init is not None:
        load_into(algo, init)
    elif settings.imitate_glyphs:
        from calli.refine.imitate import warm_start

        info["imitation"] = warm_start(
            algo, tool, train_data, settings, seed, actor_fn(algo), cache=out / "searched"
        )
    base_seconds = float(state["train_seconds"])

    buffer = VectorReplayBuffer(
        min(settings.buffer_size, max(settings.total_steps, 1)), settings.n_envs
    )
    collector = Collector[CollectStats](algo, train_envs, buffer, exploration_noise=True)
    collector.reset(gym_reset_kwargs={"seed": seed + state["env_steps"]})
    act = actor_fn(algo)

    def score() -> dict:
        s = evaluate(act, eval_env, pairs)
        s["env_steps"] = state["env_steps"]
        return s

    if not state["history"]:
        zero = evaluate(lambda o: np.zeros(action_dim(tool), np.float32), eval_env, pairs)
        # Saved like any evaluation, so that the shipped policy is never worse than the start.
        start = {"env_steps": 0, "zero_action": zero, **score()}
        _save_all(algo, tool, settings, state, info, out, time.monotonic() - t_start, start)
    # Warm-up: random actions (after a resume, the fresh buffer is refilled the same way).
    warm = settings.warmup_steps if init is None or state["env_steps"] else settings.batch_size
    with policy_within_training_step(algo.policy):
        collector.collect(
            n_step=max(warm, settings.n_envs),
            random=init is None and not state["env_steps"] and not _local_start(settings),
        )
    if not state["env_steps"]:
        state["env_steps"] = max(warm, settings.n_envs)

    deadline = None if max_minutes is None else t_start + 60 * max_minutes
    next_eval = (state["env_steps"] // settings.eval_every + 1) * settings.eval_every
    owed = 0.0
    while state["env_steps"] < settings.total_steps and (
        deadline is None or time.monotonic() < deadline
    ):
        with policy_within_training_step(algo.policy):
            stats = collector.collect(n_step=settings.collect_steps)
            state["env_steps"] += stats.n_collected_steps
            owed += stats.n_collected_steps * settings.updates_per_step
            while owed >= 1:
                if state["grad_steps"] < settings.actor_delay:
                    with _actor_frozen(algo):
                        algo.update(buffer=buffer, sample_size=settings.batch_size)
                else:
                    algo.update(buffer=buffer, sample_size=settings.batch_size)
                state["grad_steps"] += 1
                owed -= 1
        if state["env_steps"] >= next_eval:
            next_eval += settings.eval_every
            _save_all(
                algo,
                tool,
                settings,
                state,
                info,
                out,
                base_seconds + time.monotonic() - t_start,
                score(),
            )
        if progress is not None:
            progress(state["env_steps"], settings.total_steps, state["history"][-1])
    return _save_all(
        algo, tool, settings, state, info, out, base_seconds + time.monotonic() - t_start, score()
    )


def _save_all(algo, tool, settings, state, data, out: Path, seconds: float, scores: dict) -> Path:
    """Checkpoint (for resume) and the policy file with its card, both at once."""
    from safetensors.numpy import save_file

    state["history"].append(scores)
    state["train_seconds"] = seconds
    tensors = algorithm_tensors(algo)
    save_file(tensors, str(out / "checkpoint.safetensors"))
    path = out / f"refine-{tool}.safetensors"
    # The policy file keeps the best evaluation so far (the checkpoint keeps the latest).
    best = state.get("best_iou")
    if best is not None and scores["iou"] < best and path.is_file():
        (out / "checkpoint.json").write_text(json.dumps(state))
        return path
    state["best_iou"] = scores["iou"]
    state["best_env_steps"] = state["env_steps"]
    (out / "checkpoint.json").write_text(json.dumps(state))
    save_file(tensors, str(path), metadata={"format": CARD_FORMAT, "tool": tool})
    card = {
        "format": CARD_FORMAT,
        "version": 1,
        "tool": tool,
        "tool_params": get_tool(tool).params(),
        "obs_dim": OBS_DIM,
        "obs_version": OBS_VERSION,
        "act_dim": action_dim(tool),
        "actor_hidden": list(settings.actor_hidden),
        "env": {**settings.env_config(), "step_frac": settings.step_frac},
        "settings": asdict(settings),
        "data": data,
        "env_steps": state["env_steps"],
        "grad_steps": state["grad_steps"],
        "train_seconds": round(state["train_seconds"], 1),
        "selected_env_steps": state["best_env_steps"],
        "machine": _machine(settings),
        "scores": state["history"],
    }
    (out / f"refine-{tool}.json").write_text(json.dumps(card, indent=1) + "\n")
    return path


def _machine(settings: SACSettings) -> dict:
    import os
    import platform

    import tianshou
    import torch

    return {
        "cpu": platform.processor() or platform.machine(),
        "cores_visible": os.cpu_count(),
        "torch_threads": settings.threads,
        "torch": torch.__version__,
        "tianshou": tianshou.__version__,
        "python": platform.python_version(),
    }


def algorithm_tensors(algo) -> dict[str, np.ndarray]:
    """Actor, critics and log α as named float32 arrays."""
    out = {}
    for name, mod in (
        ("actor", algo.policy.actor),
        ("critic1", algo.critic),
        ("critic2", algo.critic2),
    ):
        for k, v in mod.state_dict().items():
            out[f"{name}.{k}"] = v.detach().cpu().numpy().astype(np.float32)
    log_alpha = getattr(getattr(algo, "alpha", None), "_log_alpha", None)
    if log_alpha is not None:
        out["log_alpha"] = np.atleast_1d(log_alpha.detach().cpu().numpy()).astype(np.float32)
    return out


def load_into(algo, path: str | Path) -> None:
    """Load a policy file's networks into an algorithm; target critics start equal to them."""
    import torch
    from safetensors.numpy import load_file

    t = load_file(str(path))
    for name, mod in (
        ("actor", algo.policy.actor),
        ("critic1", algo.critic),
        ("critic2", algo.critic2),
    ):
        sd = {
            k[len(name) + 1 :]: torch.from_numpy(v)
            for k, v in t.items()
            if k.startswith(name + ".")
        }
        if sd:
            mod.load_state_dict(sd)
    for src, dst in (("critic", "critic_old"), ("critic2", "critic2_old")):
        if hasattr(algo, dst):
            target = getattr(algo, dst)
            getattr(target, "module", target).load_state_dict(getattr(algo, src).state_dict())
    log_alpha = getattr(getattr(algo, "alpha", None), "_log_alpha", None)
    if log_alpha is not None and "log_alpha" in t:
        with torch.no_grad():
            log_alpha.copy_(torch.from_numpy(t["log_alpha"]).reshape(log_alpha.shape))


def actor_fn(algo) -> Callable[[np.ndarray], np.ndarray]:
    """The deterministic action tanh(μ(s)) of the current actor, for one observation."""
    import torch

    actor = algo.policy.actor

    def act(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            (mu, _), _ = actor(torch.as_tensor(obs[None], dtype=torch.float32))
        return np.tanh(mu[0].numpy())

    return act
