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
from .core.disturbances import AcousticChannel, DisturbanceConfig
from .core.formation import Formation
from .core.guidance import ExpertInput, Guidance, GuidanceOutput, ReconfigParams, Route
from .core.metrics import MetricParams, episode_metrics
from .core.planner import PlannerParams
from .core.sim import Sim
from .core.target import TargetAutopilot, desired_velocity

if TYPE_CHECKING:
    from .scenarios import Scenario

Array = np.ndarray

__all__ = ["FormationPolicy", "Rollout", "History", "ReceiverViews", "PerReceiverPolicy", "run_scenario", "edge_errors"]


class FormationPolicy(Protocol):
    control_target: bool

    def reset(self, mask: Array | None = None) -> None: ...

    def act(self, obs: ExpertInput) -> Array: ...


@dataclass(eq=False)
class ReceiverViews:
    """Every controlled vehicle's own view of the scene behind the acoustic link.

    Attributes:
        input: an ``ExpertInput`` of B·R rows, row b·R + r being receiver r's view of scene b:
            its own measurements fresh, every other vehicle's hand position and velocity as last
            received, the position extrapolated to now by the message's age (dead reckoning:
            messages carry their send time), the waypoint as the HOV's (extrapolated) position
            plus its broadcast e_t.
            The formation schedule (d, ḋ), the waypoint's derivatives and the HOV's measured
            acceleration are not delayed (slowly varying; a simplification).
        complete: (B, R) whether receiver r has heard from every vehicle at least once; before
            that its view would need invented values, and ``PerReceiverPolicy`` leaves it idle.
    """

    input: ExpertInput
    complete: Array


