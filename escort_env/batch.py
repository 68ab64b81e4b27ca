"""``EscortBatch``: B scenes of the escort task stepped together — what both environment fronts share.

``EscortParallelEnv`` (PettingZoo, B = 1) and ``EscortVecEnv`` (stable-baselines3, B scenes)
are thin views of this class: observations, rewards, terminations, truncations, per-scene
resets and episode metrics are computed here once, on (B, A, ...) arrays, A being the agents
of a scene (the escorts, plus the HOV when it is an agent).

Seeding: ``reset(seed=s)`` seeds scene b with s + b (its vehicles, its disturbances and, in the
``random`` scenario, its obstacle field), so scene b of a batch is the scene a single
environment reset with seed s + b plays; ``reset()`` without a seed draws every next episode
from the scene's own generator.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import gymnasium
import numpy as np

from .core.formation import target_inside_hull
from .core.metrics import MetricParams
from .core.observation import ObservationLayout, global_state, neighbour_table, observe, state_size
from .core.reward import RewardWeights, agent_rewards
from .core.sim import Sim
from .rollout import History, Rollout
from .scenarios import Scenario

Array = np.ndarray

__all__ = ["EscortBatch", "StepResult", "TERMINATION_REASONS"]

_BOUND = 1.0e7

#: ``StepResult.reason`` codes (0: the episode goes on, or it was truncated).
TERMINATION_REASONS = (None, "collision", "goal", "formation_lost")


class _HeldPolicy:
    """Hands the agents' τ̄ to ``Rollout.advance`` (no policy of its own)."""

    control_target = False

    def reset(self, mask=None) -> None:
        pass


@dataclasses.dataclass(eq=False)
class StepResult:
    """One step of B scenes. Arrays are (B, A, ...) per agent or (B,) per scene."""

    observation: Array
    reward: Array
    terminated: Array
    truncated: Array
    reward_terms: dict[str, Array]
    edge_error_max: Array
    tracking_error: Array
    contact: Array
    goal_reached: Array
    reason: Array


