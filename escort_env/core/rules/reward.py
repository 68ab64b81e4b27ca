"""Per-agent rewards, batched over scenes. Weights live in ``RewardWeights``.

For agent i (its vehicle's hand point p_i) at every control step:

    r_i = − w_formation · mean_{j ∈ N(i)} e_ij²          own edge errors [m²]
          − w_tracking  · ‖e_t‖²                         the HOV's tracking error, shared [m²]
          − w_control   · ‖a_i‖²                         normalised action in [−1, 1]³
          − w_collision · [vehicle i touched anything this step]
          + w_escort    · [HOV strictly inside the escorts' convex hull]   (shared; 0 if < 4 escorts)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..compiled import reward as kernels
from ..compiled.dispatch import accelerated
from ..validation import coerce_fields, require_at_most, require_nonnegative

Array = np.ndarray

__all__ = ["RewardWeights", "agent_rewards"]


@dataclass(frozen=True)
class RewardWeights:
    """Attributes (all ≥ 0):
    formation: weight of the mean squared own edge error [1/m²].
    tracking: weight of the HOV's squared tracking error [1/m²].
    control: weight of the squared normalised action.
    collision: penalty per step in contact.
    escort: bonus per step with the HOV inside the hull.
    """

    formation: float = 1.0
    tracking: float = 0.1
    control: float = 0.01
    collision: float = 10.0
    escort: float = 0.1

    #: the largest weight: the sim keeps positions within ±MAX_POSITION (1e6 m), so an edge or
    #: tracking error is at most 2√3·1e6 m and its square 1.2e13 m²; at 1e6 per term a tick's
    #: reward stays below 1e20, and a return over 1e7 ticks below 1e27, far inside float32's
    #: 3.4e38 (what the VecEnv hands a learner)
    MAX_WEIGHT = 1.0e6

    def __post_init__(self) -> None:
        coerce_fields(self)
        names = ("formation", "tracking", "control", "collision", "escort")
        require_nonnegative(self, names)
        for name in names:
            require_at_most(self, name, self.MAX_WEIGHT, "", "a weight that could carry a reward out of float32")


@accelerated(kernels.edge_sums, eligible=kernels.edge_sums_eligible)
def own_edge_sums(edge_error: Array, incidence: Array) -> Array:
    """Σ over each agent's edges of e², (B, A), for ``edge_error`` (B, l) and ``incidence`` (A, l)."""
    return edge_error**2 @ incidence.T


@accelerated(kernels.agent_rewards, eligible=kernels.rewards_eligible)
def agent_rewards(
    weights: RewardWeights,
    edge_error: Array,
    incidence: Array,
    tracking_error: Array,
    actions: Array,
    contact: Array,
    escorted: Array,
) -> tuple[Array, dict[str, Array]]:
    """Rewards (B, A) and their terms.

    Args:
        edge_error: e_ij (B, l) [m].
        incidence: (A, l) 1 where edge l touches agent a's vehicle.
        tracking_error: ‖e_t‖ (B,) [m].
        actions: normalised actions (B, A, 3).
        contact: the agents' vehicles touched something this step (B, A).
        escorted: HOV inside the hull (B,).
    """
    degree = np.maximum(incidence.sum(axis=-1), 1.0)
    per_agent = own_edge_sums(edge_error, incidence)
    agents = contact.shape[-1]
    # the per-scene terms weighted first, then repeated per agent: the same products as weighting
    # the broadcast array, without np.broadcast_to's per-call cost
    terms = {
        "formation": -weights.formation * per_agent / degree,
        "tracking": np.repeat((-weights.tracking * tracking_error**2)[:, None], agents, axis=-1),
        "control": -weights.control * np.add.reduce(actions**2, axis=-1),
        "collision": -weights.collision * contact.astype(float),
        "escort": np.repeat((weights.escort * escorted.astype(float))[:, None], agents, axis=-1),
    }
    return sum(terms.values()), terms
