"""Guidance: route, waypoint planner and formation reconfiguration, stepped together.

Each control period ``Guidance.step`` moves the waypoint ``p_t`` (``planner``), updates the
formation scale ``s`` from the free space around it (affine reconfiguration, docs/equations.md §4) and
returns the desired distances ``d``, ``ḋ`` and ``d/dt(d ḋ)`` that the formation law needs,
as a ``GuidanceOutput``.

Routes: ``Route.goal(p)`` — a fixed goal; ``Route.spiral(...)`` — a moving reference point on
a descending helix, followed with its velocity as feed-forward.

Reconfiguration: the target scale is ``s* = clip((free − r_hull − clearance) / R, s_min, 1)``
with ``free`` the distance from the waypoint to the nearest obstacle surface, ``R`` the
nominal formation radius and ``clearance`` the gap the envelope should keep (it starts the
shrinking before the planner's repulsion, which acts within ρ0 of the envelope, has stopped
the waypoint in front of a passage); ``s`` follows ``s*`` through a critically damped second-order filter
(``s̈ = ω²(s* − s) − 2ω ṡ``, so ``s`` is C¹ and ``s̈`` is bounded), and never goes below
``s_min``, the scale at which every pair of vehicles is still ``2 r_hull + margin`` apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..compiled import elementwise as elementwise_kernels
from ..compiled import planning as planning_kernels
from ..compiled import route as route_kernels
from ..compiled.dispatch import accelerated
from ..control.formation import Formation, min_safe_scale
from ..physics.obstacles import ObstacleField
from ..validation import (
    MAX_ACCEL,
    MAX_ANGLE,
    MAX_COORDINATE,
    MAX_LENGTH,
    MAX_RATE,
    MAX_SPEED,
    MAX_TIME,
    coerce_fields,
    require_at_least,
    require_at_most,
    require_positive,
)
from .planner import Planner, PlannerParams

Array = np.ndarray

__all__ = ["Route", "ReconfigParams", "GuidanceOutput", "Guidance", "ExpertInput"]


@dataclass(frozen=True)
class Route:
    """Where the HOV goes.

    Attributes:
        kind: ``"goal"`` or ``"spiral"``.
        goal: fixed goal [m] (``goal``), unused for ``spiral``.
        center: helix axis (x, y) and start depth z [m] (``spiral``).
        radius: helix radius [m].
        angular_rate: ω [rad/s] of the helix.
        climb_rate: vertical speed [m/s] (negative descends).
        phase: initial angle [rad].
        ramp_time: the spiral's speed ramps smoothly from 0 over this time [s], so that the
            formation can form before it travels (0: full speed from the start).
        goal_tolerance: the HOV within this distance of ``goal`` has reached it [m] (``goal``
            routes; the one tolerance of the task's rule ``core.predicates.goal_reached``).
    """

    kind: str = "goal"
    goal: tuple[float, float, float] = (0.0, 0.0, 0.0)
    center: tuple[float, float, float] = (32.5, 32.5, 45.0)
    radius: float = 15.0
    angular_rate: float = 2 * np.pi / 100.0
    climb_rate: float = -0.165
    phase: float = 0.0
    ramp_time: float = 10.0
    goal_tolerance: float = 2.0

    def __post_init__(self) -> None:
        coerce_fields(self)
        if not (np.isfinite(self.goal_tolerance) and self.goal_tolerance > 0):
            raise ValueError(f"Route.goal_tolerance must be a positive distance [m], got {self.goal_tolerance!r}")
        if self.kind not in ("goal", "spiral"):
            raise ValueError(f"Route.kind must be 'goal' or 'spiral', got {self.kind!r}")
        for name in ("radius", "angular_rate", "climb_rate", "phase"):
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f"Route.{name} must be finite, got {getattr(self, name)!r}")
        if self.radius < 0 or not (np.isfinite(self.ramp_time) and self.ramp_time >= 0):
            raise ValueError(f"Route.radius and ramp_time must be >= 0, got {self.radius!r} m and {self.ramp_time!r} s")
        for name in ("goal", "center"):
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.shape != (3,) or not np.all(np.isfinite(arr)):
                raise ValueError(f"Route.{name} must be 3 finite numbers [m], got {getattr(self, name)!r}")
            object.__setattr__(self, name, tuple(float(x) for x in arr))
            require_at_most(self, name, MAX_COORDINATE, "m", "a route 100 km from the scene")
        require_at_most(self, "radius", MAX_LENGTH, "m", "a helix wider than the ocean is deep")
        require_at_most(self, "goal_tolerance", MAX_LENGTH, "m", "a goal reached from anywhere")
        require_at_most(self, "climb_rate", MAX_SPEED, "m/s", "faster than any vessel")
        require_at_most(self, "phase", MAX_ANGLE, "rad", "an angle that has lost its digits")
        require_at_most(self, "ramp_time", MAX_TIME, "s", "longer than any episode")
        # the helix's speed r ω and its centripetal acceleration r ω² (eq. of ``_reference``)
        if self.radius * abs(self.angular_rate) > MAX_SPEED:
            raise ValueError(
                f"Route.radius × angular_rate is the spiral's speed and must be at most {MAX_SPEED:g} m/s "
                f"(faster than any vessel), got {self.radius!r} m × {self.angular_rate!r} rad/s"
            )
        if self.radius * self.angular_rate**2 > MAX_ACCEL:
            raise ValueError(
                f"Route.radius × angular_rate² is the spiral's acceleration and must be at most "
                f"{MAX_ACCEL:g} m/s² (10 g), got {self.radius!r} m × ({self.angular_rate!r} rad/s)²"
            )
        require_at_most(self, "angular_rate", MAX_RATE, "rad/s", "beyond any thruster's response")

    def reference(self, t: Array) -> tuple[Array, Array, Array]:
        """Reference point, velocity and acceleration at times t (B,), each (B, 3)."""
        return self._reference(np.asarray(t, dtype=float))

    @accelerated(route_kernels.spiral_reference, eligible=lambda self, t: self.kind == "spiral" and t.ndim == 1)
    def _reference(self, t: Array) -> tuple[Array, Array, Array]:
        if self.kind == "goal":
            p = np.broadcast_to(np.array(self.goal), t.shape + (3,)).copy()
            return p, np.zeros_like(p), np.zeros_like(p)
        # progress σ(t) along the helix; its rate σ̇ rises as a smoothstep 3x² − 2x³ (x = t/t_r),
        # so that the reference acceleration is continuous: σ = t_r (x³ − x⁴/2), then t − t_r/2.
        tr = self.ramp_time
        if tr > 0:
            x = np.clip(t / tr, 0.0, 1.0)
            sigma = np.where(t < tr, tr * (x**3 - 0.5 * x**4), t - tr / 2)
            speed = 3 * x**2 - 2 * x**3
            ramp_accel = 6 * x * (1 - x) / tr
        else:
            sigma, speed, ramp_accel = t, np.ones_like(t), np.zeros_like(t)
        a = self.phase + self.angular_rate * sigma
        r, w = self.radius, self.angular_rate
        cx, cy, cz = self.center
        p = np.stack((cx + r * np.cos(a), cy + r * np.sin(a), cz + self.climb_rate * sigma), axis=-1)
        tangent = np.stack((-r * w * np.sin(a), r * w * np.cos(a), np.full_like(a, self.climb_rate)), axis=-1)
        normal = np.stack((-r * w**2 * np.cos(a), -r * w**2 * np.sin(a), np.zeros_like(a)), axis=-1)
        v = speed[..., None] * tangent
        acc = (speed**2)[..., None] * normal + ramp_accel[..., None] * tangent
        return p, v, acc

    @property
    def has_goal(self) -> bool:
        return self.kind == "goal"


@dataclass(frozen=True)
class ReconfigParams:
    """Formation scaling from free space.

    Attributes:
        enabled: scale the formation at all.
        margin: gap kept between any two hulls at the least scale [m].
        clearance: gap the scaled envelope should keep to the nearest obstacle [m].
        min_scale: floor on the scale [-] (raised to the pairwise-safety scale if needed).
        bandwidth: ω of the scale filter [rad/s].
    """

    enabled: bool = True
    margin: float = 1.0
    clearance: float = 3.0
    min_scale: float = 0.4
    bandwidth: float = 0.5

    def __post_init__(self) -> None:
        coerce_fields(self)
        require_positive(self, ("margin", "clearance", "min_scale", "bandwidth"))
        if self.min_scale > 1:
            raise ValueError(f"ReconfigParams.min_scale must be at most 1, got {self.min_scale!r}")
        for name in ("margin", "clearance"):
            require_at_most(self, name, MAX_LENGTH, "m", "a gap wider than the ocean is deep")
        require_at_least(self, "min_scale", 1e-3, "", "the formation's size divides by it")
        require_at_most(self, "bandwidth", MAX_RATE, "rad/s", "beyond any thruster's response")


@dataclass(eq=False)
class GuidanceOutput:
    """What the formation law and the HOV autopilot consume each control period.

    Attributes:
        waypoint, waypoint_velocity, waypoint_accel: p_t, v_t, v̇_t (B, 3).
        scale, scale_rate, scale_accel: s, ṡ, s̈ (B,).
        distance, distance_rate, dv_rate: d_ij, ḋ_ij and d/dt(d_ij ḋ_ij) (B, l).
        goal: the route's goal or current reference point (B, 3).
    """

    waypoint: Array
    waypoint_velocity: Array
    waypoint_accel: Array
    scale: Array
    scale_rate: Array
    scale_accel: Array
    distance: Array
    distance_rate: Array
    dv_rate: Array
    goal: Array


class Guidance:
    """Route + planner + reconfiguration for B scenes."""

    def __init__(
        self,
        formation: Formation,
        route: Route,
        planner: PlannerParams,
        reconfig: ReconfigParams,
        num_scenes: int,
        control_dt: float,
        hull_radius: float,
    ) -> None:
        self.formation = formation
        self.route = route
        self.reconfig = reconfig
        self.num_scenes = num_scenes
        self.control_dt = control_dt
        self.hull_radius = hull_radius
        self.planner = Planner(planner, num_scenes)
        self.nominal_radius = float(np.linalg.norm(formation.offsets, axis=-1).max())
        self.nominal_distances = formation.nominal_distances
        self.min_scale = max(reconfig.min_scale, min_safe_scale(formation.offsets, 2 * hull_radius + reconfig.margin))
        if self.min_scale > 1:
            raise ValueError(
                f"impossible formation: at scale 1 two vehicles of {formation.name!r} are closer than "
                f"2 × hull radius + margin = {2 * hull_radius + reconfig.margin:g} m"
            )
        self.scale = np.ones(num_scenes)
        self.scale_rate = np.zeros(num_scenes)
        self.scale_accel = np.zeros(num_scenes)
        self._last_reference: tuple[Array, tuple[Array, Array, Array]] | None = None

    def reference(self, time: Array) -> tuple[Array, Array, Array]:
        """The route's reference at ``time`` (B,), read-only; a step asks for the instant the
        previous step's output did, so the last answer is kept."""
        last = self._last_reference
        if last is not None and last[0].shape == np.shape(time):
            # a goal route's reference does not depend on time
            if self.route.kind == "goal" or bool((last[0] == time).all()):
                return last[1]
        out = self.route.reference(time)
        for a in out:
            a.setflags(write=False)
        self._last_reference = (np.array(time, dtype=float), out)
        return out

    def reset(self, position: Array, time: Array, mask: Array | None = None) -> GuidanceOutput:
        """Put the waypoint at ``position`` (B, 3) at rest (on a spiral: on the reference, moving)."""
        rows = np.ones(self.num_scenes, dtype=bool) if mask is None else np.asarray(mask)
        if self.route.kind == "spiral":
            p, v, _ = self.reference(time)
        else:
            p, v = np.asarray(position, dtype=float), np.zeros((self.num_scenes, 3))
        self.planner.reset(p, v, rows)
        self.scale[rows] = 1.0
        self.scale_rate[rows] = 0.0
        self.scale_accel[rows] = 0.0
        return self.output(time)

    def envelope(self) -> Array:
        """Formation envelope radius per scene (B,) [m]: s R + r_hull."""
        return self.scale * self.nominal_radius + self.hull_radius

    def _target_scale(self, obstacles: ObstacleField, time: Array) -> Array:
        if not self.reconfig.enabled or obstacles.num_slots == 0:
            return np.ones(self.num_scenes)
        free = obstacles.clearance(self.planner.state.position[:, None, :], time)[:, 0]
        target = (free - self.hull_radius - self.reconfig.clearance) / self.nominal_radius
        return np.minimum(np.maximum(target, self.min_scale), 1.0)  # np.clip's values, half its overhead

    def step(self, time: Array, obstacles: ObstacleField, mask: Array | None = None) -> GuidanceOutput:
        """Advance waypoint and scale by one control period; ``time`` is the current time (B,)."""
        dt = self.control_dt
        goal, ref_v, _ = self.reference(time)
        self.planner.step(goal, ref_v, obstacles, time, self.envelope(), dt, mask)
        target = self._target_scale(obstacles, time + dt)
        w = self.reconfig.bandwidth
        self.scale, self.scale_rate, self.scale_accel = scale_filter_step(
            self.scale, self.scale_rate, self.scale_accel, target, mask, w, dt, self.min_scale
        )
        return self.output(time + dt)

    def output(self, time: Array) -> GuidanceOutput:
        """The current guidance quantities (no state change)."""
        ps = self.planner.state
        d0 = self.nominal_distances
        # d = s d°, ḋ = ṡ d°, d/dt(d ḋ) = (ṡ² + s s̈) d°²  (A = s I, docs/equations.md §4)
        distance, distance_rate, dv_rate = scaled_distances(d0, self.scale, self.scale_rate, self.scale_accel)
        goal, _, _ = self.reference(time)
        return GuidanceOutput(
            waypoint=ps.position.copy(),
            waypoint_velocity=ps.velocity.copy(),
            waypoint_accel=ps.acceleration.copy(),
            scale=self.scale.copy(),
            scale_rate=self.scale_rate.copy(),
            scale_accel=self.scale_accel.copy(),
            distance=distance,
            distance_rate=distance_rate,
            dv_rate=dv_rate,
            goal=goal,
        )


@dataclass(eq=False)
class ExpertInput:
    """What the expert measures and is told, for B scenes of n vehicles.

    Attributes:
        pitch, yaw: (B, n) [rad].
        body_velocity: η (B, n, 3).
        hand_position: p (B, n, 3) [m]; only relative positions enter the law, plus the HOV's
            tracking error e_t = p_t − p_n (broadcast by the HOV).
        hand_velocity: ṗ (B, n, 3) [m/s].
        hand_length: the controller's (nominal) L (B, n) [m].
        waypoint, waypoint_velocity, waypoint_accel: p_t, v_t, v̇_t (B, 3).
        distance, distance_rate, dv_rate: d, ḋ, d/dt(d ḋ) (B, l).
        target_accel: the HOV's measured hand acceleration (B, 3) [m/s²] (its IMU, broadcast
            with e_t), or None; escorts use it as the feed-forward of the HOV's motion.
        message_age: how old each vehicle's data in this view is (B, n) [s] (0: fresh), or None
            when every datum is fresh (no acoustic link).
        attitude_trig: cos θ, sin θ, cos φ, sin φ of ``pitch`` and ``yaw`` (B, n, 4), when the
            simulator has them (``Sim.attitude_trig``), or None; it must match them.
    """

    pitch: Array
    yaw: Array
    body_velocity: Array
    hand_position: Array
    hand_velocity: Array
    hand_length: Array
    waypoint: Array
    waypoint_velocity: Array
    waypoint_accel: Array
    distance: Array
    distance_rate: Array
    dv_rate: Array
    target_accel: Array | None = None
    message_age: Array | None = None
    attitude_trig: Array | None = None


@accelerated(planning_kernels.scale_step)
def scale_filter_step(
    scale: Array,
    rate: Array,
    accel: Array,
    target: Array,
    rows: Array | None,
    bandwidth: float,
    dt: float,
    min_scale: float,
) -> tuple[Array, Array, Array]:
    """One period of the formation scale's critically damped second-order filter towards
    ``target`` (B,), floored at ``min_scale`` (its rate zeroed there when falling): the new
    (scale s, rate ṡ [1/s], acceleration s̈ [1/s²]), each (B,), for the scenes in ``rows`` (B,)
    bool (all when None); the others keep theirs."""
    w = bandwidth
    rows = np.ones(scale.shape[0], dtype=bool) if rows is None else np.asarray(rows)
    new_accel = w * w * (target - scale) - 2 * w * rate
    new_rate = rate + dt * new_accel
    new_scale = scale + dt * new_rate
    floor = new_scale < min_scale
    new_scale = np.where(floor, min_scale, new_scale)
    new_rate = np.where(floor & (new_rate < 0), 0.0, new_rate)
    return (
        np.where(rows, new_scale, scale),
        np.where(rows, new_rate, rate),
        np.where(rows, (new_rate - rate) / dt, accel),
    )


@accelerated(elementwise_kernels.scaled_distances, eligible=lambda nominal, *scale: np.ndim(nominal) == 1)
def scaled_distances(nominal: Array, scale: Array, rate: Array, accel: Array) -> tuple[Array, Array, Array]:
    """d = s d°, ḋ = ṡ d° and d/dt(d ḋ) = (ṡ² + s s̈) d°², each (B, l) [m, m/s, m²/s²], for the
    nominal distances d° (l,) [m] and the scale s, ṡ, s̈ (B,) (A = s I, docs/equations.md §4)."""
    s, sd, sdd = scale[:, None], rate[:, None], accel[:, None]
    return s * nominal, sd * nominal, (sd**2 + s * sdd) * nominal**2
