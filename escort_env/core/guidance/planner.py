"""Waypoint planners: traditional APF (eq. 11-14) and the safe APF (SAPF, eq. 20-30), batched.

The planner moves the waypoint ``p_t`` the HOV tracks. Its output is a velocity field
(docs/equations.md §5): ``v_cmd = v_ref + F_att + Σ F_rep (+ F_escape)``, saturated at ``max_speed``, then
smoothed by a first-order filter whose rate is bounded by ``max_accel``, so that ``p_t``,
``v_t`` and ``v̇_t`` are all continuous and bounded. ``v_ref`` is the velocity of a moving
reference (the spiral) or zero for a fixed goal.

Obstacle distances are taken against the formation's envelope, not the waypoint alone:
``d_o = sdf(p_t) − (s · R_formation + r_hull)``, with ``s`` the current formation scale.

Forces (all with units of velocity, m/s):

* attraction (eq. 20-21): ``−k_att (p − p_g)`` within ``ρ_g`` of the goal, ``−k_att ρ_g ê``
  beyond, with ``k_att = √(2 a_max ρ_g) / ρ_g`` (eq. 26): the far-field speed
  ``k_att ρ_g`` is the one that can stop within ``ρ_g`` at deceleration ``a_max``;
* APF repulsion (eq. 13-14): ``k_rep (1/d_o − 1/ρ0) / d_o² n̂`` for ``d_o ≤ ρ0``;
* SAPF repulsion (eq. 22-25): ``F_rep1 = k_rep (1/d_o − 1/ρ0) ĝ^h / d_o² n̂`` and
  ``F_rep2 = ½ k_rep (1/d_o − 1/ρ0)² h ĝ^(h−1) / ρ_g · ê_goal``, where ``ĝ = d_g / ρ_g`` is the
  goal distance in units of ρ_g (a rescaling of k_rep only, so that it keeps APF's units).

Repulsive gain (eq. 29-30, Widrow-Hoff): ``k ← clip(k + γ (d_safe − d_min), k_low, k_up)``
with ``d_min`` the least envelope clearance. The bounds follow from the two requirements
of docs/equations.md §5.4; with ``a(d) = (1/d − 1/ρ0) ĝ^h / d²`` the normal repulsion per unit gain and
``b(d) = ½ (1/d − 1/ρ0)² h ĝ^(h−1) / ρ_g`` the goalward part per unit gain:

* lower bound — at ``d_o = d_safe`` the repulsion alone pushes away from the obstacle at
  ``reverse_speed`` even when the goalward part points straight into it:
  ``k (a(d_safe) − b(d_safe)) ≥ v_rev`` ⇒ ``k_low = v_rev / (a − b)`` (``v_rev / a`` when
  ``a ≤ b``, which only happens near the goal, where GNWON is resolved by design);
* upper bound — at ``d_o = ρ0 − Δρ`` (just inside the influence radius) the waypoint still
  advances toward the goal at ``forward_speed`` when the obstacle is straight ahead:
  ``|F_att| − k a(ρ0 − Δρ) ≥ v_fwd`` ⇒ ``k_up = (|F_att| − v_fwd) / a(ρ0 − Δρ)``.

Where ``k_low > k_up`` safety wins and ``k = k_low``. For APF, ``h = 0`` and ``b = 0``. The
bounds are evaluated at ``max(d_g, ρ_g)``: within the goal zone the gain stays put and the
``ĝ^h`` factor lets the repulsion fade at the goal (a bound that followed ``ĝ → 0`` would
cancel it and bring GNWON back).

Local minima (beyond the paper): APF's forces cancel when an obstacle lies straight between
waypoint and goal. SAPF adds a tangential component (in the plane of the obstacle normal and
the goal direction, magnitude ``escape_gain · |F_rep1| · max(0, −ê_goal · n̂)``) that slides
the waypoint around such an obstacle, and counts stalls (speed below ``stall_speed`` for
``stall_time`` while away from the goal) in ``PlannerState.stalls``; a stall doubles the
tangential push until the waypoint moves again.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..compiled import planning as planning_kernels
from ..compiled.dispatch import accelerated
from ..physics.obstacles import ObstacleField
from ..validation import (
    MAX_ACCEL,
    MAX_GAIN,
    MAX_LENGTH,
    MAX_SPEED,
    MAX_TIME,
    MIN_LENGTH,
    coerce_fields,
    require_at_least,
    require_at_most,
    require_nonnegative,
    require_positive,
)

Array = np.ndarray

__all__ = ["PlannerParams", "PlannerState", "Planner", "attraction_gain", "repulsive_gain_bounds"]

METHODS = ("sapf", "apf")


@dataclass(frozen=True)
class PlannerParams:
    """Parameters of the waypoint planner.

    Attributes:
        method: ``"sapf"`` (eq. 20-30) or ``"apf"`` (eq. 11-14, the paper's RG-APF).
        max_speed: waypoint speed saturation [m/s].
        max_accel: a_max [m/s²] of eq. 26: sets k_att (the far-field speed can stop within ρ_g).
        accel_limit: bound on the waypoint's acceleration |v̇_t| [m/s²] (output smoothing);
            larger than a_max so that the waypoint can still back away from an obstacle.
        goal_radius: ρ_g [m], radius of the quadratic attraction zone.
        influence_radius: ρ0 [m], obstacle influence distance from the envelope.
        goal_exponent: h of eq. 22 (> 1: the repulsion vanishes at the goal).
        safe_distance: d_safe [m], the clearance the Widrow-Hoff rule aims at.
        reverse_speed: v_rev_max [m/s] of the lower gain bound.
        forward_speed: v_fwd_max [m/s] of the upper gain bound.
        band: Δρ [m] of the upper gain bound.
        k_rep_init: initial repulsive gain [m⁴/s in APF units].
        learning_rate: γ [gain per metre] of the Widrow-Hoff rule (eq. 29).
        response_time: time constant of the velocity smoothing [s].
        arrival_radius: within this distance of the goal a slow waypoint is arriving, not stalled,
            so the stall escape stays off [m] (whether the HOV reached the goal is the task's rule,
            ``Route.goal_tolerance``).
        escape_gain: tangential push around obstacles between waypoint and goal (SAPF).
        stall_speed: speed below which the waypoint counts as stalled [m/s].
        stall_time: how long a stall lasts before it is counted [s].
        lookahead: horizon [s] over which an approaching obstacle's motion shrinks d_o.
        min_distance: floor on d_o in the force laws [m] (keeps them finite on contact).
    """

    method: str = "sapf"
    max_speed: float = 1.0
    max_accel: float = 0.1
    accel_limit: float = 0.5
    goal_radius: float = 5.0
    influence_radius: float = 8.0
    goal_exponent: float = 2.0
    safe_distance: float = 2.0
    reverse_speed: float = 1.0
    forward_speed: float = 0.2
    band: float = 0.5
    k_rep_init: float = 1.0
    learning_rate: float = 0.5
    response_time: float = 1.0
    arrival_radius: float = 1.0
    escape_gain: float = 1.0
    stall_speed: float = 0.05
    stall_time: float = 3.0
    lookahead: float = 3.0
    min_distance: float = 0.2

    def __post_init__(self) -> None:
        coerce_fields(self)
        if self.method not in METHODS:
            raise ValueError(f"PlannerParams.method must be one of {METHODS}, got {self.method!r}")
        positive = (
            "max_speed",
            "max_accel",
            "accel_limit",
            "goal_radius",
            "influence_radius",
            "safe_distance",
            "reverse_speed",
            "response_time",
            "arrival_radius",
            "stall_time",
            "min_distance",
        )
        require_positive(self, positive)
        require_nonnegative(
            self,
            (
                "goal_exponent",
                "forward_speed",
                "band",
                "k_rep_init",
                "learning_rate",
                "escape_gain",
                "stall_speed",
                "lookahead",
            ),
        )
        limits = {
            MAX_SPEED: (
                "m/s",
                "faster than any vessel",
                ("max_speed", "reverse_speed", "forward_speed", "stall_speed"),
            ),
            MAX_ACCEL: ("m/s²", "10 g", ("max_accel", "accel_limit")),
            MAX_LENGTH: (
                "m",
                "wider than the ocean is deep",
                ("goal_radius", "influence_radius", "safe_distance", "band", "arrival_radius", "min_distance"),
            ),
            MAX_TIME: ("s", "longer than any episode", ("response_time", "stall_time", "lookahead")),
            MAX_GAIN: ("", "a gain that saturates on any error", ("k_rep_init", "learning_rate", "escape_gain")),
            # (ρ / ρ_g)^h of eq. 22, with ρ / ρ_g < 1e9 inside the bounds above: 1e9^16 = 1e144
            16.0: ("", "a power that overflows far from the goal", ("goal_exponent",)),
        }
        for bound, (unit, why, names) in limits.items():
            for name in names:
                require_at_most(self, name, bound, unit, why)
        for name in ("goal_radius", "min_distance"):  # eq. 26 and the force laws divide by them
            require_at_least(self, name, MIN_LENGTH, "m", "the force laws divide by it")
        if not self.safe_distance < self.influence_radius - self.band:
            raise ValueError("PlannerParams needs safe_distance < influence_radius - band")

    @property
    def attraction_gain(self) -> float:
        """k_att of eq. 26 [1/s]."""
        return attraction_gain(self.max_accel, self.goal_radius)

    @property
    def exponent(self) -> float:
        """h in effect: 0 for APF."""
        return self.goal_exponent if self.method == "sapf" else 0.0


def attraction_gain(max_accel: float, goal_radius: float) -> float:
    """k_att = √(2 a_max ρ_g) / ρ_g (eq. 26) [1/s]."""
    return float(np.sqrt(2.0 * max_accel * goal_radius) / goal_radius)


def _normal_per_gain(d: Array, rho0: float, goal_units: Array, h: float) -> Array:
    """a(d) = (1/d − 1/ρ0) ĝ^h / d²: normal repulsion per unit k_rep."""
    return (1.0 / d - 1.0 / rho0) * goal_units**h / d**2


def _goalward_per_gain(d: Array, rho0: float, goal_units: Array, h: float, rho_g: float) -> Array:
    """b(d) = ½ (1/d − 1/ρ0)² h ĝ^(h−1) / ρ_g: goalward SAPF repulsion per unit k_rep."""
    if h == 0:
        return np.zeros_like(goal_units)
    return 0.5 * (1.0 / d - 1.0 / rho0) ** 2 * h * goal_units ** (h - 1.0) / rho_g


def repulsive_gain_bounds(params: PlannerParams, goal_distance: Array) -> tuple[Array, Array]:
    """(k_low, k_up) of the Widrow-Hoff rule at the given goal distances [m] (see module doc)."""
    h = params.exponent
    rho0, rho_g = params.influence_radius, params.goal_radius
    # Evaluated no nearer than ρ_g: inside the goal zone the repulsion must be free to fade
    # (that is SAPF's answer to GNWON); a bound tracking ĝ → 0 would cancel the ĝ^h factor.
    g = np.maximum(np.asarray(goal_distance, dtype=float) / rho_g, 1.0)
    ds = params.safe_distance
    a_safe = _normal_per_gain(ds, rho0, g, h)
    b_safe = _goalward_per_gain(ds, rho0, g, h, rho_g)
    net = np.where(a_safe > b_safe, a_safe - b_safe, a_safe)
    k_low = params.reverse_speed / net
    edge = rho0 - params.band
    attract = params.attraction_gain * np.minimum(np.asarray(goal_distance, dtype=float), rho_g)
    k_up = np.maximum(attract - params.forward_speed, 0.0) / _normal_per_gain(edge, rho0, g, h)
    return k_low, np.maximum(k_up, k_low)


@dataclass(eq=False)
class PlannerState:
    """Per-scene planner state (B, ...)."""

    position: Array  # p_t (B, 3) [m]
    velocity: Array  # v_t (B, 3) [m/s]
    acceleration: Array  # v̇_t (B, 3) [m/s²]
    k_rep: Array  # (B,)
    stall_timer: Array  # (B,) [s]
    stalls: Array  # (B,) number of stalls detected
    escaping: Array  # (B,) bool

    def copy(self) -> "PlannerState":
        return PlannerState(**{k: np.array(v, copy=True) for k, v in self.__dict__.items()})


class Planner:
    """Batched APF/SAPF waypoint planner over B scenes."""

    def __init__(self, params: PlannerParams, num_scenes: int) -> None:
        self.params = params
        self.num_scenes = num_scenes
        self.state = PlannerState(
            position=np.zeros((num_scenes, 3)),
            velocity=np.zeros((num_scenes, 3)),
            acceleration=np.zeros((num_scenes, 3)),
            k_rep=np.full(num_scenes, params.k_rep_init),
            stall_timer=np.zeros(num_scenes),
            stalls=np.zeros(num_scenes, dtype=np.int64),
            escaping=np.zeros(num_scenes, dtype=bool),
        )

    def reset(self, position: Array, velocity: Array, mask: Array | None = None) -> None:
        """Place the waypoint of the scenes in ``mask`` (all by default)."""
        rows = slice(None) if mask is None else np.asarray(mask)
        s = self.state
        s.position[rows] = np.asarray(position, dtype=float)[rows] if np.ndim(position) == 2 else position
        s.velocity[rows] = np.asarray(velocity, dtype=float)[rows] if np.ndim(velocity) == 2 else velocity
        s.acceleration[rows] = 0.0
        s.k_rep[rows] = self.params.k_rep_init
        s.stall_timer[rows] = 0.0
        s.stalls[rows] = 0
        s.escaping[rows] = False

    def field(
        self,
        position: Array,
        goal: Array,
        reference_velocity: Array,
        obstacles: ObstacleField,
        time: Array,
        envelope: Array,
        velocity: Array | None = None,
    ) -> tuple[Array, Array]:
        """Commanded velocity v_cmd (B, 3) before smoothing, and the least envelope clearance (B,)."""
        p = self.params
        h = p.exponent
        to_goal = goal - position
        d_g = np.linalg.norm(to_goal, axis=-1)
        e_goal = to_goal / np.maximum(d_g, 1e-9)[:, None]
        k_att = p.attraction_gain
        # eq. 20-21 (SAPF: conic beyond ρ_g) and eq. 11-12 (APF: quadratic everywhere)
        if p.method == "sapf":
            f_att = k_att * np.minimum(d_g, p.goal_radius)[:, None] * e_goal
        else:
            f_att = k_att * to_goal
        v_cmd = reference_velocity + f_att
        if obstacles.num_slots == 0:
            return _saturate(v_cmd, p.max_speed), np.full(self.num_scenes, np.inf)
        sdf, normal = obstacles.signed_distance(position[:, None, :], time)
        sdf, normal = sdf[:, 0], normal[:, 0]  # (B, K), (B, K, 3)
        clearance = sdf - envelope[:, None]
        if p.lookahead > 0:
            v_own = np.zeros_like(position) if velocity is None else velocity
            rel = obstacles.velocities(time) - v_own[:, None, :]
            # n̂ points from the obstacle to the waypoint, so the gap shrinks at rel·n̂ = −d(gap)/dt
            closing = np.maximum(np.sum(rel * normal, axis=-1), 0.0)
            d_eff = clearance - p.lookahead * closing
        else:
            d_eff = clearance
        d = np.maximum(d_eff, p.min_distance)
        active = (d_eff <= p.influence_radius) & obstacles.active
        g_units = np.maximum(d_g / p.goal_radius, 1e-6)[:, None]
        k = self.state.k_rep[:, None]
        rep1 = np.where(active, k * _normal_per_gain(d, p.influence_radius, g_units, h), 0.0)  # (B, K)
        f_rep = np.sum(rep1[..., None] * normal, axis=1)
        if p.method == "sapf":
            rep2 = np.where(active, k * _goalward_per_gain(d, p.influence_radius, g_units, h, p.goal_radius), 0.0)
            f_rep = f_rep + np.sum(rep2, axis=1)[:, None] * e_goal
            if p.escape_gain > 0:
                f_rep = f_rep + self._escape(normal, e_goal, rep1)
        return _saturate(v_cmd + f_rep, p.max_speed), clearance.min(axis=1)

    def _escape(self, normal: Array, e_goal: Array, rep1: Array) -> Array:
        """Tangential slide around obstacles that stand between waypoint and goal, (B, 3)."""
        ahead = np.maximum(-np.sum(normal * e_goal[:, None, :], axis=-1), 0.0)  # (B, K)
        tangent = e_goal[:, None, :] - np.sum(e_goal[:, None, :] * normal, axis=-1, keepdims=True) * normal
        norm = np.linalg.norm(tangent, axis=-1, keepdims=True)
        # Dead ahead the tangent vanishes: pick a side that is the same every step (n̂ × z, else n̂ × x).
        fallback = np.cross(normal, np.array([0.0, 0.0, 1.0]))
        fallback_norm = np.linalg.norm(fallback, axis=-1, keepdims=True)
        fallback = np.where(fallback_norm > 1e-6, fallback, np.cross(normal, np.array([1.0, 0.0, 0.0])))
        fallback /= np.maximum(np.linalg.norm(fallback, axis=-1, keepdims=True), 1e-12)
        tangent = np.where(norm > 1e-3, tangent / np.maximum(norm, 1e-12), fallback)
        boost = np.where(self.state.escaping, 2.0, 1.0)[:, None]
        weight = self.params.escape_gain * rep1 * ahead
        return boost * np.sum(weight[..., None] * tangent, axis=1)

    def step(
        self,
        goal: Array,
        reference_velocity: Array,
        obstacles: ObstacleField,
        time: Array,
        envelope: Array,
        dt: float,
        mask: Array | None = None,
    ) -> PlannerState:
        """Advance the waypoint of every scene by dt; ``mask`` (B,) freezes the others.

        Args:
            goal: goal (or the moving reference point) per scene (B, 3) [m].
            reference_velocity: velocity of the reference (B, 3) [m/s], zero for a fixed goal.
            obstacles: the scenes' obstacles.
            time: per-scene time (B,) [s].
            envelope: formation envelope radius per scene (B,) [m].
            dt: control period [s].
        """
        self.state = self._advanced(goal, reference_velocity, obstacles, time, envelope, dt, mask)
        return self.state

    def _advanced_kernel(self, *args) -> PlannerState:
        return PlannerState(**planning_kernels.planner_step(self.params, self.state, *args))

    @accelerated(_advanced_kernel)
    def _advanced(
        self,
        goal: Array,
        reference_velocity: Array,
        obstacles: ObstacleField,
        time: Array,
        envelope: Array,
        dt: float,
        mask: Array | None,
    ) -> PlannerState:
        """The state ``step`` moves to (``step``'s arguments); the planner's own is not changed."""
        p = self.params
        s = self.state
        v_cmd, d_min = self.field(s.position, goal, reference_velocity, obstacles, time, envelope, s.velocity)
        accel = _saturate((v_cmd - s.velocity) / p.response_time, p.accel_limit)
        velocity = _saturate(s.velocity + dt * accel, p.max_speed)
        accel = (velocity - s.velocity) / dt
        position = s.position + dt * velocity
        # eq. 29-30: Widrow-Hoff on the least clearance, within the bounds of the requirements
        d_goal = np.linalg.norm(goal - s.position, axis=-1)
        k_low, k_up = repulsive_gain_bounds(p, d_goal)
        near = np.isfinite(d_min) & (d_min <= p.influence_radius)
        k_next = np.where(near, s.k_rep + p.learning_rate * (p.safe_distance - np.where(near, d_min, 0.0)), s.k_rep)
        k_rep = np.clip(k_next, k_low, k_up)
        speed = np.linalg.norm(velocity, axis=-1)
        away = d_goal > p.arrival_radius
        slow = (speed < p.stall_speed) & away & (np.linalg.norm(reference_velocity, axis=-1) < p.stall_speed)
        stall_timer = np.where(slow, s.stall_timer + dt, 0.0)
        new_stall = (stall_timer >= p.stall_time) & ~s.escaping
        escaping = (s.escaping | new_stall) & (speed < 4 * max(p.stall_speed, 1e-3)) | new_stall
        update = np.ones(self.num_scenes, dtype=bool) if mask is None else np.asarray(mask)
        sel = update[:, None]
        return PlannerState(
            position=np.where(sel, position, s.position),
            velocity=np.where(sel, velocity, s.velocity),
            acceleration=np.where(sel, accel, s.acceleration),
            k_rep=np.where(update, k_rep, s.k_rep),
            stall_timer=np.where(update, stall_timer, s.stall_timer),
            stalls=s.stalls + (new_stall & update),
            escaping=np.where(update, escaping, s.escaping),
        )


def _saturate(v: Array, limit: float) -> Array:
    """Scale vectors (..., 3) down to at most ``limit`` in norm."""
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    return v * np.minimum(1.0, limit / np.maximum(norm, 1e-12))
