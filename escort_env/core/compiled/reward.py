"""Kernels of the rewards: each agent's sum of its edges' squared errors (reference:
``reward.agent_rewards``, ``edge_error**2 @ incidence.T``), and all five terms with their
total in one pass (reference: ``reward.agent_rewards`` itself; at B = 1024 its numpy took
150 µs, most of it reductions over short axes and broadcast copies).

Why a kernel for one product: numpy hands that (B, l) × (l, A) product to BLAS, whose worker
threads then spin for a while after the call and take the second core from the next kernel's
thread (measured on 2 cores: the whole ``EscortVecEnv.step`` at B = 4096 took 25 ms with them
spinning, 19 ms with one BLAS thread). The incidence is sparse (two agents an edge), so the
sum over each agent's own edges is also less arithmetic."""

from __future__ import annotations

import numpy as np

from .arrays import kept_per
from .jit_options import jit
from .rows import rows_kernel as _rows

Array = np.ndarray

__all__ = ["edge_sums", "edge_sums_eligible", "agent_rewards", "rewards_eligible"]


@jit
def _own_edges(error, b, edges, count, a):  # pragma: no cover - compiled
    """Σ e² over agent a's edges in scene b, in the edges' order."""
    acc = 0.0
    for k in range(count[a]):
        e = error[b, edges[a, k]]
        acc += e * e
    return acc


@_rows(light=True)
def _edge_sums(lo, hi, error, edges, count, out):  # pragma: no cover - compiled
    for b in range(lo, hi):
        for a in range(edges.shape[0]):
            out[b, a] = _own_edges(error, b, edges, count, a)


_tables: dict[tuple, tuple] = {}


def _edge_table(incidence: Array) -> tuple[Array, Array] | None:
    """(A, D) each agent's edges in increasing order (padded), and their counts (A,), or None
    when ``incidence`` is not 0/1."""
    values = np.asarray(incidence)
    if not np.all((values == 0) | (values == 1)):
        return None
    touches = values == 1
    count = touches.sum(axis=-1).astype(np.int64)
    edges = np.zeros((touches.shape[0], max(1, int(count.max(initial=0)))), dtype=np.int64)
    for a, row in enumerate(touches):
        found = np.flatnonzero(row)
        edges[a, : len(found)] = found
    return edges, count


def _table(incidence: Array) -> tuple[Array, Array] | None:
    # kept per incidence array: the task holds one for its life and never changes it
    return kept_per(_tables, incidence, lambda: _edge_table(incidence))


def edge_sums_eligible(edge_error: Array, incidence: Array) -> bool:
    """Whether ``edge_sums`` applies: a 0/1 incidence (A, l) and errors (B, l)."""
    return np.ndim(incidence) == 2 and np.ndim(edge_error) == 2 and _table(incidence) is not None


def edge_sums(edge_error: Array, incidence: Array) -> Array:
    """Σ over agent a's edges of e² (B, A) for ``edge_error`` (B, l) and a 0/1 ``incidence``
    (A, l)."""
    edges, count = _table(incidence)
    error = np.ascontiguousarray(edge_error, dtype=np.float64)
    out = np.empty((error.shape[0], edges.shape[0]))
    _edge_sums(error.shape[0], error, edges, count, out)
    return out


@_rows(light=True)
def _agent_rewards(
    lo,
    hi,
    error,
    edges,
    count,
    tracking,
    actions,
    contact,
    escorted,
    w,
    formation,
    track,
    control,
    collision,
    escort,
    total,
):  # pragma: no cover - compiled
    # the reference's arithmetic in its order: (-w·x)/degree, a left-to-right sum of the three
    # squares (numpy's reduce over a short axis), and the terms added up from 0 in dict order
    A = edges.shape[0]
    for b in range(lo, hi):
        t = -w[1] * (tracking[b] * tracking[b])
        e = w[4] * (1.0 if escorted[b] else 0.0)
        for a in range(A):
            f = (-w[0] * _own_edges(error, b, edges, count, a)) / max(float(count[a]), 1.0)
            u0, u1, u2 = actions[b, a, 0], actions[b, a, 1], actions[b, a, 2]
            c = -w[2] * ((u0 * u0 + u1 * u1) + u2 * u2)
            k_ = -w[3] * (1.0 if contact[b, a] else 0.0)
            formation[b, a], track[b, a], control[b, a], collision[b, a], escort[b, a] = f, t, c, k_, e
            total[b, a] = ((((0.0 + f) + t) + c) + k_) + e


_KINDS = (np.float64, np.float64, np.float64, np.bool_, np.bool_)


def rewards_eligible(weights, edge_error, incidence, tracking_error, actions, contact, escorted) -> bool:
    """Whether ``agent_rewards`` applies: a 0/1 incidence (A, l), float64 errors (B, l), tracking
    errors (B,) and actions (B, A, 3), bool contacts (B, A) and hull flags (B,)."""
    inputs = (edge_error, tracking_error, actions, contact, escorted)
    if any(type(x) is not np.ndarray or x.dtype != kind for x, kind in zip(inputs, _KINDS)):
        return False
    if np.ndim(incidence) != 2 or edge_error.ndim != 2 or np.shape(incidence)[1] != edge_error.shape[1]:
        return False
    table = _table(incidence)
    if table is None:
        return False
    B, A = edge_error.shape[0], table[0].shape[0]
    shapes = ((B, edge_error.shape[1]), (B,), (B, A, 3), (B, A), (B,))
    return all(x.shape == shape for x, shape in zip(inputs, shapes))


def agent_rewards(
    weights, edge_error: Array, incidence: Array, tracking_error: Array, actions: Array, contact: Array, escorted: Array
) -> tuple[Array, dict[str, Array]]:
    """The rewards (B, A) and their terms, as ``reward.agent_rewards`` returns them, for
    ``weights`` (a ``RewardWeights``) and inputs that ``rewards_eligible`` accepts."""
    edges, count = _table(incidence)
    B, A = edge_error.shape[0], edges.shape[0]
    # the contacts of the agents' vehicles are a strided view of all vehicles' (a copy is cheap)
    edge_error, tracking_error, actions, contact, escorted = map(
        np.ascontiguousarray, (edge_error, tracking_error, actions, contact, escorted)
    )
    w = np.array([weights.formation, weights.tracking, weights.control, weights.collision, weights.escort])
    out = np.empty((6, B, A))
    _agent_rewards(B, edge_error, edges, count, tracking_error, actions, contact, escorted, w, *out)
    names = ("formation", "tracking", "control", "collision", "escort")
    return out[5], dict(zip(names, out[:5]))
