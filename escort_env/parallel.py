"""``EscortParallelEnv``: the PettingZoo parallel environment, the core with B = 1.

Agents are ``escort_0 … escort_{k-1}`` (vehicles 0 … n − 2); with ``target_is_agent=True``
the HOV is agent ``hov`` too, otherwise it follows its own autopilot. One ``step`` is one
control period of the scenario (10 ms by default) with every physics substep inside it.

Observation: ``Box(-1e7, 1e7, (size,), float32)``, the layout table of
``escort_env.core.observation`` (attitude, body and hand velocity, graph neighbours' relative
position/velocity/desired distance/rate with a mask, the HOV's broadcast e_t and v_d, the
nearest obstacles with a mask). ``EscortParallelEnv.layout.slices`` names every block.

Action: ``Box(-1, 1, (3,), float32)``: surge force, pitch torque, yaw torque as fractions of
``sim.actuator_limits``.

Reward: ``escort_env.core.reward`` (own edge errors, shared tracking, control effort, collision
penalty, escort bonus), weights from ``reward_weights``.

Termination (all agents at once): any contact (vehicle–obstacle or vehicle–vehicle), the HOV
within ``goal_tolerance`` of a goal route's goal, or an unrecoverable formation (an edge error
above ``max_edge_error``). Truncation: ``max_cycles`` steps (default: the scenario's duration).
Agents that are done leave ``agents``. The last step's infos carry the episode metrics
(``infos[agent]["episode_metrics"]``, the keys of DESIGN.md; not ``"episode"``, which
stable-baselines3 reserves for its Monitor's {r, l, t}).

Arguments: ``scenario`` (a name or a ``Scenario``), ``max_cycles``, ``target_is_agent``,
``render_mode`` (``"human"``, ``"rgb_array"`` or None), ``reward_weights``, ``num_obstacles``
(obstacle slots observed), ``sensor_range`` [m], ``max_edge_error`` [m], ``overrides``
(``key=value`` strings or a mapping, as ``escort-env run --set``).
"""

from __future__ import annotations

import functools
from typing import Any, Mapping, Sequence

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv

from .core.formation import target_inside_hull
from .core.metrics import MetricParams
from .core.observation import ObservationLayout, global_state, neighbour_table, observe, state_size
from .core.reward import RewardWeights, agent_rewards
from .core.sim import Sim
from .rollout import History, Rollout
from .scenarios import Scenario, make_scenario

__all__ = ["EscortParallelEnv"]

_BOUND = 1.0e7


class _HeldPolicy:
    """Hands the agents' τ̄ to ``Rollout.advance`` (no policy of its own)."""

    control_target = False

    def reset(self, mask=None) -> None:
        pass


