"""BenchMARL tasks for the escort scenarios: BenchMARL's algorithms (MAPPO, IPPO, MASAC, ...) on ``EscortTorchRLEnv``.

``EscortBenchmarlTask`` is BenchMARL's ``Task`` enum (one member per scenario of
``escort_env.scenarios.SCENARIOS``: ``SPIRAL``, ``STATIC_OBSTACLES``, ...) and ``EscortTaskClass``
its ``TaskClass``, modelled on BenchMARL's VMAS tasks: the environment is natively batched, so
BenchMARL's ``n_envs_per_worker`` becomes the number of scenes B of one ``EscortTorchRLEnv``.
Continuous actions only; the centralised ``"state"`` feeds MAPPO's and MASAC's critics.

Task config (a dict, ``DEFAULT_TASK_CONFIG`` by default): ``max_cycles`` (steps per episode),
``overrides`` (``key=value`` strings, e.g. ``["disturbances=realistic"]``), ``hov_is_agent``,
and any other keyword of ``spec.EscortSpec`` (``terminate_on_contact``, ``reward_weights``, ...)::

    task = EscortBenchmarlTask.SPIRAL.get_task({"max_cycles": 200, "overrides": [], "hov_is_agent": False})
    Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(), model_config=MlpConfig.get_from_yaml(),
               critic_model_config=MlpConfig.get_from_yaml(), seed=0, config=ExperimentConfig.get_from_yaml()).run()

``run_benchmarl`` does that with local logging only (BenchMARL's CSV logger, no wandb, no
video) and ``learning_curve`` reads the curve back; from the command line (docs/figures/benchmarl_spiral.png,
about 7 minutes on two CPU cores; ``--replot`` redraws it from the runs' logs)::

    python -m escort_env.fronts.benchmarl --algorithm mappo ippo --scenario spiral --frames 640000 \\
        --out runs/benchmarl --plot docs/figures/benchmarl_spiral.png
"""

from __future__ import annotations

import argparse
import copy
import csv
import functools
from pathlib import Path
from typing import Any, Callable, Sequence

from ..core.renamed import renamed_keywords
from ..extras import require
from ..scenarios import SCENARIOS

_WHAT = "escort_env.fronts.benchmarl"
_common = require("benchmarl.environments.common", "benchmarl", _WHAT)
_utils = require("benchmarl.utils", "benchmarl", _WHAT)
_specs = require("torchrl.data", "benchmarl", _WHAT)
from .torchrl import EscortTorchRLEnv  # noqa: E402  (after the extra's check: its error names this extra)

__all__ = [
    "DEFAULT_TASK_CONFIG",
    "EscortBenchmarlTask",
    "EscortTaskClass",
    "ALGORITHMS",
    "learning_curve",
    "plot_learning_curves",
    "run_benchmarl",
    "zero_action_return",
]

#: the task config when none is given: episodes short enough for BenchMARL's per-batch logging
DEFAULT_TASK_CONFIG: dict[str, Any] = {"max_cycles": 500, "overrides": [], "hov_is_agent": False}

#: ``run_benchmarl``'s algorithm names → BenchMARL's config classes (continuous-action ones)
ALGORITHMS = ("mappo", "ippo", "masac", "isac", "maddpg", "iddpg")


class EscortTaskClass(_common.TaskClass):
    """An escort scenario as a BenchMARL task (module docstring); ``name`` is the scenario's name, upper-case."""

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None, device) -> Callable[[], Any]:
        if not continuous_actions:
            raise ValueError("the escort tasks have continuous actions only (surge, pitch, yaw in [-1, 1])")
        config = copy.deepcopy(self.config)
        return functools.partial(
            EscortTorchRLEnv, num_scenes=num_envs, scenario=self.name.lower(), seed=seed, device=device, **config
        )

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_render(self, env) -> bool:
        return False  # BenchMARL's videos would need torchvision; escort-env renders with its own tools

    def max_steps(self, env) -> int:
        return int(env.task.spec.max_steps)  # environment steps (decisions in velocity mode)

    def group_map(self, env) -> dict[str, list[str]]:
        return env.group_map

    def observation_spec(self, env):
        spec = env.full_observation_spec_unbatched.clone()
        del spec["state"]
        del spec["info"]
        return spec

    def info_spec(self, env):
        return _specs.Composite({"info": env.full_observation_spec_unbatched["info"].clone()})

    def state_spec(self, env):
        return _specs.Composite({"state": env.full_observation_spec_unbatched["state"].clone()})

    def action_spec(self, env):
        return env.full_action_spec_unbatched

    def action_mask_spec(self, env):
        return None

    @staticmethod
    def env_name() -> str:
        return "escort"


