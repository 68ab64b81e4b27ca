"""Per-agent observations and the global state, batched over scenes (layout below).

An agent observes only what it could measure (no absolute positions). Layout of one agent's
observation vector (``ObservationLayout`` gives each block as a named slice; D is the largest
degree of the rigidity graph, K the number of obstacle slots):

==================  =====  =====================================================================
block               size   content
==================  =====  =====================================================================
``attitude``        4      sin θ, cos θ, sin φ, cos φ of the agent's own vehicle
``body_velocity``   3      η = (v [m/s], w_θ [rad/s], w_φ [rad/s])
``hand_velocity``   3      ṗ_i [m/s], Earth frame (INS/DVL)
``neighbours``      9 D    per graph neighbour j (padded): p_j − p_i (3) [m], ṗ_j − ṗ_i (3)
                           [m/s], d_ij (1) [m], ḋ_ij (1) [m/s], mask (1)
``broadcast``       6      the HOV's tracking error e_t = p_t − p_n (3) [m] and v_d (3) [m/s]
``obstacles``       8 K    the K nearest obstacles within ``sensor_range`` of p_i: centre − p_i
                           (3) [m], velocity (3) [m/s], radius (1) [m], mask (1)
==================  =====  =====================================================================

Padding slots are zero with mask 0. ``state`` is the centralised-critic view: every vehicle's
hand position relative to the HOV, hand velocity, attitude and body velocity, the waypoint
relative to the HOV and its velocity, and d_ij, ḋ_ij.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..compiled import geometry as geometry_kernels
from ..compiled.dispatch import accelerated
from ..physics.obstacles import ObstacleField
from ..sensing.messages import MessageField, Received

Array = np.ndarray

__all__ = ["ObservationLayout", "neighbour_table", "observe", "global_state", "state_size"]

NEIGHBOUR_WIDTH = 9
OBSTACLE_WIDTH = 8


@dataclass(frozen=True)
class ObservationLayout:
    """Sizes and named slices of an agent's observation vector."""

    max_degree: int
    num_obstacles: int

    @property
    def blocks(self) -> dict[str, int]:
        return {
            "attitude": 4,
            "body_velocity": 3,
            "hand_velocity": 3,
            "neighbours": NEIGHBOUR_WIDTH * self.max_degree,
            "broadcast": 6,
            "obstacles": OBSTACLE_WIDTH * self.num_obstacles,
        }

    @property
    def slices(self) -> dict[str, slice]:
        out, start = {}, 0
        for name, size in self.blocks.items():
            out[name] = slice(start, start + size)
            start += size
        return out

    @property
    def size(self) -> int:
        return sum(self.blocks.values())


def neighbour_table(edges: Array, n: int) -> tuple[Array, Array, Array]:
    """For every vehicle its neighbours (n, D), the edge of each (n, D), and a mask (n, D)."""
    e = np.asarray(edges)
    lists = [[] for _ in range(n)]
    for k, (i, j) in enumerate(e):
        lists[i].append((j, k))
        lists[j].append((i, k))
    D = max(len(x) for x in lists)
    nbr = np.zeros((n, D), dtype=np.intp)
    edge = np.zeros((n, D), dtype=np.intp)
    mask = np.zeros((n, D), dtype=bool)
    for i, items in enumerate(lists):
        for s, (j, k) in enumerate(items):
            nbr[i, s], edge[i, s], mask[i, s] = j, k, True
    return nbr, edge, mask


def _check_out(out: Array, rows: tuple[int, int], size: int) -> None:
    """``observe``'s ``out``: C-contiguous float32 (B, A, W ≥ size), or a ValueError that says so."""
    if not (
        type(out) is np.ndarray
        and out.dtype == np.float32
        and out.ndim == 3
        and out.shape[:2] == rows
        and out.shape[2] >= size
        and out.flags.c_contiguous
    ):
        raise ValueError(
            f"out must be a C-contiguous float32 array of shape ({rows[0]}, {rows[1]}, >= {size}), got "
            f"{getattr(out, 'dtype', type(out).__name__)} {np.shape(out)}"
        )


def _observe_kernel(
    agents,
    pitch,
    yaw,
    body_velocity,
    hand_position,
    hand_velocity,
    distance,
    distance_rate,
    tracking_error,
    desired_velocity,
    table,
    obstacles,
    time,
    layout,
    sensor_range,
    received=None,
    attitude_trig=None,
    out=None,
) -> Array:
    if out is not None:
        _check_out(out, (hand_position.shape[0], len(agents)), layout.size)
    return geometry_kernels.observe(
        agents,
        pitch,
        yaw,
        body_velocity,
        hand_position,
        hand_velocity,
        distance,
        distance_rate,
        tracking_error,
        desired_velocity,
        table,
        obstacles,
        time,
        layout.size,
        layout.num_obstacles,
        sensor_range,
        received,
        attitude_trig,
        out,
    )


