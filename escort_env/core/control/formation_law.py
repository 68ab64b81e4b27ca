"""The formation law's reference velocity (eq. 46b) and its rate, batched over scenes: what the
RG-SAPF expert (``escort_env.core.control.expert``) steers each controlled vehicle's hand point towards.

    β   = ‖p̃‖² − d²,   d_v = d ḋ,   g = −k_v β + d_v
    λ   = (R_c R_cᵀ + λ_d² I)⁻¹ g                       regularised R_c⁺ (docs/equations.md §6.3)
    v_f = R_cᵀ λ + 1 ⊗ w                                (46b)

with ``v̇_f`` in closed form (docs/equations.md §3.4). It is physics-side code, like its kernel
(``compiled.formation``), so that the residual front and the expert share one core.
"""

from __future__ import annotations

import functools

import numpy as np

from ..compiled import formation as formation_kernels
from ..compiled.dispatch import accelerated
from .rigidity import incidence_matrix

Array = np.ndarray

__all__ = ["controlled_incidence", "formation_reference"]


@functools.lru_cache(maxsize=64)
def _incidence(edges: bytes, shape: tuple[int, ...], controlled: bytes, n: int) -> tuple[Array, Array]:
    H = incidence_matrix(np.frombuffer(edges, dtype=np.int64).reshape(shape), n)
    columns = np.frombuffer(controlled, dtype=np.int64)
    Hc_t = np.ascontiguousarray(H[:, columns].T)
    seen = (Hc_t, H[:, columns] @ Hc_t)
    for a in seen:
        a.setflags(write=False)
    return seen


def controlled_incidence(edges: Array, controlled: Array, n: int) -> tuple[Array, Array]:
    """H_cᵀ (m, l), the incidence matrix's controlled columns transposed, and S = H_c H_cᵀ (l, l);
    kept per graph (read-only), since a formation's graph is fixed and the law asks every tick."""
    e = np.ascontiguousarray(edges, dtype=np.int64)
    c = np.ascontiguousarray(controlled, dtype=np.int64)
    return _incidence(e.tobytes(), e.shape, c.tobytes(), int(n))


def formation_reference(
    p: Array,
    p_dot: Array,
    edges: Array,
    controlled: Array,
    d: Array,
    d_dot: Array,
    dv_dot: Array,
    w: Array,
    w_dot: Array,
    k_v: float,
    damping: float,
    incidence: tuple[Array, Array] | None = None,
) -> tuple[Array, Array, Array, Array]:
    """v_f, v̇_f and R_cᵀβ of the controlled vehicles, and β.

    Args:
        p, p_dot: hand positions and velocities of all n vehicles (B, n, 3).
        edges: (l, 2).
        controlled: indices of the m controlled vehicles (m,).
        d, d_dot, dv_dot: desired distances, their rates, and d/dt(d ḋ) (B, l).
        w, w_dot: common translation velocity and its rate (B, 3).
        k_v: distance gain; damping: λ_d of the regularised solve [m].
        incidence: ``controlled_incidence(edges, controlled, n)`` when the caller keeps it
            (the expert does: its graph is fixed), else looked up.

    Returns:
        v_f (B, m, 3), v̇_f (B, m, 3), R_cᵀβ (B, m, 3), β (B, l).
    """
    Hc_t, S = incidence or controlled_incidence(np.asarray(edges), np.asarray(controlled), p.shape[-2])
    return reference_velocity(p, p_dot, edges, Hc_t, S, d, d_dot, dv_dot, w, w_dot, k_v, damping)


@accelerated(formation_kernels.formation_reference)
def reference_velocity(
    p: Array,
    p_dot: Array,
    edges: Array,
    Hc_t: Array,
    S: Array,
    d: Array,
    d_dot: Array,
    dv_dot: Array,
    w: Array,
    w_dot: Array,
    k_v: float,
    damping: float,
) -> tuple[Array, Array, Array, Array]:
    """``formation_reference`` given the controlled incidence ``Hc_t`` (m, l) and ``S`` (l, l)."""
    i, j = edges[:, 0], edges[:, 1]
    P = p[:, i] - p[:, j]  # p̃ (B, l, 3)
    Pd = p_dot[:, i] - p_dot[:, j]  # relative velocities
    beta = np.sum(P * P, axis=-1) - d**2
    dv = d * d_dot
    g = -k_v * beta + dv
    beta_dot = 2.0 * (np.sum(P * Pd, axis=-1) - dv)
    g_dot = -k_v * beta_dot + dv_dot
    G = S * np.matmul(P, np.swapaxes(P, -1, -2)) + damping**2 * np.eye(len(edges))
    cross = np.matmul(Pd, np.swapaxes(P, -1, -2))
    G_dot = S * (cross + np.swapaxes(cross, -1, -2))
    lam = np.linalg.solve(G, g[..., None])[..., 0]
    lam_dot = np.linalg.solve(G, (g_dot - np.einsum("bkl,bl->bk", G_dot, lam))[..., None])[..., 0]
    v_f = np.matmul(Hc_t, lam[..., None] * P) + w[:, None, :]
    v_f_dot = np.matmul(Hc_t, lam_dot[..., None] * P + lam[..., None] * Pd) + w_dot[:, None, :]
    rt_beta = np.matmul(Hc_t, beta[..., None] * P)
    return v_f, v_f_dot, rt_beta, beta