class EscortBenchmarlTask(_common.Task):
    """BenchMARL's enum of the escort tasks, one per scenario (a test holds it equal to ``SCENARIOS``)."""

    SPIRAL = None
    SEAMOUNT = None
    STATIC_OBSTACLES = None
    DYNAMIC_OBSTACLES = None
    APF_VS_SAPF = None
    POOL_TRIANGLE = None
    RANDOM = None

    @staticmethod
    def associated_class():
        return EscortTaskClass

    def get_from_yaml(self, path: str | None = None) -> EscortTaskClass:
        """The task with ``DEFAULT_TASK_CONFIG``, or with the config of the yaml file ``path``
        (BenchMARL ships no yaml for these tasks)."""
        config = copy.deepcopy(DEFAULT_TASK_CONFIG) if path is None else _utils._read_yaml_config(path)
        return self.get_task(config)

    def get_task(self, config: dict[str, Any] | None = None) -> EscortTaskClass:
        if config is None:
            return self.get_from_yaml()
        EscortTorchRLEnv(1, self.name.lower(), **config)  # fail here, not inside BenchMARL, on a bad config
        return self.associated_class()(name=self.name, config=dict(config))


def _algorithm_config(name: str):
    algorithms = require("benchmarl.algorithms", "benchmarl", _WHAT)
    classes = {
        "mappo": algorithms.MappoConfig,
        "ippo": algorithms.IppoConfig,
        "masac": algorithms.MasacConfig,
        "isac": algorithms.IsacConfig,
        "maddpg": algorithms.MaddpgConfig,
        "iddpg": algorithms.IddpgConfig,
    }
    if name not in classes:
        raise ValueError(f"algorithm must be one of {', '.join(ALGORITHMS)}, got {name!r}")
    return classes[name].get_from_yaml()


