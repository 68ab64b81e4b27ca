"""Residual policies on top of the RG-SAPF expert: ``ResidualVecEnv``, an SB3 ``VecEnv``.

docs/equations.md §6.2: torque actions held for 20 ms or more cannot stabilise these vehicles, so a policy
that decides every ``decision_period`` control ticks acts *inside* the expert's loop: at every
tick the expert (``baselines.make_expert``) recomputes τ̄ from what the environment exposes
(``EscortTask.expert_input``, behind an acoustic link every vehicle's own view), and the learned
residual — scaled by ``residual_scale`` (a fraction of the actuator limits) and held across the
ticks of one decision — is added; the sum is clipped to the limits.

Rows are (scene, escort) as in ``EscortVecEnv``, one policy shared by every escort. A step's
reward is the sum of the per-tick rewards of the escort (``core.reward``). A scene whose
episode ends within a decision stops collecting reward at that tick, reports its terminal
observation, ``TimeLimit.truncated`` and episode metrics in the infos, and is reset at the end
of the decision (SB3 autoreset). With ``include_expert_action`` the observation ends with the
expert's τ̄ of the agent at the decision's start, as a fraction of the limits (3 values; in a
terminal observation, the τ̄ of the episode's last tick).

    >>> from training.residual import ResidualConfig, ResidualVecEnv
    >>> venv = ResidualVecEnv(ResidualConfig(num_scenes=16, scenario="spiral", decision_period=5))
    >>> seeds = venv.seed(0)
    >>> venv.reset().shape                      # the observation ends with the expert's τ̄ (3)
    (128, 123)
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import gymnasium
import numpy as np

from baselines import make_expert
from escort_env.spec import EscortSpec
from escort_env.task import OBSERVATION_BOUND, EscortTask
from escort_env.vector import BatchVecEnv

Array = np.ndarray

__all__ = ["ResidualConfig", "ResidualVecEnv"]


@dataclass(frozen=True)
class ResidualConfig:
    """What the residual environment is made of.

    Attributes:
        num_scenes: B scenes stepped together.
        scenario: a named scenario.
        overrides: ``key=value`` strings, as ``escort-env run --set`` (e.g. ``disturbances=realistic``).
        decision_period: control ticks per policy decision (the residual is held across them).
        residual_scale: the residual's largest size, a fraction of the actuator limits (0..1].
        include_expert_action: append the expert's τ̄ (fraction of the limits) to observations.
        gains: the expert's gain preset.
        max_cycles: control ticks per episode (default: the scenario's duration).
        record_metrics: episode metrics in the infos of the last step of each episode.
        extra: further task options of ``EscortSpec`` (``reward_weights``, ``max_edge_error``,
            ``terminate_on_contact``, ``num_obstacles``, ``sensor_range``).
    """

    num_scenes: int = 16
    scenario: str = "spiral"
    overrides: tuple[str, ...] = ()
    decision_period: int = 5
    residual_scale: float = 0.2
    include_expert_action: bool = True
    gains: str = "default"
    max_cycles: int | None = None
    record_metrics: bool = True
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if (
            isinstance(self.decision_period, bool)
            or not isinstance(self.decision_period, int)
            or self.decision_period < 1
        ):
            raise ValueError(
                f"ResidualConfig.decision_period must be an integer >= 1 control ticks, got {self.decision_period!r}"
            )
        if not (0.0 <= self.residual_scale <= 1.0):
            raise ValueError(
                f"ResidualConfig.residual_scale must lie in [0, 1] (a fraction of the actuator limits), "
                f"got {self.residual_scale!r}"
            )
        object.__setattr__(self, "overrides", tuple(self.overrides))


class ResidualVecEnv(BatchVecEnv):
    """The expert plus a held, scaled residual; one row per (scene, escort) (module docstring)."""

    def __init__(self, config: ResidualConfig | None = None, spec: EscortSpec | None = None, **kwargs: Any) -> None:
        cfg = config or ResidualConfig()
        if kwargs:
            cfg = dataclasses.replace(cfg, **kwargs)
        self.config = cfg
        if spec is None:
            spec = EscortSpec.make(cfg.scenario, cfg.overrides, cfg.max_cycles, **cfg.extra)
        elif not isinstance(spec, EscortSpec):
            raise ValueError(f"spec must be an EscortSpec, got {type(spec).__name__}")
        self.task = EscortTask(spec, cfg.num_scenes, cfg.record_metrics)
        B, A = self.task.num_scenes, self.task.num_agents
        self.expert = make_expert(spec, B, cfg.gains)
        size = self.task.layout.size + (3 if cfg.include_expert_action else 0)
        self._pending = np.zeros((B, A, 3))
        self._init_rows(gymnasium.spaces.Box(-OBSERVATION_BOUND, OBSERVATION_BOUND, (size,), np.float32))

    # ------------------------------------------------------------------ helpers
    def _expert_tau(self) -> Array:
        """The expert's τ̄ now as a fraction of the limits, (B, A, 3)."""
        return self.expert.act(self.task.expert_input()) / self.task.limits

    def _observation(self, per_agent: Array, expert_tau: Array) -> Array:
        if self.config.include_expert_action:
            per_agent = np.concatenate((per_agent, expert_tau.astype(np.float32)), axis=-1)
        return per_agent.reshape(self.num_envs, -1)

    # ------------------------------------------------------------------ VecEnv API
    def reset(self) -> Array:
        obs = self.task.reset(seed=self._take_seed())
        self.expert.reset()
        # The expert's act integrates its adaptive estimates: it is called exactly once per
        # control tick, and the call for the observation serves the next decision's first tick.
        self._pending = self._expert_tau()
        return self._observation(obs, self._pending)

    def step_wait(self):
        residual = self._take_actions() * self.config.residual_scale
        B, A = self.num_scenes, self.agents_per_scene
        rewards = np.zeros((B, A))
        ended = np.zeros(B, dtype=bool)
        infos: list[dict] = [{} for _ in range(self.num_envs)]
        result = None
        for k in range(self.config.decision_period):
            expert_tau = self._pending if k == 0 else self._expert_tau()  # recomputed at every tick
            result = self.task.step(np.clip(expert_tau + residual, -1.0, 1.0))
            live = ~ended
            rewards[live] += result.reward[live]
            done_now = live & (result.terminated | result.truncated)
            if np.any(done_now):
                last = self._observation(result.observation, expert_tau).reshape(B, A, -1)
                self._terminal_infos(infos, result, np.flatnonzero(done_now), last)
                ended |= done_now
        obs = result.observation
        if np.any(ended):
            obs = obs.copy()
            obs[ended] = self.task.reset(mask=ended)[ended]
            self.expert.reset(ended)
        self._pending = self._expert_tau()
        return self._observation(obs, self._pending), rewards.reshape(-1).astype(np.float32), np.repeat(ended, A), infos
