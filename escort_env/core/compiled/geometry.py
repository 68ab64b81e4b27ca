"""Kernels of the scene's geometry: obstacle distances, the contact queries and the observation
vector (references: ``ObstacleField.signed_distance``, ``Contacts``, ``observation.observe``);
the HOV-in-hull test is in ``hull``, a control period's contact pass in ``contacts``."""

from __future__ import annotations

import numpy as np

from .arrays import as_rows, contiguous, kept_per
from .jit_options import jit as _jit
from .rows import rows_kernel as _rows

Array = np.ndarray

__all__ = ["obstacle_distance", "obstacle_clearance", "observe", "vehicle_gaps", "edge_deviation", "edge_columns"]


# ---------------------------------------------------------------------------- obstacles
@_jit
def _distance(px, py, pz, centers, radius, half_height, is_cylinder, b, k):  # pragma: no cover - compiled
    qx = px - centers[b, k, 0]
    qy = py - centers[b, k, 1]
    qz = pz - centers[b, k, 2]
    if is_cylinder[b, k]:
        dr = np.sqrt(qx * qx + qy * qy) - radius[b, k]
        dz = np.abs(qz) - half_height[b, k]
        out_r = dr if dr > 0.0 else 0.0
        out_z = dz if dz > 0.0 else 0.0
        inner = dr if dr > dz else dz
        return (inner if inner < 0.0 else 0.0) + np.sqrt(out_r * out_r + out_z * out_z)
    return np.sqrt(qx * qx + qy * qy + qz * qz) - radius[b, k]


@_rows(light=True)
def _obstacle_distance(lo, hi, points, centers, radius, half_height, is_cylinder, active, far, out):  # pragma: no cover
    P, K = out.shape[1], out.shape[2]
    for b in range(lo, hi):
        for p in range(P):
            for k in range(K):
                if active[b, k]:
                    out[b, p, k] = _distance(
                        points[b, p, 0],
                        points[b, p, 1],
                        points[b, p, 2],
                        centers,
                        radius,
                        half_height,
                        is_cylinder,
                        b,
                        k,
                    )
                else:
                    out[b, p, k] = far


@_rows(light=True)
def _obstacle_clearance(
    lo, hi, points, centers, radius, half_height, is_cylinder, active, far, inflate, out
):  # pragma: no cover
    P = out.shape[1]
    K = active.shape[1]
    for b in range(lo, hi):
        for p in range(P):
            best = far
            for k in range(K):
                if active[b, k]:
                    d = _distance(
                        points[b, p, 0],
                        points[b, p, 1],
                        points[b, p, 2],
                        centers,
                        radius,
                        half_height,
                        is_cylinder,
                        b,
                        k,
                    )
                    if d < best:
                        best = d
            out[b, p] = best - inflate


def _field_arrays(field, time: Array) -> tuple[Array, Array, Array, Array, Array]:
    centers = np.ascontiguousarray(field.centers(time), dtype=np.float64)
    return centers, field.radius, field.half_height, field.is_cylinder, field.active


def obstacle_distance(field, points: Array, time: Array, far: float) -> Array:
    """``ObstacleField.signed_distance(points, time, normals=False)[0]``: (B, P, K) [m]."""
    B, P = points.shape[:2]
    out = np.empty((B, P, field.num_slots))
    _obstacle_distance(B, np.ascontiguousarray(points, dtype=np.float64), *_field_arrays(field, time), float(far), out)
    return out


def obstacle_clearance(field, points: Array, time: Array, far: float, inflate: float) -> Array:
    """The least signed distance over the obstacles minus ``inflate``, (B, P) [m]
    (``Contacts.obstacle_clearance``'s minimum, without the (B, P, K) intermediate)."""
    B, P = points.shape[:2]
    out = np.empty((B, P))
    _obstacle_clearance(
        B, np.ascontiguousarray(points, dtype=np.float64), *_field_arrays(field, time), float(far), float(inflate), out
    )
    return out


@_jit
def _nearest_obstacles(
    px,
    py,
    pz,
    b,
    centers,
    velocities,
    radius,
    half_height,
    is_cylinder,
    active,
    sensor_range,
    dist,
    taken,
    row,
    start,
    count,
):  # pragma: no cover
    """Write the ``count`` nearest obstacles of scene b to the point into row[start:], 8 each."""
    S = active.shape[1]
    for k in range(S):
        taken[k] = False
        if active[b, k]:
            dist[k] = _distance(px, py, pz, centers, radius, half_height, is_cylinder, b, k)
        else:
            dist[k] = np.inf
    for slot in range(count):
        # the nearest slot not yet taken; ties go to the lower index (a stable sort)
        best = -1
        for k in range(S):
            if not taken[k] and (best < 0 or dist[k] < dist[best]):
                best = k
        taken[best] = True
        valid = 1.0 if dist[best] <= sensor_range else 0.0
        o = start + 8 * slot
        row[o + 0] = (centers[b, best, 0] - px) * valid
        row[o + 1] = (centers[b, best, 1] - py) * valid
        row[o + 2] = (centers[b, best, 2] - pz) * valid
        row[o + 3] = velocities[b, best, 0] * valid
        row[o + 4] = velocities[b, best, 1] * valid
        row[o + 5] = velocities[b, best, 2] * valid
        row[o + 6] = radius[b, best] * valid
        row[o + 7] = valid


