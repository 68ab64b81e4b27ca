"""What each vehicle measures of its own motion: an AHRS, a DVL and position fixes that come at a rate.

``SensorNoise`` (``disturbances``) is the noise of the position fix and of the velocity over
ground. ``OnboardSensors`` adds the instruments a vehicle navigates with between fixes:

* an AHRS (attitude and heading reference) gives pitch θ and yaw φ with white noise
  ``attitude_std``; a fibre-optic or MEMS gyro its rates w_θ, w_φ with ``rate_std``;
* a DVL (Doppler velocity log) gives the surge speed through the water v with ``dvl_std``, and
  loses a reading with probability ``dvl_dropout`` each control tick (no bottom or water lock);
* position fixes (acoustic positioning) arrive every ``fix_period`` seconds instead of every
  tick, staggered over the vehicles.

The controllers then steer on the measured attitude and body velocity, and the navigation
filter dead-reckons from them (``navigation.DeadReckoningFilter``). All zero (the default and
``none``): the vehicle knows its attitude and body velocity exactly and gets a fix every tick.
The graded sets' values and where they come from are in ``docs/design.md`` ("Navigation");
each open-water disturbance preset carries the set of its own grade.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..validation import MAX_TIME, coerce_fields, require_at_most, require_nonnegative

Array = np.ndarray

__all__ = ["OnboardSensors", "OnboardReading"]


@dataclass(frozen=True)
class OnboardSensors:
    """Attributes:
    attitude_std: σ of the AHRS's pitch and yaw [rad].
    rate_std: σ of the gyros' pitch and yaw rates [rad/s].
    dvl_std: σ of the DVL's surge speed through the water [m/s].
    dvl_dropout: probability that a DVL reading is lost, each control tick [-].
    fix_period: time between two position fixes of a vehicle [s] (0: a fix every tick).
    """

    attitude_std: float = 0.0
    rate_std: float = 0.0
    dvl_std: float = 0.0
    dvl_dropout: float = 0.0
    fix_period: float = 0.0

    def __post_init__(self) -> None:
        coerce_fields(self)
        names = ("attitude_std", "rate_std", "dvl_std", "dvl_dropout", "fix_period")
        require_nonnegative(self, names)
        require_at_most(self, "attitude_std", 0.5, "rad", "an AHRS that does not know which way is up")
        require_at_most(self, "rate_std", 10.0, "rad/s", "a gyro that says nothing")
        require_at_most(self, "dvl_std", 10.0, "m/s", "a DVL that says nothing")
        if self.dvl_dropout >= 1:
            raise ValueError(f"OnboardSensors.dvl_dropout is a probability below 1, got {self.dvl_dropout!r}")
        require_at_most(self, "fix_period", MAX_TIME, "s", "a fix longer apart than any episode")

    @property
    def noisy(self) -> bool:
        """Whether attitude or body velocity is measured with noise or lost."""
        return bool(self.attitude_std or self.rate_std or self.dvl_std or self.dvl_dropout)

    @property
    def active(self) -> bool:
        return self.noisy or self.fix_period > 0

    def fix_ticks(self, dt: float) -> int:
        """Control ticks between two fixes of a vehicle (1: every tick)."""
        return max(1, int(round(self.fix_period / dt))) if self.fix_period > 0 else 1

    def fixes(self, tick: Array, num_vehicles: int, dt: float) -> Array | None:
        """Which vehicles get a fix this tick (B, n) from each scene's tick count (B,); vehicle
        i's fixes come i ticks after vehicle 0's (a shared acoustic channel serves one at a
        time). None: all of them."""
        every = self.fix_ticks(dt)
        if every == 1:
            return None
        offset = np.arange(num_vehicles) % every
        return (np.asarray(tick)[:, None] - offset[None, :]) % every == 0

    def read(
        self,
        pitch: Array,
        yaw: Array,
        body_velocity: Array,
        rngs: Sequence[np.random.Generator],
        scale: Array | None = None,
    ) -> "OnboardReading":
        """This tick's AHRS, gyro and DVL readings of (B, n) attitudes and (B, n, 3) body
        velocities, scene b drawing from rngs[b]; ``scale`` (B,): a per-scene factor on every σ
        and on the dropout probability (None: as they are)."""
        if not self.noisy:
            return OnboardReading(pitch, yaw, body_velocity, None)
        n = pitch.shape[1]
        draws = np.stack([rng.standard_normal((5, n)) for rng in rngs], axis=1)  # (5, B, n)
        lost = np.stack([rng.random(n) for rng in rngs])  # (B, n)
        factor = np.ones(len(rngs)) if scale is None else np.asarray(scale, dtype=float)
        f = factor[:, None]
        eta = np.array(body_velocity, dtype=float)
        eta[..., 0] += self.dvl_std * f * draws[2]
        eta[..., 1] += self.rate_std * f * draws[3]
        eta[..., 2] += self.rate_std * f * draws[4]
        dvl = lost >= np.minimum(self.dvl_dropout * f, 0.95)
        return OnboardReading(
            pitch + self.attitude_std * f * draws[0], yaw + self.attitude_std * f * draws[1], eta, dvl
        )


@dataclass(frozen=True)
class OnboardReading:
    """One tick's measurements of every vehicle's own motion.

    Attributes:
        pitch, yaw: the AHRS's θ, φ (B, n) [rad].
        body_velocity: η = (v, w_θ, w_φ) (B, n, 3) as the DVL and the gyros give it; where the
            DVL is out, its surge entry carries noise but no information (``dvl`` says where).
        dvl: where the DVL has a reading (B, n); None: everywhere.
    """

    pitch: Array
    yaw: Array
    body_velocity: Array
    dvl: Array | None
