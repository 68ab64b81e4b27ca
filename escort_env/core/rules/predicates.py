"""The task's rules, defined once: edge errors, tracking error, goal reached, HOV escorted.

Every consumer — the environments' rewards and terminations, the episode metrics, the figures,
the evaluation scripts — calls these, so that a rule changes in one place.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..compiled import geometry as geometry_kernels
from ..compiled import outcome as outcome_kernels
from ..compiled.dispatch import accelerated
from ..control.formation import target_inside_hull

Array = np.ndarray

__all__ = [
    "HULL_MIN_ESCORTS",
    "edge_deviation",
    "edge_errors",
    "gap_deviation",
    "tracking_error",
    "goal_reached",
    "hull_applies",
    "hov_escorted",
    "StepOutcome",
    "step_outcome",
]

#: Fewest escorts whose convex hull can enclose the HOV in 3D (a tetrahedron).
HULL_MIN_ESCORTS = 4


@accelerated(
    lambda hand_position, distance, edges: geometry_kernels.edge_deviation(hand_position, np.asarray(edges), distance),
    eligible=lambda hand_position, distance, edges: np.ndim(hand_position) == 3,
)
def edge_deviation(hand_position: Array, distance: Array, edges: Array) -> Array:
    """Signed ‖p_i − p_j‖ − d_ij of every edge, (..., l) [m], for (..., n, 3) positions and
    (..., l) desired distances; positive where the pair is too far apart."""
    e = np.asarray(edges)
    return gap_deviation(hand_position[..., e[:, 0], :] - hand_position[..., e[:, 1], :], distance)


def gap_deviation(gap: Array, distance: Array) -> Array:
    """Signed ‖g‖ − d of pairs whose (..., 3) offsets ``gap`` are known, (...) [m]: the edge
    error of one pair, wherever its offset comes from (true positions, or an observation)."""
    return np.linalg.norm(gap, axis=-1) - distance


def edge_errors(hand_position: Array, distance: Array, edges: Array) -> Array:
    """|‖p_i − p_j‖ − d_ij| of every edge, (..., l) [m]."""
    return np.abs(edge_deviation(hand_position, distance, edges))


def tracking_error(waypoint: Array, hov_position: Array) -> Array:
    """‖p_t − p_n‖, the HOV's distance from its waypoint, (...) [m] for (..., 3) inputs."""
    d = waypoint - hov_position
    return np.sqrt(np.add.reduce(d * d, axis=-1))  # np.linalg.norm's own sum, without its overhead


def goal_reached(hov_position: Array, goal: Array | None, tolerance: float) -> Array:
    """Whether the HOV is within ``tolerance`` [m] of the goal, (...) bool; all False without a
    goal (``goal`` None: a route that has none, such as the spiral)."""
    if goal is None:
        return np.zeros(np.shape(hov_position)[:-1], dtype=bool)
    return np.linalg.norm(hov_position - goal, axis=-1) <= tolerance


def hull_applies(num_vehicles: int) -> bool:
    """Whether n vehicles (the HOV last) have enough escorts for the escort rule to mean anything."""
    return num_vehicles - 1 >= HULL_MIN_ESCORTS


def hov_escorted(hand_position: Array) -> Array | None:
    """Whether the HOV (the last vehicle) lies strictly inside the escorts' convex hull,
    (...) bool for (..., n, 3) positions; None where the rule does not apply (too few escorts)."""
    n = hand_position.shape[-2]
    if not hull_applies(n):
        return None
    return target_inside_hull(hand_position[..., : n - 1, :], hand_position[..., n - 1, :])


class StepOutcome(NamedTuple):
    """What the task reads off a control period (``step_outcome``); (B, ...) arrays."""

    edge_error: Array  #: |‖p_i − p_j‖ − d_ij| per edge (B, l) [m]
    worst_edge: Array  #: the largest of them (B,) [m]
    tracking_error: Array  #: ‖p_t − p_n‖ (B,) [m]
    goal_reached: Array  #: (B,) bool
    contact: Array  #: the agents' vehicles touched something (B, A) bool
    any_contact: Array  #: any vehicle of the scene did (B,) bool


def _step_outcome_kernel(
    hand_position, distance, edges, waypoint, hov, goal, tolerance, obstacle_contact, vehicle_contact, vehicles
) -> StepOutcome:
    # one pass per scene (``compiled.outcome``), the same numbers
    first, second = geometry_kernels.edge_columns(np.asarray(edges))
    return StepOutcome(
        *outcome_kernels.step_outcome(
            hand_position,
            distance,
            first,
            second,
            waypoint,
            hov,
            goal,
            tolerance,
            obstacle_contact,
            vehicle_contact,
            np.asarray(vehicles, dtype=np.int64),
        )
    )


@accelerated(
    _step_outcome_kernel,
    eligible=lambda hand_position, distance, edges, *rest: np.ndim(hand_position) == 3 and len(edges) > 0,
)
def step_outcome(
    hand_position: Array,
    distance: Array,
    edges: Array,
    waypoint: Array,
    hov: int,
    goal: Array | None,
    tolerance: float,
    obstacle_contact: Array,
    vehicle_contact: Array,
    vehicles: Array,
) -> StepOutcome:
    """The rules above applied to B scenes at once: positions (B, n, 3) [m], desired distances
    (B, l) [m] of ``edges`` (l, 2), the HOV's waypoint (B, 3) [m] and index ``hov``, the goal and
    its tolerance (``goal_reached``), the contact flags (B, n) and the agents' vehicles (A,)."""
    edge_error = edge_errors(hand_position, distance, np.asarray(edges))
    touched = obstacle_contact | vehicle_contact
    hov_position = hand_position[:, hov]
    return StepOutcome(
        edge_error,
        edge_error.max(axis=-1),
        tracking_error(waypoint, hov_position),
        goal_reached(hov_position, goal, tolerance),
        touched[:, vehicles],
        touched.any(axis=-1),
    )
