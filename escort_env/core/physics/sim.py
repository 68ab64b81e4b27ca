"""The batched simulator: B independent scenes of n vehicles each; the only place state advances.

``Sim.step(tau_bar)`` holds the body input ``τ̄`` (B, n, 3) over one control period
``SimParams.control_dt`` (zero-order hold) and integrates ``SimParams.substeps`` fixed physics
substeps of the vehicle model (eq. 3, ``dynamics``), with

* actuator saturation: each channel of ``τ̄`` is clipped to ``SimParams.actuator_limits``;
* a uniform ocean current per scene, added to the kinematics ``ċ`` (``Sim.current``);
* the pitch safeguard (docs/equations.md §6.1): a hydrostatic restoring moment ``−k sin θ`` (metacentric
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

import dataclasses
from operator import attrgetter
from typing import Sequence

import numpy as np

from ..compiled import elementwise as elementwise_kernels
from ..compiled import physics as physics_kernels
from ..compiled.dispatch import accelerated
from ..compiled.rows import expect_rows
from ..sensing.disturbances import CurrentField
from ..validation import require_work_budget
from .contacts import Contacts
from .dynamics import VehicleParams, attitude_trig, hand_position, hand_velocity, heading, kinetic_energy
from .integrate import Integrator
from .obstacles import Obstacle, ObstacleField
from .state import (
    INTEGRATORS,
    MAX_POSITION,
    MAX_RATE,
    InitialConditions,
    SimParams,
    SimState,
    normalize_attitude,
    wrap_angle,
)

Array = np.ndarray

__all__ = ["SimParams", "InitialConditions", "SimState", "Sim", "normalize_attitude", "scene_seeds", "INTEGRATORS"]


#: the largest seed (a scene's seed s + b, and the seeds derived from it, stay within 64 bits)
MAX_SEED = 2**62


def scene_seeds(seed: int | Sequence[int | None] | None, rows: Array, num_scenes: int) -> dict[int, int | None]:
    """Scene → seed for the scenes ``rows`` being reset, by the batch's convention: an int s
    seeds scene b with s + b, a sequence gives one seed per scene (all ``num_scenes`` of them),
    None (or a None entry) leaves the scene to draw from its own generator."""

    def check(s, what: str = "seed"):
        if s is None:
            return None
        if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or not 0 <= s <= MAX_SEED:
            raise ValueError(f"{what} must be an integer from 0 to 2**62 or None, got {s!r}")
        return int(s)

    if seed is None or isinstance(seed, (int, np.integer, bool, float, str)):
        first = check(seed)
        return {int(b): None if first is None else first + int(b) for b in rows}
    try:
        every = list(seed)
    except TypeError:
        raise ValueError(f"seed must be a non-negative integer, None or a sequence of them, got {seed!r}") from None
    if len(every) != num_scenes:
        raise ValueError(f"seed must be an int or a sequence of {num_scenes} ints, got {len(every)}")
    return {int(b): check(every[b], f"seed[{b}]") for b in rows}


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
    (model mismatch). ``integrator`` (``core.integrate``) advances the state and ``contacts``
    (``core.contacts``) checks it; ``step`` runs the one, then the other.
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
        require_work_budget(num_scenes=int(num_scenes))
        if not isinstance(initial, InitialConditions):
            raise ValueError(f"initial must be InitialConditions, got {type(initial).__name__}")
        self.num_scenes = int(num_scenes)
        self.initial = initial
        self.num_vehicles = initial.num_vehicles
        self.params = params if params is not None else SimParams()
        B, n = self.num_scenes, self.num_vehicles
        self._limits = np.array(self.params.actuator_limits, dtype=float)
        self.integrator = Integrator(self.params, B, n)
        self.set_current(np.broadcast_to(np.array(self.params.current), (B, 3)))
        self.set_obstacles(obstacles)
        self.hand_length = np.zeros((B, n))
        self.set_vehicle_params(vehicle if vehicle is not None else VehicleParams())
        self._rngs = [np.random.default_rng() for _ in range(B)]
        #: scenes whose motion left the physical envelope (``ENVELOPE``) since their last reset;
        #: their vehicles are held still where they were, and the task ends their episode
        self.diverged = np.zeros(B, dtype=bool)
        self.state = SimState.empty(B, n)
        self.reset()

    # ------------------------------------------------------------------ parameters
    def set_vehicle_params(self, vehicle: VehicleParams | Sequence[VehicleParams], mask: Array | None = None) -> None:
        """Set rigid-body parameters: one for all vehicles, or n (one per vehicle).

        ``mask`` (B,) selects the scenes to change (all by default).
        """
        n = self.num_vehicles
        per_vehicle = [vehicle] * n if isinstance(vehicle, VehicleParams) else list(vehicle)
        if len(per_vehicle) != n or not all(isinstance(v, VehicleParams) for v in per_vehicle):
            raise ValueError(f"vehicle must be a VehicleParams or a sequence of {n} of them")
        rows = self._mask(mask)
        self._derived = {}
        self.hand_length[rows] = np.array([v.hand_length for v in per_vehicle])
        self.integrator.set_vehicle(
            rows, np.stack([v.inertia_diag for v in per_vehicle]), np.stack([v.damping_matrix for v in per_vehicle])
        )

    # Read-only views of what the integrator and the contact model own; the setters change them.
    inertia_diag = property(attrgetter("integrator.inertia_diag"), doc="M̄ diagonals (B, n, 3) [kg, kg·m², kg·m²].")
    damping = property(attrgetter("integrator.damping"), doc="D̄ (B, n, 3, 3) [N·s/m, N·m·s/rad].")
    current = property(attrgetter("integrator.current"), doc="Uniform ocean current (B, 3) [m/s], Earth frame.")
    current_field = property(attrgetter("integrator.current_field"), doc="CurrentField added to it, or None.")
    actuator_lag = property(attrgetter("integrator.actuator_lag"), doc="First-order thruster lag [s], 0: none.")
    obstacles = property(attrgetter("contacts.obstacles"), doc="The obstacles of every scene (ObstacleField).")

    def _mask(self, mask: Array | None) -> Array:
        if mask is None:
            return np.arange(self.num_scenes)
        m = np.asarray(mask)
        if m.shape != (self.num_scenes,) or m.dtype != bool:
            raise ValueError(f"mask must be a boolean array of shape ({self.num_scenes},), got {m.shape} {m.dtype}")
        return np.flatnonzero(m)

    def _seed_scenes(self, seed: int | Sequence[int] | None, rows: Array) -> None:
        for b, s in scene_seeds(seed, rows, self.num_scenes).items():
            if s is not None:
                self._rngs[b] = np.random.default_rng(s)

    def set_current(self, current: Array) -> None:
        """Set the uniform ocean current of every scene, (B, 3) or (3,) [m/s], Earth frame."""
        arr = np.broadcast_to(np.asarray(current, dtype=float), (self.num_scenes, 3))
        if not np.all(np.isfinite(arr)) or np.abs(arr).max(initial=0.0) > MAX_RATE:
            raise ValueError(f"current must be finite and within ±{MAX_RATE:g} m/s, shape (B, 3) or (3,)")
        self.integrator.set_current(arr.copy())
        self._derived = {}

    def set_obstacles(self, obstacles: Sequence[Obstacle] | Sequence[Sequence[Obstacle]]) -> None:
        """Replace the obstacles of every scene (one shared list, or one list per scene)."""
        self.contacts = Contacts(ObstacleField.build(obstacles, self.num_scenes), self.num_vehicles, self.params)

    def set_current_field(self, field: CurrentField | None) -> None:
        """A position- and time-dependent current added to the uniform one (None: none)."""
        if field is not None and not isinstance(field, CurrentField):
            raise ValueError(f"expected a CurrentField or None, got {type(field).__name__}")
        self.integrator.current_field = None if field is None or field == CurrentField() else field
        self._derived = {}

    def set_current_magnitude(self, scale: Array | None) -> None:
        """A per-scene factor (B,) on the current field's velocity (None: the field as it is);
        the uniform part set by ``set_current`` is not scaled."""
        if scale is not None:
            scale = np.asarray(scale, dtype=float)
            if scale.shape != (self.num_scenes,) or not np.all(np.isfinite(scale)) or np.any(scale < 0):
                raise ValueError(f"current magnitude must be {self.num_scenes} finite factors >= 0, got {scale!r}")
            scale = scale.copy()
        self.integrator.current_magnitude = scale
        self._derived = {}

    def set_actuator_lag(self, lag: float) -> None:
        """First-order thruster lag [s]: the applied τ̄ follows the command with this time constant."""
        if not (np.isfinite(lag) and lag >= 0):
            raise ValueError(f"actuator lag must be a finite number of seconds >= 0, got {lag!r}")
        self.integrator.actuator_lag = float(lag)

    @property
    def rngs(self) -> Sequence[np.random.Generator]:
        """Every scene's generator, scene b's at [b] (the sim's own list: read, do not modify)."""
        return self._rngs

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
                angles = np.array([0.0, init.heading]) + rng.uniform(
                    -init.attitude_noise, init.attitude_noise, size=(n, 2)
                )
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
        shapes = {
            "center": (len(rows), n, 3),
            "pitch": (len(rows), n),
            "yaw": (len(rows), n),
            "body_velocity": (len(rows), n, 3),
        }
        values = {"center": center, "pitch": pitch, "yaw": yaw, "body_velocity": body_velocity}
        arrays = {}
        for name, shape in shapes.items():
            arr = np.asarray(values[name], dtype=float)
            if arr.shape != shape:
                raise ValueError(f"set_state: {name} must have shape {shape}, got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"set_state: {name} must be finite")
            arrays[name] = arr
        if np.abs(arrays["center"]).max(initial=0.0) > MAX_POSITION:
            raise ValueError(f"set_state: positions must lie within ±{MAX_POSITION:g} m")
        if np.abs(arrays["body_velocity"]).max(initial=0.0) > MAX_RATE:
            raise ValueError(f"set_state: body velocities must lie within ±{MAX_RATE:g} (m/s, rad/s)")
        eta = arrays["body_velocity"].copy()
        pitch, yaw, eta[..., 1] = normalize_attitude(
            arrays["pitch"], arrays["yaw"], eta[..., 1], self.params.pitch_limit
        )
        self._write_rows(rows, center=arrays["center"], pitch=pitch, yaw=yaw, body_velocity=eta, time=time)
        return self.state

    def _write_rows(
        self, rows: Array, center: Array, pitch: Array, yaw: Array, body_velocity: Array, time: Array | float = 0.0
    ) -> None:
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
        self.diverged[rows] = False
        obstacle_contact, vehicle_contact, clearance = self.contacts.check(s.center, s.time)
        s.obstacle_contact[rows] = obstacle_contact[rows]
        s.vehicle_contact[rows] = vehicle_contact[rows]
        s.obstacle_clearance[rows] = clearance[rows]
        self.state = s

    # ------------------------------------------------------------------ derived quantities
    # The state is replaced, never changed in place, by every step and reset; what is derived
    # from it is computed once per state (planner, sensors, rewards and metrics all read it)
    # and handed out read-only.
    @property
    def state(self) -> SimState:
        """The current ``SimState`` of every scene."""
        return self._state

    @state.setter
    def state(self, value: SimState) -> None:
        self._state = value
        self._derived = {}

    def _kinematics_kernel(self) -> tuple[Array, Array, Array]:
        s = self.state
        # without a field the kernel adds each scene's uniform current (B, 3) itself
        water = self.current if self.current_field is None else self.water_velocity(s.center, s.time)
        return physics_kernels.hand_kinematics(s.center, s.pitch, s.yaw, s.body_velocity, self.hand_length, water)

    @accelerated(_kinematics_kernel)
    def _kinematics(self) -> tuple[Array, Array, Array]:
        """The hand points' positions (B, n, 3) [m] and velocities (B, n, 3) [m/s], water included,
        and the attitude's (cos θ, sin θ, cos φ, sin φ) (B, n, 4) in the current state."""
        s = self.state
        water = self.water_velocity(s.center, s.time)
        p = hand_position(s.center, s.pitch, s.yaw, self.hand_length)
        v = hand_velocity(s.pitch, s.yaw, s.body_velocity, self.hand_length) + water
        return p, v, attitude_trig(s.pitch, s.yaw)

    def _hand_kinematics(self) -> None:
        p, v, trig = self._kinematics()
        for name, value in (("hand_position", p), ("hand_velocity", v), ("attitude_trig", trig)):
            value.setflags(write=False)
            self._derived[name] = value

    @property
    def hand_position(self) -> Array:
        """Hand points p = c + L u (eq. 5), (B, n, 3) [m], read-only."""
        if "hand_position" not in self._derived:
            self._hand_kinematics()
        return self._derived["hand_position"]

    @property
    def hand_velocity(self) -> Array:
        """ṗ = T η + current (eq. 6 plus the drift of the water), (B, n, 3) [m/s], read-only."""
        if "hand_velocity" not in self._derived:
            self._hand_kinematics()
        return self._derived["hand_velocity"]

    @property
    def attitude_trig(self) -> Array:
        """cos θ, sin θ, cos φ, sin φ of every vehicle (B, n, 4), read-only: computed once per
        state with the hand kinematics and shared by the controllers and the observations."""
        if "attitude_trig" not in self._derived:
            self._hand_kinematics()
        return self._derived["attitude_trig"]

    def water_velocity(self, center: Array, time: Array) -> Array:
        """Current at the vehicles' centres (B, n, 3) [m/s]: the uniform part plus the field."""
        if self.current_field is not None:
            return self.current[:, None, :] + self.integrator.field_velocity(center, time)
        out = np.empty(center.shape)  # a filled array: np.broadcast_to costs more, and kernels want it contiguous
        out[:] = self.current[:, None, :]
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
        if not np.isfinite(arr).all():
            bad = np.argwhere(~np.isfinite(arr))[0].tolist()
            raise ValueError(f"tau_bar must be finite; found {arr[tuple(bad)]} at index {bad}")
        return arr

    def _saturated_kernel(self, tau_bar: Array) -> Array:
        tau, bad = elementwise_kernels.saturate_finite(tau_bar, self._limits)
        return tau if bad < 0 else Sim._saturated.reference(self, tau_bar)  # which says what is wrong

    def _saturation_eligible(self, tau_bar) -> bool:
        return (
            type(tau_bar) is np.ndarray
            and tau_bar.dtype == np.float64
            and tau_bar.shape == (self.num_scenes, self.num_vehicles, 3)
            and tau_bar.flags.c_contiguous
        )

    @accelerated(_saturated_kernel, eligible=_saturation_eligible)
    def _saturated(self, tau_bar: Array) -> Array:
        """τ̄ checked (``validate_input``) and clipped to the actuator limits, per channel."""
        # minimum/maximum rather than np.clip: the same values (τ̄ is finite here), half the overhead
        return np.minimum(np.maximum(self.validate_input(tau_bar), -self._limits), self._limits)

    def expect_step(self) -> None:
        """Say that a control period's work over these scenes follows shortly (the world calls it
        before its controllers run): the kernels' sleeping threads are woken now, while Python
        prepares the first kernel, rather than when it is posted."""
        expect_rows(self.num_scenes * self.num_vehicles)

    def step(self, tau_bar: Array) -> SimState:
        """Advance every scene by one control period under the held input ``tau_bar`` (B, n, 3)."""
        tau = self._saturated(tau_bar)
        s = self.state
        T = self.params.control_dt
        applied0 = s.applied_input if self.actuator_lag > 0 else tau
        with np.errstate(over="ignore", invalid="ignore"):  # a blow-up is caught here, per scene
            motion = self.integrator.advance(s, tau, applied0)
            out = self._outside_envelope(motion.center, motion.body_velocity, motion.pitch, motion.yaw)
            diverging = bool(out.any())
            if diverging:
                motion = self._hold_still(motion, s, out)
            obstacle_contact, vehicle_contact, clearance = self.contacts.during_step(
                s.time, motion.center, motion.travel, motion.intermediate
            )
        applied = self.integrator.applied_at(tau, applied0, T)
        if diverging:
            obstacle_contact[out], vehicle_contact[out], clearance[out] = False, False, s.obstacle_clearance[out]
            applied = applied.copy()
            applied[out] = 0.0
        any_contact = (obstacle_contact | vehicle_contact).any(axis=-1)
        self.state = SimState(
            time=s.time + T,
            steps=s.steps + 1,
            center=motion.center,
            pitch=motion.pitch,
            yaw=wrap_angle(motion.yaw),
            body_velocity=motion.body_velocity,
            applied_input=applied,
            obstacle_contact=obstacle_contact,
            vehicle_contact=vehicle_contact,
            pitch_limited=motion.pitch_limited,
            obstacle_clearance=clearance,
            collision_count=s.collision_count + any_contact,
        )
        return self.state

    #: The physical envelope [m, m/s, rad/s]: far beyond what these vehicles can reach (a few
    #: m/s, a few rad/s, scenes of hundreds of metres); a state outside it is a numerical
    #: blow-up (an unstable integrator step, an absurd configuration), never motion.
    ENVELOPE = {"position": 1.0e6, "speed": 1.0e3, "rate": 1.0e3}

    def _envelope_kernel(self, center: Array, eta: Array, pitch: Array, yaw: Array) -> Array:
        e = self.ENVELOPE
        return physics_kernels.outside_envelope(center, eta, pitch, yaw, e["position"], e["speed"], e["rate"])

    @accelerated(_envelope_kernel)
    def _outside_envelope(self, center: Array, eta: Array, pitch: Array, yaw: Array) -> Array:
        """(B,) True where any vehicle of the scene is non-finite or outside ``ENVELOPE``."""
        with np.errstate(invalid="ignore"):
            bad = ~(np.abs(center) <= self.ENVELOPE["position"]).all(axis=(1, 2))
            bad |= ~(np.abs(eta[..., 0]) <= self.ENVELOPE["speed"]).all(axis=1)
            bad |= ~(np.abs(eta[..., 1:]) <= self.ENVELOPE["rate"]).all(axis=(1, 2))
            bad |= ~np.isfinite(pitch).all(axis=1) | ~np.isfinite(yaw).all(axis=1)
        return bad

    def _hold_still(self, motion, s: SimState, out: Array):
        """The motion with the scenes ``out`` (B,) held where they were, at rest; they are marked
        ``diverged``."""
        self.diverged |= out
        fields = {
            "center": np.where(out[:, None, None], s.center, motion.center),
            "pitch": np.where(out[:, None], s.pitch, motion.pitch),
            "yaw": np.where(out[:, None], s.yaw, motion.yaw),
            "body_velocity": np.where(out[:, None, None], 0.0, motion.body_velocity),
            "travel": np.where(out[:, None], 0.0, motion.travel),
        }
        held = dataclasses.replace(motion, **fields)
        if motion.intermediate is not None:
            inner = motion.intermediate

            def intermediate():
                return [np.where(out[:, None, None], s.center, c) for c in inner()]

            held = dataclasses.replace(held, intermediate=intermediate)
        return held
