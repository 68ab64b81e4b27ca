"""Closed-loop episodes on the core: simulator, guidance, HOV autopilot and a formation policy.

``Rollout`` wires one ``Sim`` (B scenes) to its ``Guidance`` (route, planner,
reconfiguration) and the HOV's ``TargetAutopilot``; a policy with ``act(ExpertInput) -> τ̄``
drives the escorts (or all n vehicles when ``policy.control_target``). The environments
(PettingZoo, VecEnv) are fronts over the same pieces; this class is what the expert's tests,
the CLI and the benchmarks run. Nothing here imports ``baselines``: the policy is passed in.
"""

from __future__ import annotations

import dataclasses
import time as _time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, Protocol, Sequence

import numpy as np

from .core.adaptive import Gains
from .core.disturbances import DisturbanceConfig
from .core.formation import Formation
from .core.guidance import ExpertInput, Guidance, GuidanceOutput, ReconfigParams, Route
from .core.metrics import MetricParams, episode_metrics
from .core.planner import PlannerParams
from .core.sim import Sim
from .core.target import TargetAutopilot

if TYPE_CHECKING:
    from .scenarios import Scenario

Array = np.ndarray

__all__ = ["FormationPolicy", "Rollout", "History", "run_scenario", "edge_errors"]


class FormationPolicy(Protocol):
    control_target: bool

    def reset(self, mask: Array | None = None) -> None: ...

    def act(self, obs: ExpertInput) -> Array: ...


@dataclass(eq=False)
class History:
    """Per-step records of a rollout, each a list over steps of (B, ...) arrays.

    ``phi_hat`` holds the policy's ϕ̂ (B, m, 12) when it has one (the experts do).
    """

    time: list = field(default_factory=list)
    hand_position: list = field(default_factory=list)
    center: list = field(default_factory=list)
    waypoint: list = field(default_factory=list)
    distance: list = field(default_factory=list)
    applied_input: list = field(default_factory=list)
    obstacle_clearance: list = field(default_factory=list)
    contact: list = field(default_factory=list)
    scale: list = field(default_factory=list)
    phi_hat: list = field(default_factory=list)

    def arrays(self) -> dict[str, Array]:
        """Stacked (T, B, ...) arrays."""
        return {k: np.stack(v) for k, v in self.__dict__.items() if v}


class Rollout:
    """One batch of closed-loop scenes."""

    def __init__(self, sim: Sim, formation: Formation, route: Route, policy: FormationPolicy,
                 planner: PlannerParams | None = None, reconfig: ReconfigParams | None = None,
                 autopilot_gains: Gains | None = None, disturbances: DisturbanceConfig | None = None) -> None:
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
        self.disturbances = disturbances or DisturbanceConfig()
        self.noise = self.disturbances.noise
        sim.set_current_field(self.disturbances.current)
        sim.set_actuator_lag(self.disturbances.actuator_lag)
        self._nominal_vehicles = [self._vehicle_params(sim, b=0, i=i) for i in range(sim.num_vehicles)]
        self.guide: GuidanceOutput | None = None
        self._hov_velocity: Array | None = None
        self._hov_accel: Array | None = None

    @staticmethod
    def _vehicle_params(sim: Sim, b: int, i: int):
        from .core.dynamics import VehicleParams

        return VehicleParams(mass=sim.inertia_diag[b, i, 0], inertia_pitch=sim.inertia_diag[b, i, 1],
                             inertia_yaw=sim.inertia_diag[b, i, 2], damping=sim.damping[b, i], hand_length=sim.hand_length[b, i])

    def reset(self, seed: int | Sequence[int] | None = None) -> None:
        """Reset scenes (seeded as ``Sim.reset``), waypoints and every adaptive estimate; draw
        each scene's model mismatch from its own generator."""
        self.sim.reset(seed=seed)
        mismatch = self.disturbances.mismatch
        if mismatch.active:
            for b in range(self.sim.num_scenes):
                mask = np.zeros(self.sim.num_scenes, dtype=bool)
                mask[b] = True
                drawn = [mismatch.draw(v, 1, self.sim.rng(b))[0] for v in self._nominal_vehicles]
                self.sim.set_vehicle_params(drawn, mask)
        hov = self.formation.target_index
        self.guide = self.guidance.reset(self.sim.hand_position[:, hov], self.sim.state.time)
        self.autopilot.reset()
        self.policy.reset()
        self._hov_velocity = None
        self._hov_accel = None

    def expert_input(self) -> ExpertInput:
        """What the formation policy sees: the state through ``noise``, and the guidance."""
        s, g = self.sim.state, self.guide
        position, velocity = self.noise.apply(self.sim.hand_position, self.sim.hand_velocity,
                                              [self.sim.rng(b) for b in range(self.sim.num_scenes)])
        return ExpertInput(
            pitch=s.pitch, yaw=s.yaw, body_velocity=s.body_velocity, hand_position=position,
            hand_velocity=velocity, hand_length=self.sim.hand_length, waypoint=g.waypoint,
            waypoint_velocity=g.waypoint_velocity, waypoint_accel=g.waypoint_accel, distance=g.distance,
            distance_rate=g.distance_rate, dv_rate=g.dv_rate, target_accel=self._hov_accel,
        )

    def step(self) -> None:
        """One control period under the policy (and the HOV's autopilot)."""
        self.advance(self.policy.act(self.expert_input()), self.policy.control_target)

    def advance(self, tau_controlled: Array, control_target: bool) -> None:
        """One control period with τ̄ (B, m, 3) for the escorts (m = n − 1) or all n vehicles.

        The HOV follows its autopilot unless ``control_target``; then simulator and guidance
        advance and the HOV's acceleration is measured for the next broadcast.
        """
        sim, hov = self.sim, self.formation.target_index
        tau = np.zeros((sim.num_scenes, sim.num_vehicles, 3))
        if control_target:
            tau[:] = tau_controlled
        else:
            tau[:, :hov] = tau_controlled
            s, g = sim.state, self.guide
            tau[:, hov] = self.autopilot.act(
                s.pitch[:, hov], s.yaw[:, hov], s.body_velocity[:, hov], sim.hand_position[:, hov],
                sim.hand_velocity[:, hov], sim.hand_length[:, hov], g.waypoint, g.waypoint_velocity, g.waypoint_accel,
            )
        time = sim.state.time
        sim.step(tau)
        self.guide = self.guidance.step(time, sim.obstacles)
        # The HOV's acceleration over the last period, as its IMU would report it.
        velocity = sim.hand_velocity[:, hov]
        if self._hov_velocity is not None:
            self._hov_accel = (velocity - self._hov_velocity) / sim.params.control_dt
        self._hov_velocity = velocity

    def record(self, history: History) -> None:
        """Append the current state to ``history`` (what metrics and figures are computed from)."""
        s = self.sim.state
        history.time.append(s.time.copy())
        history.hand_position.append(self.sim.hand_position)
        history.center.append(s.center)
        history.waypoint.append(self.guide.waypoint)
        history.distance.append(self.guide.distance)
        history.applied_input.append(s.applied_input)
        history.obstacle_clearance.append(s.obstacle_clearance.min(axis=-1))
        history.contact.append(s.obstacle_contact.any(axis=-1) | s.vehicle_contact.any(axis=-1))
        history.scale.append(self.guide.scale)
        if hasattr(self.policy, "phi_hat"):
            history.phi_hat.append(np.array(self.policy.phi_hat, copy=True))

    def metrics(self, history: History, wall_time: float = 0.0, params: MetricParams | None = None) -> list[dict]:
        """Episode metrics of every scene from ``history`` (the DESIGN.md keys)."""
        a = history.arrays()
        route = self.guidance.route
        goal = np.broadcast_to(np.array(route.goal), (self.sim.num_scenes, 3)) if route.has_goal else None
        return episode_metrics(
            a["time"], a["hand_position"], a["center"], a["waypoint"], a["distance"], self.formation.edges,
            a["applied_input"], a["obstacle_clearance"], a["contact"], self.sim.params.control_dt,
            self.sim.obstacles.num_slots > 0, goal, wall_time, params,
        )

    def run(self, steps: int, history: History | None = None) -> History:
        """Run ``steps`` control periods, recording into ``history``."""
        history = history if history is not None else History()
        for _ in range(steps):
            self.step()
            self.record(history)
        return history


