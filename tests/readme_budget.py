"""Imported before every README block that ``test_readme.py`` runs: the same code, smaller budgets.

The README's examples are written for real use (full episodes, millions of timesteps); here each
keeps its meaning and runs for seconds. Nothing of the README's text is edited: episodes are
capped at ``MAX_CYCLES`` control periods, robustness sweeps at two seeds per point, PPO
rollouts at ``N_STEPS`` steps and a single rollout, training runs and evaluations at a few
hundred timesteps and one short episode.
"""

from __future__ import annotations

import dataclasses
import os

MAX_CYCLES = 100
N_STEPS = 8


def _cap_episodes() -> None:
    from escort_env.task.spec import EscortSpec

    make = EscortSpec.make.__func__

    def capped(cls, *args, **kwargs):
        spec = make(cls, *args, **kwargs)
        return spec.replace(max_cycles=min(spec.max_cycles, MAX_CYCLES))

    EscortSpec.make = classmethod(capped)


def _cap_sb3() -> None:
    from stable_baselines3 import PPO

    init, learn = PPO.__init__, PPO.learn

    def small_init(self, policy, env, *args, **kwargs):
        kwargs["n_steps"] = min(kwargs.get("n_steps", 2048), N_STEPS)
        kwargs["batch_size"] = min(
            kwargs.get("batch_size", 64), N_STEPS * env.num_envs if hasattr(env, "num_envs") else 64
        )
        init(self, policy, env, *args, **kwargs)

    def one_rollout(self, total_timesteps, *args, **kwargs):
        return learn(self, min(total_timesteps, 1), *args, **kwargs)

    PPO.__init__, PPO.learn = small_init, one_rollout


def _cap_training() -> None:
    import training.evaluate as evaluate
    import training.train as train

    fit, assess = train.train, evaluate.evaluate

    def small_train(cfg, resume=False):
        small = {
            "num_scenes": max(1, len(cfg.mixture)),
            "n_steps": 16,
            "batch_size": 64,
            "n_epochs": 1,
            "episode_seconds": 2.0,
        }
        small |= {"total_steps": min(cfg.total_steps, 256), "eval_every": 128, "eval_seconds": 1.0}
        small |= {"eval_seeds": cfg.eval_seeds[:2], "checkpoint_every": 128, "progress_bar": False}
        return fit(dataclasses.replace(cfg, **small), resume)

    def small_evaluate(residual, scratch, scenarios, presets, seed, episodes, seconds, progress=True, **options):
        return assess(residual, scratch, scenarios, presets, seed, 1, min(seconds, 1.0), progress=False, **options)

    train.train, evaluate.evaluate = small_train, small_evaluate


def _cap_rllib() -> None:
    try:
        import training.rllib as rllib
    except ImportError:  # the rllib extra missing: the README's RLlib commands fail by name
        return
    fit = rllib.train_rllib

    def small_train(cfg, resume=False, verbose=True):
        small = {"max_cycles": 20, "train_batch_size": 80, "minibatch_size": 40, "num_epochs": 1, "net_arch": (16,)}
        small |= {"iterations": min(cfg.iterations, 2), "envs_per_runner": min(cfg.envs_per_runner, 2), "num_cpus": 2}
        return fit(dataclasses.replace(cfg, **small), resume, verbose)

    rllib.train_rllib = small_train


def _cap_robustness() -> None:
    import escort_env.tools.robustness as robustness

    sweep = robustness.sweep

    def small_sweep(scenario, policies, seeds, axes=None, values=None, progress=None, **options):
        return sweep(scenario, policies, list(seeds)[:2], axes, values, progress=False, **options)

    robustness.sweep = small_sweep


_cap_episodes()
_cap_robustness()
if os.environ.get("README_BUDGET_TRAINING"):  # torch and SB3 cost seconds to import: only where used
    _cap_sb3()
    _cap_training()
    _cap_rllib()
