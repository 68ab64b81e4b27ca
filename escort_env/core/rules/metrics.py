"""Per-scene episode metrics with the keys ``METRIC_KEYS`` (docs/equations.md §7), computed from recorded states.

Every value is a finite number, a bool, or ``None`` where the metric does not apply (no
obstacles, no goal, too few escorts for the hull, never converged); NaN never appears.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .predicates import edge_errors, goal_reached, hov_escorted, tracking_error

Array = np.ndarray

__all__ = ["MetricParams", "METRIC_KEYS", "episode_metrics", "confidence_interval", "paired_difference"]

METRIC_KEYS = (
    "formation_rmse_m",
    "formation_max_error_m",
    "convergence_time_s",
    "tracking_rmse_m",
    "escort_ratio",
    "min_obstacle_clearance_m",
    "collisions",
    "min_vehicle_separation_m",
    "goal_reached",
    "time_to_goal_s",
    "planned_path_length_m",
    "target_path_length_m",
    "escort_path_length_m",
    "control_energy",
    "steps",
    "sim_time_s",
    "wall_time_s",
)


@dataclass(frozen=True)
class MetricParams:
    """How episodes are scored (whether the goal was reached is the route's ``goal_tolerance``).

    Attributes:
        settle_time: formation errors are scored after this time [s] (the settling window).
        tolerance: edge error below which the formation counts as converged [m].
    """

    settle_time: float = 5.0
    tolerance: float = 0.1


def _path_length(x: Array) -> Array:
    """Length of polylines (T, ..., 3) → (...)."""
    if len(x) < 2:
        return np.zeros(x.shape[1:-1])
    return np.linalg.norm(np.diff(x, axis=0), axis=-1).sum(axis=0)


def _onsets(flags: Array) -> Array:
    """Number of False→True transitions along axis 0 of (T, B), counting a True start."""
    f = flags.astype(bool)
    return f[0].astype(int) + np.sum(f[1:] & ~f[:-1], axis=0)


def episode_metrics(
    time: Array,
    hand_position: Array,
    center: Array,
    waypoint: Array,
    distance: Array,
    edges: Array,
    applied_input: Array,
    obstacle_clearance: Array,
    contact: Array,
    control_dt: float,
    has_obstacles: bool,
    goal: Array | None = None,
    goal_tolerance: float = 2.0,
    wall_time: float = 0.0,
    params: MetricParams | None = None,
) -> list[dict]:
    """Metrics of each of B scenes from (T, B, ...) records (T control steps).

    Args:
        time: (T, B) [s]; hand_position, center: (T, B, n, 3) [m] (HOV last);
        waypoint: (T, B, 3); distance: desired d_ij (T, B, l); edges: (l, 2);
        applied_input: τ̄ (T, B, n, 3); obstacle_clearance: least hull clearance (T, B) [m];
        contact: any contact during the step (T, B); goal: (B, 3) or None for routes without one;
        goal_tolerance: the route's (``Route.goal_tolerance``) [m].
    """
    p = params or MetricParams()
    T, B = time.shape
    hov = hand_position.shape[2] - 1
    err = edge_errors(hand_position, distance, edges)
    scored = time >= p.settle_time
    track = tracking_error(waypoint, hand_position[:, :, hov])
    inside = hov_escorted(hand_position)
    i, j = np.triu_indices(center.shape[2], k=1)
    separation = np.linalg.norm(center[:, :, i] - center[:, :, j], axis=-1).min(axis=(0, 2))
    energy = np.sum(applied_input**2, axis=(0, 2, 3)) * control_dt
    planned = _path_length(waypoint)
    target = _path_length(hand_position[:, :, hov])
    escorts = _path_length(hand_position[:, :, :hov]).sum(axis=-1)
    collisions = _onsets(contact)
    out = []
    for b in range(B):
        above = np.flatnonzero((err[:, b] > p.tolerance).any(axis=-1))
        if above.size == 0:
            convergence = 0.0
        elif above[-1] == T - 1:
            convergence = None
        else:
            convergence = round(float(time[above[-1] + 1, b] - time[0, b] + control_dt), 9)
        e_b = err[scored[:, b], b]
        reached = time_to_goal = None
        if goal is not None:
            reach = np.flatnonzero(goal_reached(hand_position[:, b, hov], goal[b], goal_tolerance))
            reached = bool(reach.size)
            time_to_goal = round(float(time[reach[0], b]), 9) if reach.size else None
        out.append(
            {
                "formation_rmse_m": float(np.sqrt(np.mean(e_b**2))) if e_b.size else None,
                "formation_max_error_m": float(e_b.max()) if e_b.size else None,
                "convergence_time_s": convergence,
                "tracking_rmse_m": float(np.sqrt(np.mean(track[:, b] ** 2))),
                "escort_ratio": float(inside[:, b].mean()) if inside is not None else None,
                "min_obstacle_clearance_m": float(obstacle_clearance[:, b].min()) if has_obstacles else None,
                "collisions": int(collisions[b]),
                "min_vehicle_separation_m": float(separation[b]),
                "goal_reached": reached,
                "time_to_goal_s": time_to_goal,
                "planned_path_length_m": float(planned[b]),
                "target_path_length_m": float(target[b]),
                "escort_path_length_m": float(escorts[b]),
                "control_energy": float(energy[b]),
                "steps": int(T),
                "sim_time_s": float(T * control_dt),
                "wall_time_s": float(wall_time),
            }
        )
    return out


def paired_difference(
    values: Sequence[float | None], reference: Sequence[float | None], level: float = 0.95, seed: int = 0
) -> tuple[float, float, float]:
    """(mean, low, high) of ``values − reference`` paired by position (the same seed's episode
    under two policies): a percentile bootstrap of the mean difference over the pairs (10 000
    resamples, seeded), which removes the between-seed spread that an unpaired comparison
    carries. Pairs where either value is ``None`` are skipped; NaN for all three when none is left."""
    if len(values) != len(reference):
        raise ValueError(f"paired values need equal lengths, got {len(values)} and {len(reference)}")
    diff = [a - b for a, b in zip(values, reference) if a is not None and b is not None]
    return confidence_interval(diff, level, seed)


def confidence_interval(values: Sequence[float], level: float = 0.95, seed: int = 0) -> tuple[float, float, float]:
    """(mean, low, high) of per-episode values (``None`` skipped): a percentile bootstrap of the
    mean (10 000 resamples, seeded); NaN for all three when no value applies."""
    x = np.asarray([v for v in values if v is not None], dtype=float)
    if x.size == 0:
        return (float("nan"),) * 3
    mean = float(x.mean())
    if x.size == 1 or np.all(x == x[0]):
        return mean, mean, mean
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, x.size, (10_000, x.size))].mean(axis=1)
    low, high = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return mean, float(low), float(high)
