"""``EscortTask``: the escort task over a ``World`` of B scenes — what every environment front shares.

``EscortParallelEnv`` (PettingZoo, B = 1), ``EscortVecEnv`` (stable-baselines3, B scenes) and
the residual ``VecEnv`` of ``training/`` are thin views of this class: observations, rewards,
terminations, truncations, per-scene resets and episode metrics are computed here once, on
(B, A, ...) arrays, A being the agents of a scene (the escorts, plus the HOV when it is an
agent). The task holds no policy; the rules it applies are ``core.predicates``'.

Seeding: as ``World.reset`` — ``reset(seed=s)`` seeds scene b with s + b, so scene b of a batch
is the scene a single environment reset with seed s + b plays.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import gymnasium
import numpy as np

from ..core.control.velocity_loop import VelocityLoop
from ..core.renamed import AUTOPILOT_RESIDUAL, renamed_keywords
from ..core.rules.observation import ObservationLayout, global_state, neighbour_table, observe, state_size
from ..core.rules.predicates import hov_escorted, step_outcome
from ..core.rules.reward import agent_rewards
from ..world import World
from .history import History
from .spec import EscortSpec

Array = np.ndarray

__all__ = ["EscortTask", "StepResult", "TERMINATION_REASONS", "OBSERVATION_BOUND"]

#: Finite observation bounds far beyond any scene (the simulator keeps positions within ±1e6 m).
OBSERVATION_BOUND = 1.0e7

#: ``StepResult.reason`` codes (0: the episode goes on, or it was truncated).
TERMINATION_REASONS = (None, "collision", "goal", "formation_lost", "diverged")


@dataclasses.dataclass(eq=False)
class StepResult:
    """One step of B scenes. Arrays are (B, A, ...) per agent or (B,) per scene; ``observation``
    is None where the step was asked not to observe."""

    observation: Array | None
    reward: Array
    terminated: Array
    truncated: Array
    reward_terms: dict[str, Array]
    edge_error_max: Array
    tracking_error: Array
    contact: Array
    goal_reached: Array
    reason: Array


class EscortTask:
    """B scenes of the task ``spec`` (module docstring).

    Args:
        spec: the task.
        num_scenes: B.
        record_metrics: record every step for the episode metrics (off saves the recording).
    """

    def __init__(self, spec: EscortSpec, num_scenes: int, record_metrics: bool = True) -> None:
        if not isinstance(spec, EscortSpec):
            raise ValueError(f"spec must be an EscortSpec, got {type(spec).__name__}")
        self.spec = spec
        self.world = World(spec.scenario, num_scenes)
        self.num_scenes = B = self.world.num_scenes
        formation = self.world.formation
        n = formation.num_vehicles
        self.vehicles = spec.vehicles
        self.num_agents = len(self.vehicles)
        self.table = neighbour_table(formation.edges, n)
        self.layout = ObservationLayout(max_degree=self.table[0].shape[1], num_obstacles=spec.num_obstacles)
        # (A, l): 1 where edge l touches agent a's vehicle (the agent's own edge errors)
        self.incidence = np.any(formation.edges[None, :, :] == self.vehicles[:, None, None], axis=-1).astype(float)
        self.limits = np.array(spec.actuator_limits)
        bound = OBSERVATION_BOUND
        self.observation_space = gymnasium.spaces.Box(-bound, bound, (self.layout.size,), np.float32)
        self.action_space = gymnasium.spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.state_space = gymnasium.spaces.Box(-bound, bound, (state_size(n, len(formation.edges)),), np.float32)
        self.record_metrics = bool(record_metrics)
        #: the agents' inner loop in velocity mode (None in force mode)
        self.velocity_loop = None
        if spec.action_mode == "velocity":
            self.velocity_loop = VelocityLoop(spec.config.vehicle, self.limits, spec.max_speed, spec.velocity_gain)
        self.steps = np.zeros(B, dtype=np.int64)
        self.history = History()
        self._episode_start = np.zeros(B, dtype=np.int64)  # index into history where each episode began

    @property
    def max_cycles(self) -> int:
        return self.spec.max_cycles

    # ------------------------------------------------------------------ reset
    def reset(self, seed: int | Sequence[int] | None = None, mask: Array | None = None) -> Array:
        """Start new episodes in the scenes of ``mask`` (all by default); observations (B, A, size)."""
        full = np.ones(self.num_scenes, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        self.world.reset(seed=seed, mask=full)
        self.steps[full] = 0
        if self.record_metrics:
            first = int(self._episode_start.min()) if len(self.history) else 0
            if first > 0:  # keep only what an unfinished episode still needs
                self.history.drop_before(first)
                self._episode_start -= first
            self._episode_start[full] = len(self.history)
        return self.observe()

    # ------------------------------------------------------------------ views
    def observe(self, out: Array | None = None) -> Array:
        """Every agent's observation (B, A, size) float32 (``core.observation``); ``out``: a
        float32 (B, A, W ≥ size) C-contiguous array whose first ``size`` columns receive it."""
        w = self.world
        s, g = w.sim.state, w.guide
        position, velocity = w.measured
        # the agent's own attitude and body velocity as its AHRS and DVL give them (the truth
        # where ``disturbances.onboard`` is exact)
        pitch, yaw, body_velocity, trig = w.motion
        e_t, v_d = w.broadcast()
        return observe(
            self.vehicles,
            pitch,
            yaw,
            body_velocity,
            position,
            velocity,
            g.distance,
            g.distance_rate,
            e_t,
            v_d,
            self.table,
            w.sim.obstacles,
            s.time,
            self.layout,
            self.spec.sensor_range,
            w.received,
            trig,
            out,
        )

    def state(self) -> Array:
        """The centralised state (B, state_size) float32, positions relative to the HOV."""
        sim, g = self.world.sim, self.world.guide
        s = sim.state
        return global_state(
            s.pitch,
            s.yaw,
            s.body_velocity,
            sim.hand_position,
            sim.hand_velocity,
            g.waypoint,
            g.waypoint_velocity,
            g.distance,
            g.distance_rate,
        )

    def expert_input(self):
        """What an analytic controller of the agents' vehicles sees now (``World.expert_input``)."""
        return self.world.expert_input(self.spec.hov_is_agent)

    # ------------------------------------------------------------------ step
    @renamed_keywords(AUTOPILOT_RESIDUAL)
    def step(
        self,
        normalised: Array,
        autopilot_residual: bool = False,
        observe: bool = True,
        waypoint_gain: Array | None = None,
    ) -> StepResult:
        """One step with the agents' actions (B, A, 3) in [−1, 1] (already validated): one control
        period of τ̄ in force mode, ``decision_period`` periods of a held velocity command in
        velocity mode (``EscortSpec.action_mode``; ``_decide``).
        ``autopilot_residual`` (with ``hov_is_agent``): the HOV's action is added to its autopilot's
        τ̄ instead of replacing it (a residual agent; its control reward term sees the residual).
        ``observe=False``: the result's ``observation`` is None (a caller that holds its action
        over several periods asks ``observe()`` only where it needs one). ``waypoint_gain``
        (B,): a factor on the HOV autopilot's k_t for this period (``World.advance``); these two
        are force mode's."""
        if self.velocity_loop is not None:
            if autopilot_residual or waypoint_gain is not None:
                raise ValueError("autopilot_residual and waypoint_gain act on τ̄: they need action_mode='force'")
            return self._decide(normalised, observe)
        return self._tick(normalised, autopilot_residual, observe, waypoint_gain)

    def _velocity_command(self, action: Array) -> Array:
        """The velocity loop's normalised τ̄ (B, A, 3) for the held velocity actions, on what each
        agent's vehicle measures of itself now."""
        w, v = self.world, self.vehicles
        pitch, yaw, body_velocity, _ = w.motion
        return self.velocity_loop.command(action, pitch[:, v], yaw[:, v], body_velocity[:, v], w.measured[1][:, v])

    def _decide(self, action: Array, observe: bool) -> StepResult:
        """Velocity mode: ``decision_period`` control periods with the velocity ``action`` held.
        A scene's rewards are summed over the periods up to the one its episode ends in; that
        period's termination, truncation and reason are reported, and its other outcomes are the
        decision's (contact and goal at any period, the last edge and tracking errors). A scene
        whose episode ended within the decision is stepped on to the decision's end (at most
        ``decision_period`` − 1 periods, which its episode metrics include) and reset by the front."""
        B = self.num_scenes
        ended = np.zeros(B, dtype=bool)
        terminated, truncated = np.zeros(B, dtype=bool), np.zeros(B, dtype=bool)
        reason = np.zeros(B, dtype=np.int64)
        reward, terms, contact, reached, r = None, {}, None, None, None
        for _ in range(self.spec.decision_period):
            r = self._tick(self._velocity_command(action), False, False, None)
            live = ~ended
            gained = np.where(live[:, None], r.reward, 0.0)
            reward = gained if reward is None else reward + gained
            for key, value in r.reward_terms.items():
                part = np.where(live.reshape((B,) + (1,) * (value.ndim - 1)), value, 0.0)
                terms[key] = part if key not in terms else terms[key] + part
            contact = r.contact.copy() if contact is None else contact | (r.contact & live[:, None])
            reached = r.goal_reached.copy() if reached is None else reached | (r.goal_reached & live)
            now = live & (r.terminated | r.truncated)
            terminated[now], truncated[now], reason[now] = r.terminated[now], r.truncated[now], r.reason[now]
            ended |= now
            if ended.all():
                break
        return StepResult(
            observation=self.observe() if observe else None,
            reward=reward,
            terminated=terminated,
            truncated=truncated,
            reward_terms=terms,
            edge_error_max=r.edge_error_max,
            tracking_error=r.tracking_error,
            contact=contact,
            goal_reached=reached,
            reason=reason,
        )

    def _tick(
        self, normalised: Array, autopilot_residual: bool, observe: bool, waypoint_gain: Array | None
    ) -> StepResult:
        """One control period (``step`` in force mode)."""
        w, spec = self.world, self.spec
        w.advance(normalised * self.limits, spec.hov_is_agent, autopilot_residual and spec.hov_is_agent, waypoint_gain)
        self.steps += 1
        s, g = w.sim.state, w.guide
        p = w.sim.hand_position
        outcome = step_outcome(
            p,
            g.distance,
            w.formation.edges,
            g.waypoint,
            w.hov,
            w.goal,
            spec.scenario.route.goal_tolerance,
            s.obstacle_contact,
            s.vehicle_contact,
            self.vehicles,
        )
        edge_error, tracking, contact, reached = (
            outcome.edge_error,
            outcome.tracking_error,
            outcome.contact,
            outcome.goal_reached,
        )
        escorted = hov_escorted(p)
        if escorted is None:
            escorted = np.zeros(self.num_scenes, dtype=bool)
        rewards, terms = agent_rewards(
            spec.reward_weights, edge_error, self.incidence, tracking, normalised, contact, escorted
        )
        if self.record_metrics:
            self.history.record(w)
        worst_edge = outcome.worst_edge
        broken = worst_edge > spec.max_edge_error
        ends_by_contact = outcome.any_contact & spec.terminate_on_contact
        diverged = w.sim.diverged.copy()  # the simulator held these scenes still (Sim.ENVELOPE)
        terminated = ends_by_contact | reached | broken | diverged
        truncated = ~terminated & (self.steps >= spec.max_cycles)
        if terminated.any():
            reason = np.where(diverged, 4, np.where(ends_by_contact, 1, np.where(reached, 2, np.where(broken, 3, 0))))
        else:  # the common step: no episode ends, and four nested np.where cost more than the rest of this block
            reason = np.zeros(self.num_scenes, dtype=np.int64)
        return StepResult(
            observation=self.observe() if observe else None,
            reward=rewards,
            terminated=terminated,
            truncated=truncated,
            reward_terms=terms,
            edge_error_max=worst_edge,
            tracking_error=tracking,
            contact=contact,
            goal_reached=reached,
            reason=reason,
        )

    def episode_metrics(self, scenes: Sequence[int]) -> list[dict]:
        """The episode metrics (keys of ``core.metrics.METRIC_KEYS``, docs/equations.md §7) of the
        episodes of ``scenes`` up to now (needs ``record_metrics``)."""
        if not self.record_metrics:
            raise ValueError("episode metrics need record_metrics=True")
        return [self.history.scene(b, int(self._episode_start[b])).metrics(self.world, num_scenes=1)[0] for b in scenes]