def edge_errors(hand_position: Array, distance: Array, edges: Array) -> Array:
    """|‖p_i − p_j‖ − d_ij| for (..., n, 3) positions and (..., l) distances, (..., l) [m]."""
    e = np.asarray(edges)
    return np.abs(np.linalg.norm(hand_position[..., e[:, 0], :] - hand_position[..., e[:, 1], :], axis=-1) - distance)


PolicyFactory = Callable[[Formation, int, float, tuple], FormationPolicy]


def run_scenario(scenario: "Scenario", make_policy: PolicyFactory, seeds: Sequence[int],
                 metric_params: MetricParams | None = None, progress: bool = False,
                 stop_at_goal: bool = False) -> tuple[list[dict], dict[str, Array]]:
    """Run one episode of ``scenario`` per seed, all seeds as one batch.

    Args:
        scenario: what to run.
        make_policy: ``(formation, num_scenes, control_dt, actuator_limits) -> policy``; a
            policy's ``planner_method`` attribute (``"sapf"``/``"apf"``), if any, selects the
            planner.
        seeds: one per scene.
        progress: show a tqdm progress bar (if tqdm is installed).
        stop_at_goal: end the batch early once every scene's HOV has reached the goal (goal
            routes only; checked every 100 steps), so that wall time measures the task.

    Returns:
        (metrics per seed with the DESIGN.md keys, the recorded (T, B, ...) arrays).
    """
    from .core.sim import Sim

    seeds = list(seeds)
    cfg = scenario.with_config()
    formation = cfg.build_formation()
    sim = Sim(len(seeds), cfg.initial_conditions(), cfg.sim, cfg.vehicle, scenario.obstacles_for(seeds))
    policy = make_policy(formation, len(seeds), cfg.sim.control_dt, cfg.sim.actuator_limits)
    planner = scenario.planner
    method = getattr(policy, "planner_method", None)
    if method is not None and method != planner.method:
        planner = dataclasses.replace(planner, method=method)
    rollout = Rollout(sim, formation, scenario.route, policy, planner, scenario.reconfig,
                      disturbances=scenario.disturbances)
    rollout.reset(seed=seeds)
    steps = int(round(scenario.duration / cfg.sim.control_dt))
    history = History()
    chunks = range(0, steps, 100)
    if progress:
        try:
            from tqdm import tqdm

            chunks = tqdm(chunks, desc=scenario.name, unit="x100 steps")
        except ImportError:
            pass
    mp = metric_params or MetricParams()
    goal_point = np.array(scenario.route.goal)
    wall = _time.perf_counter()
    for start in chunks:
        rollout.run(min(100, steps - start), history)
        if stop_at_goal and scenario.route.has_goal:
            reached = np.linalg.norm(sim.hand_position[:, formation.target_index] - goal_point, axis=-1) <= mp.goal_tolerance
            if np.all(reached):
                break
    wall = _time.perf_counter() - wall
    metrics = rollout.metrics(history, wall, metric_params)
    arrays = history.arrays()
    return metrics, arrays
