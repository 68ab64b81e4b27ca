"""Kernels of the expert's eq. 46b: the reference velocity v_f with its rate, from one Cholesky
factorisation of G per scene (LU where rounding makes a pivot non-positive), scene by scene or
LANES scenes at a time (reference: ``escort_env.core.control.expert.formation_reference``)."""

from __future__ import annotations

import numpy as np

from .arrays import as_rows, kept_per
from .jit_options import jit as _jit
from .rows import rows_kernel as _rows

Array = np.ndarray

__all__ = ["formation_reference", "cholesky_pattern", "LANES"]


# ---------------------------------------------------------------------------- eq. 46b and its rate
@_jit
def _lu_factor(G, piv):  # pragma: no cover - compiled
    """In-place LU with partial pivoting (as LAPACK's getrf), row swaps in ``piv``."""
    n = G.shape[0]
    for c in range(n):
        p = c
        big = np.abs(G[c, c])
        for r in range(c + 1, n):
            v = np.abs(G[r, c])
            if v > big:
                big, p = v, r
        piv[c] = p
        if p != c:
            for q in range(n):
                G[c, q], G[p, q] = G[p, q], G[c, q]
        inv = 1.0 / G[c, c]
        for r in range(c + 1, n):
            G[r, c] *= inv
            f = G[r, c]
            if f != 0.0:
                for q in range(c + 1, n):
                    G[r, q] -= f * G[c, q]


@_jit
def _lu_solve(LU, piv, x):  # pragma: no cover - compiled
    n = LU.shape[0]
    for c in range(n):
        p = piv[c]
        if p != c:
            x[c], x[p] = x[p], x[c]
    for r in range(n):
        acc = x[r]
        for q in range(r):
            acc -= LU[r, q] * x[q]
        x[r] = acc
    for r in range(n - 1, -1, -1):
        acc = x[r]
        for q in range(r + 1, n):
            acc -= LU[r, q] * x[q]
        x[r] = acc / LU[r, r]


@_jit
def _cholesky(G):  # pragma: no cover - compiled
    """G ← its lower Cholesky factor in place (the upper triangle is left as it was); False
    where a pivot is not positive."""
    n = G.shape[0]
    for j in range(n):
        acc = G[j, j]
        for k in range(j):
            acc -= G[j, k] * G[j, k]
        if not acc > 0.0:
            return False
        root = np.sqrt(acc)
        G[j, j] = root
        for i in range(j + 1, n):
            acc = G[i, j]
            for k in range(j):
                acc -= G[i, k] * G[j, k]
            G[i, j] = acc / root
    return True


@_jit
def _cholesky_solve(L, x):  # pragma: no cover - compiled
    n = L.shape[0]
    for r in range(n):
        acc = x[r]
        for q in range(r):
            acc -= L[r, q] * x[q]
        x[r] = acc / L[r, r]
    for r in range(n - 1, -1, -1):
        acc = x[r]
        for q in range(r + 1, n):
            acc -= L[q, r] * x[q]
        x[r] = acc / L[r, r]


