"""A residual that acts only where the expert degrades: a gate on the measured formation error.

In calm water the expert holds each edge to a fraction of a millimetre, and a residual can only
cost there (round 7 of ``docs/training_notes.md``: the shipped escorts' actions were saturated
in calm water too, +2-3 mm). Under the disturbances it is meant for, the same agents measure
edge errors of centimetres to metres. The gate scales each agent's residual by

    g = clip((e − e₀) / e₀, 0, 1),

e the largest error |‖p_j − p_i‖ − d_ij| of the agent's own edges as its observation shows them
(measured positions, or the messages it holds behind the acoustic link: nothing the vehicle does
not know), e₀ the gate's threshold [m]: no residual below e₀, all of it from 2 e₀, a ramp
between. It is a fixed function of the observation the policy acts on, so the gated policy is a
policy of that observation; with g = 0 the loop is exactly the expert's.
"""

from __future__ import annotations

import numpy as np

from ..core.rules.observation import NEIGHBOUR_WIDTH, ObservationLayout
from ..core.rules.predicates import gap_deviation

Array = np.ndarray

__all__ = ["measured_edge_error", "gate_factor"]


def measured_edge_error(observation: Array, layout: ObservationLayout) -> Array:
    """The largest error of each agent's own edges as its observation (…, ``layout.size``)
    shows them, (…) [m]; 0 for an agent that knows none of its neighbours yet."""
    block = observation[..., layout.slices["neighbours"]]
    entries = block.reshape(block.shape[:-1] + (layout.max_degree, NEIGHBOUR_WIDTH)).astype(np.float64)
    relative, desired = entries[..., 0:3], entries[..., 6]
    error = np.abs(gap_deviation(relative, desired))  # the task's edge error, on what the agent measures
    # an unknown or padded neighbour's entries are zeros (its desired distance too)
    return np.where(desired > 0.0, error, 0.0).max(axis=-1)


def gate_factor(error: Array, threshold: float) -> Array:
    """g = clip((e − e₀) / e₀, 0, 1) for measured edge errors ``error`` [m] and e₀ = ``threshold`` > 0 [m]."""
    return np.clip((np.asarray(error, dtype=float) - threshold) / threshold, 0.0, 1.0)
