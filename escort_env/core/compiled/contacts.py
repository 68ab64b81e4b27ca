"""Kernel of a control period's end-of-period contact queries with their broad phase, in one
pass over each scene (references: ``Contacts.obstacle_clearance``, ``Contacts.vehicle_gaps``
and the broad phase of ``Contacts.during_step``). Three kernels and their temporaries took
190-280 µs at B = 1024, bound by their gathers (a scene's 36 pairs and 9 × K obstacle
distances, one at a time); here the scenes are the inner loop, in vector registers, and only a
pair that may touch takes a square root (the broad phase compares squares)."""

from __future__ import annotations

import numpy as np

from .geometry import _field_arrays, _gap
from .rows import rows_kernel as _rows

Array = np.ndarray

__all__ = ["period_contacts", "BROAD_PHASE_SLACK", "CONTACT_LANES"]

#: Relative slack of the squared pair test of the broad phase: it says "near" wherever the
#: reference's gap − travelᵢ − travelⱼ ≤ 0 does (whose roundings are a few ulp), and rarely
#: more. Saying "near" more often changes no contact: the substep checks it triggers are exact
#: and find only what happened.
BROAD_PHASE_SLACK = 1.0e-9


#: Scenes per block of the kernel: the scenes are the inner loop (a pass over each block lays
#: them out so), which the compiler turns into vector instructions, as ``hull.HULL_LANES``.
CONTACT_LANES = 64


@_rows
def _period_contacts(
    lo,
    hi,
    points,
    centers,
    radius,
    half_height,
    is_cylinder,
    active,
    far,
    inflate,
    travel,
    obstacle_travel,
    first,
    second,
    pair_inflate,
    clearance,
    obstacle_hit,
    vehicle_hit,
    near_obstacle,
    near_vehicle,
):  # pragma: no cover - compiled
    # Each scene's arithmetic is geometry._distance's and _vehicle_gaps', in their order; only
    # the loops are turned (scenes innermost) and the branches made selections.
    n = points.shape[1]
    K = active.shape[1]
    W = CONTACT_LANES
    P = np.empty((n, 3, W))
    moved = np.empty((n, W))
    C = np.empty((K, 3, W))
    R = np.empty((K, W))
    H = np.empty((K, W))
    cylinder = np.empty((K, W), dtype=np.bool_)
    on = np.empty((K, W), dtype=np.bool_)
    kind = np.empty(K, dtype=np.int64)
    best = np.empty(W)
    near_o = np.empty(W, dtype=np.bool_)
    near_v = np.empty(W, dtype=np.bool_)
    close = np.empty(W, dtype=np.bool_)
    touching = pair_inflate * pair_inflate * (1.0 + BROAD_PHASE_SLACK)
    for r0 in range(lo, hi, W):
        w = min(W, hi - r0)
        for x in range(w):
            b = r0 + x
            for p in range(n):
                moved[p, x] = travel[b, p]
                for c in range(3):
                    P[p, c, x] = points[b, p, c]
            for k in range(K):
                R[k, x], H[k, x] = radius[b, k], half_height[b, k]
                cylinder[k, x], on[k, x] = is_cylinder[b, k], active[b, k]
                for c in range(3):
                    C[k, c, x] = centers[b, k, c]
            near_o[x] = False
            near_v[x] = False
            close[x] = False
        for k in range(K):  # 0: balls in every scene of the block, 1: cylinders, 2: both
            balls = cylinders = False
            for x in range(w):
                if on[k, x]:
                    if cylinder[k, x]:
                        cylinders = True
                    else:
                        balls = True
            kind[k] = 2 if balls and cylinders else 1 if cylinders else 0
        for p in range(n):
            for x in range(w):
                best[x] = far
            for k in range(K):
                if kind[k] == 0:  # every scene's slot k a ball (or off): one root, not three
                    for x in range(w):
                        qx = P[p, 0, x] - C[k, 0, x]
                        qy = P[p, 1, x] - C[k, 1, x]
                        qz = P[p, 2, x] - C[k, 2, x]
                        d = np.sqrt(qx * qx + qy * qy + qz * qz) - R[k, x]
                        if on[k, x] and d < best[x]:  # an inactive slot is skipped
                            best[x] = d
                    continue
                for x in range(w):
                    qx = P[p, 0, x] - C[k, 0, x]
                    qy = P[p, 1, x] - C[k, 1, x]
                    qz = P[p, 2, x] - C[k, 2, x]
                    dr = np.sqrt(qx * qx + qy * qy) - R[k, x]
                    dz = np.abs(qz) - H[k, x]
                    out_r = dr if dr > 0.0 else 0.0
                    out_z = dz if dz > 0.0 else 0.0
                    inner = dr if dr > dz else dz
                    d = (inner if inner < 0.0 else 0.0) + np.sqrt(out_r * out_r + out_z * out_z)
                    if kind[k] == 2 and not cylinder[k, x]:
                        d = np.sqrt(qx * qx + qy * qy + qz * qz) - R[k, x]
                    if on[k, x] and d < best[x]:
                        best[x] = d
            for x in range(w):
                # without a single slot, Contacts.obstacle_clearance says "far" as it is
                gap = best[x] - inflate if K > 0 else far
                clearance[r0 + x, p] = gap
                obstacle_hit[r0 + x, p] = gap < 0.0
                vehicle_hit[r0 + x, p] = False
                near_o[x] = near_o[x] or gap - moved[p, x] - obstacle_travel[r0 + x] <= 0.0
        for q in range(first.shape[0]):
            i, j = first[q], second[q]
            for x in range(w):
                dx = P[i, 0, x] - P[j, 0, x]
                dy = P[i, 1, x] - P[j, 1, x]
                dz = P[i, 2, x] - P[j, 2, x]
                d2 = dx**2 + dy**2 + dz**2
                reach = pair_inflate + moved[i, x] + moved[j, x]
                near_v[x] = near_v[x] or d2 <= reach * reach * (1.0 + BROAD_PHASE_SLACK)
                close[x] = close[x] or d2 <= touching
        for x in range(w):
            b = r0 + x
            near_obstacle[b] = near_o[x]
            near_vehicle[b] = near_v[x]
            if close[x]:  # a pair may be in contact: Contacts.vehicle_gaps' exact test, pair by pair
                for q in range(first.shape[0]):
                    i, j = first[q], second[q]
                    if _gap(points, b, i, j, pair_inflate) < 0.0:
                        vehicle_hit[b, i] = True
                        vehicle_hit[b, j] = True


