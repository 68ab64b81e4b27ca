"""``EscortParallelEnv``: the PettingZoo parallel environment, the task (``task.EscortTask``) with B = 1.

Agents are ``escort_0 … escort_{k-1}`` (vehicles 0 … n − 2); with ``hov_is_agent=True``
the HOV is agent ``hov`` too, otherwise it follows its own autopilot. One ``step`` is one
control period of the scenario (10 ms by default) with every physics substep inside it.

Observation: ``Box(-1e7, 1e7, (size,), float32)``, the layout table of
``escort_env.core.rules.observation`` (attitude, body and hand velocity, graph neighbours' relative
position/velocity/desired distance/rate with a mask, the HOV's broadcast e_t and v_d, the
nearest obstacles with a mask). ``EscortParallelEnv.layout.slices`` names every block.

Action: ``Box(-1, 1, (3,), float32)``: surge force, pitch torque, yaw torque as fractions of
``sim.actuator_limits``.

Reward: ``escort_env.core.rules.reward`` (own edge errors, shared tracking, control effort, collision
penalty, escort bonus), weights from ``reward_weights``.

Termination (all agents at once): any contact (vehicle–obstacle or vehicle–vehicle), the HOV
within ``goal_tolerance`` of a goal route's goal, or an unrecoverable formation (an edge error
above ``max_edge_error``). Truncation: ``max_cycles`` steps (default: the scenario's duration).
Agents that are done leave ``agents``. The last step's infos carry the episode metrics
(``infos[agent]["episode_metrics"]``, the keys of ``escort_env.core.rules.metrics.METRIC_KEYS``,
docs/equations.md §7; not ``"episode"``, which stable-baselines3 reserves for its Monitor's
{r, l, t}).

Arguments: ``scenario`` (a name or a ``Scenario``), ``max_cycles``, ``render_mode``
(``"human"``, ``"rgb_array"`` or None), ``overrides`` (``key=value`` strings or a mapping, as
``escort-env run --set``) and the task's options, keywords of ``spec.EscortSpec`` (each
documented there): ``hov_is_agent``, ``reward_weights`` (a ``RewardWeights`` or a mapping),
``num_obstacles`` (obstacle slots observed), ``sensor_range`` [m], ``max_edge_error`` [m],
``terminate_on_contact``; or, in place of all but ``render_mode``, a ready ``spec``.
"""

from __future__ import annotations

import functools
from typing import Any, Mapping, Sequence

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv

from ..core.renamed import renamed_attributes
from ..scenarios import Scenario
from ..task.escort_task import TERMINATION_REASONS, EscortTask
from ..task.spec import EscortSpec

__all__ = ["EscortParallelEnv"]


