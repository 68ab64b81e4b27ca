"""``EscortVecEnv``: a stable-baselines3 ``VecEnv`` over B scenes, one row per (scene, escort).

For parameter-shared learning: every agent of every scene is a row, ``num_envs = B · A`` (A
agents per scene: the escorts, plus the HOV when ``hov_is_agent``), row ``b · A + a`` being
agent a of scene b. Observations, actions and rewards are those of ``EscortParallelEnv`` (both
are fronts over ``task.EscortTask``); scene b is the scene a single environment reset with
seed s + b plays, and a test holds the two equal step for step.

SB3's contract: when a scene's episode ends, every row of the scene is ``done``, its
``infos[i]["terminal_observation"]`` holds the last observation, ``infos[i]["TimeLimit.truncated"]``
is True where it ended by the time limit and not by a termination, and the returned
observation is already the first of the scene's next episode (autoreset, drawn from the
scene's own generator). The episode metrics (the keys of
``escort_env.core.rules.metrics.METRIC_KEYS``, docs/equations.md §7) are in
``infos[i]["episode_metrics"]`` of those rows when ``record_metrics`` (default).

    >>> import escort_env
    >>> venv = escort_env.vector_env(num_scenes=16, scenario="spiral")
    >>> seeds = venv.seed(0)                    # scene b gets 0 + b
    >>> venv.reset().shape                      # one row per (scene, escort)
    (128, 120)
"""

from __future__ import annotations

from itertools import repeat
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from ..core.physics.sim import scene_seeds
from ..core.validation import unit_actions
from ..scenarios import Scenario
from ..task.escort_task import TERMINATION_REASONS, EscortTask
from ..task.spec import EscortSpec

Array = np.ndarray

__all__ = ["EscortVecEnv", "BatchVecEnv"]


def empty_infos(count: int) -> list[dict]:
    """``count`` distinct empty dicts, SB3's per-row infos (8192 of them each step at B = 1024:
    copying one empty dict is 15 % faster than a comprehension of literals)."""
    return list(map(dict.copy, repeat({}, count)))


