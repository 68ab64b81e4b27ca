"""The batched simulator: B independent scenes of n vehicles each; the only place state advances.

``Sim.step(tau_bar)`` holds the body input ``τ̄`` (B, n, 3) over one control period
``SimParams.control_dt`` (zero-order hold) and integrates ``SimParams.substeps`` fixed physics
substeps of the vehicle model (eq. 3, ``dynamics``), with

* actuator saturation: each channel of ``τ̄`` is clipped to ``SimParams.actuator_limits``;
* a uniform ocean current per scene, added to the kinematics ``ċ`` (``Sim.current``);
* the pitch safeguard (MATH §6): a hydrostatic restoring moment ``−k sin θ`` (metacentric
  stability, ``SimParams.pitch_restoring``) and a hard pitch envelope ``|θ| ≤ pitch_limit``
  enforced by projection after every substep (pitch clamped, the outward pitch rate removed,
  which only takes kinetic energy out). The hand-point Jacobian has ``1/cos θ``, so the
  envelope is what keeps every controller's view of the vehicle finite;
* contact detection at every substep: a vehicle is a sphere of ``collision_radius`` about
  its centre of mass; contacts with obstacles and between vehicles are reported in the
  state (``SimState.obstacle_contact``, ``vehicle_contact``, ``collision_count``) — the
  simulator reports them and lets the fronts decide (terminate, penalise).

Vehicle n − 1 of every scene is the HOV by convention; the simulator treats all vehicles alike.

Seeding: ``reset(seed=s)`` with an int seeds scene b with ``s + b`` (the stable-baselines3
``VecEnv.seed`` convention), so scene b of a batch is the same scene as a single-scene run
reset with seed ``s + b``; a sequence gives one seed per scene; ``None`` draws the next
episode from each scene's own generator.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Sequence

import numpy as np

from .disturbances import CurrentField
from .exact import ResponseCoefficients, gauss_legendre, response_coefficients
from .dynamics import VehicleParams, hand_position, hand_velocity, heading, kinetic_energy
from .obstacles import FAR_DISTANCE, Obstacle, ObstacleField

Array = np.ndarray

__all__ = ["SimParams", "InitialConditions", "SimState", "Sim", "normalize_attitude", "INTEGRATORS"]

INTEGRATORS = ("exact", "rk4", "semi_implicit")

#: |position| and |velocity| accepted by ``Sim.set_state`` [m, m/s or rad/s]: far beyond any
#: scene, small enough that squared distances cannot overflow.
_MAX_POSITION = 1.0e6
_MAX_RATE = 1.0e3


@dataclass(frozen=True)
class SimParams:
    """Integration, actuation and safety parameters of the simulator.

    Attributes:
        control_dt: control period [s]; ``step`` holds τ̄ for this long.
        substeps: physics substeps per control period: the instants at which contacts are
            checked, and the steps of the substep integrators; the default 1 ms substep resolves
            the yaw channel's ≈ 40 ms time constant (I2 / D̄33, MATH §6).
        integrator: ``"exact"`` (default: the velocity dynamics and attitudes in closed form over
            the whole period, the position by 4-point Gauss-Legendre quadrature, ``core.exact``;
            a current field by the same rule along the path's Hermite interpolant; scenes whose pitch may reach the envelope
            within the period go substep by substep with the same closed form, and every scene
            falls back to RK4 substeps when the velocity dynamics are nonlinear — a pitch
            restoring moment, non-diagonal damping), ``"rk4"`` (classical
            Runge-Kutta substeps) or ``"semi_implicit"`` (damping implicit, kinematics with the
            updated velocity; one evaluation per substep).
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
        if not (np.isfinite(self.control_dt) and self.control_dt > 0):
            raise ValueError(f"SimParams.control_dt must be a positive number of seconds, got {self.control_dt!r}")
        if isinstance(self.substeps, bool) or not isinstance(self.substeps, (int, np.integer)) or self.substeps < 1:
            raise ValueError(f"SimParams.substeps must be an integer >= 1, got {self.substeps!r}")
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"SimParams.integrator must be one of {INTEGRATORS}, got {self.integrator!r}")
        limits = np.asarray(self.actuator_limits, dtype=float)
        if limits.shape != (3,) or not np.all(np.isfinite(limits)) or np.any(limits <= 0):
            raise ValueError(
                "SimParams.actuator_limits must be 3 finite positive numbers "
                f"(surge N, pitch N·m, yaw N·m), got {self.actuator_limits!r}"
            )
        object.__setattr__(self, "actuator_limits", tuple(float(x) for x in limits))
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
        surge = np.broadcast_to(np.asarray(self.initial_surge, dtype=float), (len(hp),))
        if not np.all(np.isfinite(surge)):
            raise ValueError("InitialConditions.initial_surge must be finite")
        object.__setattr__(self, "initial_surge", tuple(float(x) for x in surge))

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

    def copy(self) -> "SimState":
        return SimState(**{f.name: np.array(getattr(self, f.name), copy=True) for f in fields(self)})

    def scene(self, b: int) -> "SimState":
        """The state of scene b as a batch of one (copies)."""
        return SimState(**{f.name: np.array(getattr(self, f.name)[b : b + 1], copy=True) for f in fields(self)})


