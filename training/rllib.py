"""``escort-env train --engine rllib``: multi-agent PPO on Ray RLlib (new API stack), locally or on a cluster.

The environment is ``training.rllib_env.EscortRLlibEnv`` (residual on the in-env expert, or from
scratch); every agent (the escorts, and the HOV when it is an agent) maps to one shared RLModule.
EnvRunners sample in parallel (``num_env_runners`` Ray actors, each stepping ``envs_per_runner``
copies); the learner runs in the driver. A run writes into ``RLlibConfig.out``::

    config.json                 the RLlibConfig (what --resume reads back)
    progress.csv                one row per iteration (``PROGRESS_FIELDS``)
    checkpoints/iteration_*/    ``Algorithm.save_to_path`` (written to a temporary folder, then renamed)

    escort-env train --engine rllib --mode residual --num-env-runners 2 --iterations 50 --out runs/rllib
    escort-env train --engine rllib --out runs/rllib --resume --iterations 100
    escort-env train --engine rllib --address auto ...     # an existing Ray cluster (docs/rllib.md)
"""

from __future__ import annotations

import argparse
import json
import math
import socket
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from escort_env.core.renamed import renamed_keywords
from escort_env.extras import require

from .config import JsonConfig
from .envs import MODES, EnvOptions
from .flags import add_config_arguments, given_fields
from .rllib_env import BatchedEnvRunner, EscortRLlibEnv
from .rllib_runs import (
    PROGRESS_FIELDS,
    append_progress,
    checkpoint_iteration,
    checkpoints,
    progress_line,
    progress_row,
    rewrite_progress,
    save_checkpoint,
)

ray = require("ray", "rllib", "escort-env train --engine rllib")

__all__ = ["PROGRESS_FIELDS", "RLlibConfig", "build_config", "main", "rllib_throughput", "train_rllib"]

POLICY = "shared"  # the one RLModule every agent maps to

#: what ``--resume`` may change (where and how fast a run goes on, not what it learns)
RESUMABLE = (
    "iterations",
    "address",
    "num_env_runners",
    "envs_per_runner",
    "batched",
    "num_cpus",
    "out",
    "checkpoint_every",
)