class BatchVecEnv(VecEnv):
    """What every ``VecEnv`` over an ``EscortTask`` shares: rows (scene, agent), per-scene seeds,
    action checks, SB3's terminal infos, and the plumbing of rows that are not separate envs.
    Subclasses set ``self.task`` before calling ``_init_rows`` and implement ``reset`` and
    ``step_wait``."""

    render_mode = None

    def _init_rows(self, observation_space) -> None:
        self.num_scenes = self.task.num_scenes
        self.agents_per_scene = self.task.num_agents
        self._scene_seed: int | None = None
        self._actions: Array | None = None
        self._started = False
        self._forced = np.zeros(self.task.num_scenes, dtype=bool)
        VecEnv.__init__(self, self.num_scenes * self.agents_per_scene, observation_space, self.task.action_space)

    @property
    def task_spec(self) -> EscortSpec:
        """What every scene is (``spec.EscortSpec``)."""
        return self.task.spec

    def seed(self, seed: int | None = None) -> list[int | None]:
        """Seed the next ``reset``: scene b gets ``seed + b`` (every row of a scene shares it)."""
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        scene_seeds(seed, np.arange(self.num_scenes), self.num_scenes)  # a bad seed is said here, not at reset
        self._scene_seed = int(seed)
        return [self._scene_seed + b for b in np.repeat(np.arange(self.num_scenes), self.agents_per_scene)]

    def _take_seed(self) -> int | None:
        seed, self._scene_seed = self._scene_seed, None
        self._started = True
        return seed

    def step_async(self, actions: Array) -> None:
        self._actions = unit_actions(actions, self.num_envs).reshape(self.num_scenes, self.agents_per_scene, 3)

    def restart_after_next_step(self, scenes: Array) -> None:
        """Start the ``scenes`` (B,) bool afresh at the end of the next step, whatever happens in
        it: that step is wasted for them (no reward, no ``done``, no terminal infos) and the
        observation it returns is their new episode's first. For a front whose contract hands
        out the first observation one step after an episode's end without the scene moving in
        between (RLlib's "next_step" autoreset over scenes that step together): the scene moves
        in the wasted step, and is then reset, so every episode starts from a reset state."""
        scenes = np.asarray(scenes, dtype=bool)
        if scenes.shape != (self.num_scenes,):
            raise ValueError(f"scenes must be a ({self.num_scenes},) bool mask, got shape {scenes.shape}")
        self._forced = scenes.copy()

    def _take_forced(self) -> Array:
        forced, self._forced = self._forced, np.zeros(self.num_scenes, dtype=bool)
        return forced

    def _take_actions(self) -> Array:
        if not self._started:
            raise ValueError("step() before reset(): call reset() first")
        if self._actions is None:
            raise ValueError("step_wait() without step_async(actions)")
        actions, self._actions = self._actions, None
        return actions

    def _terminal_infos(self, infos: list[dict], result, scenes: Array, last: Array) -> None:
        """SB3's infos for the rows of the ``scenes`` whose episode just ended; ``last`` (B, A, ...)."""
        A = self.agents_per_scene
        metrics = self.task.episode_metrics(scenes) if self.task.record_metrics else [None] * len(scenes)
        for b, m in zip(scenes, metrics):
            for a in range(A):
                info = infos[b * A + a]
                info["terminal_observation"] = last[b, a].copy()
                info["TimeLimit.truncated"] = bool(result.truncated[b] and not result.terminated[b])
                info["termination_reason"] = TERMINATION_REASONS[int(result.reason[b])]
                if m is not None:
                    info["episode_metrics"] = m

    def close(self) -> None:
        pass

    def _indices(self, indices: None | int | Iterable[int]) -> list[int]:
        return (
            list(range(self.num_envs)) if indices is None else [indices] if isinstance(indices, int) else list(indices)
        )

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        if attr_name == "render_mode":
            return [None for _ in self._indices(indices)]
        value = getattr(self.task, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        raise ValueError(
            f"{type(self).__name__} rows share one batched simulator; set {attr_name!r} in its configuration"
        )

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        raise ValueError(f"{type(self).__name__} rows are not separate environments; no per-row {method_name!r}")

    def env_is_wrapped(self, wrapper_class: type, indices=None) -> list[bool]:
        return [False for _ in self._indices(indices)]


class EscortVecEnv(BatchVecEnv):
    """B escort scenes as one SB3 ``VecEnv`` (module docstring).

    Args: ``num_scenes`` (B), ``scenario`` (a name or a ``Scenario``), ``max_cycles`` (default:
    the scenario's duration), ``overrides`` and the task's options (``spec.EscortSpec``'s
    keywords: ``hov_is_agent``, ``reward_weights``, ``num_obstacles``, ``sensor_range``,
    ``max_edge_error``, ``terminate_on_contact`` — off: a contact is counted and the episode
    goes on, for fixed-length evaluation episodes), as ``EscortParallelEnv``, or a ready
    ``spec``; and ``record_metrics`` (episode metrics in the infos; off saves the per-step
    recording).
    """

    def __init__(
        self,
        num_scenes: int = 16,
        scenario: str | Scenario = "spiral",
        max_cycles: int | None = None,
        *,
        overrides: Sequence[str] | Mapping[str, Any] = (),
        record_metrics: bool = True,
        spec: EscortSpec | None = None,
        **task_options: Any,
    ) -> None:
        spec = EscortSpec.resolve(spec, scenario, overrides, max_cycles, **task_options)
        self.task = EscortTask(spec, num_scenes, record_metrics)
        self._init_rows(self.task.observation_space)

    def reset(self) -> Array:
        obs = self.task.reset(seed=self._take_seed())
        self.reset_infos = empty_infos(self.num_envs)
        return obs.reshape(self.num_envs, -1)

    def step_wait(self):
        result = self.task.step(self._take_actions())
        forced = self._take_forced()
        done_scenes = (result.terminated | result.truncated) & ~forced
        rewards = result.reward.reshape(-1).astype(np.float32)
        infos = empty_infos(self.num_envs)
        obs = result.observation
        if np.any(done_scenes):
            self._terminal_infos(infos, result, np.flatnonzero(done_scenes), obs)
        restart = done_scenes | forced
        if np.any(restart):
            obs = obs.copy()
            obs[restart] = self.task.reset(mask=restart)[restart]
            rewards.reshape(self.num_scenes, -1)[forced] = 0.0
        return obs.reshape(self.num_envs, -1), rewards, np.repeat(done_scenes, self.agents_per_scene), infos
