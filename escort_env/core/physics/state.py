"""What the simulator is made of: its parameters, how a scene starts, and the state it advances.

``SimParams`` and ``InitialConditions`` are frozen and validated on construction; ``SimState``
is the batch of B scenes × n vehicles that ``Sim.step`` replaces once per control period.
``normalize_attitude`` folds any attitude into the pitch envelope.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from ..compiled import elementwise as elementwise_kernels
from ..compiled.arrays import contiguous
from ..compiled.dispatch import accelerated
from ..validation import MAX_ANGLE, MAX_COORDINATE, MAX_SPEED, coerce_fields, require_at_most
from .obstacles import FAR_DISTANCE

Array = np.ndarray

__all__ = [
    "INTEGRATORS",
    "MAX_POSITION",
    "MAX_RATE",
    "SimParams",
    "InitialConditions",
    "SimState",
    "wrap_angle",
    "normalize_attitude",
]

INTEGRATORS = ("exact", "rk4", "semi_implicit")

#: |position| and |velocity| accepted by ``Sim.set_state`` [m, m/s or rad/s]: far beyond any
#: scene, small enough that squared distances cannot overflow.
MAX_POSITION = 1.0e6
#: the shortest control period [s]
MIN_CONTROL_DT = 1.0e-4
MAX_RATE = 1.0e3


@dataclass(frozen=True)
class SimParams:
    """Integration, actuation and safety parameters of the simulator.

    Attributes:
        control_dt: control period [s]; ``step`` holds τ̄ for this long.
        substeps: physics substeps per control period: the instants at which contacts are
            checked, and the steps of the substep integrators; the default 1 ms substep resolves
            the yaw channel's ≈ 40 ms time constant (I2 / D̄33, docs/equations.md §6.2).
        integrator: ``"exact"`` (default: the velocity dynamics and attitudes in closed form over
            the whole period, the position by 4-point Gauss-Legendre quadrature, ``core.exact``;
            a current field by the same rule along the path's Hermite interpolant; scenes whose
            pitch may reach the envelope within the period go substep by substep with the same
            closed form, and every scene falls back to RK4 substeps when the velocity dynamics
            are nonlinear — a pitch restoring moment, non-diagonal damping), ``"rk4"``
            (classical Runge-Kutta substeps) or ``"semi_implicit"`` (damping implicit,
            kinematics with the updated velocity; one evaluation per substep).
        actuator_limits: largest |surge force| [N], |pitch torque| [N·m], |yaw torque| [N·m].
        pitch_limit: pitch envelope [rad], below π/2 (80° by default: |1/cos θ| ≤ 5.8).
        pitch_restoring: hydrostatic restoring coefficient k [N·m] (weight × metacentric
            height BG); the moment is −k sin θ. 0 keeps the paper's model.
        collision_radius: radius of the sphere that stands for a vehicle's hull [m].
        current: default uniform ocean current [m/s] in the Earth frame.
    """

    control_dt: float = 0.01
    substeps: int = 10
    integrator: str = "exact"
    actuator_limits: tuple[float, float, float] = (200.0, 20.0, 5.0)
    pitch_limit: float = float(np.deg2rad(80.0))
    pitch_restoring: float = 0.0
    collision_radius: float = 0.5
    current: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        coerce_fields(self)
        if not (np.isfinite(self.control_dt) and self.control_dt > 0):
            raise ValueError(f"SimParams.control_dt must be a positive number of seconds, got {self.control_dt!r}")
        if isinstance(self.substeps, bool) or not isinstance(self.substeps, (int, np.integer)) or self.substeps < 1:
            raise ValueError(f"SimParams.substeps must be an integer >= 1, got {self.substeps!r}")
        if self.substeps > 10_000:
            raise ValueError(
                f"SimParams.substeps must be at most 10000 per control period (a 1 ms substep needs 10 at "
                f"10 ms), got {self.substeps!r}"
            )
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"SimParams.integrator must be one of {INTEGRATORS}, got {self.integrator!r}")
        limits = np.asarray(self.actuator_limits, dtype=float)
        if limits.shape != (3,) or not np.all(np.isfinite(limits)) or np.any(limits <= 0):
            raise ValueError(
                "SimParams.actuator_limits must be 3 finite positive numbers "
                f"(surge N, pitch N·m, yaw N·m), got {self.actuator_limits!r}"
            )
        object.__setattr__(self, "actuator_limits", tuple(float(x) for x in limits))
        require_at_most(self, "actuator_limits", 1.0e6, "N or N·m", "thrust no underwater vehicle has")
        require_at_most(self, "control_dt", 1.0, "s", "a controller that acts less than once a second")
        if self.control_dt < MIN_CONTROL_DT:
            raise ValueError(
                f"SimParams.control_dt must be at least {MIN_CONTROL_DT:g} s (no thruster follows a command that "
                f"changes faster than 10 kHz), got {self.control_dt!r}"
            )
        if not (0 < self.pitch_limit < np.pi / 2):
            raise ValueError(f"SimParams.pitch_limit must lie in (0, π/2) rad, got {self.pitch_limit!r}")
        if not (np.isfinite(self.pitch_restoring) and self.pitch_restoring >= 0):
            raise ValueError(f"SimParams.pitch_restoring must be finite and >= 0 N·m, got {self.pitch_restoring!r}")
        if not (np.isfinite(self.collision_radius) and self.collision_radius >= 0):
            raise ValueError(f"SimParams.collision_radius must be finite and >= 0 m, got {self.collision_radius!r}")
        current = np.asarray(self.current, dtype=float)
        if current.shape != (3,) or not np.all(np.isfinite(current)):
            raise ValueError(f"SimParams.current must be 3 finite numbers in m/s, got {self.current!r}")
        object.__setattr__(self, "current", tuple(float(x) for x in current))
        require_at_most(self, "current", 10.0, "m/s", "twice the strongest tidal race")
        # weight × metacentric height of a 1e9 kg vehicle: the bound on its masses and damping
        require_at_most(self, "pitch_restoring", 1.0e9, "N·m", "a vehicle heavier than a supertanker")

    @property
    def physics_dt(self) -> float:
        """Physics substep [s]."""
        return self.control_dt / self.substeps


@dataclass(frozen=True)
class InitialConditions:
    """How ``reset`` draws a scene's initial state (paper §5.1 by default).

    Attributes:
        hand_positions: desired initial hand positions, (n, 3) [m], absolute.
        position_noise: half-width of the uniform perturbation added to each coordinate
            [m] (the paper: ``rand(0, 1) − 0.5``, i.e. 0.5).
        attitude: ``"random"`` draws pitch and yaw uniformly in [0, 2π) as the paper does
            (pitch is then folded into the envelope, see ``normalize_attitude``);
            ``"aligned"`` starts level with yaw ``heading``.
        heading: initial yaw for ``"aligned"`` [rad].
        attitude_noise: half-width of a uniform perturbation of pitch and yaw for
            ``"aligned"`` [rad].
        initial_surge: initial surge speed v of each vehicle [m/s], n values or one.
    """

    hand_positions: tuple[tuple[float, float, float], ...]
    position_noise: float = 0.5
    attitude: str = "random"
    heading: float = 0.0
    attitude_noise: float = 0.0
    initial_surge: tuple[float, ...] | float = 0.0

    def __post_init__(self) -> None:
        coerce_fields(self)
        hp = np.asarray(self.hand_positions, dtype=float)
        if hp.ndim != 2 or hp.shape[1] != 3 or len(hp) < 1 or not np.all(np.isfinite(hp)):
            raise ValueError(f"InitialConditions.hand_positions must be finite (n, 3), got shape {hp.shape}")
        object.__setattr__(self, "hand_positions", tuple(tuple(float(x) for x in row) for row in hp))
        if self.attitude not in ("random", "aligned"):
            raise ValueError(f"InitialConditions.attitude must be 'random' or 'aligned', got {self.attitude!r}")
        for name in ("position_noise", "attitude_noise"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"InitialConditions.{name} must be finite and >= 0, got {value!r}")
        require_at_most(self, "position_noise", 1.0e3, "m", "vehicles scattered over kilometres")
        require_at_most(self, "hand_positions", MAX_COORDINATE, "m", "a vehicle 100 km from the scene")
        for name in ("heading", "attitude_noise"):
            require_at_most(self, name, MAX_ANGLE, "rad", "an angle that has lost its digits")
        surge = np.broadcast_to(np.asarray(self.initial_surge, dtype=float), (len(hp),))
        if not np.all(np.isfinite(surge)):
            raise ValueError("InitialConditions.initial_surge must be finite")
        object.__setattr__(self, "initial_surge", tuple(float(x) for x in surge))
        require_at_most(self, "initial_surge", MAX_SPEED, "m/s", "faster than any vessel")

    @property
    def num_vehicles(self) -> int:
        return len(self.hand_positions)


@dataclass(eq=False)
class SimState:
    """State of B scenes × n vehicles. Arrays are replaced, never mutated, by ``Sim.step``.

    Attributes:
        time: per-scene simulation time (B,) [s].
        steps: control steps since the scene's reset (B,).
        center: centres of mass (B, n, 3) [m].
        pitch, yaw: attitudes (B, n) [rad]; |pitch| ≤ pitch_limit, yaw in [−π, π).
        body_velocity: η = (v, w_θ, w_φ) (B, n, 3) [m/s, rad/s, rad/s].
        applied_input: τ̄ after saturation during the last step (B, n, 3).
        obstacle_contact: vehicle touched an obstacle during the last step (B, n).
        vehicle_contact: vehicle touched another vehicle during the last step (B, n).
        pitch_limited: the pitch envelope acted on the vehicle during the last step (B, n).
        obstacle_clearance: least hull-to-surface distance to any obstacle at the end of the
            last step (B, n) [m] (``FAR_DISTANCE`` without obstacles).
        collision_count: control steps with any contact since reset (B,).
    """

    time: Array
    steps: Array
    center: Array
    pitch: Array
    yaw: Array
    body_velocity: Array
    applied_input: Array
    obstacle_contact: Array
    vehicle_contact: Array
    pitch_limited: Array
    obstacle_clearance: Array
    collision_count: Array

    @classmethod
    def empty(cls, num_scenes: int, num_vehicles: int) -> "SimState":
        """B = ``num_scenes`` scenes of n = ``num_vehicles`` vehicles at rest at the origin, no contacts."""
        B, n = num_scenes, num_vehicles
        return cls(
            time=np.zeros(B),
            steps=np.zeros(B, dtype=np.int64),
            center=np.zeros((B, n, 3)),
            pitch=np.zeros((B, n)),
            yaw=np.zeros((B, n)),
            body_velocity=np.zeros((B, n, 3)),
            applied_input=np.zeros((B, n, 3)),
            obstacle_contact=np.zeros((B, n), dtype=bool),
            vehicle_contact=np.zeros((B, n), dtype=bool),
            pitch_limited=np.zeros((B, n), dtype=bool),
            obstacle_clearance=np.full((B, n), FAR_DISTANCE),
            collision_count=np.zeros(B, dtype=np.int64),
        )

    def copy(self) -> "SimState":
        return SimState(**{f.name: np.array(getattr(self, f.name), copy=True) for f in fields(self)})

    def scene(self, b: int) -> "SimState":
        """The state of scene b as a batch of one (copies)."""
        return SimState(**{f.name: np.array(getattr(self, f.name)[b : b + 1], copy=True) for f in fields(self)})


@accelerated(
    lambda angle: elementwise_kernels.wrap_angles(contiguous(angle)),  # (B, n): the same bits, one pass
    eligible=lambda angle: type(angle) is np.ndarray and angle.dtype == np.float64 and angle.ndim == 2,
)
def wrap_angle(angle: Array) -> Array:
    """Wrap to [−π, π)."""
    return (np.asarray(angle, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def normalize_attitude(pitch: Array, yaw: Array, pitch_rate: Array, pitch_limit: float) -> tuple[Array, Array, Array]:
    """Fold any attitude into the pitch envelope without changing the heading where possible.

    This model has no roll, so an attitude with |θ| > 90° (nose past vertical) points the
    same way as (π − θ, φ + π); the fold keeps the surge direction u(θ, φ) and its rate
    (w_θ changes sign). What is left beyond ``pitch_limit`` is clamped.

    Returns:
        (pitch, yaw, pitch_rate), pitch in [−pitch_limit, pitch_limit], yaw in [−π, π).
    """
    theta = wrap_angle(pitch)
    phi = np.asarray(yaw, dtype=float)
    w = np.asarray(pitch_rate, dtype=float)
    flip = np.abs(theta) > np.pi / 2
    theta = np.where(flip, np.sign(theta) * np.pi - theta, theta)
    phi = np.where(flip, phi + np.pi, phi)
    w = np.where(flip, -w, w)
    return np.clip(theta, -pitch_limit, pitch_limit), wrap_angle(phi), w