@_rows
def _observe(
    lo,
    hi,
    agents,
    pitch,
    yaw,
    trig,
    given,
    eta,
    pos,
    vel,
    dist,
    rate,
    broadcast,
    nbr,
    edge,
    mask,
    messages,
    held,
    arrived,
    ever,
    hov,
    num_obstacles,
    centers,
    velocities,
    radius,
    half_height,
    is_cylinder,
    active,
    sensor_range,
    out,
):  # pragma: no cover
    # held's fields sit at MessageField's offsets: position 0:3, velocity 3:6, broadcast 6:12
    A = out.shape[1]
    D = nbr.shape[1]
    S = active.shape[1]
    count = min(num_obstacles, S)
    slot_dist = np.empty(S)
    taken = np.empty(S, dtype=np.bool_)
    for b in range(lo, hi):
        for a in range(A):
            i = agents[a]
            row = out[b, a]
            if given:  # the simulator's (cos θ, sin θ, cos φ, sin φ); the row wants sin, cos
                row[0], row[1], row[2], row[3] = trig[b, i, 1], trig[b, i, 0], trig[b, i, 3], trig[b, i, 2]
            else:
                row[0], row[1] = np.sin(pitch[b, i]), np.cos(pitch[b, i])
                row[2], row[3] = np.sin(yaw[b, i]), np.cos(yaw[b, i])
            for c in range(3):
                row[4 + c] = eta[b, i, c]
                row[7 + c] = vel[b, i, c]
            base = 10
            for s in range(D):
                j, e = nbr[i, s], edge[i, s]
                if messages:
                    fresh = mask[i, s] and arrived[b, i, j]
                    known = 1.0 if mask[i, s] and ever[b, i, j] else 0.0
                    for c in range(3):
                        row[base + c] = (held[b, i, j, c] - pos[b, i, c]) * known
                        row[base + 3 + c] = (held[b, i, j, 3 + c] - vel[b, i, c]) * known
                else:
                    fresh = mask[i, s]
                    known = 1.0 if fresh else 0.0
                    for c in range(3):
                        row[base + c] = (pos[b, j, c] - pos[b, i, c]) * known
                        row[base + 3 + c] = (vel[b, j, c] - vel[b, i, c]) * known
                row[base + 6] = dist[b, e] * known
                row[base + 7] = rate[b, e] * known
                row[base + 8] = 1.0 if fresh else 0.0
                base += 9
            for c in range(6):
                row[base + c] = held[b, i, hov, 6 + c] if messages else broadcast[b, c]
            base += 6
            if count:
                _nearest_obstacles(
                    pos[b, i, 0],
                    pos[b, i, 1],
                    pos[b, i, 2],
                    b,
                    centers,
                    velocities,
                    radius,
                    half_height,
                    is_cylinder,
                    active,
                    sensor_range,
                    slot_dist,
                    taken,
                    row,
                    base,
                    count,
                )
            for q in range(base + 8 * count, base + 8 * num_obstacles):
                row[q] = 0.0  # slots beyond the field's obstacles (a wider ``out`` keeps its columns after them)


#: the kernel's stand-ins for the messages and the broadcast where there is no acoustic link
#: (it only reads them; left writable so that the kernel keeps one signature)
_NO_MESSAGES = (np.zeros((1, 1, 1, 12)), np.zeros((1, 1, 1), dtype=np.bool_), np.zeros((1, 1, 1), dtype=np.bool_))
_NO_BROADCAST = np.zeros((1, 6))
_NO_TRIG = np.zeros((1, 1, 4))