@renamed_keywords({"target_is_agent": "hov_is_agent"})
def run_benchmarl(
    algorithm: str = "mappo",
    scenario: str = "spiral",
    frames: int = 60_000,
    seed: int = 0,
    out: str | Path = "runs/benchmarl",
    *,
    num_envs: int = 32,
    frames_per_batch: int | None = None,
    max_cycles: int = 200,
    overrides: Sequence[str] = (),
    hov_is_agent: bool = False,
    epochs: int = 4,
    minibatch_size: int = 1024,
    lr: float = 3e-4,
    num_cells: Sequence[int] = (128, 128),
    evaluation: bool = False,
    **experiment_options: Any,
) -> Path:
    """Run one BenchMARL experiment of ``algorithm`` on the escort ``scenario`` for ``frames``
    frames (scene steps), CPU, CSV logging under ``out``; return the experiment's folder (its
    ``scalars/`` hold the learning curve, ``learning_curve`` reads it).

    ``num_envs`` scenes collect ``frames_per_batch`` frames per iteration (default: two episodes
    of each scene, so that every batch logs finished episodes); on-policy algorithms train
    ``epochs`` passes over each batch in minibatches of ``minibatch_size`` frames, off-policy
    ones as many optimiser steps of that batch size. ``experiment_options``: any other field of
    BenchMARL's ``ExperimentConfig``."""
    experiment_mod = require("benchmarl.experiment", "benchmarl", _WHAT)
    models = require("benchmarl.models", "benchmarl", _WHAT)
    scenario = scenario.lower()
    if scenario not in SCENARIOS:
        raise ValueError(f"scenario must be one of {', '.join(SCENARIOS)}, got {scenario!r}")
    algorithm_config = _algorithm_config(algorithm)
    task = EscortBenchmarlTask[scenario.upper()].get_task(
        {"max_cycles": max_cycles, "overrides": list(overrides), "hov_is_agent": hov_is_agent}
    )
    per_batch = frames_per_batch or 2 * num_envs * max_cycles
    config = experiment_mod.ExperimentConfig.get_from_yaml()
    settings = dict(
        sampling_device="cpu",
        train_device="cpu",
        buffer_device="cpu",
        loggers=["csv"],
        create_json=False,
        render=False,
        evaluation=evaluation,
        evaluation_interval=per_batch,
        evaluation_episodes=4,
        checkpoint_interval=0,
        checkpoint_at_end=False,
        save_folder=None,
        max_n_iters=None,
        max_n_frames=int(frames),
        lr=lr,
        on_policy_collected_frames_per_batch=per_batch,
        on_policy_n_envs_per_worker=num_envs,
        on_policy_n_minibatch_iters=epochs,
        on_policy_minibatch_size=minibatch_size,
        off_policy_collected_frames_per_batch=per_batch,
        off_policy_n_envs_per_worker=num_envs,
        off_policy_n_optimizer_steps=epochs,
        off_policy_train_batch_size=minibatch_size,
        off_policy_memory_size=max(10 * per_batch, 100_000),
    )
    settings.update(experiment_options)
    for key, value in settings.items():
        if not hasattr(config, key):
            raise ValueError(f"unknown BenchMARL experiment option {key!r}")
        setattr(config, key, value)
    folder = Path(out).resolve()
    folder.mkdir(parents=True, exist_ok=True)
    config.save_folder = str(folder)
    model = models.MlpConfig.get_from_yaml()
    model.num_cells = list(num_cells)
    experiment = experiment_mod.Experiment(
        task=task,
        algorithm_config=algorithm_config,
        model_config=model,
        critic_model_config=copy.deepcopy(model),
        seed=seed,
        config=config,
    )
    experiment.run()
    return Path(experiment.folder_name)


def _scalar(folder: Path, name: str) -> dict[int, float]:
    """One CSV-logged scalar of an experiment: iteration → value."""
    path = Path(folder) / Path(folder).name / "scalars" / f"{name}.csv"
    if not path.exists():
        path = next(Path(folder).rglob(f"scalars/{name}.csv"), path)
    if not path.exists():
        return {}
    with open(path) as f:
        return {int(row[0]): float(row[1]) for row in csv.reader(f) if row}


def learning_curve(folder: str | Path, key: str = "collection_reward_episode_reward_mean") -> dict[str, list[float]]:
    """``run_benchmarl``'s learning curve: ``frames`` (total frames after each iteration) and
    ``reward`` (the mean return of the episodes that ended in it, summed over steps and averaged
    over agents), from BenchMARL's CSV logger."""
    frames, values = _scalar(Path(folder), "counters_total_frames"), _scalar(Path(folder), key)
    steps = sorted(set(frames) & set(values))
    return {"frames": [frames[s] for s in steps], "reward": [values[s] for s in steps]}


def zero_action_return(scenario: str = "spiral", max_cycles: int = 200, num_scenes: int = 32, seed: int = 0, **task):
    """The mean episode reward (summed over an episode's steps, averaged over agents and scenes)
    of all-zero actions, the learning curve's reference: the first episode of each of
    ``num_scenes`` scenes, as ``EscortTorchRLEnv`` plays it."""
    import torch
    from tensordict import TensorDictBase

    env = EscortTorchRLEnv(num_scenes, scenario, max_cycles, seed=seed, **task)
    zeros = torch.zeros(num_scenes, env.num_agents, 3)

    def policy(td: TensorDictBase) -> TensorDictBase:  # annotated: TorchRL then passes the whole tensordict
        return td.set(("agents", "action"), zeros)

    with torch.no_grad():
        td = env.rollout(max_cycles, policy, break_when_any_done=False)
    done = td["next", "done"].squeeze(-1).long()  # (B, T)
    first_episode = (done.cumsum(1) - done) == 0
    reward = td["next", "agents", "reward"].squeeze(-1).mean(-1)  # (B, T), averaged over agents
    return float((reward * first_episode).sum(1).mean())


