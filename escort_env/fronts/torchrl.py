"""``EscortTorchRLEnv``: the escort task as a TorchRL ``EnvBase`` of batch size (B,), B scenes of one simulator.

A thin front over ``task.EscortTask`` (as ``EscortParallelEnv`` and ``EscortVecEnv`` are): the
tensors are the task's arrays, laid out by TorchRL's multi-agent conventions (those of its VMAS
and PettingZoo wrappers), every agent of a scene in one group ``"agents"`` (``group_map``):

- ``("agents", "observation")`` (B, A, size) float32 and ``("agents", "action")`` (B, A, 3) in
  [-1, 1] (surge force, pitch torque, yaw torque as fractions of ``sim.actuator_limits``);
- ``("agents", "reward")`` (B, A, 1) float32 and ``("agents", "done" | "terminated" | "truncated")``
  (B, A, 1), the scene's flags repeated for each agent (a scene's agents end together);
- per scene: ``"done"``, ``"terminated"``, ``"truncated"`` (B, 1); ``"state"`` (B, state_size),
  the centralised state for MAPPO-style critics; ``"info"``: ``edge_error_max`` [m] and
  ``tracking_error`` [m] (B, 1) float32, ``reason`` (B, 1) int64 (the index of
  ``task.TERMINATION_REASONS``), all 0 just after a reset (nothing measured yet).

Resets follow TorchRL: ``reset()`` starts every scene, ``reset(td)`` with a ``"_reset"`` mask
(B, 1) (or ``("agents", "_reset")``) only those scenes, so ``env.rollout(..., break_when_any_done=False)``
and collectors restart each scene where it ends, from the scene's own generator. Seeding:
``set_seed(s)`` (or ``seed=s``) seeds the next reset, scene b then playing the scene
``EscortParallelEnv.reset(seed=s + b)`` plays. A test holds the two equal step for step.
"""

from __future__ import annotations

import collections
import time
import warnings
from typing import Any, Mapping, Sequence

import numpy as np

from ..extras import require
from ..scenarios import Scenario
from ..task.escort_task import EscortTask
from ..task.spec import EscortSpec

torch = require("torch", "torchrl", "escort_env.fronts.torchrl")
_tensordict = require("tensordict", "torchrl", "escort_env.fronts.torchrl")
_torchrl_envs = require("torchrl.envs", "torchrl", "escort_env.fronts.torchrl")
_specs = require("torchrl.data", "torchrl", "escort_env.fronts.torchrl")

TensorDict = _tensordict.TensorDict
TensorDictBase = _tensordict.TensorDictBase
Composite, Bounded, Unbounded, Categorical = _specs.Composite, _specs.Bounded, _specs.Unbounded, _specs.Categorical

__all__ = ["EscortTorchRLEnv", "GROUP", "torchrl_throughput"]

#: the one agent group (TorchRL's default name when agents are all of a kind)
GROUP = "agents"
_DONE_KEYS = ("done", "terminated", "truncated")
_INFO_FLOATS = ("edge_error_max", "tracking_error")


