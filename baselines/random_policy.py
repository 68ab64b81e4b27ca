"""A uniformly random policy: τ̄ drawn in the actuator limits (a floor for comparisons)."""

from __future__ import annotations

import numpy as np

from escort_env.core.control.formation import Formation
from escort_env.core.guidance.guidance import ExpertInput
from escort_env.core.renamed import renamed_attributes, renamed_keywords

__all__ = ["RandomPolicy"]


@renamed_attributes({"control_target": "hov_is_agent"})
@renamed_keywords({"control_target": "hov_is_agent"})
class RandomPolicy:
    """τ̄ ~ U(−limits, limits) for every escort (or all n with ``hov_is_agent``), seeded.

    Takes the experts' constructor arguments so that the CLI can swap it in; ``gains`` is ignored.
    """

    def __init__(
        self,
        formation: Formation,
        num_scenes: int,
        control_dt: float,
        gains: object = None,
        hov_is_agent: bool = False,
        actuator_limits: tuple[float, float, float] = (1.0, 1.0, 1.0),
        seed: int = 0,
    ) -> None:
        self.hov_is_agent = hov_is_agent
        self.count = formation.num_vehicles if hov_is_agent else formation.num_escorts
        self.num_scenes = num_scenes
        self.limits = np.asarray(actuator_limits, dtype=float)
        self.rng = np.random.default_rng(seed)

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Nothing to reset."""

    def act(self, obs: ExpertInput) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, size=(self.num_scenes, self.count, 3)) * self.limits