def plot_learning_curves(
    curves: dict[str, dict[str, list[float]]],
    path: str | Path,
    title: str = "",
    references: dict[str, float] | None = None,
) -> Path:
    """One line per curve (label → ``learning_curve``'s dict): mean episode reward vs frames, and
    a dashed line per reference (label → reward), saved to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.0, 3.6), dpi=120)
    for label, c in curves.items():
        ax.plot(c["frames"], c["reward"], marker=".", label=label)
    for k, (label, value) in enumerate((references or {}).items()):
        ax.axhline(value, color=f"C{len(curves) + k}", linestyle="--", label=label)
    ax.set_xlabel("frames (scene steps)")
    ax.set_ylabel("mean episode reward")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def main(argv: Sequence[str] | None = None) -> dict[str, dict[str, list[float]]]:
    parser = argparse.ArgumentParser(prog="python -m escort_env.fronts.benchmarl", description=__doc__.splitlines()[0])
    parser.add_argument("--algorithm", nargs="+", default=["mappo"], choices=ALGORITHMS)
    parser.add_argument("--scenario", default="spiral", choices=list(SCENARIOS))
    parser.add_argument("--frames", type=int, default=60_000, help="frames (scene steps) per experiment")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--num-envs", type=int, default=32, help="scenes collecting in parallel")
    parser.add_argument("--max-cycles", type=int, default=200, help="steps per episode")
    parser.add_argument("--set", dest="overrides", action="append", default=[], help="key=value scenario override")
    parser.add_argument(
        "--hov-is-agent", "--target-is-agent", dest="hov_is_agent", action="store_true", help="the HOV is an agent too"
    )
    parser.add_argument("--out", default="runs/benchmarl", help="folder of the experiments' CSV logs")
    parser.add_argument("--plot", default=None, help="save the learning curves to this image")
    parser.add_argument("--replot", action="store_true", help="plot the newest runs under --out, train nothing")
    args = parser.parse_args(argv)
    curves = {}
    for algorithm in args.algorithm:
        runs = sorted(Path(args.out).glob(f"{algorithm}_{args.scenario}_*"), key=lambda p: p.stat().st_mtime)
        if args.replot and not runs:
            raise SystemExit(f"no {algorithm} run of {args.scenario} under {args.out}")
        folder = (
            runs[-1]
            if args.replot
            else run_benchmarl(
                algorithm,
                args.scenario,
                args.frames,
                args.seed,
                args.out,
                num_envs=args.num_envs,
                max_cycles=args.max_cycles,
                overrides=args.overrides,
                hov_is_agent=args.hov_is_agent,
            )
        )
        curves[algorithm.upper()] = c = learning_curve(folder)
        first, last = (c["reward"][0], c["reward"][-1]) if c["reward"] else (float("nan"),) * 2
        print(f"{algorithm}: {folder}  episode reward {first:.2f} -> {last:.2f} over {c['frames'][-1:]} frames")
    if args.plot:
        title = f"BenchMARL on escort {args.scenario} (max_cycles={args.max_cycles}, seed {args.seed})"
        task = {"overrides": args.overrides, "hov_is_agent": args.hov_is_agent}
        zero = zero_action_return(args.scenario, args.max_cycles, args.num_envs, args.seed, **task)
        print(f"zero actions: episode reward {zero:.2f}")
        print("saved", plot_learning_curves(curves, args.plot, title, {"zero actions": zero}))
    return curves


if __name__ == "__main__":
    # the classes of the importable module, not of ``__main__``: BenchMARL pickles the task into each run's folder
    from escort_env.fronts.benchmarl import main as _main

    _main()