@renamed_attributes({"target_is_agent": "hov_is_agent"})
class EscortParallelEnv(ParallelEnv):
    """Cooperative escort, PettingZoo parallel API (see the module docstring)."""

    metadata = {
        "name": "escort_v0",
        "render_modes": ["human", "rgb_array"],
        "render_fps": 10,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        scenario: str | Scenario = "spiral",
        max_cycles: int | None = None,
        *,
        render_mode: str | None = None,
        overrides: Sequence[str] | Mapping[str, Any] = (),
        spec: EscortSpec | None = None,
        **task_options: Any,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        spec = EscortSpec.resolve(spec, scenario, overrides, max_cycles, **task_options)
        self.task = EscortTask(spec, 1)
        self.scenario = spec.scenario
        self.config = spec.config
        self.formation = spec.formation
        self.max_cycles = spec.max_steps  # environment steps (control ticks in force mode)
        self.hov_is_agent = spec.hov_is_agent
        self.reward_weights = spec.reward_weights
        self.layout = self.task.layout
        self.state_space = self.task.state_space
        self.render_mode = render_mode
        self.possible_agents = list(spec.agents)
        self._index = {a: k for k, a in enumerate(self.possible_agents)}
        self._renderer = None
        self._was_reset = False
        self.agents: list[str] = []

    # ------------------------------------------------------------------ spaces (cached)
    @functools.lru_cache(maxsize=None)  # noqa: B019 - one entry per agent name, the same object each call
    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        self._check_agent(agent)
        return self.task.observation_space

    @functools.lru_cache(maxsize=None)  # noqa: B019
    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        self._check_agent(agent)
        return self.task.action_space

    def _check_agent(self, agent: str) -> None:
        if agent not in self._index:
            raise ValueError(f"unknown agent {agent!r}; the agents are {self.possible_agents}")

    # ------------------------------------------------------------------ task views
    @property
    def task_spec(self) -> EscortSpec:
        """What this environment is (``spec.EscortSpec``): scenario, episode length, reward, termination."""
        return self.task.spec

    @property
    def world(self):
        """The plant (``world.World``) of the one scene."""
        return self.task.world

    def _as_dict(self, per_agent: np.ndarray) -> dict[str, np.ndarray]:
        return {a: per_agent[0, self._index[a]] for a in self.agents}

    def expert_input(self):
        """What an analytic formation controller of the agents sees now: an ``ExpertInput`` (this
        tick's sensor reading, the one the observations are made of, and the guidance) or, behind
        an acoustic link, every agent's own delayed view (``core.messages.ReceiverViews``; build
        the expert with ``baselines.make_expert(env.task_spec, 1)``, which wraps it for that). The
        expert acts on the information the environment exposes."""
        return self.task.expert_input()

    def state(self) -> np.ndarray:
        """The global state (``state_space``), positions relative to the HOV."""
        self._require_reset("state()")
        return self.task.state()[0]

    def _require_reset(self, what: str) -> None:
        if not self._was_reset:
            raise ValueError(f"{what} before reset(): call reset() first")

    # ------------------------------------------------------------------ API
    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        obs = self.task.reset(seed=seed)
        self._was_reset = True
        self.agents = list(self.possible_agents)
        return self._as_dict(obs), {a: {} for a in self.agents}

    def _to_actions(self, actions: Mapping[str, Any]) -> np.ndarray:
        if not isinstance(actions, Mapping):
            raise ValueError(f"actions must be a dict from agent name to action, got {type(actions).__name__}")
        for agent in actions:
            if agent not in self._index:
                raise ValueError(f"unknown agent {agent!r} in actions; the agents are {self.possible_agents}")
        for agent in self.agents:
            if agent not in actions:
                raise ValueError(f"no action for agent {agent!r}; every live agent acts each step: {self.agents}")
        # one array for all agents (a per-agent loop of numpy calls is most of a B = 1 step's
        # overhead); the per-agent checks run only to name the culprit
        try:
            raw = np.array([actions[agent] for agent in self.agents])
            stacked = raw.astype(float) if raw.dtype.kind in "biuf" else None  # not strings, not complex
        except (TypeError, ValueError):
            stacked = None
        if stacked is None or stacked.shape != (len(self.agents), 3) or not np.isfinite(stacked).all():
            for agent in self.agents:
                kind = np.asarray(actions[agent]).dtype
                if kind.kind not in "biuf":
                    raise ValueError(f"action of {agent!r} must be real numbers (surge, pitch, yaw), got {kind}")
                a = np.asarray(actions[agent], dtype=float)
                if a.shape != (3,):
                    raise ValueError(
                        f"action of {agent!r} must have shape (3,) (surge, pitch, yaw in [-1, 1]), got {a.shape}"
                    )
                if not np.all(np.isfinite(a)):
                    raise ValueError(f"action of {agent!r} must be finite, got {a.tolist()}")
            stacked = np.stack([np.asarray(actions[agent], dtype=float) for agent in self.agents])
        normalised = np.zeros((1, len(self.possible_agents), 3))
        rows = slice(None) if len(self.agents) == len(self.possible_agents) else [self._index[a] for a in self.agents]
        normalised[0, rows] = np.minimum(np.maximum(stacked, -1.0), 1.0)  # np.clip's values, less overhead
        return normalised

    def step(self, actions: Mapping[str, Any]):
        self._require_reset("step()")
        if not self.agents:
            raise ValueError("step() called on a finished episode; call reset() first")
        r = self.task.step(self._to_actions(actions))
        terminated, truncated = bool(r.terminated[0]), bool(r.truncated[0])
        obs = self._as_dict(r.observation)
        reward = r.reward[0].tolist()
        rew = {a: reward[self._index[a]] for a in self.agents}
        # each array to Python scalars once (tolist), not one float() per agent and term
        terms = {k: v[0].tolist() for k, v in r.reward_terms.items()}
        contact = r.contact[0].tolist()
        edge_error_max, tracking = float(r.edge_error_max[0]), float(r.tracking_error[0])
        reached = bool(r.goal_reached[0])
        infos = {
            a: {
                "reward_terms": {k: v[self._index[a]] for k, v in terms.items()},
                "edge_error_max_m": edge_error_max,
                "tracking_error_m": tracking,
                "contact": contact[self._index[a]],
                "goal_reached": reached,
            }
            for a in self.agents
        }
        if terminated or truncated:
            episode = self.task.episode_metrics([0])[0]
            for a in self.agents:
                infos[a]["episode_metrics"] = episode
                infos[a]["termination_reason"] = TERMINATION_REASONS[int(r.reason[0])]
        terms_d = {a: terminated for a in self.agents}
        truncs_d = {a: truncated for a in self.agents}
        if terminated or truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return obs, rew, terms_d, truncs_d, infos

    # ------------------------------------------------------------------ rendering
    def render(self):
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        self._require_reset("render()")
        if self._renderer is None:
            from .render import SceneRenderer

            self._renderer = SceneRenderer(self.formation.edges, human=self.render_mode == "human")
        w = self.world
        return self._renderer.draw(w.sim.hand_position[0], w.guide.waypoint[0], w.sim.obstacles, w.sim.state.time[0])

    def __getstate__(self) -> dict:
        # the renderer holds a matplotlib figure (not picklable); a copy draws its own
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
