"""``escort-env train``: SB3 PPO, SAC or TD3, residual on top of the expert or from scratch.

One policy is shared by every escort (parameter sharing: each (scene, escort) is a row of one
``VecEnv``). ``TrainConfig`` says what is trained; a run writes into ``TrainConfig.out``::

    config.json                 the TrainConfig (what --resume reads back)
    logs/                       progress*.csv and TensorBoard events (SB3's logger)
    evaluations.csv             the periodic evaluation on fixed seeds (the learning curve)
    expert_baseline.json        the expert on the same evaluation episodes
    checkpoints/step_*/         model.zip, vecnormalize.npz, replay_buffer.pkl (SAC, TD3), state.json
    best/, final/               the best evaluated and the last policy, same files

A checkpoint is written into a temporary folder and renamed (an atomic ``os.replace``), so a
run killed at any instant leaves only complete checkpoints; ``--resume`` continues from the
newest one with its step count, its VecNormalize statistics and (SAC, TD3) its replay buffer.

    escort-env train --algo ppo --mode residual --scenario spiral --set disturbances=realistic \\
        --total-steps 2000000 --out runs/residual
    escort-env train --out runs/residual --resume
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .config import TrainConfig
from .envs import make_venv
from .evaluate import evaluate_model, expert_baseline
from .flags import add_config_arguments, given_fields
from .models import actor_parameters, exploration_report, new_model, zero_mean_residual
from .runs import (
    EVAL_FIELDS,
    RunLock,
    algo_class,
    append_evaluation,
    checkpoints,
    holds_progress,
    intact_checkpoint,
    load_normalization,
    policy_config,
    read_evaluations,
    recover_policy_folders,
    save_policy,
    truncate_evaluations,
    write_json_atomic,
)

ENGINES = ("sb3", "rllib")

__all__ = [
    "ENGINES",
    "TrainConfig",
    "actor_parameters",
    "config_from_args",
    "exploration_report",
    "main",
    "split_engine",
    "train",
    "zero_mean_residual",
]


def _saved_config(cfg: TrainConfig, out: Path) -> dict:
    """The run's ``config.json``: its escort policy named relative to the run's folder (where
    loading resolves it, never the working directory: ``training.trust``)."""
    saved = cfg.to_json()
    if cfg.escort_policy:
        saved["escort_policy"] = os.path.relpath(Path(cfg.escort_policy).resolve(), out.resolve())
    return saved


def _train_venv(cfg: TrainConfig):
    from stable_baselines3.common.vec_env import VecMonitor

    def part(scenario: str, overrides: Sequence[str], num_scenes: int):
        return make_venv(
            cfg.env_options().replace(scenario=scenario, overrides=overrides), num_scenes, record_metrics=False
        )

    # domain randomisation over the magnitudes: the training scenes only (the evaluation stays on the preset)
    drawn = () if not cfg.disturbance_magnitude else (f"disturbance_magnitude={list(cfg.disturbance_magnitude)}",)
    if cfg.mixture:
        from escort_env.fronts.mixture import MixtureVecEnv, parse_mixture

        parts = parse_mixture(cfg.mixture)
        each = cfg.num_scenes // len(parts)
        members = [part(s, (*cfg.overrides, f"disturbances={p}", *drawn), each) for s, p in parts]
        if cfg.part_rewards:
            from stable_baselines3.common.vec_env import VecNormalize

            members = [VecNormalize(m, norm_obs=False, norm_reward=True, gamma=cfg.gamma) for m in members]
        venv = MixtureVecEnv(members)
    else:
        venv = part(cfg.scenario, (*cfg.overrides, *drawn), cfg.num_scenes)
    return VecMonitor(venv)  # episode returns and lengths into the logs (rollout/ep_rew_mean)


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
        the killed one would have gone on; SAC's and TD3's at any step."""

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
    """Train (or resume) a run; returns its final ``state.json`` (timesteps, wall seconds).

    The run folder is locked while this runs (``runs.RunLock``: a second process is refused).
    A fresh start that fails before learning begins (a bad value, an unreadable config) leaves
    no half-made folder behind."""
    out = Path(cfg.out)
    existed = out.exists()
    with RunLock(out):  # first: a folder another process trains in is refused as such
        recover_policy_folders(out, lambda line: print(line, flush=True))
        if not resume and existed and any(p.name != ".lock" for p in out.iterdir()):
            if holds_progress(out):
                raise ValueError(f"{out} is not empty: pass --resume to continue that run, or another --out")
            # a run stopped before its first checkpoint: nothing to lose, start it again in place
            print(f"restarting {out} afresh: it holds no checkpoint and no policy", flush=True)
            for p in out.iterdir():
                if p.name != ".lock":
                    shutil.rmtree(p) if p.is_dir() else p.unlink()
        try:
            model, callback = _set_up(cfg, resume)
        except Exception:
            if not resume:  # a fresh start in a folder we hold and found empty: leave it as it was
                if existed:
                    for p in out.iterdir():
                        shutil.rmtree(p) if p.is_dir() else p.unlink()
                else:
                    shutil.rmtree(out, ignore_errors=True)
            raise
        # from here a failure leaves a run that --resume can continue
        return _learn(cfg, model, callback)