def _path_length(start: Array, points: list[Array]) -> Array:
    """Length of the polyline start → points[0] → … ((..., 3) each), shape (...) [m]: the
    chord sum the contact broad phase bounds distances with."""
    chords = [np.sqrt(np.sum((b - a) ** 2, axis=-1)) for a, b in zip([start] + points[:-1], points)]
    return np.sum(chords, axis=0)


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


class Sim:
    """B independent scenes of n vehicles, stepped together.

    Args:
        num_scenes: B.
        initial: how ``reset`` draws each scene (defines n).
        params: integration, actuation and safety parameters.
        vehicle: one ``VehicleParams`` for every vehicle, or a sequence of n.
        obstacles: obstacles shared by all scenes, or one list per scene.

    Per-vehicle rigid-body parameters live in ``inertia_diag`` (B, n, 3), ``damping``
    (B, n, 3, 3) and ``hand_length`` (B, n); ``set_vehicle_params`` changes them per scene
    (model mismatch).
    """

    def __init__(
        self,
        num_scenes: int,
        initial: InitialConditions,
        params: SimParams | None = None,
        vehicle: VehicleParams | Sequence[VehicleParams] | None = None,
        obstacles: Sequence[Obstacle] | Sequence[Sequence[Obstacle]] = (),
    ) -> None:
        if isinstance(num_scenes, bool) or not isinstance(num_scenes, (int, np.integer)) or num_scenes < 1:
            raise ValueError(f"num_scenes must be an integer >= 1, got {num_scenes!r}")
        if not isinstance(initial, InitialConditions):
            raise ValueError(f"initial must be InitialConditions, got {type(initial).__name__}")
        self.num_scenes = int(num_scenes)
        self.initial = initial
        self.num_vehicles = initial.num_vehicles
        self.params = params if params is not None else SimParams()
        B, n = self.num_scenes, self.num_vehicles
        self._limits = np.array(self.params.actuator_limits)
        self.set_current(np.broadcast_to(np.array(self.params.current), (B, 3)))
        self.current_field: CurrentField | None = None
        self.actuator_lag = 0.0
        self.set_obstacles(obstacles)
        self.inertia_diag = np.zeros((B, n, 3))
        self.damping = np.zeros((B, n, 3, 3))
        self.hand_length = np.zeros((B, n))
        self._params_version = 0
        self._exact_cache: dict = {}
        self.set_vehicle_params(vehicle if vehicle is not None else VehicleParams())
        self._pairs = np.triu_indices(n, k=1)
        self._rngs = [np.random.default_rng() for _ in range(B)]
        self.state = self._empty_state()
        self.reset()

    # ------------------------------------------------------------------ parameters
    def set_vehicle_params(
        self, vehicle: VehicleParams | Sequence[VehicleParams], mask: Array | None = None
    ) -> None:
        """Set rigid-body parameters: one for all vehicles, or n (one per vehicle).

        ``mask`` (B,) selects the scenes to change (all by default).
        """
        n = self.num_vehicles
        per_vehicle = [vehicle] * n if isinstance(vehicle, VehicleParams) else list(vehicle)
        if len(per_vehicle) != n or not all(isinstance(v, VehicleParams) for v in per_vehicle):
            raise ValueError(f"vehicle must be a VehicleParams or a sequence of {n} of them")
        rows = self._mask(mask)
        self.inertia_diag[rows] = np.stack([v.inertia_diag for v in per_vehicle])
        self.damping[rows] = np.stack([v.damping_matrix for v in per_vehicle])
        self.hand_length[rows] = np.array([v.hand_length for v in per_vehicle])
        self._refresh_implicit_matrices()

    def _refresh_implicit_matrices(self) -> None:
        # Derived from the parameters once, not at every substep: M̄⁻¹D̄ (with a fast path when
        # every D̄ is diagonal, the paper's case) and (M̄ + h D̄)⁻¹ for the semi-implicit substep.
        h = self.params.physics_dt
        self._params_version += 1
        self._damping_rate = self.damping / self.inertia_diag[..., None]
        off_diagonal = self.damping * (1.0 - np.eye(3))
        self._diagonal_damping = not np.any(off_diagonal)
        self._damping_rate_diag = np.diagonal(self._damping_rate, axis1=-2, axis2=-1).copy()
        system = self.damping * h + self.inertia_diag[..., None] * np.eye(3)
        self._implicit_inverse = np.linalg.inv(system)

    # ------------------------------------------------------------------ reset / state
    def _empty_state(self) -> SimState:
        B, n = self.num_scenes, self.num_vehicles
        return SimState(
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

    def _mask(self, mask: Array | None) -> Array:
        if mask is None:
            return np.arange(self.num_scenes)
        m = np.asarray(mask)
        if m.shape != (self.num_scenes,) or m.dtype != bool:
            raise ValueError(f"mask must be a boolean array of shape ({self.num_scenes},), got {m.shape} {m.dtype}")
        return np.flatnonzero(m)

    def _seed_scenes(self, seed: int | Sequence[int] | None, rows: Array) -> None:
        if seed is None:
            return
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [int(seed) + int(b) for b in rows]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_scenes:
                raise ValueError(f"seed must be an int or a sequence of {self.num_scenes} ints, got {len(seeds)}")
            seeds = [seeds[b] for b in rows]
        for b, s in zip(rows, seeds):
            self._rngs[b] = np.random.default_rng(s)

    def set_current(self, current: Array) -> None:
        """Set the uniform ocean current of every scene, (B, 3) or (3,) [m/s], Earth frame."""
        arr = np.broadcast_to(np.asarray(current, dtype=float), (self.num_scenes, 3))
        if not np.all(np.isfinite(arr)) or np.abs(arr).max(initial=0.0) > _MAX_RATE:
            raise ValueError(f"current must be finite and within ±{_MAX_RATE:g} m/s, shape (B, 3) or (3,)")
        self.current = arr.copy()
        self._has_current = bool(np.any(arr != 0.0))

    def set_obstacles(self, obstacles: Sequence[Obstacle] | Sequence[Sequence[Obstacle]]) -> None:
        """Replace the obstacles of every scene (one shared list, or one list per scene)."""
        self.obstacles = ObstacleField.build(obstacles, self.num_scenes)
        self._obstacle_speed_bound = self.obstacles.speed_bound()

    def set_current_field(self, field: CurrentField | None) -> None:
        """A position- and time-dependent current added to the uniform one (None: none)."""
        if field is not None and not isinstance(field, CurrentField):
            raise ValueError(f"expected a CurrentField or None, got {type(field).__name__}")
        self.current_field = None if field is None or field == CurrentField() else field

    def set_actuator_lag(self, lag: float) -> None:
        """First-order thruster lag [s]: the applied τ̄ follows the command with this time constant."""
        if not (np.isfinite(lag) and lag >= 0):
            raise ValueError(f"actuator lag must be a finite number of seconds >= 0, got {lag!r}")
        self.actuator_lag = float(lag)

    def rng(self, b: int) -> np.random.Generator:
        """Scene b's generator (reseeded by ``reset(seed=...)``); other modules draw from it."""
        return self._rngs[b]

    def reset(self, seed: int | Sequence[int] | None = None, mask: Array | None = None) -> SimState:
        """Draw new initial states for the scenes in ``mask`` (all by default)."""
        rows = self._mask(mask)
        self._seed_scenes(seed, rows)
        init = self.initial
        n = self.num_vehicles
        desired = np.asarray(init.hand_positions)
        noise = np.empty((len(rows), n, 3))
        pitch = np.empty((len(rows), n))
        yaw = np.empty((len(rows), n))
        for r, b in enumerate(rows):
            rng = self._rngs[b]
            noise[r] = rng.uniform(-init.position_noise, init.position_noise, size=(n, 3))
            if init.attitude == "random":
                angles = rng.uniform(0.0, 2.0 * np.pi, size=(n, 2))
            else:
                angles = np.array([0.0, init.heading]) + rng.uniform(-init.attitude_noise, init.attitude_noise, size=(n, 2))
            pitch[r], yaw[r] = angles[:, 0], angles[:, 1]
        eta = np.zeros((len(rows), n, 3))
        eta[..., 0] = np.asarray(init.initial_surge)
        pitch, yaw, eta[..., 1] = normalize_attitude(pitch, yaw, eta[..., 1], self.params.pitch_limit)
        hand = desired + noise
        center = hand - self.hand_length[rows][..., None] * heading(pitch, yaw)
        self._write_rows(rows, center=center, pitch=pitch, yaw=yaw, body_velocity=eta)
        return self.state

    def set_state(
        self,
        center: Array,
        pitch: Array,
        yaw: Array,
        body_velocity: Array,
        mask: Array | None = None,
        time: Array | float = 0.0,
    ) -> SimState:
        """Place the scenes of ``mask`` in a given state (for tests, replays and curricula).

        Arrays are (b, n, 3) / (b, n) for the b selected scenes. Any attitude is accepted and
        folded into the pitch envelope (``normalize_attitude``).
        """
        rows = self._mask(mask)
        n = self.num_vehicles
        shapes = {"center": (len(rows), n, 3), "pitch": (len(rows), n), "yaw": (len(rows), n), "body_velocity": (len(rows), n, 3)}
        values = {"center": center, "pitch": pitch, "yaw": yaw, "body_velocity": body_velocity}
        arrays = {}
        for name, shape in shapes.items():
            arr = np.asarray(values[name], dtype=float)
            if arr.shape != shape:
                raise ValueError(f"set_state: {name} must have shape {shape}, got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"set_state: {name} must be finite")
            arrays[name] = arr
        if np.abs(arrays["center"]).max(initial=0.0) > _MAX_POSITION:
            raise ValueError(f"set_state: positions must lie within ±{_MAX_POSITION:g} m")
        if np.abs(arrays["body_velocity"]).max(initial=0.0) > _MAX_RATE:
            raise ValueError(f"set_state: body velocities must lie within ±{_MAX_RATE:g} (m/s, rad/s)")
        eta = arrays["body_velocity"].copy()
        pitch, yaw, eta[..., 1] = normalize_attitude(arrays["pitch"], arrays["yaw"], eta[..., 1], self.params.pitch_limit)
        self._write_rows(rows, center=arrays["center"], pitch=pitch, yaw=yaw, body_velocity=eta, time=time)
        return self.state

    def _write_rows(self, rows: Array, center: Array, pitch: Array, yaw: Array, body_velocity: Array, time: Array | float = 0.0) -> None:
        s = self.state.copy()
        s.time[rows] = time
        s.steps[rows] = 0
        s.center[rows] = center
        s.pitch[rows] = pitch
        s.yaw[rows] = yaw
        s.body_velocity[rows] = body_velocity
        s.applied_input[rows] = 0.0
        s.pitch_limited[rows] = False
        s.collision_count[rows] = 0
        obstacle_contact, vehicle_contact, clearance = self._contacts(s.center, s.time)
        s.obstacle_contact[rows] = obstacle_contact[rows]
        s.vehicle_contact[rows] = vehicle_contact[rows]
        s.obstacle_clearance[rows] = clearance[rows]
        self.state = s

    # ------------------------------------------------------------------ derived quantities
    @property
    def hand_position(self) -> Array:
        """Hand points p = c + L u (eq. 5), (B, n, 3) [m]."""
        s = self.state
        return hand_position(s.center, s.pitch, s.yaw, self.hand_length)

    @property
    def hand_velocity(self) -> Array:
        """ṗ = T η + current (eq. 6 plus the drift of the water), (B, n, 3) [m/s]."""
        s = self.state
        return hand_velocity(s.pitch, s.yaw, s.body_velocity, self.hand_length) + self.water_velocity(s.center, s.time)

    def water_velocity(self, center: Array, time: Array) -> Array:
        """Current at the vehicles' centres (B, n, 3) [m/s]: the uniform part plus the field."""
        out = np.broadcast_to(self.current[:, None, :], center.shape)
        if self.current_field is not None:
            out = out + self.current_field.velocity(center, time)
        return out

    @property
    def kinetic_energy(self) -> Array:
        """½ ηᵀM̄η per vehicle (B, n) [J]."""
        return kinetic_energy(self.state.body_velocity, self.inertia_diag)

    # ------------------------------------------------------------------ stepping
    def validate_input(self, tau_bar: Array) -> Array:
        """Check τ̄: shape (B, n, 3), finite. Returns it as float64."""
        expected = (self.num_scenes, self.num_vehicles, 3)
        arr = np.asarray(tau_bar, dtype=float)
        if arr.shape != expected:
            raise ValueError(
                f"tau_bar must have shape {expected} (scenes, vehicles, [surge N, pitch N·m, yaw N·m]), got {arr.shape}"
            )
        if not np.all(np.isfinite(arr)):
            bad = np.argwhere(~np.isfinite(arr))[0].tolist()
            raise ValueError(f"tau_bar must be finite; found {arr[tuple(bad)]} at index {bad}")
        return arr

    # The integration state is packed in one (B, n, 8) array, [c (3), θ, φ, η (3)], so that a
    # Runge-Kutta stage is one array operation rather than one per field: at small B numpy's
    # per-call overhead, not arithmetic, is what the step costs.
    _C, _PITCH, _YAW, _ETA = slice(0, 3), 3, 4, slice(5, 8)

    def _derivative(self, x: Array, accel_input: Array, time: Array) -> Array:
        """ẋ of the packed state; ``accel_input`` is M̄⁻¹τ̄ (B, n, 3)."""
        out = np.empty_like(x)
        pitch, yaw = x[..., 3], x[..., 4]
        eta = x[..., 5:8]
        surge = eta[..., 0]
        horizontal = surge * np.cos(pitch)
        out[..., 0] = horizontal * np.cos(yaw)  # eq. 3a
        out[..., 1] = horizontal * np.sin(yaw)
        out[..., 2] = surge * np.sin(pitch)
        if self._has_current:
            out[..., 0:3] += self.current[:, None, :]
        if self.current_field is not None:
            out[..., 0:3] += self.current_field.velocity(x[..., 0:3], time)
        out[..., 3:5] = eta[..., 1:3]
        if self._diagonal_damping:
            out[..., 5:8] = accel_input - self._damping_rate_diag * eta  # eq. 3b
        else:
            D = self._damping_rate
            out[..., 5:8] = accel_input - (
                D[..., :, 0] * eta[..., 0, None] + D[..., :, 1] * eta[..., 1, None] + D[..., :, 2] * eta[..., 2, None]
            )
        if self.params.pitch_restoring > 0:
            out[..., 6] -= self.params.pitch_restoring * np.sin(pitch) / self.inertia_diag[..., 1]
        return out

    def _rk4(self, x: Array, accel: tuple[Array, Array, Array], h: float, time: Array) -> Array:
        """One RK4 substep; ``accel`` is M̄⁻¹τ̄ at the substep's start, middle and end."""
        k1 = self._derivative(x, accel[0], time)
        k2 = self._derivative(x + (0.5 * h) * k1, accel[1], time + 0.5 * h)
        k3 = self._derivative(x + (0.5 * h) * k2, accel[1], time + 0.5 * h)
        k4 = self._derivative(x + h * k3, accel[2], time + h)
        return x + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)

    def _semi_implicit(self, x: Array, accel: tuple[Array, Array, Array], h: float, time: Array) -> Array:
        # (M̄ + hD̄) η⁺ = M̄ η + h (τ̄ + τ_ext): damping implicit, unconditionally stable;
        # then the pose with the new velocity.
        rhs = self.inertia_diag * (x[..., 5:8] + h * accel[1])
        if self.params.pitch_restoring > 0:
            rhs[..., 1] -= h * self.params.pitch_restoring * np.sin(x[..., 3])
        inv = self._implicit_inverse
        out = np.empty_like(x)
        eta = out[..., 5:8]
        eta[...] = inv[..., :, 0] * rhs[..., 0, None] + inv[..., :, 1] * rhs[..., 1, None] + inv[..., :, 2] * rhs[..., 2, None]
        out[..., 3] = x[..., 3] + h * eta[..., 1]
        out[..., 4] = x[..., 4] + h * eta[..., 2]
        horizontal = eta[..., 0] * np.cos(out[..., 3])
        out[..., 0] = x[..., 0] + h * horizontal * np.cos(out[..., 4])
        out[..., 1] = x[..., 1] + h * horizontal * np.sin(out[..., 4])
        out[..., 2] = x[..., 2] + h * eta[..., 0] * np.sin(out[..., 3])
        if self._has_current:
            out[..., 0:3] += h * self.current[:, None, :]
        if self.current_field is not None:
            out[..., 0:3] += h * self.current_field.velocity(x[..., 0:3], time)
        return out

    def _applied_at(self, tau: Array, applied0: Array, offset: float) -> Array:
        """τ̄ actually applied ``offset`` seconds into the step: exact first-order lag, or τ̄."""
        if self.actuator_lag > 0:
            return tau + (applied0 - tau) * np.exp(-offset / self.actuator_lag)
        return tau

    def _substep_path(self, tau: Array, applied0: Array) -> tuple[Array, Array, list[Array]]:
        """RK4 or semi-implicit substeps for every scene: end state (B, n, 8), pitch-limited
        flags (B, n) and the centres at every substep instant."""
        s = self.state
        h = self.params.physics_dt
        advance = self._semi_implicit if self.params.integrator == "semi_implicit" else self._rk4
        x = np.concatenate((s.center, s.pitch[..., None], s.yaw[..., None], s.body_velocity), axis=-1)
        limited = np.zeros(x.shape[:2], dtype=bool)
        centers = []
        for k in range(self.params.substeps):
            accel = tuple(self._applied_at(tau, applied0, (k + f) * h) / self.inertia_diag for f in (0.0, 0.5, 1.0))
            x = advance(x, accel, h, s.time + k * h)
            limited |= self._project_pitch(x)
            centers.append(x[..., 0:3])
        return x, limited, centers

    # ------------------------------------------------------------------ exact integrator
    #: Gauss-Legendre points for the position integral of the exact path: per control period,
    #: and per substep where the pitch envelope makes the motion piecewise.
    _QUADRATURE = 4
    _SUBSTEP_QUADRATURE = 2

    def _exact_applicable(self) -> bool:
        """The closed form needs linear velocity dynamics (diagonal damping, no restoring moment)."""
        return self.params.integrator == "exact" and self._diagonal_damping and self.params.pitch_restoring == 0.0

    def _exact_coefficients(self, length: float, order: int) -> tuple[ResponseCoefficients, Array]:
        # Cached per parameter set: the closed form's coefficients at the quadrature nodes and
        # the interval's end depend only on the damping rates, the lag and the interval.
        key = (self.actuator_lag, self._params_version, length, order)
        cached = self._exact_cache.get((length, order))
        if cached is None or cached[0] != key:
            nodes, weights = gauss_legendre(order, length)
            coeffs = response_coefficients(self._damping_rate_diag, self.actuator_lag, np.append(nodes, length))
            cached = self._exact_cache[(length, order)] = (key, coeffs, weights)
        return cached[1], cached[2]

    @staticmethod
    def _exact_rates(c: ResponseCoefficients, rows: Array | slice, a_c: Array, a_0: Array, eta0: Array) -> tuple[Array, Array]:
        """η at the instants (b, n, 3, G) and the pitch/yaw increments (b, n, 2, G)."""
        eta = eta0[..., None] * c.decay[rows] + a_c[..., None] * c.p1[rows]
        angle = eta0[..., 1:3, None] * c.p1[rows, :, 1:3] + a_c[..., 1:3, None] * c.p2[rows, :, 1:3]
        if c.r is not None:
            gap = (a_0 - a_c)[..., None]
            eta = eta + gap * c.r[rows]
            angle = angle + gap[..., 1:3, :] * c.big_r[rows, :, 1:3]
        return eta, angle

    @staticmethod
    def _kinematics(pitch: Array, yaw: Array, eta: Array, angle: Array, weights: Array) -> Array:
        """Weighted samples of ċ − current (eq. 3a) at the nodes: (b, n, G, 3) [m]."""
        th = pitch[..., None] + angle[..., 0, :]
        ps = yaw[..., None] + angle[..., 1, :]
        weighted_surge = eta[..., 0, :] * weights
        horizontal = weighted_surge * np.cos(th)
        return np.stack((horizontal * np.cos(ps), horizontal * np.sin(ps), weighted_surge * np.sin(th)), axis=-1)

    def _exact_interval(self, c: ResponseCoefficients, weights: Array, rows: Array | slice, center: Array, pitch: Array,
                        yaw: Array, eta0: Array, a_c: Array, a_0: Array, length: float, time: Array,
                        coarse_field: bool = False, uniform: Array | None = None):
        """(center, pitch, yaw, η, field) after one interval of the closed form (eq. 3 under a
        held τ̄). A current field is integrated by the same Gauss rule, sampled along the cubic
        Hermite interpolant of the path between the start and the predicted end (error O(T⁴));
        ``field`` is then the field's sampled speed bound (b, n) and mean velocity (b, n, 3).
        ``coarse_field``: the trapezoidal rule from the start to the predicted end instead (for
        1 ms substeps, where its O(h³) error per substep is below 1e-9 m)."""
        G = len(weights)
        rates, angle = self._exact_rates(c, rows, a_c, a_0, eta0)
        start = center
        center = center + self._kinematics(pitch, yaw, rates[..., :G], angle[..., :G], weights).sum(axis=-2)
        if uniform is None and self._has_current:
            uniform = self.current[rows, None, :]
        if uniform is not None:
            center = center + uniform * length
        end_pitch, end_yaw, end_eta = pitch + angle[..., 0, G], yaw + angle[..., 1, G], rates[..., G]
        field = None
        if self.current_field is not None and coarse_field:
            v0 = self.current_field.velocity(start, time)
            mean = 0.5 * (v0 + self.current_field.velocity(center + v0 * length, time + length))
            center = center + mean * length
            field = (np.sqrt(np.sum(mean * mean, axis=-1)), mean)
        elif self.current_field is not None:
            f = self.current_field
            uniform = 0.0 if uniform is None else uniform
            field_start = f.velocity(start, time)
            v_start = eta0[..., 0, None] * heading(pitch, yaw) + uniform + field_start
            own_end = end_eta[..., 0, None] * heading(end_pitch, end_yaw) + uniform
            mean = field_start
            for _ in range(2):  # predictor, then one corrector: the end's error drops to O(T³)
                predicted = center + mean * length
                v_end = own_end + f.velocity(predicted, time + length)
                samples = []
                for x in c.instants[:G] / length:
                    h00, h10, h01, h11 = 2 * x**3 - 3 * x**2 + 1, x**3 - 2 * x**2 + x, -2 * x**3 + 3 * x**2, x**3 - x**2
                    on_path = h00 * start + h10 * length * v_start + h01 * predicted + h11 * length * v_end
                    samples.append(f.velocity(on_path, time + x * length))
                mean = sum(w * v for w, v in zip(weights, samples)) / length
            center = center + mean * length
            field = (np.max([np.linalg.norm(v, axis=-1) for v in samples], axis=0), mean)
        return center, end_pitch, end_yaw, end_eta, field

    def _rate_bound(self, a_c: Array, a_0: Array, eta0: Array) -> Array:
        """max over the period of |η| per channel (b, n, 3): η stays in the hull of η₀ and a/d
        (the applied input moves monotonically from a₀ to a_c)."""
        d = self._damping_rate_diag
        T = self.params.control_dt
        demand = np.maximum(np.abs(a_c), np.abs(a_0))
        damped = d > 0
        hull = np.maximum(np.abs(eta0), demand / np.where(damped, d, 1.0))
        # and d|η|/dt ≤ |a|: the hull is loose when the terminal speed a/d is far away
        return np.minimum(np.where(damped, hull, np.inf), np.abs(eta0) + T * demand)

    def _exact_centers_at(self, a_c: Array, a_0: Array, field, instants: Array) -> list[Array]:
        """Centres of every scene at the given instants of the period (for contact checks), composite Gauss."""
        s = self.state
        nodes, weights = gauss_legendre(self._SUBSTEP_QUADRATURE, 1.0)
        starts = np.concatenate(([0.0], instants[:-1]))
        lengths = instants - starts
        points = (starts[:, None] + lengths[:, None] * nodes).ravel()
        coeffs = response_coefficients(self._damping_rate_diag, self.actuator_lag, points)
        eta, angle = self._exact_rates(coeffs, slice(None), a_c, a_0, s.body_velocity)
        samples = self._kinematics(s.pitch, s.yaw, eta, angle, (lengths[:, None] * weights).ravel())
        steps = samples.reshape(*samples.shape[:2], len(instants), len(nodes), 3).sum(axis=-2)
        current = self.current[:, None, :] if self._has_current else 0.0
        path = s.center[..., None, :] + np.cumsum(steps, axis=-2)
        out = [path[..., k, :] + current * instants[k] for k in range(len(instants))]
        if field is not None:  # the field's mean velocity over the period (contact checks only)
            out = [c + field[1] * t for c, t in zip(out, instants)]
        return out

    def _exact_substeps(self, vehicles: Array, tau: Array, applied0: Array) -> tuple[Array, Array, list[Array]]:
        """The closed form substep by substep, with the pitch envelope projected after each (the
        envelope makes the motion piecewise), for the vehicles of the (B, n) mask ``vehicles``
        only: each is treated as a scene of one, so its neighbours keep the one-period closed
        form. ``tau`` and ``applied0`` are (B, n, 3); returns the end state (k, 8), pitch-limited
        flags (k,) and the centres (k, 3) at every substep instant."""
        s = self.state
        h = self.params.physics_dt
        full, weights = self._exact_coefficients(h, self._SUBSTEP_QUADRATURE)

        def pick(a: Array | None) -> Array | None:  # (B, n, ...) → (k, 1, ...)
            return None if a is None else a[vehicles][:, None]

        coeffs = ResponseCoefficients(instants=full.instants, decay=pick(full.decay), p1=pick(full.p1), p2=pick(full.p2),
                                      r=pick(full.r), big_r=pick(full.big_r))
        inertia = pick(self.inertia_diag)
        tau, applied0 = pick(tau), pick(applied0)
        center, pitch, yaw, eta = pick(s.center), pick(s.pitch), pick(s.yaw), pick(s.body_velocity)
        uniform = pick(np.broadcast_to(self.current[:, None, :], s.center.shape)) if self._has_current else None
        t0 = np.broadcast_to(s.time[:, None], s.pitch.shape)[vehicles]
        limit = self.params.pitch_limit
        limited = np.zeros(pitch.shape, dtype=bool)
        a_c = tau / inertia
        centers = []
        for k in range(self.params.substeps):
            a_0 = self._applied_at(tau, applied0, k * h) / inertia
            center, pitch, yaw, eta, _ = self._exact_interval(coeffs, weights, slice(None), center, pitch, yaw, eta, a_c,
                                                              a_0, h, t0 + k * h, coarse_field=True, uniform=uniform)
            pitch, rate, over = self._pitch_envelope(pitch, eta[..., 1])
            if np.any(over):
                eta = np.concatenate((eta[..., :1], rate[..., None], eta[..., 2:]), axis=-1)
                limited |= over
            centers.append(center[:, 0])
        x = np.concatenate((center, pitch[..., None], yaw[..., None], eta), axis=-1)[:, 0]
        return x, limited[:, 0], centers

    def _project_pitch(self, x: Array) -> Array:
        """Enforce |θ| ≤ pitch_limit on a packed state in place; returns where it acted (B, n)."""
        x[..., 3], x[..., 6], over = self._pitch_envelope(x[..., 3], x[..., 6])
        return over

    def _pitch_envelope(self, pitch: Array, pitch_rate: Array) -> tuple[Array, Array, Array]:
        """(pitch clamped to ±pitch_limit, pitch rate without its outward part where clamped,
        where the envelope acted): the projection applied after every substep."""
        limit = self.params.pitch_limit
        over = np.abs(pitch) > limit
        if not np.any(over):
            return pitch, pitch_rate, over
        outward = over & (pitch_rate * pitch > 0)
        return np.clip(pitch, -limit, limit), np.where(outward, 0.0, pitch_rate), over

    def _contacts(self, center: Array, time: Array) -> tuple[Array, Array, Array]:
        """Obstacle contact (B, n), vehicle contact (B, n) and obstacle clearance (B, n)."""
        obstacle_contact, clearance = self._obstacle_clearance(center, time)
        vehicle_contact, _ = self._vehicle_gaps(center)
        return obstacle_contact, vehicle_contact, clearance

    def _obstacle_clearance(self, center: Array, time: Array) -> tuple[Array, Array]:
        if not self.obstacles.num_slots:
            clearance = np.full((self.num_scenes, self.num_vehicles), FAR_DISTANCE)
            return np.zeros(clearance.shape, dtype=bool), clearance
        distance, _ = self.obstacles.signed_distance(center, time)
        clearance = distance.min(axis=-1) - self.params.collision_radius
        return clearance < 0.0, clearance

    def _vehicle_gaps(self, center: Array) -> tuple[Array, Array]:
        """Vehicle contact (B, n) and hull-to-hull gap of every pair (B, P) [m]."""
        i, j = self._pairs
        B, n = self.num_scenes, self.num_vehicles
        hit = np.zeros((B, n), dtype=bool)
        if not len(i):
            return hit, np.zeros((B, 0))
        d = center[:, i, :] - center[:, j, :]
        gap = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2 + d[..., 2] ** 2) - 2.0 * self.params.collision_radius
        close = gap < 0.0
        if np.any(close):
            rows, pairs = np.nonzero(close)
            hit[rows, i[pairs]] = True
            hit[rows, j[pairs]] = True
        return hit, gap

    def _contacts_during_step(self, end: Array, travel: Array, intermediate) -> tuple[Array, Array, Array]:
        """Contacts at every substep instant, checked exactly only where one is possible.

        Signed distances are 1-Lipschitz, so at any instant of the step a vehicle's clearance is
        at least its clearance at the end minus the path length ``travel`` (B, n) it covered in
        the step (plus what the obstacle moved). Where that bound stays positive no contact can
        have happened and the per-substep queries are skipped; elsewhere ``intermediate()``
        gives the centres at the earlier substep instants and they are all checked.
        """
        time = self.state.time + self.params.control_dt
        obstacle_contact, clearance = self._obstacle_clearance(end, time)
        vehicle_contact, gap = self._vehicle_gaps(end)
        K = self.params.substeps
        if K == 1:
            return obstacle_contact, vehicle_contact, clearance
        obstacle_travel = self._obstacle_speed_bound * self.params.control_dt
        near_obstacle = np.any(clearance - travel - obstacle_travel[:, None] <= 0.0)
        i, j = self._pairs
        near_vehicle = len(i) and np.any(gap - travel[:, i] - travel[:, j] <= 0.0)
        if near_obstacle or near_vehicle:
            h = self.params.physics_dt
            for k, center in enumerate(intermediate()):
                if near_obstacle:
                    obstacle_contact |= self._obstacle_clearance(center, self.state.time + (k + 1) * h)[0]
                if near_vehicle:
                    vehicle_contact |= self._vehicle_gaps(center)[0]
        return obstacle_contact, vehicle_contact, clearance

    def step(self, tau_bar: Array) -> SimState:
        """Advance every scene by one control period under the held input ``tau_bar`` (B, n, 3)."""
        tau = np.clip(self.validate_input(tau_bar), -self._limits, self._limits)
        s = self.state
        T = self.params.control_dt
        K = self.params.substeps
        applied0 = s.applied_input if self.actuator_lag > 0 else tau
        inertia = self.inertia_diag
        center = np.empty_like(s.center)
        pitch = np.empty_like(s.pitch)
        yaw = np.empty_like(s.yaw)
        eta = np.empty_like(s.body_velocity)
        limited = np.zeros_like(s.pitch_limited)
        travel = np.zeros(s.pitch.shape)
        exact_path = piecewise = rk4 = None
        if self._exact_applicable():
            a_c, a_0 = tau / inertia, applied0 / inertia
            bound = self._rate_bound(a_c, a_0, s.body_velocity)
            coeffs, weights = self._exact_coefficients(T, self._QUADRATURE)
            center[:], pitch[:], yaw[:], eta[:], field = self._exact_interval(
                coeffs, weights, slice(None), s.center, s.pitch, s.yaw, s.body_velocity, a_c, a_0, T, s.time)
            speed = np.sqrt(np.sum(self.current**2, axis=-1))[:, None] if self._has_current else 0.0
            if field is not None:
                speed = speed + 1.5 * field[0]  # margin: the samples bound the field's speed only approximately
            travel[:] = T * (bound[..., 0] + speed)
            exact_path = a_c, a_0, field
            # Vehicles whose pitch may reach its envelope within the period: the envelope's
            # projection makes their motion piecewise, so they go substep by substep.
            near = np.abs(s.pitch) + T * bound[..., 1] > self.params.pitch_limit
            if np.any(near):
                x, lim, centers = self._exact_substeps(near, tau, applied0)
                center[near], pitch[near], yaw[near], eta[near] = x[:, 0:3], x[:, 3], x[:, 4], x[:, 5:8]
                limited[near] = lim
                travel[near] = _path_length(s.center[near], centers)
                piecewise = near, centers
        else:
            x, lim, centers = self._substep_path(tau, applied0)
            center[:], pitch[:], yaw[:], eta[:] = x[..., 0:3], x[..., 3], x[..., 4], x[..., 5:8]
            limited[:] = lim
            travel[:] = _path_length(s.center, centers)
            rk4 = centers

        def intermediate() -> list[Array]:
            if rk4 is not None:
                return rk4[:-1]
            a_c, a_0, field = exact_path
            out = self._exact_centers_at(a_c, a_0, field, np.arange(1, K) * self.params.physics_dt)
            if piecewise is not None:
                near, centers = piecewise
                for k in range(K - 1):
                    out[k][near] = centers[k]
            return out

        obstacle_contact, vehicle_contact, clearance = self._contacts_during_step(center, travel, intermediate)
        any_contact = np.any(obstacle_contact | vehicle_contact, axis=-1)
        self.state = SimState(
            time=s.time + T,
            steps=s.steps + 1,
            center=center,
            pitch=pitch,
            yaw=wrap_angle(yaw),
            body_velocity=eta,
            applied_input=self._applied_at(tau, applied0, T),
            obstacle_contact=obstacle_contact,
            vehicle_contact=vehicle_contact,
            pitch_limited=limited,
            obstacle_clearance=clearance,
            collision_count=s.collision_count + any_contact,
        )
        return self.state