class EscortBatch:
    """B scenes of one scenario with their agents' observations and rewards (module docstring)."""

    def __init__(self, scenario: Scenario, num_scenes: int, max_cycles: int, target_is_agent: bool = False,
                 reward_weights: RewardWeights | None = None, num_obstacles: int = 4, sensor_range: float = 30.0,
                 max_edge_error: float = 20.0, record_metrics: bool = True, terminate_on_contact: bool = True) -> None:
        if isinstance(num_scenes, bool) or not isinstance(num_scenes, (int, np.integer)) or num_scenes < 1:
            raise ValueError(f"num_scenes must be an integer >= 1, got {num_scenes!r}")
        if max_cycles < 1:
            raise ValueError(f"max_cycles must be >= 1, got {max_cycles!r}")
        self.scenario = scenario
        cfg = scenario.with_config()
        self.config = cfg
        self.formation = cfg.build_formation()
        self.num_scenes = B = int(num_scenes)
        self.max_cycles = int(max_cycles)
        n = self.formation.num_vehicles
        self.target_is_agent = bool(target_is_agent)
        self.reward_weights = reward_weights or RewardWeights()
        self.max_edge_error = float(max_edge_error)
        self.sensor_range = float(sensor_range)
        self.record_metrics = bool(record_metrics)
        # off for fixed-length evaluation episodes (metrics over the same horizon for every policy)
        self.terminate_on_contact = bool(terminate_on_contact)
        self.vehicles = np.arange(n) if self.target_is_agent else np.arange(n - 1)
        self.num_agents = len(self.vehicles)
        self.table = neighbour_table(self.formation.edges, n)
        self.layout = ObservationLayout(max_degree=self.table[0].shape[1], num_obstacles=int(num_obstacles))
        incidence = np.zeros((self.num_agents, len(self.formation.edges)))
        for a, v in enumerate(self.vehicles):
            incidence[a] = np.any(self.formation.edges == v, axis=1)
        self.incidence = incidence
        self.limits = np.array(cfg.sim.actuator_limits)
        # Finite bounds far beyond any scene (positions are kept within ±1e6 m by the simulator).
        self.observation_space = gymnasium.spaces.Box(-_BOUND, _BOUND, (self.layout.size,), np.float32)
        self.action_space = gymnasium.spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.state_space = gymnasium.spaces.Box(-_BOUND, _BOUND, (state_size(n, len(self.formation.edges)),), np.float32)
        self._obstacle_lists = [list(scenario.obstacles_for([b])[0]) for b in range(B)]
        self.sim = Sim(B, cfg.initial_conditions(), cfg.sim, cfg.vehicle, self._obstacle_lists)
        self.rollout = Rollout(self.sim, self.formation, scenario.route, _HeldPolicy(), scenario.planner,
                               scenario.reconfig, disturbances=scenario.disturbances)
        self.steps = np.zeros(B, dtype=np.int64)
        self._goal = np.array(scenario.route.goal) if scenario.route.has_goal else None
        self._goal_tolerance = MetricParams().goal_tolerance
        self.history = History()
        self._episode_start = np.zeros(B, dtype=np.int64)  # index into history where each episode began

    # ------------------------------------------------------------------ reset
    def _rows(self, mask: Array | None) -> Array:
        return np.arange(self.num_scenes) if mask is None else np.flatnonzero(mask)

    def reset(self, seed: int | Sequence[int] | None = None, mask: Array | None = None) -> Array:
        """Start new episodes in the scenes of ``mask`` (all by default); observations (B, A, size)."""
        rows = self._rows(mask)
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds: list[int | None] = [int(seed) + int(b) for b in rows]
        elif seed is None:
            seeds = [None] * len(rows)
        else:
            all_seeds = list(seed)
            if len(all_seeds) != self.num_scenes:
                raise ValueError(f"seed must be an int or a sequence of {self.num_scenes} ints, got {len(all_seeds)}")
            seeds = [all_seeds[b] for b in rows]
        if self.scenario.random_field is not None:
            # each scene's field is drawn from its episode's seed (unseeded: from its generator)
            for b, s in zip(rows, seeds):
                field_seed = s if s is not None else int(self.sim.rng(b).integers(2**31))
                self._obstacle_lists[b] = list(self.scenario.obstacles_for([field_seed])[0])
            self.sim.set_obstacles(self._obstacle_lists)
        full = np.zeros(self.num_scenes, dtype=bool)
        full[rows] = True
        if all(s is not None for s in seeds):
            seed_arg = list(np.zeros(self.num_scenes, dtype=np.int64))
            for b, s in zip(rows, seeds):
                seed_arg[b] = s
            self.rollout.reset(seed=[int(s) for s in seed_arg], mask=full)
        else:
            self.rollout.reset(seed=None, mask=full)
        self.steps[rows] = 0
        if self.record_metrics:
            self._trim_history()
            self._episode_start[rows] = len(self.history.time)
        return self.observe()

    def _trim_history(self) -> None:
        # keep only what an unfinished episode still needs
        first = int(self._episode_start.min()) if len(self.history.time) else 0
        if first > 0:
            for values in self.history.__dict__.values():
                del values[:first]
            self._episode_start -= first

    # ------------------------------------------------------------------ views
    def observe(self) -> Array:
        """Every agent's observation (B, A, size) float32 (``core.observation``)."""
        sim, g, r = self.sim, self.rollout.guide, self.rollout
        s = sim.state
        position, velocity = r.measured
        e_t, v_d = r.broadcast()
        return observe(self.vehicles, s.pitch, s.yaw, s.body_velocity, position, velocity, g.distance, g.distance_rate,
                       e_t, v_d, self.table, sim.obstacles, s.time, self.layout, self.sensor_range, r.received)

    def state(self) -> Array:
        """The centralised state (B, state_size) float32, positions relative to the HOV."""
        sim, g = self.sim, self.rollout.guide
        s = sim.state
        return global_state(s.pitch, s.yaw, s.body_velocity, sim.hand_position, sim.hand_velocity, g.waypoint,
                            g.waypoint_velocity, g.distance, g.distance_rate)

    # ------------------------------------------------------------------ step
    def step(self, normalised: Array) -> StepResult:
        """One control period with the agents' actions (B, A, 3) in [−1, 1] (already validated)."""
        sim, hov = self.sim, self.formation.target_index
        self.rollout.advance(normalised * self.limits, self.target_is_agent)
        self.steps += 1
        s, g = sim.state, self.rollout.guide
        p = sim.hand_position
        e = self.formation.edges
        edge_error = np.abs(np.linalg.norm(p[:, e[:, 0]] - p[:, e[:, 1]], axis=-1) - g.distance)
        tracking = np.linalg.norm(g.waypoint - p[:, hov], axis=-1)
        touched = s.obstacle_contact | s.vehicle_contact
        contact = touched[:, self.vehicles]
        escorted = target_inside_hull(p[:, :hov], p[:, hov]) if hov >= 4 else np.zeros(self.num_scenes, dtype=bool)
        rewards, terms = agent_rewards(self.reward_weights, edge_error, self.incidence, tracking, normalised, contact,
                                       escorted)
        if self.record_metrics:
            self.rollout.record(self.history)
        any_contact = np.any(touched, axis=-1)
        reached = np.zeros(self.num_scenes, dtype=bool)
        if self._goal is not None:
            reached = np.linalg.norm(p[:, hov] - self._goal, axis=-1) <= self._goal_tolerance
        broken = edge_error.max(axis=-1) > self.max_edge_error
        terminated = (any_contact & self.terminate_on_contact) | reached | broken
        truncated = ~terminated & (self.steps >= self.max_cycles)
        reason = np.where(any_contact & self.terminate_on_contact, 1, np.where(reached, 2, np.where(broken, 3, 0)))
        return StepResult(
            observation=self.observe(), reward=rewards, terminated=terminated, truncated=truncated, reward_terms=terms,
            edge_error_max=edge_error.max(axis=-1), tracking_error=tracking, contact=contact, goal_reached=reached,
            reason=reason,
        )

    def episode_metrics(self, scenes: Sequence[int]) -> list[dict]:
        """The DESIGN.md metrics of the episodes of ``scenes`` up to now (needs ``record_metrics``)."""
        if not self.record_metrics:
            raise ValueError("episode metrics need record_metrics=True")
        out = []
        arrays = {k: v for k, v in self.history.__dict__.items() if v}
        for b in scenes:
            start = int(self._episode_start[b])
            part = History(**{k: [step[b : b + 1] for step in v[start:]] for k, v in arrays.items()})
            out.append(self.rollout.metrics(part, num_scenes=1)[0])
        return out