class EscortTorchRLEnv(_torchrl_envs.EnvBase):
    """B escort scenes as one batched TorchRL environment (module docstring).

    Args: ``num_scenes`` (B, the batch size), ``scenario`` (a name or a ``Scenario``),
    ``max_cycles`` (default: the scenario's duration), ``overrides`` and the task's options
    (``spec.EscortSpec``'s keywords: ``hov_is_agent``, ``reward_weights``, ...) as
    ``EscortVecEnv``, or a ready ``spec``; ``seed`` (of the first reset), ``device`` (of every
    tensor; the simulation runs on the CPU), ``record_metrics`` (keep each finished episode's
    metrics in ``finished_episodes``; off saves the per-step recording).
    """

    batch_locked = True

    def __init__(
        self,
        num_scenes: int = 16,
        scenario: str | Scenario = "spiral",
        max_cycles: int | None = None,
        *,
        overrides: Sequence[str] | Mapping[str, Any] = (),
        spec: EscortSpec | None = None,
        seed: int | None = None,
        device: Any = "cpu",
        record_metrics: bool = False,
        **task_options: Any,
    ) -> None:
        spec = EscortSpec.resolve(spec, scenario, overrides, max_cycles, **task_options)
        task = EscortTask(spec, num_scenes, record_metrics)
        super().__init__(device=device, batch_size=torch.Size([task.num_scenes]))
        self.task = task
        self.num_scenes, self.num_agents = task.num_scenes, task.num_agents
        self.agent_names = list(spec.agents)
        self.group_map: dict[str, list[str]] = {GROUP: list(self.agent_names)}
        #: with ``record_metrics``: the metrics (``core.metrics.METRIC_KEYS``, and ``"scene"``) of the latest episodes
        self.finished_episodes: collections.deque[dict] = collections.deque(maxlen=10_000)
        self._pending_seed: int | None = None
        self._started = False
        self._make_specs()
        self._set_seed(seed)

    @property
    def task_spec(self) -> EscortSpec:
        """What every scene is (``spec.EscortSpec``)."""
        return self.task.spec

    @property
    def max_cycles(self) -> int:
        """Steps per episode before truncation."""
        return self.task.max_cycles

    def _make_specs(self) -> None:
        A, t = self.num_agents, self.task
        obs_bound = float(t.observation_space.high.flat[0])
        state_bound = float(t.state_space.high.flat[0])

        def flag(*shape: int):
            return Categorical(n=2, shape=torch.Size(shape), dtype=torch.bool, device=self.device)

        self.full_observation_spec_unbatched = Composite(
            {
                GROUP: Composite(
                    {
                        "observation": Bounded(
                            -obs_bound, obs_bound, (A, t.layout.size), dtype=torch.float32, device=self.device
                        )
                    },
                    shape=(A,),
                ),
                "state": Bounded(
                    -state_bound, state_bound, t.state_space.shape, dtype=torch.float32, device=self.device
                ),
                "info": Composite(
                    {
                        **{k: Unbounded((1,), dtype=torch.float32, device=self.device) for k in _INFO_FLOATS},
                        "reason": Unbounded((1,), dtype=torch.int64, device=self.device),
                    }
                ),
            }
        )
        self.full_action_spec_unbatched = Composite(
            {
                GROUP: Composite(
                    {"action": Bounded(-1.0, 1.0, (A, 3), dtype=torch.float32, device=self.device)}, shape=(A,)
                )
            }
        )
        self.full_reward_spec_unbatched = Composite(
            {GROUP: Composite({"reward": Unbounded((A, 1), dtype=torch.float32, device=self.device)}, shape=(A,))}
        )
        self.full_done_spec_unbatched = Composite(
            {
                **{k: flag(1) for k in _DONE_KEYS},
                GROUP: Composite({k: flag(A, 1) for k in _DONE_KEYS}, shape=(A,)),
            }
        )

    # ------------------------------------------------------------------ seeding
    def _set_seed(self, seed: int | None) -> None:
        """Seed the next reset: scene b gets ``seed + b`` (None: each scene's own generator)."""
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
            raise ValueError(f"seed must be a non-negative integer or None, got {seed!r}")
        self._pending_seed = None if seed is None else int(seed)

    # ------------------------------------------------------------------ reset
    def _reset_mask(self, tensordict: TensorDictBase | None) -> np.ndarray | None:
        """The scenes (B,) a ``"_reset"`` entry asks for, or None (all of them)."""
        if tensordict is None:
            return None
        masks = []
        for key in ("_reset", (GROUP, "_reset")):
            m = tensordict.get(key, None)
            if m is not None:
                masks.append(m.reshape(self.num_scenes, -1).any(-1).cpu().numpy())
        if not masks:
            return None
        mask = np.logical_or.reduce(masks)
        return None if mask.all() else mask

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        mask = self._reset_mask(tensordict)
        if mask is not None and not mask.any():
            obs = self.task.observe()  # nothing to restart; TorchRL keeps every scene as it was
        else:
            seed, self._pending_seed = self._pending_seed, None
            obs = self.task.reset(seed=seed, mask=mask)
        self._started = True
        B = self.num_scenes
        no = np.zeros(B, dtype=bool)
        zero = np.zeros(B, dtype=np.float32)
        return self._pack(obs, None, no, no, {"edge_error_max": zero, "tracking_error": zero, "reason": no})

    # ------------------------------------------------------------------ step
    def _actions(self, tensordict: TensorDictBase) -> np.ndarray:
        """The agents' actions (B, A, 3) as float64, checked and clipped to [-1, 1]."""
        action = tensordict.get((GROUP, "action"), None)
        if action is None:
            raise ValueError(f"no ({GROUP!r}, 'action') entry in the tensordict given to step()")
        expected = (self.num_scenes, self.num_agents, 3)
        if tuple(action.shape) != expected:
            raise ValueError(
                f"({GROUP!r}, 'action') must have shape {expected} (scene, agent, surge/pitch/yaw in [-1, 1]), "
                f"got {tuple(action.shape)}"
            )
        if action.dtype.is_complex or action.dtype == torch.bool:
            raise ValueError(f"({GROUP!r}, 'action') must be real numbers, got dtype {action.dtype}")
        a = action.detach().to("cpu", torch.float64).numpy()
        finite = np.isfinite(a)
        if not finite.all():
            b, k, j = np.argwhere(~finite)[0]
            raise ValueError(
                f"actions must be finite; found {a[b, k, j]} at scene {b}, agent {self.agent_names[k]!r}, component {j}"
            )
        return np.clip(a, -1.0, 1.0)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        if not self._started:
            raise ValueError("step() before reset(): call reset() first")
        r = self.task.step(self._actions(tensordict))
        if self.task.record_metrics:
            ended = np.flatnonzero(r.terminated | r.truncated)
            for b, m in zip(ended, self.task.episode_metrics(ended) if len(ended) else []):
                self.finished_episodes.append({"scene": int(b), **m})
        info = {"edge_error_max": r.edge_error_max, "tracking_error": r.tracking_error, "reason": r.reason}
        return self._pack(r.observation, r.reward, r.terminated, r.truncated, info)

    def _pack(self, obs, reward, terminated, truncated, info: dict) -> TensorDictBase:
        """The task's arrays as TorchRL's tensordict: obs (B, A, size), reward (B, A) or None, flags (B,)."""
        B, A, dev = self.num_scenes, self.num_agents, self.device

        def tensor(x, dtype) -> Any:  # zero-copy on the CPU: the task returns fresh arrays every call
            return torch.as_tensor(np.ascontiguousarray(x), dtype=dtype).to(dev)

        flags = {"terminated": terminated, "truncated": truncated, "done": terminated | truncated}
        scene = {k: tensor(v, torch.bool).reshape(B, 1) for k, v in flags.items()}
        agents = {"observation": tensor(obs, torch.float32)}
        agents.update({k: v.reshape(B, 1, 1).repeat(1, A, 1) for k, v in scene.items()})
        if reward is not None:
            agents["reward"] = tensor(reward, torch.float32).reshape(B, A, 1)
        info_td = TensorDict(
            {
                **{k: tensor(info[k], torch.float32).reshape(B, 1) for k in _INFO_FLOATS},
                "reason": tensor(info["reason"], torch.int64).reshape(B, 1),
            },
            batch_size=(B,),
            device=dev,
        )
        out = TensorDict(
            {**scene, "state": tensor(self.task.state(), torch.float32), "info": info_td},
            batch_size=(B,),
            device=dev,
        )
        out.set(GROUP, TensorDict(agents, batch_size=(B, A), device=dev))
        return out

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(scenario={self.task_spec.scenario.name!r}, num_scenes={self.num_scenes}, "
            f"agents={self.num_agents}, max_cycles={self.max_cycles}, device={self.device})"
        )


