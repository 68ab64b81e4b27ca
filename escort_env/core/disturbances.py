"""Disturbances between truth and what controllers see (this module grows with the environment).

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

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .validation import require_nonnegative

Array = np.ndarray

__all__ = ["SensorNoise", "POOL_VISUAL_NOISE"]


@dataclass(frozen=True)
class SensorNoise:
    """Attributes:
        position_std: σ of the noise on each measured hand position coordinate [m].
        velocity_std: σ of the noise on each measured hand velocity coordinate [m/s].
    """

    position_std: float = 0.0
    velocity_std: float = 0.0

    def __post_init__(self) -> None:
        require_nonnegative(self, ("position_std", "velocity_std"))

    @property
    def active(self) -> bool:
        return self.position_std > 0 or self.velocity_std > 0

    def apply(self, position: Array, velocity: Array, rngs: Sequence[np.random.Generator]) -> tuple[Array, Array]:
        """Noisy copies of (B, n, 3) positions and velocities, scene b drawing from rngs[b]."""
        if not self.active:
            return position, velocity
        noise = np.stack([rng.standard_normal((2,) + position.shape[1:]) for rng in rngs], axis=1)  # (2, B, n, 3)
        return position + self.position_std * noise[0], velocity + self.velocity_std * noise[1]


POOL_VISUAL_NOISE = SensorNoise(position_std=0.15, velocity_std=0.1)