@_jit
def _formation_reference_rows(
    lo, hi, p, p_dot, edges, hc_t, S, d, d_dot, dv_dot, w, w_dot, k_v, damping, v_f, v_f_dot, rt_beta, beta_out
):  # pragma: no cover
    l = edges.shape[0]
    m = hc_t.shape[0]
    P = np.empty((l, 3))
    Pd = np.empty((l, 3))
    G = np.empty((l, l))
    Gd = np.empty((l, l))
    g = np.empty(l)
    g_dot = np.empty(l)
    lam = np.empty(l)
    piv = np.empty(l, dtype=np.int64)
    ridge = damping * damping
    for b in range(lo, hi):
        for e in range(l):
            i, j = edges[e, 0], edges[e, 1]
            for c in range(3):
                P[e, c] = p[b, i, c] - p[b, j, c]
                Pd[e, c] = p_dot[b, i, c] - p_dot[b, j, c]
            beta = P[e, 0] * P[e, 0] + P[e, 1] * P[e, 1] + P[e, 2] * P[e, 2] - d[b, e] * d[b, e]
            dv = d[b, e] * d_dot[b, e]
            beta_out[b, e] = beta
            g[e] = -k_v * beta + dv
            beta_dot = 2.0 * (P[e, 0] * Pd[e, 0] + P[e, 1] * Pd[e, 1] + P[e, 2] * Pd[e, 2] - dv)
            g_dot[e] = -k_v * beta_dot + dv_dot[b, e]
        # G and Ġ are symmetric and zero where two edges share no controlled vehicle (S = 0)
        for e in range(l):
            for f in range(e, l):
                s = S[e, f]
                if s == 0.0:
                    G[e, f] = G[f, e] = Gd[e, f] = Gd[f, e] = 0.0
                    continue
                G[e, f] = G[f, e] = s * (P[e, 0] * P[f, 0] + P[e, 1] * P[f, 1] + P[e, 2] * P[f, 2])
                cross = Pd[e, 0] * P[f, 0] + Pd[e, 1] * P[f, 1] + Pd[e, 2] * P[f, 2]
                cross_t = Pd[f, 0] * P[e, 0] + Pd[f, 1] * P[e, 1] + Pd[f, 2] * P[e, 2]
                Gd[e, f] = Gd[f, e] = s * (cross + cross_t)
            G[e, e] += ridge
        # G = S ⊙ P̃P̃ᵀ + λ_d² I is positive definite (Schur's product theorem): Cholesky, with
        # LU on a rebuilt G should rounding make a pivot non-positive
        cholesky = _cholesky(G)
        if not cholesky:
            for e in range(l):
                for f in range(l):
                    G[e, f] = S[e, f] * (P[e, 0] * P[f, 0] + P[e, 1] * P[f, 1] + P[e, 2] * P[f, 2])
                G[e, e] += ridge
            _lu_factor(G, piv)
        for e in range(l):
            lam[e] = g[e]
        if cholesky:
            _cholesky_solve(G, lam)
        else:
            _lu_solve(G, piv, lam)
        for e in range(l):
            acc = 0.0
            for f in range(l):
                acc += Gd[e, f] * lam[f]
            g_dot[e] -= acc
        if cholesky:  # now λ̇, with the same factorisation
            _cholesky_solve(G, g_dot)
        else:
            _lu_solve(G, piv, g_dot)
        for q in range(m):
            for c in range(3):
                a0 = 0.0
                a1 = 0.0
                a2 = 0.0
                for e in range(l):
                    h = hc_t[q, e]
                    if h != 0.0:
                        a0 += h * (lam[e] * P[e, c])
                        a1 += h * (g_dot[e] * P[e, c] + lam[e] * Pd[e, c])
                        a2 += h * (beta_out[b, e] * P[e, c])
                v_f[b, q, c] = a0 + w[b, c]
                v_f_dot[b, q, c] = a1 + w_dot[b, c]
                rt_beta[b, q, c] = a2


_formation_reference = _rows(_formation_reference_rows)

#: Scenes per block of the lane kernel. Measured at B = 1024 on one core (AVX-512): 8 lanes
#: made the kernel 1.4x faster than scene by scene, 16 1.5x, 32 1.3x, 64 2.2x, 128 1.9-2.2x
#: (the short inner loops pay the vectoriser's alias checks; 64 amortises them).
LANES = 64


@_jit
def _cholesky_solve_lanes(L, pat, x, acc):  # pragma: no cover - compiled
    """``_cholesky_solve`` lane by lane: L (l, l, W) the factors, x (l, W) solved in place, acc (W,)
    scratch; only the factor's structural non-zeros ``pat`` (l, l) are read."""
    n, W = x.shape[0], LANES  # the block size as a constant: the compiler unrolls and vectorises by it
    for r in range(n):
        for w in range(W):
            acc[w] = x[r, w]
        for q in range(r):
            if pat[r, q]:
                for w in range(W):
                    acc[w] -= L[r, q, w] * x[q, w]
        for w in range(W):
            x[r, w] = acc[w] / L[r, r, w]
    for r in range(n - 1, -1, -1):
        for w in range(W):
            acc[w] = x[r, w]
        for q in range(r + 1, n):
            if pat[q, r]:
                for w in range(W):
                    acc[w] -= L[q, r, w] * x[q, w]
        for w in range(W):
            x[r, w] = acc[w] / L[r, r, w]


