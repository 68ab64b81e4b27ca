"""A single-agent Gymnasium view of one escort, the others driven by the RG-SAPF expert.

``SingleEscortEnv(agent="escort_0", scenario="spiral")`` is a ``gymnasium.Env`` whose action is
that escort's normalised τ̄ (``Box(-1, 1, (3,))``) and whose observation, reward, termination
and truncation are the PettingZoo environment's for that agent. Every other escort follows the
expert (``baselines.make_expert``), which sees the same (noisy) information as the agents —
behind an acoustic link, every escort's own delayed view. It lives in ``training/``
because it needs the expert (``escort_env`` never imports ``baselines``).
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

from ..policy import make_expert
from .parallel import EscortParallelEnv

__all__ = ["SingleEscortEnv"]


class SingleEscortEnv(gymnasium.Env):
    """One escort learns; the rest of the formation is the expert (see the module docstring)."""

    metadata = EscortParallelEnv.metadata

    def __init__(
        self, agent: str = "escort_0", gains: str = "default", render_mode: str | None = None, **env_kwargs: Any
    ) -> None:
        self.env = EscortParallelEnv(render_mode=render_mode, **env_kwargs)
        if agent not in self.env.possible_agents:
            raise ValueError(f"unknown agent {agent!r}; the agents are {self.env.possible_agents}")
        self.agent = agent
        self.render_mode = render_mode
        self.observation_space = self.env.observation_space(agent)
        self.action_space = self.env.action_space(agent)
        self.expert = make_expert(self.env.task_spec, 1, gains)
        self._limits = np.array(self.env.task_spec.actuator_limits)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs, infos = self.env.reset(seed=seed, options=options)
        self.expert.reset()
        return obs[self.agent], infos[self.agent]

    def step(self, action):
        env = self.env
        expert = self.expert.act(env.expert_input())[0] / self._limits
        actions = {a: np.clip(expert[i], -1.0, 1.0).astype(np.float32) for i, a in enumerate(env.agents)}
        actions[self.agent] = action
        obs, rewards, terms, truncs, infos = env.step(actions)
        return obs[self.agent], rewards[self.agent], terms[self.agent], truncs[self.agent], infos[self.agent]

    def render(self):
        return self.env.render()

    def close(self) -> None:
        self.env.close()