@accelerated(_observe_kernel)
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
    obstacles: ObstacleField,
    time: Array,
    layout: ObservationLayout,
    sensor_range: float,
    received: Received | None = None,
    attitude_trig: Array | None = None,
    out: Array | None = None,
) -> Array:
    """Observations (B, A, size) float32 for the vehicles ``agents`` (A,) of every scene; with
    ``out`` (float32 (B, A, W ≥ size), C-contiguous) they are written into its first ``size``
    columns and ``out`` is returned (a caller's row with more columns after them).

    Positions and velocities are what the agents measure (pass them through sensor noise
    first); ``tracking_error`` and ``desired_velocity`` are the HOV's broadcast (B, 3).
    ``received`` — what each receiver holds of each sender after the acoustic channel
    (``messages.Received``) — replaces the neighbours' positions and velocities and the broadcast; a neighbour
    whose message did not arrive keeps its last values and gets mask 0; one never heard from is
    all zeros. ``attitude_trig`` (B, n, 4): cos θ, sin θ, cos φ, sin φ of ``pitch`` and ``yaw``
    if the caller has them (``Sim.attitude_trig``; the compiled path reads them, the numpy
    reference takes its own).
    """
    if out is not None:
        _check_out(out, (hand_position.shape[0], len(agents)), layout.size)
    nbr, edge, mask = (t[agents] for t in table)  # (A, D)
    B, A = hand_position.shape[0], len(agents)
    p_i = hand_position[:, agents]  # (B, A, 3)
    v_i = hand_velocity[:, agents]
    if received is None:
        nb_p, nb_v = hand_position[:, nbr], hand_velocity[:, nbr]  # (B, A, D, 3)
        fresh = known = np.broadcast_to(mask, (B, A, nbr.shape[1]))
        broadcast = np.broadcast_to(np.concatenate((tracking_error, desired_velocity), axis=-1)[:, None, :], (B, A, 6))
    else:
        msg = received.held[:, agents[:, None], nbr]  # (B, A, D, MESSAGE_SIZE)
        nb_p, nb_v = msg[..., MessageField.POSITION], msg[..., MessageField.VELOCITY]
        fresh = mask[None] & received.arrived[:, agents[:, None], nbr]
        known = mask[None] & received.ever[:, agents[:, None], nbr]
        hov = hand_position.shape[1] - 1
        # zeros until the HOV's first message arrives
        broadcast = received.held[:, agents, hov, MessageField.BROADCAST]
    m = fresh[..., None].astype(float)
    rel_p = nb_p - p_i[:, :, None, :]
    rel_v = nb_v - v_i[:, :, None, :]
    known = known[..., None].astype(float)  # held values stay visible; the mask says they are stale
    neighbours = np.concatenate(
        (
            rel_p * known,
            rel_v * known,
            distance[:, edge][..., None] * known,
            distance_rate[:, edge][..., None] * known,
            m,
        ),
        axis=-1,
    ).reshape(B, A, -1)
    th, ph = pitch[:, agents], yaw[:, agents]
    parts = [
        np.stack((np.sin(th), np.cos(th), np.sin(ph), np.cos(ph)), axis=-1),
        body_velocity[:, agents],
        v_i,
        neighbours,
        broadcast,
    ]
    K = layout.num_obstacles
    if K:
        obs_block = np.zeros((B, A, K, OBSTACLE_WIDTH))
        if obstacles.num_slots:
            sdf, _ = obstacles.signed_distance(p_i, time, normals=False)  # (B, A, S)
            sdf = np.where(obstacles.active[:, None, :], sdf, np.inf)
            order = np.argsort(sdf, axis=-1)[..., :K]  # nearest first
            k = order.shape[-1]
            near = np.take_along_axis(sdf, order, axis=-1)
            valid = (near <= sensor_range)[..., None].astype(float)
            idx = order[..., None]
            centers = np.take_along_axis(obstacles.centers(time)[:, None], idx, axis=2)  # (B, A, k, 3)
            velocities = np.take_along_axis(obstacles.velocities(time)[:, None], idx, axis=2)
            radius = np.take_along_axis(obstacles.radius[:, None], order, axis=2)
            obs_block[..., :k, 0:3] = (centers - p_i[:, :, None, :]) * valid
            obs_block[..., :k, 3:6] = velocities * valid
            obs_block[..., :k, 6] = radius * valid[..., 0]
            obs_block[..., :k, 7] = valid[..., 0]
        parts.append(obs_block.reshape(B, A, -1))
    rows = np.concatenate(parts, axis=-1).astype(np.float32)
    if out is None:
        return rows
    out[..., : rows.shape[-1]] = rows
    return out


def state_size(n: int, l: int) -> int:
    """Length of ``global_state`` for n vehicles and l edges."""
    return n * 13 + 6 + 2 * l


def global_state(
    pitch: Array,
    yaw: Array,
    body_velocity: Array,
    hand_position: Array,
    hand_velocity: Array,
    waypoint: Array,
    waypoint_velocity: Array,
    distance: Array,
    distance_rate: Array,
) -> Array:
    """Centralised state (B, state_size) float32, positions relative to the HOV (the last vehicle)."""
    B = hand_position.shape[0]
    hov = hand_position[:, -1:, :]
    parts = [
        (hand_position - hov).reshape(B, -1),
        hand_velocity.reshape(B, -1),
        np.stack((np.sin(pitch), np.cos(pitch), np.sin(yaw), np.cos(yaw)), axis=-1).reshape(B, -1),
        body_velocity.reshape(B, -1),
        waypoint - hov[:, 0],
        waypoint_velocity,
        distance,
        distance_rate,
    ]
    return np.concatenate(parts, axis=-1).astype(np.float32)
