"""Kernel of what the task reads off every control period (reference: ``predicates.step_outcome``,
the edge errors, the worst of them, the HOV's tracking error, the goal test and the contact
flags). At B = 1024 numpy took about 0.25 ms for them in seven passes over (B, l) and (B, n)
arrays; one pass per scene takes a fraction of it."""

from __future__ import annotations

import numpy as np

from .geometry import _deviation
from .rows import rows_kernel as _rows

Array = np.ndarray

__all__ = ["step_outcome"]


@_rows
def _step_outcome(
    lo,
    hi,
    position,
    first,
    second,
    distance,
    waypoint,
    hov,
    goal,
    has_goal,
    tolerance,
    obstacle_contact,
    vehicle_contact,
    vehicles,
    edge_error,
    worst,
    tracking,
    reached,
    contact,
    any_contact,
):  # pragma: no cover - compiled
    # each quantity's arithmetic is its reference's, in its order (edge_deviation's root, then
    # |.|; numpy's max, NaN winning; the norms' left-to-right sums of three squares)
    n = position.shape[1]
    for b in range(lo, hi):
        m = 0.0
        for e in range(first.shape[0]):
            err = np.abs(_deviation(position, b, first[e], second[e], distance[b, e]))
            edge_error[b, e] = err
            if e == 0:
                m = err
            elif m == m and (err > m or err != err):  # once NaN, the maximum stays NaN
                m = err
        worst[b] = m
        tx = waypoint[b, 0] - position[b, hov, 0]
        ty = waypoint[b, 1] - position[b, hov, 1]
        tz = waypoint[b, 2] - position[b, hov, 2]
        tracking[b] = np.sqrt((tx * tx + ty * ty) + tz * tz)
        if has_goal:
            gx = position[b, hov, 0] - goal[0]
            gy = position[b, hov, 1] - goal[1]
            gz = position[b, hov, 2] - goal[2]
            reached[b] = np.sqrt((gx * gx + gy * gy) + gz * gz) <= tolerance
        else:
            reached[b] = False
        touched = False
        for i in range(n):
            if obstacle_contact[b, i] or vehicle_contact[b, i]:
                touched = True
        any_contact[b] = touched
        for a in range(vehicles.shape[0]):
            i = vehicles[a]
            contact[b, a] = obstacle_contact[b, i] or vehicle_contact[b, i]


_NO_GOAL = np.zeros(3)


def step_outcome(
    position: Array,
    distance: Array,
    first: Array,
    second: Array,
    waypoint: Array,
    hov: int,
    goal: Array | None,
    tolerance: float,
    obstacle_contact: Array,
    vehicle_contact: Array,
    vehicles: Array,
) -> tuple[Array, Array, Array, Array, Array, Array]:
    """For hand positions (B, n, 3) [m], the edges (``first``, ``second`` (l,), l ≥ 1) and their
    desired lengths (B, l) [m], the HOV's waypoint (B, 3) [m], vehicle ``hov``, the route's
    ``goal`` (3,) or None and its ``tolerance`` [m], the contact flags (B, n) and the agents'
    ``vehicles`` (A,): the edge errors (B, l), their maximum (B,), the tracking error (B,),
    whether the goal is reached (B,), the agents' contact (B, A) and any contact (B,)."""
    B, l = distance.shape
    c = np.ascontiguousarray
    out = (
        np.empty((B, l)),
        np.empty(B),
        np.empty(B),
        np.empty(B, dtype=np.bool_),
        np.empty((B, len(vehicles)), dtype=np.bool_),
        np.empty(B, dtype=np.bool_),
    )
    _step_outcome(
        B,
        c(position, dtype=np.float64),
        first,
        second,
        c(distance, dtype=np.float64),
        c(waypoint, dtype=np.float64),
        int(hov),
        _NO_GOAL if goal is None else c(goal, dtype=np.float64),
        goal is not None,
        float(tolerance),
        c(obstacle_contact, dtype=np.bool_),
        c(vehicle_contact, dtype=np.bool_),
        vehicles,
        *out,
    )
    return out