class EscortParallelEnv(ParallelEnv):
    """Cooperative escort, PettingZoo parallel API (see the module docstring)."""

    metadata = {"name": "escort_v0", "render_modes": ["human", "rgb_array"], "render_fps": 10, "is_parallelizable": True}

    def __init__(
        self,
        scenario: str | Scenario = "spiral",
        max_cycles: int | None = None,
        target_is_agent: bool = False,
        render_mode: str | None = None,
        reward_weights: RewardWeights | None = None,
        num_obstacles: int = 4,
        sensor_range: float = 30.0,
        max_edge_error: float = 20.0,
        overrides: Sequence[str] | Mapping[str, Any] = (),
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        sc = make_scenario(scenario) if isinstance(scenario, str) else scenario
        if not isinstance(sc, Scenario):
            raise ValueError(f"scenario must be a name or a Scenario, got {type(scenario).__name__}")
        self.scenario = sc.with_overrides(overrides) if overrides else sc
        cfg = self.scenario.with_config()
        self.config = cfg
        self.formation = cfg.build_formation()
        n = self.formation.num_vehicles
        self.render_mode = render_mode
        self.target_is_agent = bool(target_is_agent)
        self.reward_weights = reward_weights or RewardWeights()
        self.max_edge_error = float(max_edge_error)
        self.sensor_range = float(sensor_range)
        dt = cfg.sim.control_dt
        self.max_cycles = int(round(self.scenario.duration / dt)) if max_cycles is None else int(max_cycles)
        if self.max_cycles < 1:
            raise ValueError(f"max_cycles must be >= 1, got {max_cycles!r}")
        self._vehicles = np.arange(n) if self.target_is_agent else np.arange(n - 1)
        self.possible_agents = [f"escort_{i}" for i in range(n - 1)] + (["hov"] if self.target_is_agent else [])
        self._index = {a: k for k, a in enumerate(self.possible_agents)}
        self._table = neighbour_table(self.formation.edges, n)
        self.layout = ObservationLayout(max_degree=self._table[0].shape[1], num_obstacles=int(num_obstacles))
        incidence = np.zeros((len(self._vehicles), len(self.formation.edges)))
        for a, v in enumerate(self._vehicles):
            incidence[a] = np.any(self.formation.edges == v, axis=1)
        self._incidence = incidence
        self._limits = np.array(cfg.sim.actuator_limits)
        # Finite bounds far beyond any scene (positions are kept within ±1e6 m by the simulator).
        self._obs_space = gymnasium.spaces.Box(-_BOUND, _BOUND, (self.layout.size,), np.float32)
        self._act_space = gymnasium.spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.state_space = gymnasium.spaces.Box(-_BOUND, _BOUND, (state_size(n, len(self.formation.edges)),), np.float32)
        self._sim = Sim(1, cfg.initial_conditions(), cfg.sim, cfg.vehicle, self.scenario.obstacles_for([0]))
        self._rollout = Rollout(self._sim, self.formation, self.scenario.route, _HeldPolicy(), self.scenario.planner,
                                self.scenario.reconfig, disturbances=self.scenario.disturbances)
        self._renderer = None
        self.agents: list[str] = []
        self._history = History()

    # ------------------------------------------------------------------ spaces (cached)
    @functools.lru_cache(maxsize=None)  # noqa: B019 - one entry per agent name, the same object each call
    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        self._check_agent(agent)
        return self._obs_space

    @functools.lru_cache(maxsize=None)  # noqa: B019
    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        self._check_agent(agent)
        return self._act_space

    def _check_agent(self, agent: str) -> None:
        if agent not in self._index:
            raise ValueError(f"unknown agent {agent!r}; the agents are {self.possible_agents}")

    # ------------------------------------------------------------------ core views
    def _observations(self) -> dict[str, np.ndarray]:
        sim, g, r = self._sim, self._rollout.guide, self._rollout
        s = sim.state
        position, velocity = r.measured
        e_t, v_d = r.broadcast()
        obs = observe(self._vehicles, s.pitch, s.yaw, s.body_velocity, position, velocity, g.distance, g.distance_rate,
                      e_t, v_d, self._table, sim.obstacles, s.time, self.layout, self.sensor_range, r.received)[0]
        return {a: obs[self._index[a]] for a in self.agents}

    def expert_input(self):
        """What an analytic formation controller sees now: an ``ExpertInput`` (this tick's sensor
        reading, the same one the observations are made of, and the guidance) or, behind an
        acoustic link, every controlled vehicle's own delayed view (``rollout.ReceiverViews``;
        run the expert through ``rollout.PerReceiverPolicy``). The expert acts on the
        information the environment exposes."""
        return self._rollout.expert_input()

    def state(self) -> np.ndarray:
        """The global state (``state_space``), positions relative to the HOV."""
        sim, g = self._sim, self._rollout.guide
        s = sim.state
        return global_state(s.pitch, s.yaw, s.body_velocity, sim.hand_position, sim.hand_velocity, g.waypoint,
                            g.waypoint_velocity, g.distance, g.distance_rate)[0]

    # ------------------------------------------------------------------ API
    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        if self.scenario.random_field is not None:
            # the field is drawn from the episode's seed (or, unseeded, from the scene's generator)
            field_seed = seed if seed is not None else int(self._sim.rng(0).integers(2**31))
            self._sim.set_obstacles(self.scenario.obstacles_for([field_seed]))
        self._rollout.reset(seed=seed)
        self.agents = list(self.possible_agents)
        self._steps = 0
        self._history = History()
        obs = self._observations()
        return obs, {a: {} for a in self.agents}

    def _to_tau(self, actions: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        if not isinstance(actions, Mapping):
            raise ValueError(f"actions must be a dict from agent name to action, got {type(actions).__name__}")
        for agent in actions:
            if agent not in self._index:
                raise ValueError(f"unknown agent {agent!r} in actions; the agents are {self.possible_agents}")
        normalised = np.zeros((len(self._vehicles), 3))
        for agent in self.agents:
            if agent not in actions:
                raise ValueError(f"no action for agent {agent!r}; every live agent acts each step: {self.agents}")
            a = np.asarray(actions[agent], dtype=float)
            if a.shape != (3,):
                raise ValueError(f"action of {agent!r} must have shape (3,) (surge, pitch, yaw in [-1, 1]), got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"action of {agent!r} must be finite, got {a.tolist()}")
            normalised[self._index[agent]] = np.clip(a, -1.0, 1.0)
        return normalised, normalised * self._limits

    def step(self, actions: Mapping[str, Any]):
        if not self.agents:
            raise ValueError("step() called on a finished episode; call reset() first")
        normalised, tau = self._to_tau(actions)
        sim, hov = self._sim, self.formation.target_index
        self._rollout.advance(tau[None], self.target_is_agent)
        self._steps += 1
        s, g = sim.state, self._rollout.guide
        p = sim.hand_position
        e = self.formation.edges
        edge_error = np.abs(np.linalg.norm(p[:, e[:, 0]] - p[:, e[:, 1]], axis=-1) - g.distance)
        tracking = np.linalg.norm(g.waypoint - p[:, hov], axis=-1)
        contact = (s.obstacle_contact | s.vehicle_contact)[:, self._vehicles]
        escorted = target_inside_hull(p[:, :hov], p[:, hov]) if hov >= 4 else np.zeros(1, dtype=bool)
        rewards, terms = agent_rewards(self.reward_weights, edge_error, self._incidence, tracking, normalised[None],
                                       contact, escorted)
        self._rollout.record(self._history)
        any_contact = bool(np.any(s.obstacle_contact | s.vehicle_contact))
        reached = self.scenario.route.has_goal and bool(
            np.linalg.norm(p[0, hov] - np.array(self.scenario.route.goal)) <= MetricParams().goal_tolerance)
        broken = bool(edge_error.max() > self.max_edge_error)
        terminated = any_contact or reached or broken
        truncated = (not terminated) and self._steps >= self.max_cycles
        obs = self._observations()
        rew = {a: float(rewards[0, self._index[a]]) for a in self.agents}
        infos = {
            a: {
                "reward_terms": {k: float(v[0, self._index[a]]) for k, v in terms.items()},
                "edge_error_max_m": float(edge_error.max()),
                "tracking_error_m": float(tracking[0]),
                "contact": bool(contact[0, self._index[a]]),
                "goal_reached": reached,
            }
            for a in self.agents
        }
        if terminated or truncated:
            episode = self._rollout.metrics(self._history)[0]
            for a in self.agents:
                infos[a]["episode_metrics"] = episode
                infos[a]["termination_reason"] = (
                    "collision" if any_contact else "goal" if reached else "formation_lost" if broken else None)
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
        if self._renderer is None:
            from .render import SceneRenderer

            self._renderer = SceneRenderer(self.formation.edges, human=self.render_mode == "human")
        s = self._sim.state
        return self._renderer.draw(self._sim.hand_position[0], self._rollout.guide.waypoint[0], self._sim.obstacles, s.time[0])

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
