"""``escort-env train``: SB3 PPO or SAC, residual on top of the expert or from scratch.

One policy is shared by every escort (parameter sharing: each (scene, escort) is a row of one
``VecEnv``). ``TrainConfig`` says what is trained; a run writes into ``TrainConfig.out``::

    config.json                 the TrainConfig (what --resume reads back)
    logs/                       progress*.csv and TensorBoard events (SB3's logger)
    evaluations.csv             the periodic evaluation on fixed seeds (the learning curve)
    expert_baseline.json        the expert on the same evaluation episodes
    checkpoints/step_*/         model.zip, vecnormalize.pkl, replay_buffer.pkl (SAC), state.json
    best/, final/               the best evaluated and the last policy, same files

A checkpoint is written into a temporary folder and renamed (an atomic ``os.replace``), so a
run killed at any instant leaves only complete checkpoints; ``--resume`` continues from the
newest one with its step count, its VecNormalize statistics and (SAC) its replay buffer.

    escort-env train --algo ppo --mode residual --scenario spiral --set disturbances=realistic \\
        --total-steps 2000000 --out runs/residual
    escort-env train --out runs/residual --resume
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .envs import MODES, make_venv, residual_options
from .evaluate import evaluate_model, expert_baseline
from .runs import (
    ALGOS,
    EVAL_FIELDS,
    algo_class,
    append_evaluation,
    checkpoints,
    latest_checkpoint,
    read_evaluations,
    save_policy,
    truncate_evaluations,
    write_json_atomic,
)

__all__ = [
    "TrainConfig",
    "actor_parameters",
    "config_from_args",
    "exploration_report",
    "main",
    "train",
    "zero_mean_residual",
]


@dataclass(frozen=True)
class TrainConfig:
    """What a training run is.

    Attributes:
        algo: ``ppo`` or ``sac`` (stable-baselines3).
        mode: ``residual`` (``training.residual.ResidualVecEnv``: expert + held, scaled residual)
            or ``scratch`` (``EscortVecEnv``: the policy's τ̄ alone, one decision per control tick).
        scenario: a named scenario.
        overrides: ``key=value`` scenario overrides, as ``escort-env run --set``.
        num_scenes: B scenes stepped together (B × 8 rows).
        episode_seconds: simulated seconds per training episode.
        decision_period: control ticks per residual decision (residual mode).
        residual_scale: the residual's largest size, a fraction of the actuator limits.
        hov_residual: the HOV is a residual agent too, on top of its autopilot (residual mode).
        mixture: ``SCENARIO:PRESET`` parts to train on side by side (``training.mixture``; the
            scenes split evenly between them); empty: ``scenario`` with ``overrides`` alone. The
            periodic evaluation stays on ``scenario`` with ``overrides``.
        safety_margin: the residual's safety layer margin [m] (``training.safety``; 0: off).
        history: observations per row: the last ``history`` decisions' (residual mode; memory
            for lag and delay).
        zero_init: the actor's last layer starts at zero, so the policy's mean residual is
            exactly zero and the combined policy is the expert before any update (residual mode).
        critic_burn_in: timesteps at the start during which only the critic learns (the actor
            frozen: residual policy learning's burn-in, so that the first policy updates follow a
            critic that has seen the expert's returns).
        reward: training reward weights (``RewardWeights`` fields; the rest keep their defaults).
            Per-tick rewards are mostly negative, so without a bonus for going on an agent
            learns to end its episodes (a contact costs 10 once); the escort bonus (HOV inside
            the hull) is that bonus.
        max_edge_error: a training episode ends when an edge error exceeds it [m] (``inf``: never).
        terminate_on_contact: a training episode ends at a contact (else the contact is penalised
            and the episode goes on).
        total_steps: SB3 timesteps (one per row per VecEnv step).
        seed: seeds the policy, the training scenes (seed + b) and nothing else.
        eval_every: timesteps between evaluations (0: none).
        eval_seeds: the fixed evaluation scenes (kept apart from the training seeds).
        eval_seconds: simulated seconds per evaluation episode (no early termination).
        checkpoint_every: timesteps between checkpoints (0: only the final one).
        keep_checkpoints: how many checkpoints to keep (the newest).
        normalize: VecNormalize observations and rewards.
        net_arch: hidden layer sizes of the actor and critic.
        learning_rate, gamma, batch_size: the algorithm's.
        n_steps, n_epochs, gae_lambda, clip_range, log_std_init: PPO's.
        buffer_size, learning_starts, train_freq, gradient_steps: SAC's.
        use_sde, sde_sample_freq: SB3's generalised state-dependent exploration: noise held for
            ``sde_sample_freq`` decisions (-1: a whole rollout) instead of drawn afresh at each; a
            residual's effect builds up through the vehicles' dynamics, so noise that changes every
            50 ms mostly averages out before it can show in the return.
        torch_threads: torch's intra-op threads (None: torch's default).
        progress_bar: SB3's progress bar (tqdm/rich).
        out: the run's folder.
    """

    algo: str = "ppo"
    mode: str = "residual"
    scenario: str = "spiral"
    overrides: tuple[str, ...] = ("disturbances=realistic",)
    num_scenes: int = 16
    episode_seconds: float = 30.0
    decision_period: int = 5
    residual_scale: float = 0.2
    hov_residual: bool = False
    mixture: tuple[str, ...] = ()
    safety_margin: float = 0.0
    history: int = 1
    zero_init: bool = True
    critic_burn_in: int = 0
    reward: dict = field(default_factory=lambda: {"escort": 2.0})
    max_edge_error: float = 5.0
    terminate_on_contact: bool = True
    total_steps: int = 2_000_000
    seed: int = 0
    eval_every: int = 250_000
    eval_seeds: tuple[int, ...] = tuple(range(10_000, 10_008))
    eval_seconds: float = 20.0
    checkpoint_every: int = 250_000
    keep_checkpoints: int = 2
    normalize: bool = True
    net_arch: tuple[int, ...] = (64, 64)
    learning_rate: float = 3e-4
    gamma: float = 0.99
    batch_size: int = 2048
    n_steps: int = 64
    n_epochs: int = 5
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    log_std_init: float = -1.0
    buffer_size: int = 200_000
    learning_starts: int = 5_000
    train_freq: int = 1
    gradient_steps: int = 1
    use_sde: bool = False
    sde_sample_freq: int = -1
    torch_threads: int | None = None
    progress_bar: bool = True
    out: str = "runs/residual"

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"TrainConfig.algo must be one of {ALGOS}, got {self.algo!r}")
        if self.mode not in MODES:
            raise ValueError(f"TrainConfig.mode must be one of {MODES}, got {self.mode!r}")
        for name in ("num_scenes", "total_steps", "batch_size", "n_steps", "n_epochs", "decision_period"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"TrainConfig.{name} must be an integer >= 1, got {v!r}")
        if isinstance(self.history, bool) or not isinstance(self.history, int) or self.history < 1:
            raise ValueError(f"TrainConfig.history must be an integer >= 1, got {self.history!r}")
        for name in ("eval_every", "checkpoint_every", "critic_burn_in"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"TrainConfig.{name} must be an integer >= 0 timesteps, got {v!r}")
        if not self.episode_seconds > 0 or not self.eval_seconds > 0:
            raise ValueError("TrainConfig.episode_seconds and eval_seconds must be > 0 s")
        if self.keep_checkpoints < 1:
            raise ValueError(f"TrainConfig.keep_checkpoints must be >= 1, got {self.keep_checkpoints!r}")
        if self.mixture:
            from .mixture import parse_mixture

            parse_mixture(self.mixture)  # validates the names
            if self.num_scenes < len(self.mixture):
                raise ValueError(
                    f"TrainConfig.num_scenes ({self.num_scenes}) must be at least the mixture's parts "
                    f"({len(self.mixture)})"
                )
        for name in ("overrides", "eval_seeds", "net_arch", "mixture"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        from escort_env.core.reward import RewardWeights

        known = {f.name for f in dataclasses.fields(RewardWeights)}
        if not isinstance(self.reward, dict) or set(self.reward) - known:
            raise ValueError(
                f"TrainConfig.reward must map RewardWeights fields {sorted(known)} to weights, got {self.reward!r}"
            )
        RewardWeights(**self.reward)  # validates the values
        if not self.max_edge_error > 0:
            raise ValueError(f"TrainConfig.max_edge_error must be > 0 m, got {self.max_edge_error!r}")

    def to_json(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls, data: dict) -> TrainConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"unknown TrainConfig keys {unknown}; expected some of {sorted(names)}")
        return cls(**data)


def _train_venv(cfg: TrainConfig):
    from stable_baselines3.common.vec_env import VecMonitor

    def part(scenario: str, overrides: Sequence[str], num_scenes: int):
        return make_venv(
            cfg.mode,
            scenario,
            overrides,
            num_scenes,
            cfg.episode_seconds,
            cfg.decision_period,
            cfg.residual_scale,
            evaluation=False,
            record_metrics=False,
            reward=cfg.reward,
            max_edge_error=cfg.max_edge_error,
            terminate_on_contact=cfg.terminate_on_contact,
            **residual_options(cfg),
        )

    if cfg.mixture:
        from .mixture import MixtureVecEnv, parse_mixture

        parts = parse_mixture(cfg.mixture)
        each = cfg.num_scenes // len(parts)
        venv = MixtureVecEnv([part(s, (*cfg.overrides, f"disturbances={p}"), each) for s, p in parts])
    else:
        venv = part(cfg.scenario, cfg.overrides, cfg.num_scenes)
    return VecMonitor(venv)  # episode returns and lengths into the logs (rollout/ep_rew_mean)


def _new_model(cfg: TrainConfig, venv):
    policy_kwargs: dict[str, Any] = {"net_arch": list(cfg.net_arch)}
    common = {
        "learning_rate": cfg.learning_rate,
        "gamma": cfg.gamma,
        "batch_size": cfg.batch_size,
        "seed": cfg.seed,
        "use_sde": cfg.use_sde,
        "sde_sample_freq": cfg.sde_sample_freq,
        "device": "cpu",
        "verbose": 0,
    }
    if cfg.algo == "ppo":
        policy_kwargs["log_std_init"] = cfg.log_std_init
        specific = {
            "n_steps": cfg.n_steps,
            "n_epochs": cfg.n_epochs,
            "gae_lambda": cfg.gae_lambda,
            "clip_range": cfg.clip_range,
        }
    else:
        specific = {
            "buffer_size": cfg.buffer_size,
            "learning_starts": cfg.learning_starts,
            "train_freq": cfg.train_freq,
            "gradient_steps": cfg.gradient_steps,
        }
    model = algo_class(cfg.algo)("MlpPolicy", venv, policy_kwargs=policy_kwargs, **specific, **common)
    if cfg.mode == "residual" and cfg.zero_init:
        zero_mean_residual(model)
    return model


def _actor_layers(model) -> list:
    """The layers whose output is the action's mean (PPO) or pre-squash mean (SAC)."""
    if hasattr(model, "actor"):  # SAC: its actor and (TD3-like) target share the layer names
        return [model.actor.mu]
    return [model.policy.action_net]