def torchrl_throughput(
    num_scenes: int = 1024,
    steps: int = 100,
    scenario: str = "spiral",
    *,
    max_cycles: int | None = None,
    seed: int = 0,
) -> dict[str, float]:
    """Scene steps per second [1/s] of ``num_scenes`` scenes under uniform random actions, for
    ``steps`` steps each: of the bare ``EscortTask`` (numpy, the reference), through
    ``env.rollout`` (``break_when_any_done=False``: scenes restart as they end) and through a
    ``SyncDataCollector`` (one batch of ``num_scenes × steps`` frames). Agent steps are these × A
    (``"agents"`` in the result)."""
    collectors = require("torchrl.collectors", "torchrl", "escort_env.fronts.torchrl")
    env = EscortTorchRLEnv(num_scenes, scenario, max_cycles, seed=seed)
    out: dict[str, float] = {"num_scenes": num_scenes, "steps": steps, "agents": env.num_agents}
    rng = np.random.default_rng(seed)
    task = EscortTask(env.task_spec, num_scenes, record_metrics=False)
    task.reset(seed=seed)
    t0 = time.perf_counter()
    for _ in range(steps):
        r = task.step(rng.uniform(-1.0, 1.0, (num_scenes, env.num_agents, 3)))
        ended = r.terminated | r.truncated
        if ended.any():
            task.reset(mask=ended)
    out["task_steps_per_s"] = num_scenes * steps / (time.perf_counter() - t0)
    shape = (num_scenes, env.num_agents, 3)

    def policy(td: TensorDictBase) -> TensorDictBase:
        # uniform actions drawn directly: the action spec's own ``rand`` rebuilds its (B, A, 3)
        # bounds every call, a cost of the random policy and not of the environment
        return td.set((GROUP, "action"), torch.rand(shape, device=env.device) * 2.0 - 1.0)

    with torch.no_grad():
        env.rollout(2, policy, break_when_any_done=False)  # warm-up: the first calls build TorchRL's caches
        t0 = time.perf_counter()
        env.rollout(steps, policy, break_when_any_done=False)
        out["rollout_steps_per_s"] = num_scenes * steps / (time.perf_counter() - t0)
        with warnings.catch_warnings():  # torchrl 0.11 deprecates it for ``Collector``; BenchMARL 1.5 uses it
            warnings.simplefilter("ignore", DeprecationWarning)
            collector = collectors.SyncDataCollector(
                env, policy, frames_per_batch=num_scenes * steps, total_frames=num_scenes * steps
            )
        t0 = time.perf_counter()
        for batch in collector:
            assert batch.numel() == num_scenes * steps
        out["collector_steps_per_s"] = num_scenes * steps / (time.perf_counter() - t0)
        collector.shutdown()
    return out


if __name__ == "__main__":
    import json

    for B in (64, 1024):
        print(json.dumps(torchrl_throughput(B, 100)))
