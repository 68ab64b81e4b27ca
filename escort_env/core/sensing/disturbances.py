"""Disturbances: currents, sensor noise, model mismatch, actuator lag; the acoustic link is
``acoustic``, the vehicles' own instruments ``onboard``, a thruster fault ``physics.faults``.

``CurrentField`` is the water's velocity at a position and time: a uniform part, a gust (a
sinusoid in time), a linear shear with depth and a Lamb-Oseen vortex about a vertical axis;
the simulator adds it to the kinematics at every Runge-Kutta stage. ``ModelMismatch`` draws
each vehicle's mass, inertias and damping per episode around the nominal values, while the
controllers keep the nominal ones. ``DisturbanceConfig`` gathers them with the sensor noise
and the actuator lag; ``DISTURBANCE_PRESETS`` holds ``none``, ``pool`` and the graded
``mild``, ``realistic``, ``harsh``.

``SensorNoise`` perturbs every relative measurement an expert or agent receives: hand
positions and hand velocities of all vehicles get independent zero-mean Gaussian noise of the
configured standard deviation, drawn from each scene's own generator (so a seeded scene is
reproducible). The truth in the simulator is never touched.

``POOL_VISUAL_NOISE`` is our reading of the pool experiment (§6): relative positions from
underwater cameras at 5-10 m range, σ = 0.15 m, and velocities differenced from them,
σ = 0.1 m/s. The paper gives no figure; these are typical of monocular marker tracking in
clear water at that range.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..physics.dynamics import VehicleParams
from ..physics.faults import ThrusterFault
from ..validation import (
    MAX_COORDINATE,
    MAX_LENGTH,
    MAX_RATE,
    MIN_LENGTH,
    coerce_fields,
    require_at_least,
    require_at_most,
    require_nonnegative,
)
from .acoustic import AcousticChannel, AcousticLink
from .onboard import OnboardSensors

Array = np.ndarray

__all__ = [
    "SensorNoise",
    "POOL_VISUAL_NOISE",
    "CurrentField",
    "ModelMismatch",
    "DisturbanceConfig",
    "DISTURBANCE_PRESETS",
    "make_disturbances",
    "AcousticLink",
    "AcousticChannel",
]


@dataclass(frozen=True)
class SensorNoise:
    """Attributes:
    position_std: σ of the noise on each measured hand position coordinate [m].
    velocity_std: σ of the noise on each measured hand velocity coordinate [m/s].
    """

    position_std: float = 0.0
    velocity_std: float = 0.0

    def __post_init__(self) -> None:
        coerce_fields(self)
        require_nonnegative(self, ("position_std", "velocity_std"))
        require_at_most(self, "position_std", 100.0, "m", "a sensor that says nothing")
        require_at_most(self, "velocity_std", 100.0, "m/s", "a sensor that says nothing")

    @property
    def active(self) -> bool:
        return self.position_std > 0 or self.velocity_std > 0

    def apply(
        self, position: Array, velocity: Array, rngs: Sequence[np.random.Generator], scale: Array | None = None
    ) -> tuple[Array, Array]:
        """Noisy copies of (B, n, 3) positions and velocities, scene b drawing from rngs[b];
        ``scale`` (B,): a per-scene factor on both σ (None: the σ as they are)."""
        if not self.active:
            return position, velocity
        noise = np.stack([rng.standard_normal((2,) + position.shape[1:]) for rng in rngs], axis=1)  # (2, B, n, 3)
        if scale is not None:
            noise = noise * np.asarray(scale, dtype=float)[None, :, None, None]
        return position + self.position_std * noise[0], velocity + self.velocity_std * noise[1]


POOL_VISUAL_NOISE = SensorNoise(position_std=0.15, velocity_std=0.1)


def _vec3(owner: object, name: str) -> None:
    arr = np.asarray(getattr(owner, name), dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{type(owner).__name__}.{name} must be 3 finite numbers, got {getattr(owner, name)!r}")
    object.__setattr__(owner, name, tuple(float(x) for x in arr))


@dataclass(frozen=True)
class CurrentField:
    """Water velocity c(p, t) [m/s], Earth frame:

        c = uniform + gust ⊙ sin(ω t) + shear · (z − shear_depth) · shear_direction
            + Γ / (2π r) (1 − exp(−r² / r_c²)) ê_θ      (Lamb-Oseen vortex about a vertical axis)

    Attributes:
        uniform: [m/s]. gust: amplitude per axis [m/s]. gust_frequency: ω [rad/s].
        shear: [1/s] per metre of height above ``shear_depth`` [m], along ``shear_direction``.
        vortex_strength: circulation Γ [m²/s]; vortex_center: axis (x, y, ·) [m];
        vortex_core: r_c [m].
    """

    uniform: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_frequency: float = 0.0
    shear: float = 0.0
    shear_depth: float = 0.0
    shear_direction: tuple[float, float, float] = (1.0, 0.0, 0.0)
    vortex_strength: float = 0.0
    vortex_center: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vortex_core: float = 5.0

    def __post_init__(self) -> None:
        coerce_fields(self)
        for name in ("uniform", "gust", "shear_direction", "vortex_center"):
            _vec3(self, name)
        for name in ("gust_frequency", "shear", "shear_depth", "vortex_strength"):
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f"CurrentField.{name} must be finite, got {getattr(self, name)!r}")
        if not (np.isfinite(self.vortex_core) and self.vortex_core > 0):
            raise ValueError(f"CurrentField.vortex_core must be a positive length, got {self.vortex_core!r}")
        for name in ("uniform", "gust"):
            require_at_most(self, name, 10.0, "m/s", "faster than any ocean current")
        require_at_most(self, "shear", 1.0, "1/s", "a current changing by 1 m/s per metre of depth")
        require_at_most(self, "vortex_strength", 1.0e4, "m²/s", "a whirlpool")
        require_at_most(self, "gust_frequency", MAX_RATE, "rad/s", "beyond any thruster's response")
        for name in ("shear_depth", "vortex_center"):
            require_at_most(self, name, MAX_COORDINATE, "m", "100 km from the scene")
        require_at_most(self, "shear_direction", 1.0, "", "a direction; each component at most 1")
        require_at_most(self, "vortex_core", MAX_LENGTH, "m", "a vortex wider than the ocean is deep")
        require_at_least(self, "vortex_core", MIN_LENGTH, "m", "the vortex's velocity divides by r_c²")

    @property
    def is_uniform(self) -> bool:
        """True when c depends neither on position nor on time."""
        return not (any(self.gust) or self.shear or self.vortex_strength)

    def velocity(self, position: Array, time: Array) -> Array:
        """c at positions (B, n, 3) and per-scene times (B,), shape (B, n, 3)."""
        position = np.asarray(position, dtype=float)
        out = np.zeros(position.shape)
        out += self.uniform
        if any(self.gust):
            out += np.multiply.outer(np.sin(self.gust_frequency * np.asarray(time, dtype=float)), self.gust)[:, None, :]
        if self.shear:
            out += (self.shear * (position[..., 2:3] - self.shear_depth)) * self.shear_direction
        if self.vortex_strength:
            dx = position[..., 0] - self.vortex_center[0]
            dy = position[..., 1] - self.vortex_center[1]
            r2 = dx**2 + dy**2
            # v_θ / r = Γ/(2π r²)(1 − e^{−r²/r_c²}), finite at the axis (→ Γ/(2π r_c²))
            rc2 = self.vortex_core**2
            small = r2 < 1e-12 * rc2
            factor = np.where(small, 1.0 / rc2, -np.expm1(-r2 / rc2) / np.where(small, 1.0, r2))
            omega = self.vortex_strength / (2 * np.pi) * factor
            out[..., 0] -= omega * dy
            out[..., 1] += omega * dx
        return out


@dataclass(frozen=True)
class ModelMismatch:
    """Per-episode, per-vehicle relative spread of the rigid-body parameters.

    Each vehicle's mass, inertias and every damping entry are multiplied by factors drawn
    uniformly in [1 − spread, 1 + spread]; the controllers keep the nominal values.
    """

    mass: float = 0.0
    inertia: float = 0.0
    damping: float = 0.0

    def __post_init__(self) -> None:
        coerce_fields(self)
        require_nonnegative(self, ("mass", "inertia", "damping"))
        for name in ("mass", "inertia", "damping"):
            if getattr(self, name) >= 1:
                raise ValueError(
                    f"ModelMismatch.{name} is a relative spread and must be below 1, got {getattr(self, name)!r}"
                )

    @property
    def active(self) -> bool:
        return bool(self.mass or self.inertia or self.damping)

    def scaled(self, factor: float) -> "ModelMismatch":
        """Every spread times ``factor`` (at most ``MAX_SCALED``, a spread stays below 1)."""
        return ModelMismatch(
            *(min(getattr(self, name) * factor, self.MAX_SCALED) for name in ("mass", "inertia", "damping"))
        )

    #: the largest spread ``scaled`` gives
    MAX_SCALED = 0.95

    def draw(self, nominal: VehicleParams, n: int, rng: np.random.Generator) -> list[VehicleParams]:
        """n perturbed copies of ``nominal``."""
        out = []
        for _ in range(n):
            f_m, f_i1, f_i2 = 1 + rng.uniform(-1, 1, 3) * [self.mass, self.inertia, self.inertia]
            f_d = 1 + rng.uniform(-1, 1, (3, 3)) * self.damping
            D = nominal.damping_matrix * f_d
            D = 0.5 * (D + D.T) if np.allclose(nominal.damping_matrix, nominal.damping_matrix.T) else D
            # a draw stays inside what a vehicle may be (it only matters at the bounds' edges)
            low, high = VehicleParams.MIN_INERTIA, VehicleParams.MAX_INERTIA
            out.append(
                VehicleParams(
                    mass=min(max(nominal.mass * f_m, low), high),
                    inertia_pitch=min(max(nominal.inertia_pitch * f_i1, low), high),
                    inertia_yaw=min(max(nominal.inertia_yaw * f_i2, low), high),
                    damping=np.clip(D, -high, high),
                    hand_length=nominal.hand_length,
                )
            )
        return out


@dataclass(frozen=True)
class DisturbanceConfig:
    """Everything between the world and what controllers see or command.

    Attributes:
        current: the water's velocity field.
        noise: sensor noise on relative measurements.
        mismatch: per-episode model mismatch (controllers keep nominal values).
        actuator_lag: first-order lag of the thrusters [s] (0: none).
        assumed_lag: the lag the controllers' compensators assume [s] (``control.actuation``);
            None: the true ``actuator_lag``. A thruster slower than its data sheet (fouled,
            worn, cold) is one the controllers do not know about.
        acoustic: delay and dropout of neighbour and broadcast messages (agents' observations).
        onboard: each vehicle's AHRS, gyros, DVL and how often its position is fixed
            (``onboard.OnboardSensors``; the default: exact, a fix every tick).
        fault: a thruster channel that fails part-way through an episode
            (``core.physics.faults.ThrusterFault``; the default: never).
    """

    current: CurrentField = CurrentField()
    noise: SensorNoise = SensorNoise()
    mismatch: ModelMismatch = ModelMismatch()
    actuator_lag: float = 0.0
    acoustic: AcousticLink = AcousticLink()
    onboard: OnboardSensors = OnboardSensors()
    fault: ThrusterFault = ThrusterFault()
    assumed_lag: float | None = None

    def __post_init__(self) -> None:
        coerce_fields(self)
        require_nonnegative(self, ("actuator_lag",))
        require_at_most(self, "actuator_lag", 60.0, "s", "thrusters that answer after a minute")
        if self.assumed_lag is not None:
            require_nonnegative(self, ("assumed_lag",))
            require_at_most(self, "assumed_lag", 60.0, "s", "thrusters that answer after a minute")

    @property
    def nominal_lag(self) -> float:
        """The thruster lag the controllers compensate [s]: ``assumed_lag``, or the true one."""
        return self.actuator_lag if self.assumed_lag is None else self.assumed_lag
        if not isinstance(self.acoustic, AcousticLink):
            raise ValueError(f"DisturbanceConfig.acoustic must be an AcousticLink, got {type(self.acoustic).__name__}")
        if not isinstance(self.onboard, OnboardSensors):
            raise ValueError(f"DisturbanceConfig.onboard must be an OnboardSensors, got {type(self.onboard).__name__}")
        if not isinstance(self.fault, ThrusterFault):
            raise ValueError(f"DisturbanceConfig.fault must be a ThrusterFault, got {type(self.fault).__name__}")


EXACT_ONBOARD = OnboardSensors()


def _open_water(
    scale: float,
    noise: SensorNoise,
    mismatch: float,
    lag: float,
    delay: float,
    dropout: float,
    onboard: OnboardSensors = EXACT_ONBOARD,
):
    """Open-water disturbances: a current of ``scale`` × (0.15, 0.1, 0) m/s with gusts of
    ``scale`` × (0.1, 0.05, 0) m/s (2 min period) and ``scale`` × 0.005 1/s of shear."""
    return DisturbanceConfig(
        onboard=onboard,
        current=CurrentField(
            uniform=(0.15 * scale, 0.1 * scale, 0.0),
            gust=(0.1 * scale, 0.05 * scale, 0.0),
            gust_frequency=2 * np.pi / 120,
            shear=0.005 * scale,
            shear_depth=30.0,
        ),
        noise=noise,
        mismatch=ModelMismatch(mass=mismatch, inertia=mismatch, damping=1.5 * mismatch),
        actuator_lag=lag,
        acoustic=AcousticLink(delay=delay, dropout=dropout),
    )


#: The vehicles' own instruments in open water, graded (docs/design.md, "Navigation"): a good
#: MEMS AHRS and fixes at 10 Hz (mild); a typical AUV's AHRS (0.3°), gyros, a DVL with 1 cm/s of
#: noise losing 5 % of its pings, acoustic fixes at 1 Hz (realistic); a poor AHRS (1°), a DVL
#: that loses a fifth of its pings and fixes every 2 s (harsh). Each open-water preset carries the
#: set of its own name; ``disturbances.onboard=exact`` gives any preset exact instruments and a
#: fix every tick.
ONBOARD: dict[str, OnboardSensors] = {
    "exact": EXACT_ONBOARD,
    "mild": OnboardSensors(attitude_std=0.0017, rate_std=0.0005, dvl_std=0.005, dvl_dropout=0.01, fix_period=0.1),
    "realistic": OnboardSensors(attitude_std=0.005, rate_std=0.001, dvl_std=0.01, dvl_dropout=0.05, fix_period=1.0),
    "harsh": OnboardSensors(attitude_std=0.017, rate_std=0.005, dvl_std=0.03, dvl_dropout=0.2, fix_period=2.0),
}

#: Graded presets. ``realistic`` is open water as an AUV meets it: a 0.18 m/s current with
#: ±0.11 m/s gusts and shear, the pool's sensor noise, ±20 % mass and inertia and ±30 % damping,
#: thrusters that answer in 0.1 s, acoustic messages 0.2 s late with 10 % lost, the instruments
#: of ``ONBOARD["realistic"]`` (fixes once a second). ``mild`` is half
#: of it on every axis; ``harsh`` markedly worse on every axis: a 0.4 m/s current, σ = 0.3 m and
#: 0.2 m/s, ±40 % (±60 % damping), a 0.25 s lag, messages 0.5 s late with 30 % lost.
DISTURBANCE_PRESETS: dict[str, DisturbanceConfig] = {
    "none": DisturbanceConfig(),
    "pool": DisturbanceConfig(noise=POOL_VISUAL_NOISE),
    "mild": _open_water(0.5, SensorNoise(0.075, 0.05), 0.1, 0.05, 0.1, 0.05, ONBOARD["mild"]),
    "realistic": _open_water(1.0, POOL_VISUAL_NOISE, 0.2, 0.1, 0.2, 0.1, ONBOARD["realistic"]),
    "harsh": _open_water(2.2, SensorNoise(0.3, 0.2), 0.4, 0.25, 0.5, 0.3, ONBOARD["harsh"]),
}


#: Conditions that change within an episode and between episodes (what no fixed gain is tuned
#: for): ``realistic``'s sensors and instruments; a current that swings like a tide (±0.15 m/s
#: over a minute) over a 0.18 m/s drift, sheared with depth and turned by a vortex about the
#: middle of the 65 m space (Γ = 20 m²/s, core 15 m: about 0.13 m/s at its edge); ±30 % mass and
#: inertia and ±45 % damping; thrusters that answer in 0.15 s where the controllers compensate
#: 0.1 s (half again slower than their data sheet); an acoustic link 0.2 s late and 5 % lossy that gets later and
#: lossier with range (5 ms and 0.5 % per metre) and loses 90 % of a pair's messages in bursts
#: (one in a hundred periods starts one, ten periods long on average); and in half the
#: episodes one escort's thruster channel drops to 30-70 % of its thrust between 5 and 25 s.
VARYING = DisturbanceConfig(
    current=CurrentField(
        uniform=(0.15, 0.1, 0.0),
        gust=(0.15, 0.1, 0.0),
        gust_frequency=2 * np.pi / 60,
        shear=0.005,
        shear_depth=30.0,
        vortex_strength=20.0,
        vortex_center=(32.5, 32.5, 0.0),
        vortex_core=15.0,
    ),
    noise=POOL_VISUAL_NOISE,
    mismatch=ModelMismatch(mass=0.3, inertia=0.3, damping=0.45),
    actuator_lag=0.15,
    assumed_lag=0.1,
    acoustic=AcousticLink(
        delay=0.2,
        dropout=0.05,
        range_delay=0.005,
        range_dropout=0.005,
        burst_enter=0.01,
        burst_exit=0.1,
        burst_dropout=0.9,
    ),
    onboard=ONBOARD["realistic"],
    fault=ThrusterFault(probability=0.5),
)
DISTURBANCE_PRESETS["varying"] = VARYING
#: The same changing conditions with exact navigation (no sensor noise, exact instruments, a fix
#: every tick): what is left is what control can do about them (the link, the current, the lag,
#: the mismatch, the fault), not what the instruments allow.
DISTURBANCE_PRESETS["varying-exact"] = dataclasses.replace(VARYING, noise=SensorNoise(), onboard=EXACT_ONBOARD)


def make_disturbances(preset: str | DisturbanceConfig) -> DisturbanceConfig:
    """A preset by name (``none``, ``mild``, ``pool``, ``realistic``, ``harsh``, ``varying``,
    ``varying-exact``) or the config itself."""
    if isinstance(preset, DisturbanceConfig):
        return preset
    if preset not in DISTURBANCE_PRESETS:
        raise ValueError(f"unknown disturbance preset {preset!r}; expected one of {sorted(DISTURBANCE_PRESETS)}")
    return DISTURBANCE_PRESETS[preset]
