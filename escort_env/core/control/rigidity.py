"""Rigidity graph of the formation (docs/equations.md §2, eq. 1-2, Lemma 1), batched.

Positions ``p`` are ``(..., n, 3)`` [m]; ``edges`` is an ``(l, 2)`` integer array of vehicle
index pairs ``(i, j)``. For edge ``k = (i, j)`` the edge function is ``f_k = ‖p_i − p_j‖²``
and row ``k`` of the rigidity matrix ``R = ½ ∂f/∂p`` holds ``(p_i − p_j)ᵀ`` in the columns of
vehicle ``i`` and ``−(p_i − p_j)ᵀ`` in those of ``j``.

The controller never needs ``R`` as a dense ``(l, 3n)`` matrix: ``R v``, ``Rᵀ λ`` and the
Gram matrix ``R Rᵀ = (H Hᵀ) ⊙ (P̃ P̃ᵀ)`` (``H`` the ``(l, n)`` signed incidence matrix, ``P̃``
the ``(l, 3)`` edge vectors) are computed from the edge vectors directly, which is what
``apply_rigidity``, ``apply_rigidity_transpose``, ``rigidity_gram`` and
``regularized_pinv_apply`` do. The dense matrix is kept for rank checks and tests.
"""

from __future__ import annotations

import itertools

import numpy as np

Array = np.ndarray

__all__ = [
    "as_edges",
    "incidence_matrix",
    "edge_vectors",
    "edge_function",
    "rigidity_matrix",
    "rigidity_rank_target",
    "rigidity_rank",
    "is_infinitesimally_rigid",
    "is_minimally_rigid",
    "minimally_rigid_edges",
    "apply_rigidity",
    "apply_rigidity_transpose",
    "rigidity_gram",
    "regularized_pinv_apply",
    "DEFAULT_PINV_DAMPING",
]

#: Damping λ [m] of the regularised pseudo-inverse. Against the paper's formations (edges of
#: metres, singular values of R of the order of metres) λ² = 1e-4 m² changes R⁺x by ~1e-5
#: relatively, while it bounds ‖R⁺x‖ by ‖x‖ / (2 λ) at a degenerate framework.
DEFAULT_PINV_DAMPING = 1e-2


def as_edges(edges: Array, n: int | None = None) -> Array:
    """Validate an edge list and return it as an ``(l, 2)`` int array."""
    e = np.asarray(edges)
    if e.ndim != 2 or e.shape[1] != 2 or not np.issubdtype(e.dtype, np.integer):
        if e.size == 0:
            return np.zeros((0, 2), dtype=np.intp)
        raise ValueError(
            f"edges must be an (l, 2) array of integer vehicle indices, got shape {e.shape}, dtype {e.dtype}"
        )
    if np.any(e[:, 0] == e[:, 1]):
        raise ValueError(f"edges must join two different vehicles, got self-loops {e[e[:, 0] == e[:, 1]].tolist()}")
    if n is not None and e.size and (e.min() < 0 or e.max() >= n):
        raise ValueError(f"edge indices must lie in [0, {n}), got {e.min()}..{e.max()}")
    return e.astype(np.intp, copy=False)


def incidence_matrix(edges: Array, n: int) -> Array:
    """Signed incidence matrix H, shape (l, n): +1 at i and −1 at j for edge (i, j)."""
    e = as_edges(edges, n)
    H = np.zeros((len(e), n))
    H[np.arange(len(e)), e[:, 0]] = 1.0
    H[np.arange(len(e)), e[:, 1]] = -1.0
    return H


def _check_positions(p: Array) -> Array:
    p = np.asarray(p, dtype=float)
    if p.ndim < 2 or p.shape[-1] != 3:
        raise ValueError(f"positions must have shape (..., n, 3), got {p.shape}")
    return p


def edge_vectors(p: Array, edges: Array) -> Array:
    """p̃_k = p_i − p_j for every edge, shape (..., l, 3)."""
    p = _check_positions(p)
    e = as_edges(edges, p.shape[-2])
    return p[..., e[:, 0], :] - p[..., e[:, 1], :]


def edge_function(p: Array, edges: Array) -> Array:
    """f(p)_k = ‖p_i − p_j‖² (eq. 1), shape (..., l)."""
    d = edge_vectors(p, edges)
    return d[..., 0] ** 2 + d[..., 1] ** 2 + d[..., 2] ** 2


def rigidity_matrix(p: Array, edges: Array) -> Array:
    """Dense rigidity matrix R = ½ ∂f/∂p (eq. 2), shape (..., l, 3n)."""
    p = _check_positions(p)
    n = p.shape[-2]
    e = as_edges(edges, n)
    d = edge_vectors(p, e)
    R = np.zeros(p.shape[:-2] + (len(e), n, 3))
    rows = np.arange(len(e))
    R[..., rows, e[:, 0], :] = d
    R[..., rows, e[:, 1], :] = -d
    return R.reshape(p.shape[:-2] + (len(e), 3 * n))


def rigidity_rank_target(n: int) -> int:
    """Rank of R for an infinitesimally rigid framework of n points in 3D."""
    if n >= 3:
        return 3 * n - 6
    return 1 if n == 2 else 0


def rigidity_rank(p: Array, edges: Array, tol: float | None = None) -> Array:
    """Numerical rank of R, shape (...)."""
    R = rigidity_matrix(p, edges)
    if R.shape[-2] == 0:
        return np.zeros(R.shape[:-2], dtype=int)
    return np.linalg.matrix_rank(R, tol=tol)