@renamed_keywords(EnvOptions.RENAMED)
@dataclass(frozen=True)
class RLlibConfig(EnvOptions, JsonConfig):
    """What an RLlib training run is: its environment (``training.envs.EnvOptions``: its fields are
    this config's too, the same as an SB3 run's) and how it learns.

    Attributes:
        iterations: training iterations in all (``--resume`` goes on up to this many).
        seed: seeds RLlib (torch, the env copies' episodes: ``rllib_env``).
        num_env_runners: Ray actors that sample (0: the driver samples).
        envs_per_runner: environment copies each EnvRunner steps.
        batched: an EnvRunner's copies are the scenes of one batched simulator
            (``rllib_env.BatchedEscortEnv``, 2-4x the env steps/s at 4-8 copies; one wasted
            step per episode, the episodes those of separate copies: see there); off, or one
            copy: separate ``EscortRLlibEnv`` copies.
        address: an existing Ray cluster (``auto`` or ``host:port``); None: a local Ray.
        num_cpus: CPUs of the local Ray (None: every core); ignored with ``address``.
        train_batch_size: environment steps sampled per iteration (each step one per agent).
        minibatch_size, num_epochs, lr, gamma, lambda_, clip_param: PPO's.
        net_arch: hidden layer widths of the policy and value networks.
        checkpoint_every: iterations between checkpoints (the last one is always saved).
        keep_checkpoints: how many checkpoints to keep (the newest).
        out: the run's folder.
    """

    iterations: int = 100
    seed: int = 0
    num_env_runners: int = 2
    envs_per_runner: int = 8
    batched: bool = True
    address: str | None = None
    num_cpus: int | None = None
    train_batch_size: int = 4000
    minibatch_size: int = 1000
    num_epochs: int = 5
    lr: float = 3e-4
    gamma: float = 0.99
    lambda_: float = 0.95
    clip_param: float = 0.2
    net_arch: tuple[int, ...] = (64, 64)
    checkpoint_every: int = 10
    keep_checkpoints: int = 2
    out: str = "runs/rllib"

    def __post_init__(self) -> None:
        super().__post_init__()  # the environment's fields (EnvOptions)
        for name, least in (
            ("iterations", 1),
            ("num_env_runners", 0),
            ("envs_per_runner", 1),
            ("train_batch_size", 1),
            ("minibatch_size", 1),
            ("num_epochs", 1),
            ("checkpoint_every", 0),
            ("keep_checkpoints", 1),
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < least:
                raise ValueError(f"RLlibConfig.{name} must be an integer >= {least}, got {v!r}")
        if self.minibatch_size > self.train_batch_size:  # RLlib's own check, said in our terms and up front
            raise ValueError(
                f"RLlibConfig.minibatch_size ({self.minibatch_size}) must be <= train_batch_size "
                f"({self.train_batch_size})"
            )
        for name in ("num_cpus",):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
                raise ValueError(f"RLlibConfig.{name} must be None or an integer >= 1, got {v!r}")
        for name in ("lr", "clip_param"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v > 0 and math.isfinite(v)):
                raise ValueError(f"RLlibConfig.{name} must be a number > 0, got {v!r}")
        if not (0 < self.gamma <= 1 and 0 <= self.lambda_ <= 1):
            raise ValueError("RLlibConfig.gamma must lie in (0, 1], lambda_ in [0, 1]")
        arch = tuple(self.net_arch)
        if not arch or not all(isinstance(w, int) and not isinstance(w, bool) and 1 <= w <= 4096 for w in arch):
            raise ValueError(f"RLlibConfig.net_arch must be hidden layer widths in [1, 4096], got {self.net_arch!r}")
        if self.address is not None and not str(self.address).strip():
            raise ValueError("RLlibConfig.address must be None (a local Ray), 'auto' or host:port")
        for name in ("net_arch",):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        self.env_config()  # a bad scenario, override or reward weight fails here, not on a remote actor

    def env_config(self) -> dict[str, Any]:
        """``EscortRLlibEnv``'s ``env_config``: the ``EnvOptions`` of this run as JSON."""
        config = self.env_options().env_config()
        EscortRLlibEnv(config)  # validates every value where the driver can say so
        return config


def shared_policy(agent_id: str, episode: Any = None, **kwargs: Any) -> str:
    """RLlib's ``policy_mapping_fn``: every agent, escort or HOV, maps to the one shared module."""
    return POLICY


def build_config(cfg: RLlibConfig, seed: int | None = None):
    """The ``PPOConfig`` of a run (``seed``: instead of ``cfg.seed``, e.g. a resumed run's)."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    model = DefaultModelConfig(fcnet_hiddens=list(cfg.net_arch), fcnet_activation="tanh")
    config = (
        PPOConfig()
        # RLlib's env checker resets every copy of a runner with seed 42, after which unseeded copies would
        # all play the same episodes; the adapter enforces what it checks (tests/test_rllib.py)
        .environment(EscortRLlibEnv, env_config=cfg.env_config(), disable_env_checking=True)
        .env_runners(
            num_env_runners=cfg.num_env_runners,
            num_envs_per_env_runner=cfg.envs_per_runner,
            num_cpus_per_env_runner=1,
            rollout_fragment_length="auto",
        )
        .multi_agent(policies={POLICY}, policy_mapping_fn=shared_policy)
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={POLICY: RLModuleSpec(model_config=model)}))
        .training(
            train_batch_size_per_learner=cfg.train_batch_size,
            minibatch_size=cfg.minibatch_size,
            num_epochs=cfg.num_epochs,
            lr=cfg.lr,
            gamma=cfg.gamma,
            lambda_=cfg.lambda_,
            clip_param=cfg.clip_param,
        )
        .debugging(seed=cfg.seed if seed is None else seed, log_level="ERROR")
    )
    if cfg.batched and cfg.envs_per_runner > 1:
        config = config.env_runners(env_runner_cls=BatchedEnvRunner)
    return config


# ---------------------------------------------------------------------------- Ray
class _Ray:
    """``ray.init`` unless Ray is up already (a caller's, or a test's); shut down only what it started."""

    def __init__(self, address: str | None, num_cpus: int | None, needs_cpus: int) -> None:
        self.started = False
        self.address, self.num_cpus, self.needs_cpus = address, num_cpus, needs_cpus

    def __enter__(self) -> _Ray:
        if not ray.is_initialized():
            if self.address:
                _reachable(self.address)
                try:
                    ray.init(address=self.address, log_to_driver=True)
                except ConnectionError as err:
                    raise ValueError(f"--address {self.address}: no Ray cluster there ({err})") from err
            else:
                ray.init(num_cpus=self.num_cpus, include_dashboard=False)
            self.started = True
        cpus = ray.cluster_resources().get("CPU", 0)
        if cpus < self.needs_cpus:  # EnvRunner actors would wait for CPUs forever
            if self.started:
                ray.shutdown()
            raise ValueError(
                f"{self.needs_cpus} env runners need {self.needs_cpus} CPUs (one each); the Ray cluster has {cpus:g} "
                "(fewer --num-env-runners, or more nodes / --num-cpus)"
            )
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.started:
            ray.shutdown()


def _reachable(address: str, timeout: float = 5.0) -> None:
    """Fail fast on a ``host:port`` nothing listens at (``ray.init`` would retry for minutes)."""
    host, sep, port = address.rpartition(":")
    if "://" in address or not sep or not port.isdigit():
        return  # "auto", "ray://...": Ray's own lookup, which fails quickly
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as err:
        raise ValueError(
            f"--address {address}: no Ray cluster answers there ({err}); start one with `ray start --head`"
        ) from err


# ---------------------------------------------------------------------------- training
def train_rllib(cfg: RLlibConfig, resume: bool = False, verbose: bool = True) -> dict:
    """Train (or, with ``resume``, continue from the newest checkpoint in ``cfg.out``) up to
    ``cfg.iterations``; returns the last iteration's ``progress.csv`` row plus ``checkpoint``."""
    out = Path(cfg.out)
    ckpt = None
    if resume:
        ckpt = (checkpoints(out) or [None])[-1]
        if ckpt is None:
            raise ValueError(f"--resume: no complete checkpoint under {out / 'checkpoints'}")
    elif out.exists() and any(out.iterdir()):
        raise ValueError(f"{out} is not empty: pass --resume to continue that run, or another --out")
    start = checkpoint_iteration(ckpt) if ckpt else 0
    with _Ray(cfg.address, cfg.num_cpus, cfg.num_env_runners):
        # a resumed run plays fresh episodes (its env copies would otherwise replay the first ones), reproducibly
        algo = build_config(cfg, seed=cfg.seed + 7919 * start).build_algo()
        try:
            if ckpt is not None:
                algo.restore_from_path(str(ckpt.resolve()))
                rewrite_progress(out / "progress.csv", algo.iteration)
                if verbose:
                    print(f"resuming {out} at iteration {algo.iteration} ({ckpt.name})", flush=True)
            else:
                out.mkdir(parents=True, exist_ok=True)
                (out / "config.json").write_text(json.dumps(cfg.to_json(), indent=2))
            row: dict = {}
            saved = ckpt
            while algo.iteration < cfg.iterations:
                t = time.perf_counter()
                result = algo.train()
                row = progress_row(result, time.perf_counter() - t)
                append_progress(out / "progress.csv", row)
                if verbose:
                    print(progress_line(row, cfg.iterations), flush=True)
                if cfg.checkpoint_every and algo.iteration % cfg.checkpoint_every == 0:
                    saved = save_checkpoint(algo, out, cfg.keep_checkpoints)
            if saved is None or checkpoint_iteration(saved) != algo.iteration:
                saved = save_checkpoint(algo, out, cfg.keep_checkpoints)
            return {**row, "iteration": algo.iteration, "checkpoint": str(saved)}
        finally:
            algo.stop()


def rllib_throughput(
    num_env_runners: int = 0,
    envs_per_runner: int = 1,
    seconds: float = 5.0,
    scenario: str = "spiral",
    mode: str = "scratch",
    **config: Any,
) -> dict:
    """Environment steps per second through RLlib's EnvRunners sampling with the untrained
    policy (``EnvRunner.sample``: env, connectors, RLModule inference, episode bookkeeping; no
    learning), timed for about ``seconds`` after one warm-up sample. ``config``: further
    ``RLlibConfig`` fields. Starts a local Ray unless one is up. An env step is one decision of
    every agent (``decision_period`` control ticks in residual mode)."""
    cfg = RLlibConfig(
        **{
            "mode": mode,
            "scenario": scenario,
            "num_env_runners": num_env_runners,
            "envs_per_runner": envs_per_runner,
            "out": "",
            **config,
        }
    )
    with _Ray(cfg.address, cfg.num_cpus, num_env_runners):
        algo = build_config(cfg).build_algo()
        try:
            if num_env_runners == 0:
                counts = [_sample_for(algo.env_runner, seconds)]
            else:  # every runner times itself, all at once: no driver round trip inside the timing
                counts = algo.env_runner_group.foreach_env_runner(
                    lambda runner: _sample_for(runner, seconds), local_env_runner=False
                )
        finally:
            algo.stop()
    # the runners sample side by side: the rates add up
    env_rate = sum(c[0] / c[2] for c in counts)
    ticks = cfg.decision_period if mode == "residual" else 1
    return {
        "num_env_runners": num_env_runners,
        "envs_per_runner": envs_per_runner,
        "batched": cfg.batched and envs_per_runner > 1,
        "mode": mode,
        "scenario": scenario,
        "seconds": max(c[2] for c in counts),
        "env_steps": sum(c[0] for c in counts),
        "env_steps_per_s": env_rate,
        "agent_steps_per_s": sum(c[1] / c[2] for c in counts),
        "control_steps_per_s": env_rate * ticks,
    }


def _sample_for(runner, seconds: float) -> tuple[int, int, float]:
    """(env steps, agent steps, wall seconds) of ``runner.sample`` calls over about ``seconds``,
    after one warm-up call (first resets, compiled kernels, connector set-up)."""
    per_call = 100 * runner.num_envs

    def once() -> tuple[int, int]:
        episodes = runner.sample(num_timesteps=per_call)
        return sum(e.env_steps() for e in episodes), sum(e.agent_steps() for e in episodes)

    once()
    env_steps = agent_steps = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds or env_steps == 0:
        e, a = once()
        env_steps, agent_steps = env_steps + e, agent_steps + a
    return env_steps, agent_steps, time.perf_counter() - t0


# ---------------------------------------------------------------------------- CLI
def build_parser() -> argparse.ArgumentParser:
    """``escort-env train --engine rllib`` options: one per ``RLlibConfig`` field, same names (``training.flags``)."""
    parser = argparse.ArgumentParser(
        prog="escort-env train --engine rllib", description="Multi-agent PPO on Ray RLlib, locally or on a cluster."
    )
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its newest checkpoint")
    add_config_arguments(parser, RLlibConfig, choices={"mode": MODES})
    return parser


def config_from_args(args: argparse.Namespace) -> RLlibConfig:
    """The run's config: the saved one on --resume (only ``RESUMABLE`` fields may change), then the flags."""
    given = given_fields(args, RLlibConfig)
    if not args.resume:
        return RLlibConfig.from_json(given)
    saved = Path(given.get("out", RLlibConfig.out)) / "config.json"
    if not saved.is_file():
        raise ValueError(f"--resume: no run in {saved.parent} (expected {saved})")
    base = RLlibConfig.from_json(json.loads(saved.read_text()))
    merged = RLlibConfig.from_json({**base.to_json(), **given})
    changed = sorted(k for k in given if k not in RESUMABLE and getattr(merged, k) != getattr(base, k))
    if changed:
        raise ValueError(f"--resume continues a run as it was configured; cannot change {changed}")
    return merged


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    cfg = config_from_args(args)
    last = train_rllib(cfg, resume=args.resume)
    print(
        f"trained {last['iteration']} iterations ({last.get('env_steps', 0):,} env steps); "
        f"progress in {Path(cfg.out) / 'progress.csv'}, checkpoint {last['checkpoint']}"
    )
    return 0


if __name__ == "__main__":
    import sys

    try:
        sys.exit(main())
    except ValueError as err:
        print(f"escort-env train --engine rllib: error: {err}", file=sys.stderr)
        sys.exit(2)