@_rows
def _formation_reference_lanes(
    lo, hi, p, p_dot, edges, hc_t, S, pat, d, d_dot, dv_dot, w, w_dot, k_v, damping, v_f, v_f_dot, rt_beta, beta_out
):  # pragma: no cover - compiled
    """``_formation_reference_rows`` for LANES scenes at a time, each scene's arithmetic in the
    same order (the same bits), the scenes innermost so that the loops run on vector registers.
    The rows after the last whole block, and a scene whose Cholesky pivot is not positive (the
    LU fallback), go through the scalar kernel.

    Only the structural non-zeros are touched: G's and Ġ's where S ≠ 0, the factor's where
    ``pat`` (``cholesky_pattern``) says. The products skipped are exact zeros in the scalar
    kernel (a factor entry outside the pattern is 0 / root = 0), so the bits stay the same; for
    the 9-vehicle frameworks it takes the factorisation from 1540 lane products to 300 and the
    two triangular solves from 231 factor entries to 112 (measured at B = 1024: the kernel
    0.7-1.0 → 0.44-0.58 ms). The triangle above the diagonal of G, and Ġ where S = 0, are never
    read, so they are never written either."""
    l = edges.shape[0]
    m = hc_t.shape[0]
    W = LANES
    P = np.empty((l, 3, W))
    Pd = np.empty((l, 3, W))
    G = np.empty((l, l, W))
    Gd = np.empty((l, l, W))
    g = np.empty((l, W))
    g_dot = np.empty((l, W))
    beta = np.empty((l, W))
    acc = np.empty(W)
    root = np.empty(W)
    bad = np.empty(W)
    a0 = np.empty(W)
    a1 = np.empty(W)
    a2 = np.empty(W)
    ridge = damping * damping
    whole = lo + (hi - lo) // W * W
    for b0 in range(lo, whole, W):
        for e in range(l):
            i, j = edges[e, 0], edges[e, 1]
            for x in range(W):
                b = b0 + x
                for c in range(3):
                    P[e, c, x] = p[b, i, c] - p[b, j, c]
                    Pd[e, c, x] = p_dot[b, i, c] - p_dot[b, j, c]
                be = P[e, 0, x] * P[e, 0, x] + P[e, 1, x] * P[e, 1, x] + P[e, 2, x] * P[e, 2, x] - d[b, e] * d[b, e]
                dv = d[b, e] * d_dot[b, e]
                beta[e, x] = be
                g[e, x] = -k_v * be + dv
                be_dot = 2.0 * (P[e, 0, x] * Pd[e, 0, x] + P[e, 1, x] * Pd[e, 1, x] + P[e, 2, x] * Pd[e, 2, x] - dv)
                g_dot[e, x] = -k_v * be_dot + dv_dot[b, e]
        for e in range(l):
            for f in range(e, l):
                s = S[e, f]
                if s == 0.0:
                    if pat[f, e]:  # a fill-in of the factor: starts at zero
                        for x in range(W):
                            G[f, e, x] = 0.0
                    continue
                for x in range(W):
                    v = s * (P[e, 0, x] * P[f, 0, x] + P[e, 1, x] * P[f, 1, x] + P[e, 2, x] * P[f, 2, x])
                    G[f, e, x] = v
                    cross = Pd[e, 0, x] * P[f, 0, x] + Pd[e, 1, x] * P[f, 1, x] + Pd[e, 2, x] * P[f, 2, x]
                    cross_t = Pd[f, 0, x] * P[e, 0, x] + Pd[f, 1, x] * P[e, 1, x] + Pd[f, 2, x] * P[e, 2, x]
                    vd = s * (cross + cross_t)
                    Gd[e, f, x] = vd
                    Gd[f, e, x] = vd
            for x in range(W):
                G[e, e, x] += ridge
        # Cholesky (_cholesky), lane by lane in the same order
        for x in range(W):
            bad[x] = 0.0
        for jj in range(l):
            for x in range(W):
                acc[x] = G[jj, jj, x]
            for k in range(jj):
                if pat[jj, k]:
                    for x in range(W):
                        acc[x] -= G[jj, k, x] * G[jj, k, x]
            for x in range(W):
                bad[x] = max(bad[x], 0.0 if acc[x] > 0.0 else 1.0)
                root[x] = np.sqrt(acc[x])
                G[jj, jj, x] = root[x]
            for r in range(jj + 1, l):
                if not pat[r, jj]:
                    continue
                for x in range(W):
                    acc[x] = G[r, jj, x]
                for k in range(jj):
                    if pat[r, k] and pat[jj, k]:
                        for x in range(W):
                            acc[x] -= G[r, k, x] * G[jj, k, x]
                for x in range(W):
                    G[r, jj, x] = acc[x] / root[x]
        # λ: G λ = g (_cholesky_solve), in g's place
        _cholesky_solve_lanes(G, pat, g, acc)
        # λ̇: G λ̇ = ġ − Ġ λ, with the same factor
        for e in range(l):
            for x in range(W):
                acc[x] = 0.0
            for f in range(l):
                if S[e, f] != 0.0:
                    for x in range(W):
                        acc[x] += Gd[e, f, x] * g[f, x]
            for x in range(W):
                g_dot[e, x] -= acc[x]
        _cholesky_solve_lanes(G, pat, g_dot, acc)
        for q in range(m):
            for c in range(3):
                for x in range(W):
                    a0[x] = 0.0
                    a1[x] = 0.0
                    a2[x] = 0.0
                for e in range(l):
                    h = hc_t[q, e]
                    if h != 0.0:
                        for x in range(W):
                            a0[x] += h * (g[e, x] * P[e, c, x])
                            a1[x] += h * (g_dot[e, x] * P[e, c, x] + g[e, x] * Pd[e, c, x])
                            a2[x] += h * (beta[e, x] * P[e, c, x])
                for x in range(W):
                    b = b0 + x
                    v_f[b, q, c] = a0[x] + w[b, c]
                    v_f_dot[b, q, c] = a1[x] + w_dot[b, c]
                    rt_beta[b, q, c] = a2[x]
        for x in range(W):
            b = b0 + x
            for e in range(l):
                beta_out[b, e] = beta[e, x]
            if bad[x] != 0.0:
                _formation_reference_rows(
                    b,
                    b + 1,
                    p,
                    p_dot,
                    edges,
                    hc_t,
                    S,
                    d,
                    d_dot,
                    dv_dot,
                    w,
                    w_dot,
                    k_v,
                    damping,
                    v_f,
                    v_f_dot,
                    rt_beta,
                    beta_out,
                )
    if whole < hi:
        _formation_reference_rows(
            whole,
            hi,
            p,
            p_dot,
            edges,
            hc_t,
            S,
            d,
            d_dot,
            dv_dot,
            w,
            w_dot,
            k_v,
            damping,
            v_f,
            v_f_dot,
            rt_beta,
            beta_out,
        )


