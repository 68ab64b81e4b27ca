"""Contact detection: obstacle clearance, hull-to-hull gaps between vehicles, and the broad phase
that decides when a control period needs its substep instants checked at all.

A vehicle is a sphere of ``SimParams.collision_radius`` about its centre of mass. Contacts are
reported, never resolved: the fronts decide what a contact means (terminate, penalise).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from ..compiled import contacts as contact_kernels
from ..compiled import geometry as geometry_kernels
from ..compiled.dispatch import accelerated
from .obstacles import FAR_DISTANCE, ObstacleField
from .state import SimParams

Array = np.ndarray

__all__ = ["Contacts", "path_length"]


def path_length(start: Array, points: list[Array]) -> Array:
    """Length of the polyline start → points[0] → … ((..., 3) each), shape (...) [m]: the
    chord sum the contact broad phase bounds distances with."""
    chords = [np.sqrt(np.sum((b - a) ** 2, axis=-1)) for a, b in zip([start] + points[:-1], points)]
    return np.sum(chords, axis=0)


class Contacts:
    """Contact queries for B scenes of n vehicles among the obstacles of ``obstacles``.

    Args:
        obstacles: the obstacles of every scene.
        num_vehicles: n.
        params: the simulator's parameters (collision radius, control period, substeps).
    """

    def __init__(self, obstacles: ObstacleField, num_vehicles: int, params: SimParams) -> None:
        self.obstacles = obstacles
        self.params = params
        self._pairs = tuple(np.ascontiguousarray(a, dtype=np.int64) for a in np.triu_indices(num_vehicles, k=1))
        # [m/s] per scene (B,): how fast any obstacle surface can approach a vehicle
        self._obstacle_speed_bound = obstacles.speed_bound()

    def check(self, center: Array, time: Array) -> tuple[Array, Array, Array]:
        """Obstacle contact (B, n), vehicle contact (B, n) and obstacle clearance (B, n) [m] of the
        centres ``center`` (B, n, 3) [m] at the scenes' times ``time`` (B,) [s]."""
        obstacle_contact, clearance = self.obstacle_clearance(center, time)
        vehicle_contact, _ = self.vehicle_gaps(center)
        return obstacle_contact, vehicle_contact, clearance

    def obstacle_clearance(self, center: Array, time: Array) -> tuple[Array, Array]:
        """Obstacle contact (B, n) and least hull-to-surface distance (B, n) [m] (``FAR_DISTANCE``
        without obstacles) of the centres (B, n, 3) at the times (B,) [s]."""
        if not self.obstacles.num_slots:
            clearance = np.full(center.shape[:-1], FAR_DISTANCE)
            return np.zeros(clearance.shape, dtype=bool), clearance
        clearance = self.obstacles.clearance(center, time, self.params.collision_radius)
        return clearance < 0.0, clearance

    def _gaps_kernel(self, center: Array) -> tuple[Array, Array]:
        i, j = self._pairs
        return geometry_kernels.vehicle_gaps(center, i, j, 2.0 * self.params.collision_radius)

    @accelerated(_gaps_kernel, eligible=lambda self, center: len(self._pairs[0]) > 0)
    def vehicle_gaps(self, center: Array) -> tuple[Array, Array]:
        """Vehicle contact (B, n) and hull-to-hull gap of every pair (B, P) [m] of the centres (B, n, 3)."""
        i, j = self._pairs
        hit = np.zeros(center.shape[:-1], dtype=bool)
        if not len(i):
            return hit, np.zeros((center.shape[0], 0))
        d = center[:, i, :] - center[:, j, :]
        gap = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2 + d[..., 2] ** 2) - 2.0 * self.params.collision_radius
        close = gap < 0.0
        if np.any(close):
            rows, pairs = np.nonzero(close)
            hit[rows, i[pairs]] = True
            hit[rows, j[pairs]] = True
        return hit, gap

    def during_step(
        self, start_time: Array, end: Array, travel: Array, intermediate: Callable[[], list[Array]]
    ) -> tuple[Array, Array, Array]:
        """Contacts at every substep instant of the control period from ``start_time`` (B,) [s],
        checked exactly only where one is possible: obstacle contact (B, n), vehicle contact
        (B, n), and the obstacle clearance at the end (B, n) [m].

        Signed distances are 1-Lipschitz, so at any instant of the step a vehicle's clearance is
        at least its clearance at the end ``end`` (B, n, 3) minus the path length ``travel``
        (B, n) [m] it covered in the step (plus what the obstacle moved). Where that bound stays
        positive no contact can have happened and the per-substep queries are skipped; elsewhere
        ``intermediate()`` gives the centres at the earlier substep instants and they are all
        checked.
        """
        time = start_time + self.params.control_dt
        K = self.params.substeps
        obstacle_travel = self._obstacle_speed_bound * self.params.control_dt
        obstacle_contact, clearance, vehicle_contact, near_obstacle, near_vehicle = self._end_contacts(
            end, time, travel, obstacle_travel
        )
        if K == 1:
            return obstacle_contact, vehicle_contact, clearance
        if near_obstacle or near_vehicle:
            h = self.params.physics_dt
            for k, center in enumerate(intermediate()):
                if near_obstacle:
                    obstacle_contact |= self.obstacle_clearance(center, start_time + (k + 1) * h)[0]
                if near_vehicle:
                    vehicle_contact |= self.vehicle_gaps(center)[0]
        return obstacle_contact, vehicle_contact, clearance

    def _end_contacts_kernel(self, end: Array, time: Array, travel: Array, obstacle_travel: Array):
        # the end's queries and the broad phase in one pass (the kernel's docstring)
        i, j = self._pairs
        radius = self.params.collision_radius
        return contact_kernels.period_contacts(
            self.obstacles, end, time, FAR_DISTANCE, radius, travel, obstacle_travel, i, j
        )

    @accelerated(_end_contacts_kernel, eligible=lambda self, *args: len(self._pairs[0]) > 0)
    def _end_contacts(self, end: Array, time: Array, travel: Array, obstacle_travel: Array):
        """At the period's end: obstacle contact (B, n), clearance (B, n) [m], vehicle contact
        (B, n), and whether any vehicle may have touched an obstacle, or another vehicle, at an
        earlier substep instant (the Lipschitz bound of ``during_step``)."""
        i, j = self._pairs
        obstacle_contact, clearance = self.obstacle_clearance(end, time)
        vehicle_contact, gap = self.vehicle_gaps(end)
        near_obstacle = np.any(clearance - travel - obstacle_travel[:, None] <= 0.0)
        near_vehicle = len(i) > 0 and np.any(gap - travel[:, i] - travel[:, j] <= 0.0)
        return obstacle_contact, clearance, vehicle_contact, near_obstacle, near_vehicle