def zero_mean_residual(model) -> None:
    """Zero the last layer of ``model``'s actor: its mean action (the residual) is exactly 0 for
    every observation, so the combined policy is the expert until the first update. The
    hidden layers keep their random initialisation, so gradients still reach them."""
    import torch

    with torch.no_grad():
        for layer in _actor_layers(model):
            if isinstance(layer, torch.nn.Sequential):  # SAC with gSDE: Linear, then a clip
                layer = next(m for m in layer if isinstance(m, torch.nn.Linear))
            layer.weight.zero_()
            layer.bias.zero_()


def actor_parameters(model) -> list:
    """The actor's parameters (what the critic burn-in freezes)."""
    if hasattr(model, "actor"):
        return list(model.actor.parameters())
    policy = model.policy
    params = list(policy.action_net.parameters()) + list(policy.mlp_extractor.policy_net.parameters())
    if hasattr(policy, "log_std"):  # PPO's state-independent exploration std
        params.append(policy.log_std)
    return params


def exploration_report(cfg: TrainConfig) -> str:
    """The residual's bound and the initial exploration noise, as fractions of the actuator limits."""
    if cfg.mode != "residual":
        return (
            f"from scratch: actions are fractions of the actuator limits (initial std {np.exp(cfg.log_std_init):.2f})"
        )
    if cfg.algo == "ppo":
        std = f"initial exploration std {np.exp(cfg.log_std_init) * cfg.residual_scale:.3f} of the limits"
    else:
        std = "exploration: SAC's learned entropy (squashed to the bound)"
    return f"residual bound {cfg.residual_scale:.3f} of the actuator limits; {std}"


