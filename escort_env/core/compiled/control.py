"""Kernels of the expert's law: eq. 46b's reference velocity with its rate, and eq. 46a's input
with eq. 10's regressor (references: ``baselines.rg_sapf.formation_reference``,
``adaptive.tracking_input``)."""

from __future__ import annotations

import math

import numpy as np

from .switch import as_rows
from .switch import jit as _jit
from .switch import rows_kernel as _rows

Array = np.ndarray

__all__ = ["formation_reference", "tracking_input", "adaptive_tick"]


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


@_rows
def _formation_reference_lanes(
    lo, hi, p, p_dot, edges, hc_t, S, d, d_dot, dv_dot, w, w_dot, k_v, damping, v_f, v_f_dot, rt_beta, beta_out
):  # pragma: no cover - compiled
    """``_formation_reference_rows`` for LANES scenes at a time, each scene's arithmetic in the
    same order (the same bits), the scenes innermost so that the loops run on vector registers.
    The rows after the last whole block, and a scene whose Cholesky pivot is not positive (the
    LU fallback), go through the scalar kernel."""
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
                    for x in range(W):
                        G[e, f, x] = 0.0
                        G[f, e, x] = 0.0
                        Gd[e, f, x] = 0.0
                        Gd[f, e, x] = 0.0
                    continue
                for x in range(W):
                    v = s * (P[e, 0, x] * P[f, 0, x] + P[e, 1, x] * P[f, 1, x] + P[e, 2, x] * P[f, 2, x])
                    G[e, f, x] = v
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
                for x in range(W):
                    acc[x] -= G[jj, k, x] * G[jj, k, x]
            for x in range(W):
                bad[x] = max(bad[x], 0.0 if acc[x] > 0.0 else 1.0)
                root[x] = np.sqrt(acc[x])
                G[jj, jj, x] = root[x]
            for r in range(jj + 1, l):
                for x in range(W):
                    acc[x] = G[r, jj, x]
                for k in range(jj):
                    for x in range(W):
                        acc[x] -= G[r, k, x] * G[jj, k, x]
                for x in range(W):
                    G[r, jj, x] = acc[x] / root[x]
        # λ: G λ = g (_cholesky_solve), in g's place
        for r in range(l):
            for x in range(W):
                acc[x] = g[r, x]
            for q in range(r):
                for x in range(W):
                    acc[x] -= G[r, q, x] * g[q, x]
            for x in range(W):
                g[r, x] = acc[x] / G[r, r, x]
        for r in range(l - 1, -1, -1):
            for x in range(W):
                acc[x] = g[r, x]
            for q in range(r + 1, l):
                for x in range(W):
                    acc[x] -= G[q, r, x] * g[q, x]
            for x in range(W):
                g[r, x] = acc[x] / G[r, r, x]
        # λ̇: G λ̇ = ġ − Ġ λ, with the same factor
        for e in range(l):
            for x in range(W):
                acc[x] = 0.0
            for f in range(l):
                for x in range(W):
                    acc[x] += Gd[e, f, x] * g[f, x]
            for x in range(W):
                g_dot[e, x] -= acc[x]
        for r in range(l):
            for x in range(W):
                acc[x] = g_dot[r, x]
            for q in range(r):
                for x in range(W):
                    acc[x] -= G[r, q, x] * g_dot[q, x]
            for x in range(W):
                g_dot[r, x] = acc[x] / G[r, r, x]
        for r in range(l - 1, -1, -1):
            for x in range(W):
                acc[x] = g_dot[r, x]
            for q in range(r + 1, l):
                for x in range(W):
                    acc[x] -= G[q, r, x] * g_dot[q, x]
            for x in range(W):
                g_dot[r, x] = acc[x] / G[r, r, x]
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
    """``baselines.rg_sapf.formation_reference`` with H_cᵀ (m, l) and S = H_c H_cᵀ (l, l) given:
    one LU factorisation of G per scene serves both λ and λ̇."""
    B, m = p.shape[0], hc_t.shape[0]
    v_f, v_f_dot, rt_beta = (np.empty((B, m, 3)) for _ in range(3))
    beta = np.empty((B, len(edges)))
    c = np.ascontiguousarray
    kernel = _formation_reference_lanes if B >= LANES else _formation_reference
    kernel(
        B,
        c(p, dtype=np.float64),
        c(p_dot, dtype=np.float64),
        c(edges, dtype=np.int64),
        c(hc_t, dtype=np.float64),
        c(S, dtype=np.float64),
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


# ---------------------------------------------------------------------------- eq. 46a with eq. 10's Y
@_jit
def _tracking_rows(
    lo, hi, ct, st, cp, sp, eta, p_dot, L, mu, mu_dot, phi_hat, k_a, extra, tau_bar, Y, v_err
):  # pragma: no cover
    rows = np.empty((3, 3))
    rates = np.empty((3, 3))
    tau = np.empty(3)
    for r in range(lo, hi):
        c_t, s_t, c_p, s_p = ct[r], st[r], cp[r], sp[r]
        td, pd = eta[r, 1], eta[r, 2]
        rows[0, 0], rows[0, 1], rows[0, 2] = c_t * c_p, c_t * s_p, s_t
        rows[1, 0], rows[1, 1], rows[1, 2] = -s_t * c_p, -s_t * s_p, c_t
        rows[2, 0], rows[2, 1], rows[2, 2] = -s_p / c_t, c_p / c_t, 0.0
        rates[0, 0] = -td * s_t * c_p - pd * c_t * s_p
        rates[0, 1] = -td * s_t * s_p + pd * c_t * c_p
        rates[0, 2] = td * c_t
        rates[1, 0] = -td * c_t * c_p + pd * s_t * s_p
        rates[1, 1] = -td * c_t * s_p - pd * s_t * c_p
        rates[1, 2] = -td * s_t
        rates[2, 0] = -td * s_p * s_t / c_t**2 - pd * c_p / c_t
        rates[2, 1] = td * c_p * s_t / c_t**2 - pd * s_p / c_t
        rates[2, 2] = 0.0
        for k in range(3):
            along = rows[k, 0] * mu_dot[r, 0] + rows[k, 1] * mu_dot[r, 1] + rows[k, 2] * mu_dot[r, 2]
            turn = rates[k, 0] * mu[r, 0] + rates[k, 1] * mu[r, 1] + rates[k, 2] * mu[r, 2]
            for i in range(3):
                Y[r, i, k] = rows[k, i] * (along + turn)
        col = 3
        for a in range(3):
            for b in range(3):
                proj = rows[b, 0] * p_dot[r, 0] + rows[b, 1] * p_dot[r, 1] + rows[b, 2] * p_dot[r, 2]
                for i in range(3):
                    Y[r, i, col] = rows[a, i] * proj
                col += 1
        for i in range(3):
            v_err[r, i] = p_dot[r, i] - mu[r, i]
            acc = 0.0
            for q in range(12):
                acc += Y[r, i, q] * phi_hat[r, q]
            tau[i] = -k_a * v_err[r, i] + acc + extra[r, i]
        length = L[r]
        tx, ty, tz = tau[0], tau[1], tau[2]
        tau_bar[r, 0] = c_t * c_p * tx + c_t * s_p * ty + s_t * tz
        tau_bar[r, 1] = length * (-s_t * c_p * tx - s_t * s_p * ty + c_t * tz)
        tau_bar[r, 2] = length * (-c_t * s_p * tx + c_t * c_p * ty)


_zero_arrays: dict[tuple, Array] = {}


def _zeros(shape: tuple[int, ...], dtype=np.float64) -> Array:
    """A read-only array of zeros, kept per shape: the kernels' stand-in for an absent input."""
    key = (shape, dtype)
    out = _zero_arrays.get(key)
    if out is None:
        if len(_zero_arrays) > 256:
            _zero_arrays.clear()
        out = _zero_arrays[key] = np.zeros(shape, dtype=dtype)
        out.setflags(write=False)
    return out


def _vehicle_rows(pitch: Array, yaw: Array, hand_length: Array, v_ref: Array):
    """(leading shape, its row count N, ``flat``) of a set of vehicles' inputs: ``flat(x, tail,
    dtype)`` lays ``x`` out as the kernels read it, (N, *tail) C-contiguous (no copy when it is)."""
    shape = np.shape(pitch)
    if np.shape(yaw) != shape or np.shape(hand_length) != shape or np.shape(v_ref)[:-1] != shape:
        shape = np.broadcast_shapes(shape, np.shape(yaw), np.shape(hand_length), np.shape(v_ref)[:-1])
    N = math.prod(shape)  # not np.prod: 3 µs a call, this runs twice per control step

    def flat(x: Array, tail: tuple[int, ...] = (), dtype=np.float64) -> Array:
        return as_rows(x, shape + tail, dtype).reshape((N,) + tail)

    return shape, N, flat


def _tracking_inputs(pitch, yaw, body_velocity, hand_velocity, hand_length, v_ref, v_ref_dot, phi_hat, k_a, extra):
    """What both eq. 46a kernels read, laid out: (leading shape, N, ``flat``, θ (N,), and the
    kernel arguments from cos θ to the extra term). The trigonometry is numpy's, so that the
    kernels and their references start from the same cos and sin."""
    shape, N, flat = _vehicle_rows(pitch, yaw, hand_length, v_ref)
    scalar, vector = (N,), (N, 3)
    lead3 = shape + (3,)
    # as_rows and reshape inline (this runs twice per control step, a dozen arrays each)
    theta = as_rows(pitch, shape).reshape(scalar)
    phi = as_rows(yaw, shape).reshape(scalar)
    inputs = (
        np.cos(theta),
        np.sin(theta),
        np.cos(phi),
        np.sin(phi),
        as_rows(body_velocity, lead3).reshape(vector),
        as_rows(hand_velocity, lead3).reshape(vector),
        as_rows(hand_length, shape).reshape(scalar),
        as_rows(v_ref, lead3).reshape(vector),
        as_rows(v_ref_dot, lead3).reshape(vector),
        as_rows(phi_hat, shape + (12,)).reshape((N, 12)),
        float(k_a),
        _zeros(vector) if extra is None else as_rows(extra, lead3).reshape(vector),
    )
    return shape, N, flat, theta, inputs


_tracking_input = _rows(_tracking_rows, light=True)


def tracking_input(
    pitch: Array,
    yaw: Array,
    body_velocity: Array,
    hand_velocity: Array,
    hand_length: Array,
    v_ref: Array,
    v_ref_dot: Array,
    phi_hat: Array,
    k_a: float,
    extra: Array | None,
) -> tuple[Array, Array, Array]:
    """``adaptive.tracking_input`` (τ̄ (..., 3), Y (..., 3, 12), ṽ (..., 3))."""
    shape, N, _, _, inputs = _tracking_inputs(
        pitch, yaw, body_velocity, hand_velocity, hand_length, v_ref, v_ref_dot, phi_hat, k_a, extra
    )
    tau_bar, v_err = np.empty((N, 3)), np.empty((N, 3))
    Y = np.empty((N, 3, 12))
    _tracking_input(N, *inputs, tau_bar, Y, v_err)
    return tau_bar.reshape(shape + (3,)), Y.reshape(shape + (3, 12)), v_err.reshape(shape + (3,))


@_rows(light=True)
def _adaptive_tick(
    lo,
    hi,
    pitch_,
    ct,
    st,
    cp,
    sp,
    eta,
    p_dot,
    L,
    mu,
    mu_dot,
    phi_hat,
    k_a,
    extra,
    guard,
    freeze,
    limits,
    has_limits,
    stale,
    gamma_dt,
    sigma,
    nominal,
    lower,
    upper,
    bounded,
    tau_bar,
    Y,
    v_err,
    phi_next,
):  # pragma: no cover - compiled
    guard_angle, stiffness, damping = guard[0], guard[1], guard[2]
    _tracking_rows(lo, hi, ct, st, cp, sp, eta, p_dot, L, mu, mu_dot, phi_hat, k_a, extra, tau_bar, Y, v_err)
    for r in range(lo, hi):
        # the pitch guard (adaptive.pitch_guard)
        pitch = pitch_[r]
        rate = eta[r, 1]
        excess = pitch - min(max(pitch, -guard_angle), guard_angle)
        correction = -stiffness * excess - damping * (rate if excess * rate > 0 else 0.0)
        tau_bar[r, 1] = (0.0 if excess * tau_bar[r, 1] > 0 else tau_bar[r, 1]) + correction
        # freezing (adaptive.adaptation_frozen), then eq. 46d (ParameterEstimator.update)
        frozen = False
        if freeze:
            frozen = np.abs(pitch) > guard_angle or stale[r]
            if has_limits:
                for c in range(3):
                    if np.abs(tau_bar[r, c]) > limits[c]:
                        frozen = True
        for q in range(12):
            if frozen:
                phi_next[r, q] = phi_hat[r, q]
                continue
            change = Y[r, 0, q] * v_err[r, 0] + Y[r, 1, q] * v_err[r, 1] + Y[r, 2, q] * v_err[r, 2]
            if sigma != 0.0:
                change = change + sigma * (phi_hat[r, q] - nominal[q])
            value = phi_hat[r, q] - gamma_dt * change
            if bounded:
                value = min(max(value, lower[q]), upper[q])
            phi_next[r, q] = value


def adaptive_tick(
    pitch: Array,
    yaw: Array,
    body_velocity: Array,
    hand_velocity: Array,
    hand_length: Array,
    v_ref: Array,
    v_ref_dot: Array,
    phi_hat: Array,
    k_a: float,
    extra: Array | None,
    guard: tuple[float, float, float],
    freeze: bool,
    limits: Array | None,
    stale: Array | None,
    gamma_dt: float,
    sigma: float,
    nominal: Array,
    lower: Array | None,
    upper: Array | None,
) -> tuple[Array, Array]:
    """``ParameterEstimator.tick``: (τ̄ (..., 3) after the pitch guard, before saturation; the new
    ϕ̂ (..., 12)) in one pass (eq. 46a with eq. 10's Y, the guard, the freezing, eq. 46d)."""
    shape, N, flat, theta, inputs = _tracking_inputs(
        pitch, yaw, body_velocity, hand_velocity, hand_length, v_ref, v_ref_dot, phi_hat, k_a, extra
    )
    tau_bar, v_err, phi_next = np.empty((N, 3)), np.empty((N, 3)), np.empty((N, 12))
    Y = np.empty((N, 3, 12))
    _adaptive_tick(
        N,
        theta,
        *inputs,
        as_rows(guard, (3,)),
        bool(freeze),
        _zeros((3,)) if limits is None else as_rows(limits, (3,)),
        limits is not None,
        _zeros((N,), np.bool_) if stale is None else flat(stale, (), np.bool_),
        float(gamma_dt),
        float(sigma),
        as_rows(nominal, (12,)),
        _zeros((12,)) if lower is None else as_rows(lower, (12,)),
        _zeros((12,)) if upper is None else as_rows(upper, (12,)),
        lower is not None,
        tau_bar,
        Y,
        v_err,
        phi_next,
    )
    return tau_bar.reshape(shape + (3,)), phi_next.reshape(shape + (12,))
