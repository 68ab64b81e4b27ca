"""A thruster that fails part-way through an episode, unannounced.

With probability ``probability`` per episode and scene, one escort's thruster channel (surge,
pitch or yaw, each escort and channel alike likely) keeps only a fraction of the thrust it is
commanded, drawn uniformly in the interval ``effectiveness``, from an instant drawn uniformly in
the interval ``onset`` [s] on:

    τ̄_applied = e · sat(τ̄_c)   on that vehicle and channel, t ≥ t_fault;   τ̄_applied = sat(τ̄_c) elsewhere

The controllers are not told: the expert's adaptive law and its lag compensator keep their
nominal model, in which every channel answers fully. A fault is what no fixed gain is tuned for
(the gain a healthy vehicle needs is wrong for the failed channel from t_fault on), so it is the
condition on which a policy that adapts from what it observes can beat one that does not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..validation import MAX_TIME, coerce_fields, require_nonnegative

Array = np.ndarray

__all__ = ["ThrusterFault", "FaultDraw"]


def _interval(obj, name: str, low: float, high: float, what: str) -> tuple[float, float]:
    """The field ``name`` as (a, b) with low ≤ a ≤ b ≤ high (stored back as a tuple), or a
    one-line ``ValueError`` naming it."""
    value = getattr(obj, name)
    try:
        a, b = (float(x) for x in value)
    except (TypeError, ValueError):
        a = b = float("nan")
    if not (low <= a <= b <= high):  # False for NaN too
        raise ValueError(
            f"ThrusterFault.{name} must be ({what}) with {low:g} <= first <= second <= {high:g}, got {value!r}"
        )
    object.__setattr__(obj, name, (a, b))
    return a, b


@dataclass(frozen=True)
class ThrusterFault:
    """Attributes:
    probability: chance that a scene's episode has a fault [-], in [0, 1] (0: never).
    effectiveness: (lowest, highest) fraction of thrust the failed channel keeps [-], in (0, 1].
    onset: (earliest, latest) instant the channel fails [s from the episode's start].
    """

    probability: float = 0.0
    effectiveness: tuple[float, float] = (0.3, 0.7)
    onset: tuple[float, float] = (5.0, 25.0)

    def __post_init__(self) -> None:
        coerce_fields(self)
        require_nonnegative(self, ("probability",))
        if self.probability > 1:
            raise ValueError(f"ThrusterFault.probability is a probability in [0, 1], got {self.probability!r}")
        _interval(self, "effectiveness", 1e-3, 1.0, "lowest, highest fraction of thrust kept")
        _interval(self, "onset", 0.0, MAX_TIME, "earliest, latest instant [s]")

    @property
    def active(self) -> bool:
        return self.probability > 0

    def draw(self, rng: np.random.Generator, num_escorts: int) -> tuple[int, int, float, float]:
        """One episode's fault from the scene's generator: (vehicle, channel, effectiveness,
        onset [s]); onset = inf where the episode has none. Always five draws, so that what a
        scene draws next does not depend on whether it failed."""
        fails, vehicle, channel, factor, onset = rng.random(5)
        if fails >= self.probability:
            return 0, 0, 1.0, np.inf
        (e0, e1), (t0, t1) = self.effectiveness, self.onset
        e, t = e0 + (e1 - e0) * factor, t0 + (t1 - t0) * onset
        return int(vehicle * num_escorts), int(channel * 3), float(e), float(t)


class FaultDraw:
    """Each scene's drawn fault (B scenes of n vehicles, the HOV last) and the effectiveness it gives."""

    def __init__(self, num_scenes: int, num_vehicles: int) -> None:
        self.vehicle = np.zeros(num_scenes, dtype=np.int64)
        self.channel = np.zeros(num_scenes, dtype=np.int64)
        self.factor = np.ones(num_scenes)
        self.onset = np.full(num_scenes, np.inf)
        self._effectiveness = np.ones((num_scenes, num_vehicles, 3))

    def set(self, scene: int, drawn: tuple[int, int, float, float]) -> None:
        self.vehicle[scene], self.channel[scene], self.factor[scene], self.onset[scene] = drawn

    def effectiveness(self, time: Array) -> Array:
        """The fraction of its command each channel delivers at the scenes' times ``time`` (B,)
        [s], (B, n, 3) (a view rewritten by the next call)."""
        e = self._effectiveness
        e[:] = 1.0
        failed = np.flatnonzero(time >= self.onset)
        e[failed, self.vehicle[failed], self.channel[failed]] = self.factor[failed]
        return e