def period_contacts(
    field,
    center: Array,
    time: Array,
    far: float,
    inflate: float,
    travel: Array,
    obstacle_travel: Array,
    first: Array,
    second: Array,
) -> tuple[Array, Array, Array, bool, bool]:
    """At the end of a control period, for centres (B, n, 3) [m] at times (B,) [s] among the
    obstacles of ``field``: obstacle contact (B, n); clearance (B, n) [m], the least signed
    distance minus ``inflate`` (the hull radius; ``far`` − ``inflate`` without an active
    obstacle, ``far`` in a field without slots); vehicle contact (B, n), the pairs ``first``,
    ``second`` (P,) closer than twice the hull radius; and the broad phase's answers: whether
    any vehicle may have touched an obstacle during the period, having covered ``travel``
    (B, n) [m] while the obstacles moved ``obstacle_travel`` (B,) [m], and whether any pair
    may have touched."""
    B, n = center.shape[:2]
    clearance = np.empty((B, n))
    obstacle_hit = np.empty((B, n), dtype=np.bool_)
    vehicle_hit = np.empty((B, n), dtype=np.bool_)
    near_obstacle = np.empty(B, dtype=np.bool_)
    near_vehicle = np.empty(B, dtype=np.bool_)
    c = np.ascontiguousarray
    _period_contacts(
        B,
        c(center, dtype=np.float64),
        *_field_arrays(field, time),
        float(far),
        float(inflate),
        c(travel, dtype=np.float64),
        c(obstacle_travel, dtype=np.float64),
        first,
        second,
        2.0 * float(inflate),
        clearance,
        obstacle_hit,
        vehicle_hit,
        near_obstacle,
        near_vehicle,
    )
    return obstacle_hit, clearance, vehicle_hit, bool(near_obstacle.any()), bool(near_vehicle.any())
