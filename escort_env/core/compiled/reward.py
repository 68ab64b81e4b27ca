"""Kernel of the rewards' formation term: each agent's sum of its edges' squared errors
(reference: ``reward.agent_rewards``, ``edge_error**2 @ incidence.T``).

Why a kernel for one product: numpy hands that (B, l) × (l, A) product to BLAS, whose worker
threads then spin for a while after the call and take the second core from the next kernel's
thread (measured on 2 cores: the whole ``EscortVecEnv.step`` at B = 4096 took 25 ms with them
spinning, 19 ms with one BLAS thread). The incidence is sparse (two agents an edge), so the
sum over each agent's own edges is also less arithmetic."""

from __future__ import annotations

import numpy as np

from .switch import kept_per
from .switch import rows_kernel as _rows

Array = np.ndarray

__all__ = ["edge_sums"]


@_rows(light=True)
def _edge_sums(lo, hi, error, edges, count, out):  # pragma: no cover - compiled
    A = edges.shape[0]
    for b in range(lo, hi):
        for a in range(A):
            acc = 0.0
            for k in range(count[a]):
                e = error[b, edges[a, k]]
                acc += e * e
            out[b, a] = acc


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


def edge_sums(edge_error: Array, incidence: Array) -> Array | None:
    """Σ over agent a's edges of e² (B, A) for ``edge_error`` (B, l) and a 0/1 ``incidence``
    (A, l); None for any other incidence (the caller's product handles it)."""
    # kept per incidence array: the task holds one for its life and never changes it
    table = kept_per(_tables, incidence, lambda: _edge_table(incidence))
    if table is None:
        return None
    edges, count = table
    error = np.ascontiguousarray(edge_error, dtype=np.float64)
    out = np.empty((error.shape[0], edges.shape[0]))
    _edge_sums(error.shape[0], error, edges, count, out)
    return out