def cholesky_pattern(S: Array) -> Array:
    """Where the lower Cholesky factor of a matrix with S's zeros (l, l) can be non-zero (l, l,
    uint8): S's own lower triangle and diagonal, and the fill-in of the elimination in the
    natural order (column j's rows below it become a clique)."""
    l = S.shape[0]
    L = np.tril((np.asarray(S) != 0) | np.eye(l, dtype=bool))
    for j in range(l):
        rows = np.nonzero(L[j + 1 :, j])[0] + j + 1
        L[np.ix_(rows, rows)] = True
    return np.tril(L).astype(np.uint8)


_patterns: dict = {}


def formation_reference(
    p: Array,
    p_dot: Array,
    edges: Array,
    hc_t: Array,
    S: Array,
    d: Array,
    d_dot: Array,
    dv_dot: Array,
    w: Array,
    w_dot: Array,
    k_v: float,
    damping: float,
) -> tuple[Array, Array, Array, Array]:
    """``escort_env.core.control.expert.formation_reference`` with H_cᵀ (m, l) and S = H_c H_cᵀ (l, l) given:
    one factorisation of G per scene serves both λ and λ̇."""
    B, m = p.shape[0], hc_t.shape[0]
    v_f, v_f_dot, rt_beta = (np.empty((B, m, 3)) for _ in range(3))
    beta = np.empty((B, len(edges)))
    c = np.ascontiguousarray
    S = c(S, dtype=np.float64)
    inputs = (
        c(p, dtype=np.float64),
        c(p_dot, dtype=np.float64),
        c(edges, dtype=np.int64),
        c(hc_t, dtype=np.float64),
        S,
    )
    if B >= LANES:
        # S is the expert's kept incidence product, so its pattern is laid out once per graph
        kernel, inputs = _formation_reference_lanes, (*inputs, kept_per(_patterns, S, lambda: cholesky_pattern(S)))
    else:
        kernel = _formation_reference
    kernel(
        B,
        *inputs,
        as_rows(d, beta.shape),
        as_rows(d_dot, beta.shape),
        as_rows(dv_dot, beta.shape),
        as_rows(w, (B, 3)),
        as_rows(w_dot, (B, 3)),
        float(k_v),
        float(damping),
        v_f,
        v_f_dot,
        rt_beta,
        beta,
    )
    return v_f, v_f_dot, rt_beta, beta