def _set_up(cfg: TrainConfig, resume: bool):
    """The run's model (new, or from its newest intact checkpoint) with its logger, and the
    callback; for a fresh start also ``config.json`` and the expert's reference evaluation."""
    from stable_baselines3.common.logger import Logger, make_output_format
    from stable_baselines3.common.vec_env import VecNormalize

    out = Path(cfg.out)
    if cfg.torch_threads:
        import torch

        torch.set_num_threads(int(cfg.torch_threads))
    venv = _train_venv(cfg)
    wall_offset, parts = 0.0, 0
    ckpt = intact_checkpoint(out, lambda line: print(line, flush=True)) if resume else None
    if resume and ckpt is None:
        raise ValueError(
            f"--resume: no complete checkpoint under {out / 'checkpoints'} (none written, or every one damaged); "
            f"start the run afresh without --resume{'' if holds_progress(out) else ' (it holds nothing to lose)'}"
        )
    if ckpt is not None:
        state = json.loads((ckpt / "state.json").read_text())
        print(f"resuming {out} from step {state['num_timesteps']:,} ({ckpt.name})", flush=True)
        wall_offset = float(state["wall_s"])
        parts = len(list((out / "logs").glob("progress*.csv")))
        norm = load_normalization(ckpt, venv)
        if norm is not None:
            venv = norm
        model = algo_class(cfg.algo).load(ckpt / "model.zip", env=venv, device="cpu")
        if (ckpt / "replay_buffer.pkl").is_file():
            model.load_replay_buffer(ckpt / "replay_buffer.pkl")
        truncate_evaluations(out, int(state["num_timesteps"]))
        venv.seed(cfg.seed + 7919 * (parts + 1))  # fresh training episodes, still reproducible
    else:
        out.mkdir(parents=True, exist_ok=True)
        write_json_atomic(out / "config.json", _saved_config(cfg, out))
        if cfg.normalize:
            venv = VecNormalize(venv, norm_obs=True, norm_reward=True, clip_obs=10.0, gamma=cfg.gamma)
        venv.seed(cfg.seed)
        model = new_model(cfg, venv)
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
    return model, _callbacks(cfg, out, wall_offset)


def _learn(cfg: TrainConfig, model, callback) -> dict:
    """Learn up to ``total_steps``, evaluate and checkpoint at the end; the final ``state.json``."""
    out = Path(cfg.out)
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
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``escort-env train`` options: one per ``TrainConfig`` field, same names (``training.flags``)."""
    parser.add_argument(
        "--engine",
        choices=ENGINES,
        default="sb3",
        help="sb3: stable-baselines3, the options below (default); rllib: multi-agent PPO on Ray RLlib, with "
        "its own options (escort-env train --engine rllib --help)",
    )
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its newest checkpoint")
    parser.add_argument("--config", default=None, help="a JSON TrainConfig (fields below override it)")
    add_config_arguments(parser, TrainConfig)


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """The run's config: the saved one on --resume, else --config, then the flags given."""
    base: dict = {}
    saved = Path(args.out or TrainConfig.out) / "config.json"
    if args.resume:
        if not saved.is_file():
            raise ValueError(f"--resume: no run in {saved.parent} (expected {saved})")
        base = policy_config(saved.parent)  # the escort policy resolved against the run's folder
    elif args.config:
        base = json.loads(Path(args.config).read_text())
    given = given_fields(args, TrainConfig)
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


def split_engine(words: Sequence[str]) -> tuple[str, list[str]]:
    """The ``--engine`` of ``train``'s arguments (default ``sb3``) and the arguments without it;
    ``rllib`` has its own options (``training.rllib.main``), so the CLI picks it before parsing."""
    rest, engine, k = [], "sb3", 0
    while k < len(words):
        word = words[k]
        if word == "--engine" and k + 1 < len(words):
            engine, k = words[k + 1], k + 2
        elif word.startswith("--engine="):
            engine, k = word.partition("=")[2], k + 1
        else:
            rest, k = [*rest, word], k + 1
    if engine not in ENGINES:
        raise ValueError(f"--engine must be one of {ENGINES}, got {engine!r}")
    return engine, rest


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