# ---------------------------------------------------------------------------- callbacks
def _evaluation_line(row: dict) -> str:
    """One line of a periodic evaluation, for the console."""

    def cell(key: str, fmt: str) -> str:
        return "-" if row.get(key) is None else format(row[key], fmt)

    return (
        f"eval @ {row['timesteps']:,} steps: return {row['mean_return']:.2f}, formation RMSE "
        f"{cell('formation_rmse_m', '.3f')} m, tracking RMSE {cell('tracking_rmse_m', '.3f')} m, "
        f"collisions {cell('collisions', '.2f')}, formation held {cell('formation_held_s', '.1f')} s"
    )


def _callbacks(cfg: TrainConfig, out: Path, wall_offset: float):
    from stable_baselines3.common.callbacks import BaseCallback

    class Periodic(BaseCallback):
        """Evaluation on fixed seeds and atomic checkpoints, every so many timesteps. PPO's
        checkpoints are taken between rollouts (after an update) so a resumed run starts where
        the killed one would have gone on; SAC's at any step."""

        def __init__(self) -> None:
            super().__init__()
            self.start = time.perf_counter()
            self.next_eval = self.next_ckpt = 0
            self.best = -np.inf

        def burn_in(self) -> None:
            """Freeze the actor while the critic burns in; release it once past ``critic_burn_in``."""
            frozen = self.model.num_timesteps < cfg.critic_burn_in
            if frozen != getattr(self, "frozen", None):
                for p in actor_parameters(self.model):
                    p.requires_grad_(not frozen)
                if getattr(self, "frozen", None) is not None or frozen:
                    state = "frozen (critic burn-in)" if frozen else "released"
                    print(f"actor {state} at {self.model.num_timesteps:,} timesteps", flush=True)
                self.frozen = frozen

        def _init_callback(self) -> None:
            self.burn_in()
            n = self.model.num_timesteps
            self.next_eval = (n // cfg.eval_every + 1) * cfg.eval_every if cfg.eval_every else np.inf
            self.next_ckpt = (n // cfg.checkpoint_every + 1) * cfg.checkpoint_every if cfg.checkpoint_every else np.inf
            rows = read_evaluations(out)
            self.best = max((r["mean_return"] for r in rows), default=-np.inf)

        def wall(self) -> float:
            return wall_offset + time.perf_counter() - self.start

        def state(self) -> dict:
            return {
                "algo": cfg.algo,
                "mode": cfg.mode,
                "num_timesteps": int(self.model.num_timesteps),
                "wall_s": round(self.wall(), 3),
            }

        def _due(self) -> None:
            n = self.model.num_timesteps
            if n >= self.next_eval:
                self.next_eval = (n // cfg.eval_every + 1) * cfg.eval_every
                self.evaluate()
            if n >= self.next_ckpt:
                self.next_ckpt = (n // cfg.checkpoint_every + 1) * cfg.checkpoint_every
                self.checkpoint()

        def evaluate(self) -> None:
            summary = evaluate_model(self.model, cfg, seeds=cfg.eval_seeds, seconds=cfg.eval_seconds)
            row = {"timesteps": int(self.model.num_timesteps), "wall_s": round(self.wall(), 3), **summary}
            for k in EVAL_FIELDS[2:]:
                if row[k] is not None:  # a metric that applies to no episode is left out, never NaN
                    self.logger.record(f"eval/{k}", row[k])
            print(_evaluation_line(row), flush=True)
            append_evaluation(out, row)
            if row["mean_return"] > self.best:
                self.best = row["mean_return"]
                save_policy(self.model, out / "best", self.state())

        def checkpoint(self) -> None:
            save_policy(self.model, out / "checkpoints" / f"step_{self.model.num_timesteps}", self.state())
            for old in checkpoints(out)[: -cfg.keep_checkpoints]:
                shutil.rmtree(old, ignore_errors=True)

        def _on_rollout_start(self) -> None:
            if cfg.algo == "ppo":
                self._due()
                self.burn_in()

        def _on_step(self) -> bool:
            if cfg.algo != "ppo":
                self._due()
                self.burn_in()
            return True

    return Periodic()


# ---------------------------------------------------------------------------- training
def train(cfg: TrainConfig, resume: bool = False) -> dict:
    """Train (or resume) a run; returns its final ``state.json`` (timesteps, wall seconds)."""
    from stable_baselines3.common.logger import Logger, make_output_format
    from stable_baselines3.common.vec_env import VecNormalize

    out = Path(cfg.out)
    if cfg.torch_threads:
        import torch

        torch.set_num_threads(int(cfg.torch_threads))
    venv = _train_venv(cfg)
    wall_offset, parts = 0.0, 0
    ckpt = latest_checkpoint(out) if resume else None
    if resume and ckpt is None:
        raise ValueError(f"--resume: no complete checkpoint under {out / 'checkpoints'}")
    if ckpt is not None:
        state = json.loads((ckpt / "state.json").read_text())
        print(f"resuming {out} from step {state['num_timesteps']:,} ({ckpt.name})", flush=True)
        wall_offset = float(state["wall_s"])
        parts = len(list((out / "logs").glob("progress*.csv")))
        if (ckpt / "vecnormalize.pkl").is_file():
            venv = VecNormalize.load(str(ckpt / "vecnormalize.pkl"), venv)
        model = algo_class(cfg.algo).load(ckpt / "model.zip", env=venv, device="cpu")
        if (ckpt / "replay_buffer.pkl").is_file():
            model.load_replay_buffer(ckpt / "replay_buffer.pkl")
        truncate_evaluations(out, int(state["num_timesteps"]))
        venv.seed(cfg.seed + 7919 * (parts + 1))  # fresh training episodes, still reproducible
    else:
        if out.exists() and any(out.iterdir()):
            raise ValueError(f"{out} is not empty: pass --resume to continue that run, or another --out")
        out.mkdir(parents=True, exist_ok=True)
        write_json_atomic(out / "config.json", cfg.to_json())
        if cfg.normalize:
            venv = VecNormalize(venv, norm_obs=True, norm_reward=True, clip_obs=10.0, gamma=cfg.gamma)
        venv.seed(cfg.seed)
        model = _new_model(cfg, venv)
        if cfg.eval_every:
            write_json_atomic(out / "expert_baseline.json", expert_baseline(cfg, cfg.eval_seeds, cfg.eval_seconds))
    suffix = "" if parts == 0 else f"_resume{parts}"
    logs = out / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    model.set_logger(
        Logger(
            str(logs),
            [make_output_format("csv", str(logs), suffix), make_output_format("tensorboard", str(logs), suffix)],
        )
    )
    print(exploration_report(cfg), flush=True)
    callback = _callbacks(cfg, out, wall_offset)
    remaining = cfg.total_steps - model.num_timesteps
    if remaining > 0:
        model.learn(
            total_timesteps=remaining, callback=callback, reset_num_timesteps=False, progress_bar=cfg.progress_bar
        )
    if getattr(callback, "model", None) is None:  # nothing left to learn: the callback still evaluates and saves
        callback.init_callback(model)
    if cfg.eval_every and not any(r["timesteps"] >= model.num_timesteps for r in read_evaluations(out)):
        callback.evaluate()
    callback.checkpoint()  # the last one too, so that --resume --total-steps N can go further
    state = callback.state()
    save_policy(model, out / "final", state)
    return state


# ---------------------------------------------------------------------------- CLI
def _field_help() -> dict[str, str]:
    """Each field's line of the ``TrainConfig`` docstring (one place documents them)."""
    out: dict[str, str] = {}
    current = None
    for line in (TrainConfig.__doc__ or "").split("Attributes:")[-1].splitlines():
        head, sep, text = line.strip().partition(": ")
        names = [n.strip() for n in head.split(",")]
        if sep and all(n.isidentifier() for n in names):
            current = names
            for n in names:
                out[n] = text
        elif current and line.strip():
            for n in current:
                out[n] += " " + line.strip()
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``escort-env train`` options: one per ``TrainConfig`` field, same names."""
    defaults = TrainConfig()
    docs = _field_help()
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its newest checkpoint")
    parser.add_argument("--config", default=None, help="a JSON TrainConfig (fields below override it)")
    for f in dataclasses.fields(TrainConfig):
        flag = "--" + f.name.replace("_", "-")
        default = getattr(defaults, f.name)
        shown = default
        extra: dict[str, Any]
        if f.name == "overrides":
            flag, shown = "--set", " ".join(default)
            extra = {"nargs": "*", "metavar": "KEY=VALUE"}
        elif isinstance(default, dict):
            extra = {"nargs": "*", "metavar": "NAME=WEIGHT", "type": _weight}
        elif isinstance(default, bool):
            extra = {"action": argparse.BooleanOptionalAction}
        elif f.name == "mixture":
            extra = {"nargs": "+", "metavar": "SCENARIO:PRESET"}
        elif isinstance(default, tuple):
            extra = {"type": int, "nargs": "+"}
        else:
            extra = {"type": type(default) if default is not None else int}
        text = f"{docs.get(f.name, '')} (default: {shown})".replace("%", "%%")
        parser.add_argument(flag, dest=f.name, default=None, help=text, **extra)


def _weight(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"expected NAME=WEIGHT (e.g. escort=2.0), got {text!r}")
    try:
        return name, float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected NAME=WEIGHT (e.g. escort=2.0), got {text!r}") from None


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """The run's config: the saved one on --resume, else --config, then the flags given."""
    base: dict = {}
    saved = Path(args.out or TrainConfig.out) / "config.json"
    if args.resume:
        if not saved.is_file():
            raise ValueError(f"--resume: no run in {saved.parent} (expected {saved})")
        base = json.loads(saved.read_text())
    elif args.config:
        base = json.loads(Path(args.config).read_text())
    given = {
        f.name: getattr(args, f.name) for f in dataclasses.fields(TrainConfig) if getattr(args, f.name) is not None
    }
    if "reward" in given:
        given["reward"] = dict(given["reward"])
    if args.resume:
        changed = {
            k
            for k, v in given.items()
            if k not in ("out", "total_steps", "progress_bar", "torch_threads")
            and TrainConfig.from_json({**base, k: v}).to_json()[k] != TrainConfig.from_json(base).to_json()[k]
        }
        if changed:
            raise ValueError(f"--resume continues a run as it was configured; cannot change {sorted(changed)}")
    return TrainConfig.from_json({**base, **given})


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="escort-env train", description=__doc__.split("\n")[0])
    add_arguments(parser)
    args = parser.parse_args(argv)
    return run_from_args(args)


def run_from_args(args: argparse.Namespace) -> int:
    cfg = config_from_args(args)
    state = train(cfg, resume=args.resume)
    final = Path(cfg.out) / "final"
    print(f"trained {state['num_timesteps']} timesteps in {state['wall_s']:.1f} s wall; policy in {final}")
    return 0


if __name__ == "__main__":
    import sys

    try:
        sys.exit(main())
    except ValueError as err:
        print(f"escort-env train: error: {err}", file=sys.stderr)
        sys.exit(2)