def observe(
    agents: Array,
    pitch: Array,
    yaw: Array,
    body_velocity: Array,
    hand_position: Array,
    hand_velocity: Array,
    distance: Array,
    distance_rate: Array,
    tracking_error: Array,
    desired_velocity: Array,
    table: tuple[Array, Array, Array],
    obstacles,
    time: Array,
    size: int,
    num_obstacles: int,
    sensor_range: float,
    received,
    attitude_trig: Array | None = None,
    out: Array | None = None,
) -> Array:
    """``observation.observe``: (B, A, size) float32, written in one pass. ``attitude_trig``
    (B, n, 4): the state's cos θ, sin θ, cos φ, sin φ if known, else the kernel takes them
    (libm's sines, as numpy's). ``out``: a C-contiguous float32 (B, A, W ≥ size) array whose
    first ``size`` columns receive the observations (the rest is left as it was; checked by
    ``observation.observe``); returned."""
    B, n = hand_position.shape[:2]

    c = contiguous
    if out is None:
        out = np.empty((B, len(agents), size), dtype=np.float32)  # the kernel writes every entry
    if received is None:
        held, arrived, ever = _NO_MESSAGES
        broadcast = np.concatenate((tracking_error, desired_velocity), axis=-1)
    else:
        held, arrived, ever = c(received.held), c(received.arrived, np.bool_), c(received.ever, np.bool_)
        broadcast = _NO_BROADCAST
    centers = c(obstacles.centers(time))
    velocities = c(obstacles.velocities(time))
    nbr, edge, mask = table
    _observe(
        B,
        c(agents, np.int64),
        c(pitch),
        c(yaw),
        _NO_TRIG if attitude_trig is None else c(attitude_trig),
        attitude_trig is not None,
        c(body_velocity),
        c(hand_position),
        c(hand_velocity),
        c(distance),
        c(distance_rate),
        c(broadcast),
        c(nbr, np.int64),
        c(edge, np.int64),
        c(mask, np.bool_),
        received is not None,
        held,
        arrived,
        ever,
        n - 1,
        int(num_obstacles),
        centers,
        velocities,
        obstacles.radius,
        obstacles.half_height,
        obstacles.is_cylinder,
        obstacles.active,
        float(sensor_range),
        out,
    )
    return out


@_jit
def _gap(center, b, i, j, inflate):  # pragma: no cover - compiled
    """Hull-to-hull gap of vehicles i and j of scene b (``Contacts.vehicle_gaps``' arithmetic)."""
    dx = center[b, i, 0] - center[b, j, 0]
    dy = center[b, i, 1] - center[b, j, 1]
    dz = center[b, i, 2] - center[b, j, 2]
    return np.sqrt(dx**2 + dy**2 + dz**2) - inflate


@_rows(light=True)
def _vehicle_gaps(lo, hi, center, first, second, inflate, hit, gap):  # pragma: no cover - compiled
    for b in range(lo, hi):
        for q in range(first.shape[0]):
            i, j = first[q], second[q]
            g = _gap(center, b, i, j, inflate)
            gap[b, q] = g
            if g < 0.0:
                hit[b, i] = True
                hit[b, j] = True


def vehicle_gaps(center: Array, first: Array, second: Array, inflate: float) -> tuple[Array, Array]:
    """``Contacts.vehicle_gaps``: contact flags (B, n) and the gap of every pair (i, j) of
    ``first``, ``second`` (P,) [m], hull to hull (``inflate``: twice the hull radius)."""
    B, n = center.shape[:2]
    hit = np.zeros((B, n), dtype=np.bool_)
    gap = np.empty((B, len(first)))
    _vehicle_gaps(B, np.ascontiguousarray(center), first, second, float(inflate), hit, gap)
    return hit, gap


@_jit
def _deviation(position, b, i, j, desired):  # pragma: no cover - compiled
    """‖p_i − p_j‖ − d of scene b: ``predicates.edge_deviation``'s arithmetic, in its order."""
    dx = position[b, i, 0] - position[b, j, 0]
    dy = position[b, i, 1] - position[b, j, 1]
    dz = position[b, i, 2] - position[b, j, 2]
    return np.sqrt(dx * dx + dy * dy + dz * dz) - desired


@_rows(light=True)
def _edge_deviation(lo, hi, position, first, second, distance, out):  # pragma: no cover - compiled
    for b in range(lo, hi):
        for e in range(first.shape[0]):
            out[b, e] = _deviation(position, b, first[e], second[e], distance[b, e])


_columns: dict[tuple, tuple] = {}


def edge_columns(edges: Array) -> tuple[Array, Array]:
    """The two columns of an (l, 2) edge array as contiguous int64 arrays, as the kernels read
    them; kept per edge array (a formation's lives as long as its task, and this runs every
    control period)."""

    def split() -> tuple[Array, Array]:
        e = np.asarray(edges, dtype=np.int64)
        return np.ascontiguousarray(e[:, 0]), np.ascontiguousarray(e[:, 1])

    return kept_per(_columns, edges, split)


def edge_deviation(position: Array, edges: Array, distance: Array) -> Array:
    """``predicates.edge_deviation`` for (B, n, 3) positions, (l, 2) edges, (B, l) distances."""
    B = position.shape[0]
    out = np.empty((B, len(edges)))
    first, second = edge_columns(edges)
    _edge_deviation(
        B,
        np.ascontiguousarray(position, dtype=np.float64),
        first,
        second,
        as_rows(distance, out.shape),
        out,
    )
    return out