class PerReceiverPolicy:
    """A centralised formation law run on board every controlled vehicle, on that vehicle's view.

    The RG-SAPF law couples all vehicles (R⁺ solves for the whole framework), so under delayed,
    lossy communication each vehicle runs its own copy on what it has received and applies its
    own row (``ReceiverViews``). ``policy`` must be built for B·R scenes; ``act`` returns
    (B, R, 3). A receiver whose view is not yet complete gets τ̄ = 0.
    """

    def __init__(self, policy: FormationPolicy, receivers: int) -> None:
        self.policy = policy
        self.receivers = int(receivers)
        self.control_target = policy.control_target

    def reset(self, mask: Array | None = None) -> None:
        self.policy.reset(None if mask is None else np.repeat(np.asarray(mask), self.receivers))

    def act(self, views: ReceiverViews) -> Array:
        if not isinstance(views, ReceiverViews):
            raise ValueError(f"PerReceiverPolicy acts on ReceiverViews (a Rollout with an acoustic link), got {type(views).__name__}")
        R = self.receivers
        tau = np.asarray(self.policy.act(views.input))
        own = tau.reshape(-1, R, R, 3)[:, np.arange(R), np.arange(R)]  # (B, R, 3)
        return np.where(views.complete[..., None], own, 0.0)

    @property
    def phi_hat(self) -> Array:
        phi = np.asarray(self.policy.phi_hat)
        R = self.receivers
        return phi.reshape(-1, R, R, phi.shape[-1])[:, np.arange(R), np.arange(R)]

    @property
    def gains(self):
        return getattr(self.policy, "gains", None)

    @property
    def planner_method(self):
        return getattr(self.policy, "planner_method", None)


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
        link = self.disturbances.acoustic
        self.channel = AcousticChannel(link) if link.active else None
        #: the sensors' reading of (hand position, hand velocity) this control tick
        self.measured: tuple[Array, Array] | None = None
        #: what every receiver holds after the acoustic channel this tick (``AcousticChannel``)
        self.received: tuple[Array, Array, Array] | None = None
        #: whether ``ReceiverViews`` extrapolate held messages to now (p + age · ṗ)
        self.extrapolate = True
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

    def reset(self, seed: int | Sequence[int] | None = None, mask: Array | None = None) -> None:
        """Reset the scenes of ``mask`` (all by default; seeded as ``Sim.reset``), their
        waypoints, every adaptive estimate and the acoustic channel; draw each scene's model
        mismatch from its own generator."""
        B = self.sim.num_scenes
        rows = np.ones(B, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        self.sim.reset(seed=seed, mask=None if mask is None else rows)
        mismatch = self.disturbances.mismatch
        if mismatch.active:
            for b in np.flatnonzero(rows):
                one = np.zeros(B, dtype=bool)
                one[b] = True
                drawn = [mismatch.draw(v, 1, self.sim.rng(b))[0] for v in self._nominal_vehicles]
                self.sim.set_vehicle_params(drawn, one)
        hov = self.formation.target_index
        self.guide = self.guidance.reset(self.sim.hand_position[:, hov], self.sim.state.time, rows)
        self.autopilot.reset(None if mask is None else rows)
        self.policy.reset(None if mask is None else rows)
        # NaN: not measured yet in that scene (the HOV's IMU needs one period)
        if self._hov_velocity is None or mask is None:
            self._hov_velocity = np.full((B, 3), np.nan)
            self._hov_accel = np.full((B, 3), np.nan)
        self._hov_velocity[rows] = np.nan
        self._hov_accel[rows] = np.nan
        if self.channel is not None:
            self.channel.reset(None if mask is None else rows)
        self._sense()

    def _sense(self) -> None:
        """One sensor reading and one acoustic exchange per control tick, shared by every
        consumer (the policy's input, the environments' observations)."""
        sim, g = self.sim, self.guide
        self.measured = self.noise.apply(sim.hand_position, sim.hand_velocity, [sim.rng(b) for b in range(sim.num_scenes)])
        self.received = None
        if self.channel is not None:
            position, velocity = self.measured
            e_t, v_d = self.broadcast()
            message = np.zeros(position.shape[:2] + (12,))
            message[..., 0:3], message[..., 3:6] = position, velocity
            hov = self.formation.target_index
            message[:, hov, 6:9], message[:, hov, 9:12] = e_t, v_d
            self.received = self.channel.transmit(message, [sim.rng(b) for b in range(sim.num_scenes)])

    def broadcast(self) -> tuple[Array, Array]:
        """The HOV's broadcast: tracking error e_t = p_t − p_n and desired velocity v_d (B, 3)."""
        sim, g, hov = self.sim, self.guide, self.formation.target_index
        p, p_dot = sim.hand_position[:, hov], sim.hand_velocity[:, hov]
        v_d, _ = desired_velocity(g.waypoint, g.waypoint_velocity, g.waypoint_accel, p, p_dot, self.autopilot.gains.k_t)
        return g.waypoint - p, v_d

    def expert_input(self) -> ExpertInput | ReceiverViews:
        """What the formation policy sees this tick: the measured state and the guidance; behind
        an acoustic link, every controlled vehicle's own view (``ReceiverViews``)."""
        fresh = self.measured_input()
        if self.received is None:
            return fresh
        return self._receiver_views(fresh)

    def measured_input(self) -> ExpertInput:
        """This tick's measurements of every vehicle, as if they were all in one place: what a
        centralised law would see without the acoustic link (a privileged teacher's input)."""
        s, g = self.sim.state, self.guide
        position, velocity = self.measured
        return ExpertInput(
            pitch=s.pitch, yaw=s.yaw, body_velocity=s.body_velocity, hand_position=position,
            hand_velocity=velocity, hand_length=self.sim.hand_length, waypoint=g.waypoint,
            waypoint_velocity=g.waypoint_velocity, waypoint_accel=g.waypoint_accel, distance=g.distance,
            distance_rate=g.distance_rate, dv_rate=g.dv_rate,
            target_accel=None if np.all(np.isnan(self._hov_accel)) else self._hov_accel,
        )

    def _receiver_views(self, fresh: ExpertInput) -> ReceiverViews:
        held, _, ever = self.received
        n, hov = self.sim.num_vehicles, self.formation.target_index
        R = n if self.policy.control_target else n - 1
        B = self.sim.num_scenes
        rcv = np.arange(R)
        view = held[:, rcv]  # (B, R, n, 12)

        def per_receiver(a: Array | None) -> Array | None:
            return None if a is None else np.repeat(a, R, axis=0)

        waypoint = view[:, :, hov, 0:3] + view[:, :, hov, 6:9]
        inp = dataclasses.replace(
            fresh,
            **{f.name: per_receiver(getattr(fresh, f.name)) for f in dataclasses.fields(fresh)},
        )
        position, velocity = view[..., 0:3], view[..., 3:6]
        if self.extrapolate:
            # dead reckoning: a held message's age is known (messages carry their send time)
            age = self.channel.age[:, rcv][..., None] * self.sim.params.control_dt
            position = position + age * velocity
            waypoint = waypoint + age[:, :, hov] * view[:, :, hov, 3:6]
        inp.hand_position = position.reshape(B * R, n, 3)
        inp.hand_velocity = velocity.reshape(B * R, n, 3)
        inp.waypoint = waypoint.reshape(B * R, 3)
        return ReceiverViews(input=inp, complete=np.all(ever[:, rcv], axis=-1))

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
        self._hov_accel = (velocity - self._hov_velocity) / sim.params.control_dt
        self._hov_velocity = velocity
        self._sense()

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

    def metrics(self, history: History, wall_time: float = 0.0, params: MetricParams | None = None,
                num_scenes: int | None = None) -> list[dict]:
        """Episode metrics of every scene recorded in ``history`` (the DESIGN.md keys);
        ``num_scenes``: how many scenes it holds (default: all of the batch)."""
        a = history.arrays()
        route = self.guidance.route
        count = self.sim.num_scenes if num_scenes is None else int(num_scenes)
        goal = np.broadcast_to(np.array(route.goal), (count, 3)) if route.has_goal else None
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
    if scenario.disturbances.acoustic.active:
        receivers = formation.num_vehicles if policy.control_target else formation.num_vehicles - 1
        policy = PerReceiverPolicy(make_policy(formation, len(seeds) * receivers, cfg.sim.control_dt,
                                               cfg.sim.actuator_limits), receivers)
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
