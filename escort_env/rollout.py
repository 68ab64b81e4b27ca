"""Closed-loop episodes on the core: simulator, guidance, HOV autopilot and a formation policy.

``Rollout`` wires one ``Sim`` (B scenes) to its ``Guidance`` (route, planner,
reconfiguration) and the HOV's ``TargetAutopilot``; a policy with ``act(ExpertInput) -> τ̄``
drives the escorts (or all n vehicles when ``policy.control_target``). The environments
(PettingZoo, VecEnv) are fronts over the same pieces; this class is what the expert's tests,
the CLI and the benchmarks run. Nothing here imports ``baselines``: the policy is passed in.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from .core.adaptive import Gains
from .core.formation import Formation
from .core.guidance import ExpertInput, Guidance, GuidanceOutput, ReconfigParams, Route
from .core.planner import PlannerParams
from .core.sim import Sim
from .core.target import TargetAutopilot

Array = np.ndarray

__all__ = ["FormationPolicy", "Rollout", "History"]


class FormationPolicy(Protocol):
    control_target: bool

    def reset(self, mask: Array | None = None) -> None: ...

    def act(self, obs: ExpertInput) -> Array: ...


@dataclass(eq=False)
class History:
    """Per-step records of a rollout, each a list over steps of (B, ...) arrays."""

    time: list = field(default_factory=list)
    hand_position: list = field(default_factory=list)
    waypoint: list = field(default_factory=list)
    distance: list = field(default_factory=list)
    applied_input: list = field(default_factory=list)
    obstacle_clearance: list = field(default_factory=list)
    contact: list = field(default_factory=list)
    scale: list = field(default_factory=list)

    def arrays(self) -> dict[str, Array]:
        """Stacked (T, B, ...) arrays."""
        return {k: np.stack(v) for k, v in self.__dict__.items() if v}


class Rollout:
    """One batch of closed-loop scenes."""

    def __init__(self, sim: Sim, formation: Formation, route: Route, policy: FormationPolicy,
                 planner: PlannerParams | None = None, reconfig: ReconfigParams | None = None,
                 autopilot_gains: Gains | None = None) -> None:
        if formation.num_vehicles != sim.num_vehicles:
            raise ValueError(f"formation has {formation.num_vehicles} vehicles, the simulator {sim.num_vehicles}")
        self.sim = sim
        self.formation = formation
        self.policy = policy
        dt = sim.params.control_dt
        self.guidance = Guidance(formation, route, planner or PlannerParams(), reconfig or ReconfigParams(),
                                 sim.num_scenes, dt, sim.params.collision_radius)
        gains = autopilot_gains or getattr(policy, "gains", None) or Gains()
        self.autopilot = TargetAutopilot(gains, sim.num_scenes, dt)
        self.guide: GuidanceOutput | None = None

    def reset(self, seed: int | None = None) -> None:
        """Reset scenes, waypoints and every adaptive estimate."""
        self.sim.reset(seed=seed)
        hov = self.formation.target_index
        self.guide = self.guidance.reset(self.sim.hand_position[:, hov], self.sim.state.time)
        self.autopilot.reset()
        self.policy.reset()

    def expert_input(self) -> ExpertInput:
        s, g = self.sim.state, self.guide
        return ExpertInput(
            pitch=s.pitch, yaw=s.yaw, body_velocity=s.body_velocity, hand_position=self.sim.hand_position,
            hand_velocity=self.sim.hand_velocity, hand_length=self.sim.hand_length, waypoint=g.waypoint,
            waypoint_velocity=g.waypoint_velocity, waypoint_accel=g.waypoint_accel, distance=g.distance,
            distance_rate=g.distance_rate, dv_rate=g.dv_rate,
        )

    def step(self) -> None:
        """One control period: policy and autopilot act, the simulator and guidance advance."""
        obs = self.expert_input()
        sim, hov = self.sim, self.formation.target_index
        tau = np.zeros((sim.num_scenes, sim.num_vehicles, 3))
        if self.policy.control_target:
            tau[:] = self.policy.act(obs)
        else:
            tau[:, :hov] = self.policy.act(obs)
            tau[:, hov] = self.autopilot.act(
                obs.pitch[:, hov], obs.yaw[:, hov], obs.body_velocity[:, hov], obs.hand_position[:, hov],
                obs.hand_velocity[:, hov], obs.hand_length[:, hov], obs.waypoint, obs.waypoint_velocity, obs.waypoint_accel,
            )
        time = sim.state.time
        sim.step(tau)
        self.guide = self.guidance.step(time, sim.obstacles)

    def run(self, steps: int, history: History | None = None) -> History:
        """Run ``steps`` control periods, recording into ``history``."""
        history = history if history is not None else History()
        for _ in range(steps):
            self.step()
            s = self.sim.state
            history.time.append(s.time.copy())
            history.hand_position.append(self.sim.hand_position)
            history.waypoint.append(self.guide.waypoint)
            history.distance.append(self.guide.distance)
            history.applied_input.append(s.applied_input)
            history.obstacle_clearance.append(s.obstacle_clearance.min(axis=-1))
            history.contact.append(s.obstacle_contact.any(axis=-1) | s.vehicle_contact.any(axis=-1))
            history.scale.append(self.guide.scale)
        return history


def edge_errors(hand_position: Array, distance: Array, edges: Array) -> Array:
    """|‖p_i − p_j‖ − d_ij| for (..., n, 3) positions and (..., l) distances, (..., l) [m]."""
    e = np.asarray(edges)
    return np.abs(np.linalg.norm(hand_position[..., e[:, 0], :] - hand_position[..., e[:, 1], :], axis=-1) - distance)
