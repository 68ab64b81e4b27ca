"""Throughput through each training engine's front, side by side in one run (``escort-env bench``).

The same task (``spiral``, uniform random actions in [−1, 1], scenes restarting as they end)
stepped through:

* ``sb3``: ``EscortVecEnv.step`` (stable-baselines3's ``VecEnv``), B scenes per call;
* ``torchrl``: ``EscortTorchRLEnv`` through ``env.rollout`` and a ``SyncDataCollector``
  (``escort_env.fronts.torchrl.torchrl_throughput``), B scenes per call;
* ``rllib``: ``EnvRunner.sample`` of multi-agent PPO's env runners (``training.rllib``:
  the CLI passes ``rllib_throughput``, the package never imports ``training``), each runner
  holding ``envs_per_runner`` one-scene environments; with 0 runners the driver samples, with
  2 both runners sample at once and their rates add up.

Rates are scene-steps/s (one control period of one scene, every agent acting) and agent-steps/s;
``÷ sb3`` is a rate over the SB3 ``VecEnv``'s at the same B (for RLlib: B = all its runners'
scenes together). An engine whose extra is not installed is a line saying so, never a silent gap.
The RLlib rates include the untrained policy's inference and the episode bookkeeping of its
runners, as a learner pays them; the others' random actions cost nothing.
"""

from __future__ import annotations

import time
from typing import Callable, Sequence

import numpy as np

__all__ = ["bench_engines", "format_engines", "sb3_throughput"]

SCENARIO = "spiral"


def sb3_throughput(num_scenes: int, steps: int, scenario: str = SCENARIO, seed: int = 0) -> dict:
    """Scene-steps/s of ``EscortVecEnv.step`` under uniform random actions (after one warm-up step)."""
    from ..fronts.vector import EscortVecEnv

    venv = EscortVecEnv(num_scenes=num_scenes, scenario=scenario, record_metrics=False)
    venv.seed(seed)
    venv.reset()
    rng = np.random.default_rng(seed)
    actions = [rng.uniform(-1.0, 1.0, (venv.num_envs, 3)) for _ in range(steps + 1)]
    venv.step(actions[0])
    start = time.perf_counter()
    for a in actions[1:]:
        venv.step(a)
    rate = num_scenes * steps / (time.perf_counter() - start)
    return {"num_scenes": num_scenes, "agents": venv.agents_per_scene, "scene_steps_per_s": rate}


def _torchrl(num_scenes: int, steps: int) -> dict:
    try:
        from ..fronts.torchrl import torchrl_throughput
    except ImportError as err:
        return {"unavailable": str(err).split(";")[0]}
    r = torchrl_throughput(num_scenes, steps, SCENARIO)
    return {
        "num_scenes": num_scenes,
        "agents": r["agents"],
        "scene_steps_per_s": r["rollout_steps_per_s"],
        "collector_scene_steps_per_s": r["collector_steps_per_s"],
    }


def bench_engines(
    batch_sizes: Sequence[int] = (64, 1024),
    steps: int = 100,
    rllib_throughput: Callable[..., dict] | None = None,
    rllib_runs: Sequence[tuple[int, int]] = ((0, 8), (2, 8)),
    rllib_seconds: float = 5.0,
) -> dict:
    """The engines' rates (module docstring). ``rllib_runs``: (env runners, envs per runner) pairs;
    ``rllib_throughput``: ``training.rllib.rllib_throughput`` (None: RLlib not measured)."""
    rows = []
    for B in batch_sizes:
        sb3 = sb3_throughput(B, steps)
        rows.append({"engine": "sb3", "front": "EscortVecEnv.step", **sb3})
        torch_row = _torchrl(B, steps)
        rows.append({"engine": "torchrl", "front": "EscortTorchRLEnv.rollout", "num_scenes": B, **torch_row})
    rllib: list[dict] = []
    if rllib_throughput is None:
        rllib.append({"unavailable": "training.rllib not importable (pip install 'escort-env[rllib]')"})
    else:
        for runners, per_runner in rllib_runs:
            try:
                r = rllib_throughput(runners, per_runner, rllib_seconds, SCENARIO)
            except ImportError as err:
                rllib.append({"num_env_runners": runners, "unavailable": str(err).split(";")[0]})
                break
            rllib.append(
                {
                    "num_env_runners": runners,
                    "envs_per_runner": per_runner,
                    "num_scenes": max(runners, 1) * per_runner,  # all runners' scenes together
                    "scene_steps_per_s": r["env_steps_per_s"],
                    "agent_steps_per_s": r["agent_steps_per_s"],
                }
            )
        for B in sorted({r["num_scenes"] for r in rllib if "num_scenes" in r}):  # SB3 at as many scenes
            if B not in batch_sizes:
                rows.append({"engine": "sb3", "front": "EscortVecEnv.step", **sb3_throughput(B, steps)})
    rows.sort(key=lambda r: r["num_scenes"])  # stable: SB3 before TorchRL at each B
    for r in rows:
        if "scene_steps_per_s" in r:
            r["agent_steps_per_s"] = r["scene_steps_per_s"] * r["agents"]
    return {"scenario": SCENARIO, "steps": steps, "batched": rows, "rllib": rllib}


def format_engines(report: dict) -> str:
    """The engines' table of ``bench_engines``' report."""
    sb3 = {r["num_scenes"]: r["scene_steps_per_s"] for r in report["batched"] if r["engine"] == "sb3"}
    lines = [
        f"throughput through each engine ({report['scenario']}, random actions; scene-steps/s, agent-steps/s; "
        "÷ sb3: over EscortVecEnv at the same B)",
        f"{'engine':<34} {'B':>5} {'scene-st/s':>11} {'agent-st/s':>11} {'÷ sb3':>6}",
    ]
    for r in report["batched"]:
        label = f"{r['engine']}: {r['front']}"
        if "unavailable" in r:
            lines.append(f"{label:<34} {r['num_scenes']:>5} not measured: {r['unavailable']}")
            continue
        ratio = r["scene_steps_per_s"] / sb3[r["num_scenes"]]
        lines.append(
            f"{label:<34} {r['num_scenes']:>5} {r['scene_steps_per_s']:>11,.0f} {r['agent_steps_per_s']:>11,.0f} "
            f"{ratio:>6.2f}"
        )
        if "collector_scene_steps_per_s" in r:
            c = r["collector_scene_steps_per_s"]
            lines.append(
                f"{'torchrl: SyncDataCollector':<34} {r['num_scenes']:>5} {c:>11,.0f} {c * r['agents']:>11,.0f} "
                f"{c / sb3[r['num_scenes']]:>6.2f}"
            )
    for r in report["rllib"]:
        if "unavailable" in r:
            lines.append(f"{'rllib':<34} {'':>5} not measured: {r['unavailable']}")
            continue
        B = r["num_scenes"]
        label = f"rllib: {r['num_env_runners']} env runners × {r['envs_per_runner']} envs"
        lines.append(
            f"{label:<34} {B:>5} {r['scene_steps_per_s']:>11,.0f} {r['agent_steps_per_s']:>11,.0f} "
            f"{r['scene_steps_per_s'] / sb3[B]:>6.2f}"
        )
    return "\n".join(lines)
