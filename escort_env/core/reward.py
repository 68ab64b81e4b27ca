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

from .compiled import agent_rewards as agent_rewards_compiled
from .compiled import edge_sums as edge_sums_compiled
from .compiled import enabled as use_compiled
from .validation import coerce_fields, require_nonnegative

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

    def __post_init__(self) -> None:
        coerce_fields(self)
        require_nonnegative(self, ("formation", "tracking", "control", "collision", "escort"))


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
    if use_compiled():
        fused = agent_rewards_compiled(
            (weights.formation, weights.tracking, weights.control, weights.collision, weights.escort),
            edge_error,
            incidence,
            tracking_error,
            actions,
            contact,
            escorted,
        )
        if fused is not None:
            return fused
    degree = np.maximum(incidence.sum(axis=-1), 1.0)
    per_agent = None
    if use_compiled() and incidence.ndim == 2 and edge_error.ndim == 2:
        per_agent = edge_sums_compiled(edge_error, incidence)  # None unless the incidence is 0/1
    if per_agent is None:
        per_agent = edge_error**2 @ incidence.T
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