def is_infinitesimally_rigid(p: Array, edges: Array, tol: float | None = None) -> Array:
    """True where rank R = 3n − 6 (Lemma 1), shape (...)."""
    p = _check_positions(p)
    return rigidity_rank(p, edges, tol) == rigidity_rank_target(p.shape[-2])


def is_minimally_rigid(p: Array, edges: Array, tol: float | None = None) -> Array:
    """True where the framework is infinitesimally rigid with exactly 3n − 6 edges."""
    p = _check_positions(p)
    e = as_edges(edges, p.shape[-2])
    rigid = is_infinitesimally_rigid(p, e, tol)
    return np.logical_and(rigid, len(e) == rigidity_rank_target(p.shape[-2]))


def minimally_rigid_edges(points: Array, tol: float = 1e-9) -> Array:
    """Choose a minimally rigid edge set for one framework by rank (docs/equations.md §2).

    Pairs are tried from the shortest to the longest (ties by index) and kept when they raise
    the rank of R, until it reaches 3n − 6.

    Args:
        points: nominal positions (n, 3) [m].
        tol: relative singular-value tolerance of the rank test.

    Returns:
        edges (3n − 6, 2), each row (i, j) with i < j.

    Raises:
        ValueError: if the points do not span 3D (coplanar, collinear or coincident), so that
            no edge set is rigid.
    """
    pts = _check_positions(points)
    if pts.ndim != 2:
        raise ValueError(f"minimally_rigid_edges takes one framework (n, 3), got {pts.shape}")
    n = len(pts)
    target = rigidity_rank_target(n)
    pairs = sorted(itertools.combinations(range(n), 2), key=lambda ij: (np.linalg.norm(pts[ij[0]] - pts[ij[1]]), ij))
    chosen: list[tuple[int, int]] = []
    rows = np.zeros((0, 3 * n))
    scale = max(float(np.ptp(pts, axis=0).max()), 1e-12)
    for i, j in pairs:
        row = np.zeros(3 * n)
        row[3 * i : 3 * i + 3] = (pts[i] - pts[j]) / scale
        row[3 * j : 3 * j + 3] = -(pts[i] - pts[j]) / scale
        trial = np.vstack((rows, row))
        if np.linalg.matrix_rank(trial, tol=tol * max(1.0, np.sqrt(n))) > len(rows):
            rows = trial
            chosen.append((i, j))
            if len(chosen) == target:
                return np.array(chosen, dtype=np.intp)
    raise ValueError(
        f"these {n} points cannot carry a rigid framework: the best edge set reaches rank "
        f"{len(chosen)} < 3n-6 = {target}; the points are coplanar, collinear or coincide"
    )


def apply_rigidity(p: Array, edges: Array, v: Array) -> Array:
    """R(p) v without forming R: (R v)_k = p̃_k · (v_i − v_j), shape (..., l)."""
    d = edge_vectors(p, edges)
    dv = edge_vectors(v, edges)
    return d[..., 0] * dv[..., 0] + d[..., 1] * dv[..., 1] + d[..., 2] * dv[..., 2]


def apply_rigidity_transpose(p: Array, edges: Array, lam: Array) -> Array:
    """R(p)ᵀ λ without forming R, returned per vehicle, shape (..., n, 3)."""
    p = _check_positions(p)
    n = p.shape[-2]
    H = incidence_matrix(edges, n)
    weighted = edge_vectors(p, edges) * np.asarray(lam, dtype=float)[..., None]
    return np.matmul(H.T, weighted)


def rigidity_gram(p: Array, edges: Array) -> Array:
    """R Rᵀ = (H Hᵀ) ⊙ (P̃ P̃ᵀ), shape (..., l, l)."""
    p = _check_positions(p)
    H = incidence_matrix(edges, p.shape[-2])
    d = edge_vectors(p, edges)
    inner = (
        d[..., :, None, 0] * d[..., None, :, 0]
        + d[..., :, None, 1] * d[..., None, :, 1]
        + d[..., :, None, 2] * d[..., None, :, 2]
    )
    return (H @ H.T) * inner


def regularized_pinv_apply(p: Array, edges: Array, x: Array, damping: float = DEFAULT_PINV_DAMPING) -> Array:
    """Damped least-squares R⁺x = Rᵀ (R Rᵀ + λ² I)⁻¹ x, shape (..., n, 3).

    At a generic (rigid) framework this equals the Moore-Penrose ``Rᵀ(RRᵀ)⁻¹x`` of eq. 46b up
    to a relative error of order λ²/σ_min². Near collinear, coplanar or coincident frameworks
    ``RRᵀ`` is singular; with λ > 0 the result stays finite and obeys
    ``‖R⁺x‖ ≤ ‖x‖ / (2λ)`` (the largest gain of σ/(σ² + λ²) over σ ≥ 0).

    Args:
        p: positions (..., n, 3) [m].
        edges: (l, 2) vehicle index pairs.
        x: right-hand side (..., l) [m²/s for eq. 46b].
        damping: λ [m], must be positive.
    """
    if not damping > 0:
        raise ValueError(f"damping must be positive, got {damping!r}")
    G = rigidity_gram(p, edges)
    l = G.shape[-1]
    G = G + (damping**2) * np.eye(l)
    lam = np.linalg.solve(G, np.asarray(x, dtype=float)[..., None])[..., 0]
    return apply_rigidity_transpose(p, edges, lam)
