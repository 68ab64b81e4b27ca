"""Kernel of the waypoint planner's step: the APF/SAPF field (eq. 11-25, with the look-ahead and
the escape slide), the first-order smoothing, the Widrow-Hoff gain (eq. 29-30) and the stall
detector (reference: ``planner.Planner.step`` with ``Planner.field``; the obstacle normals are
``ObstacleField.signed_distance``'s). Every expression is written in the order of the
reference, so that the two agree to the bit (``tests/test_compiled.py``)."""

from __future__ import annotations

import numpy as np

from .arrays import as_rows, constant, contiguous, kept_per
from .jit_options import jit as _jit
from .rows import rows_kernel as _rows

Array = np.ndarray

__all__ = ["planner_step", "scale_step"]


@_jit
def _power(x, h):  # pragma: no cover - compiled
    # numpy's power takes these exponents exactly (square, identity, one); so do we
    if h == 2.0:
        return x * x
    if h == 1.0:
        return x
    if h == 0.0:
        return 1.0
    return x**h


@_jit
def _normal_per_gain(d, rho0, g, h):  # pragma: no cover - compiled
    return (1.0 / d - 1.0 / rho0) * _power(g, h) / (d * d)


@_jit
def _goalward_per_gain(d, rho0, g, h, rho_g):  # pragma: no cover - compiled
    if h == 0.0:
        return 0.0
    a = 1.0 / d - 1.0 / rho0
    return 0.5 * (a * a) * h * _power(g, h - 1.0) / rho_g


@_jit
def _saturate(v, limit):  # pragma: no cover - compiled
    norm = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    scale = min(1.0, limit / max(norm, 1e-12))
    v[0] *= scale
    v[1] *= scale
    v[2] *= scale


@_jit
def _surface(qx, qy, qz, radius, half_height, is_cylinder, normal):  # pragma: no cover - compiled
    """Signed distance of q (point − centre) to one obstacle, its outward normal into ``normal``."""
    if not is_cylinder:
        norm = np.sqrt(qx * qx + qy * qy + qz * qz)
        if norm > 1e-12:
            s = max(norm, 1e-12)
            normal[0], normal[1], normal[2] = qx / s, qy / s, qz / s
        else:
            normal[0], normal[1], normal[2] = 0.0, 0.0, 1.0
        return norm - radius
    rho = np.sqrt(qx * qx + qy * qy)
    dr = rho - radius
    dz = np.abs(qz) - half_height
    out_r = max(dr, 0.0)
    out_z = max(dz, 0.0)
    out_norm = np.sqrt(out_r * out_r + out_z * out_z)
    if rho > 1e-12:
        s = max(rho, 1e-12)
        r0, r1, r2 = qx / s, qy / s, 0.0 / s
    else:
        r0, r1, r2 = 1.0, 0.0, 0.0
    if qz >= 0:
        a0, a1, a2 = 0.0, 0.0, 1.0
    else:
        a0, a1, a2 = -0.0, -0.0, -1.0
    if dr > 0 and dz > 0:
        s = max(out_norm, 1e-12)
        normal[0] = (out_r * r0 + out_z * a0) / s
        normal[1] = (out_r * r1 + out_z * a1) / s
        normal[2] = (out_r * r2 + out_z * a2) / s
    elif dr >= dz:
        normal[0], normal[1], normal[2] = r0, r1, r2
    else:
        normal[0], normal[1], normal[2] = a0, a1, a2
    inner = max(dr, dz)
    return min(inner, 0.0) + out_norm


@_jit
def _numpy_sum(values, count):  # pragma: no cover - compiled
    """Σ values[:count] in numpy's order for a contiguous reduction (pairwise in blocks of 8)."""
    if count < 8:
        total = 0.0
        for k in range(count):
            total += values[k]
        return total
    r = values[:8].copy()
    i = 8
    while i + 8 <= count:
        for j in range(8):
            r[j] += values[i + j]
        i += 8
    total = (r[0] + r[1] + (r[2] + r[3])) + (r[4] + r[5] + (r[6] + r[7]))
    while i < count:
        total += values[i]
        i += 1
    return total


@_rows
def _planner_step(
    lo,
    hi,
    position,
    velocity,
    acceleration,
    k_rep,
    stall_timer,
    stalls,
    escaping,
    goal,
    reference_velocity,
    envelope,
    update,
    centers,
    obstacle_velocity,
    radius,
    half_height,
    is_cylinder,
    active,
    params,
    sapf,
    h,
    dt,
    out_position,
    out_velocity,
    out_acceleration,
    out_k_rep,
    out_stall_timer,
    out_stalls,
    out_escaping,
):  # pragma: no cover - compiled
    k_att = params[0]
    goal_radius = params[1]
    max_speed = params[2]
    lookahead = params[3]
    min_distance = params[4]
    influence = params[5]
    escape_gain = params[6]
    response_time = params[7]
    accel_limit = params[8]
    safe_distance = params[9]
    learning_rate = params[10]
    reverse_speed = params[11]
    forward_speed = params[12]
    band = params[13]
    arrival_radius = params[14]
    stall_speed = params[15]
    stall_time = params[16]
    K = active.shape[1]
    sdf = np.empty(K)
    normal = np.empty((K, 3))
    rep1 = np.empty(K)
    rep2 = np.empty(K)
    n_k = np.empty(3)
    v_cmd = np.empty(3)
    v_new = np.empty(3)
    acc = np.empty(3)
    for b in range(lo, hi):
        px, py, pz = position[b, 0], position[b, 1], position[b, 2]
        tx, ty, tz = goal[b, 0] - px, goal[b, 1] - py, goal[b, 2] - pz
        d_g = np.sqrt(tx * tx + ty * ty + tz * tz)
        s = max(d_g, 1e-9)
        ex, ey, ez = tx / s, ty / s, tz / s
        if sapf:
            pull = k_att * min(d_g, goal_radius)
            v_cmd[0] = reference_velocity[b, 0] + pull * ex
            v_cmd[1] = reference_velocity[b, 1] + pull * ey
            v_cmd[2] = reference_velocity[b, 2] + pull * ez
        else:
            v_cmd[0] = reference_velocity[b, 0] + k_att * tx
            v_cmd[1] = reference_velocity[b, 1] + k_att * ty
            v_cmd[2] = reference_velocity[b, 2] + k_att * tz
        d_min = np.inf
        if K > 0:
            g_units = max(d_g / goal_radius, 1e-6)
            kr = k_rep[b]
            d_min = 0.0
            for k in range(K):
                if active[b, k]:
                    dist = _surface(
                        px - centers[b, k, 0],
                        py - centers[b, k, 1],
                        pz - centers[b, k, 2],
                        radius[b, k],
                        half_height[b, k],
                        is_cylinder[b, k],
                        n_k,
                    )
                    normal[k, 0], normal[k, 1], normal[k, 2] = n_k[0], n_k[1], n_k[2]
                else:
                    dist = 1.0e6
                    normal[k, 0], normal[k, 1], normal[k, 2] = 0.0, 0.0, 0.0
                clearance = dist - envelope[b]
                sdf[k] = clearance
                d_min = clearance if k == 0 else min(d_min, clearance)
                if lookahead > 0:
                    closing = (
                        (obstacle_velocity[b, k, 0] - velocity[b, 0]) * normal[k, 0]
                        + (obstacle_velocity[b, k, 1] - velocity[b, 1]) * normal[k, 1]
                        + (obstacle_velocity[b, k, 2] - velocity[b, 2]) * normal[k, 2]
                    )
                    d_eff = clearance - lookahead * max(closing, 0.0)
                else:
                    d_eff = clearance
                d = max(d_eff, min_distance)
                on = d_eff <= influence and active[b, k]
                rep1[k] = kr * _normal_per_gain(d, influence, g_units, h) if on else 0.0
                rep2[k] = kr * _goalward_per_gain(d, influence, g_units, h, goal_radius) if (on and sapf) else 0.0
            fx = 0.0
            fy = 0.0
            fz = 0.0
            for k in range(K):
                fx += rep1[k] * normal[k, 0]
                fy += rep1[k] * normal[k, 1]
                fz += rep1[k] * normal[k, 2]
            if sapf:
                goalward = _numpy_sum(rep2, K) if h != 0.0 else 0.0
                fx = fx + goalward * ex
                fy = fy + goalward * ey
                fz = fz + goalward * ez
                if escape_gain > 0:
                    boost = 2.0 if escaping[b] else 1.0
                    sx = 0.0
                    sy = 0.0
                    sz = 0.0
                    for k in range(K):
                        n0, n1, n2 = normal[k, 0], normal[k, 1], normal[k, 2]
                        ahead = max(-(n0 * ex + n1 * ey + n2 * ez), 0.0)
                        along = ex * n0 + ey * n1 + ez * n2
                        t0, t1, t2 = ex - along * n0, ey - along * n1, ez - along * n2
                        norm = np.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
                        # n̂ × z, else n̂ × x (np.cross's expressions, signed zeros included)
                        c0, c1, c2 = n1 * 1.0 - n2 * 0.0, n2 * 0.0 - n0 * 1.0, n0 * 0.0 - n1 * 0.0
                        if not np.sqrt(c0 * c0 + c1 * c1 + c2 * c2) > 1e-6:
                            c0, c1, c2 = n1 * 0.0 - n2 * 0.0, n2 * 1.0 - n0 * 0.0, n0 * 0.0 - n1 * 1.0
                        cs = max(np.sqrt(c0 * c0 + c1 * c1 + c2 * c2), 1e-12)
                        c0, c1, c2 = c0 / cs, c1 / cs, c2 / cs
                        if norm > 1e-3:
                            ts = max(norm, 1e-12)
                            t0, t1, t2 = t0 / ts, t1 / ts, t2 / ts
                        else:
                            t0, t1, t2 = c0, c1, c2
                        weight = escape_gain * rep1[k] * ahead
                        sx += weight * t0
                        sy += weight * t1
                        sz += weight * t2
                    fx = fx + boost * sx
                    fy = fy + boost * sy
                    fz = fz + boost * sz
            v_cmd[0] = v_cmd[0] + fx
            v_cmd[1] = v_cmd[1] + fy
            v_cmd[2] = v_cmd[2] + fz
        _saturate(v_cmd, max_speed)
        for c in range(3):
            acc[c] = (v_cmd[c] - velocity[b, c]) / response_time
        _saturate(acc, accel_limit)
        for c in range(3):
            v_new[c] = velocity[b, c] + dt * acc[c]
        _saturate(v_new, max_speed)
        # eq. 29-30 at the goal distance before the move
        gx, gy, gz = goal[b, 0] - px, goal[b, 1] - py, goal[b, 2] - pz
        d_goal = np.sqrt(gx * gx + gy * gy + gz * gz)
        g = max(d_goal / goal_radius, 1.0)
        a_safe = _normal_per_gain(safe_distance, influence, g, h)
        b_safe = _goalward_per_gain(safe_distance, influence, g, h, goal_radius)
        net = a_safe - b_safe if a_safe > b_safe else a_safe
        k_low = reverse_speed / net
        edge = influence - band
        attract = k_att * min(d_goal, goal_radius)
        k_up = max(max(attract - forward_speed, 0.0) / _normal_per_gain(edge, influence, g, h), k_low)
        near = np.isfinite(d_min) and d_min <= influence
        k_next = k_rep[b] + learning_rate * (safe_distance - d_min) if near else k_rep[b]
        k_new = min(max(k_next, k_low), k_up)
        speed = np.sqrt(v_new[0] * v_new[0] + v_new[1] * v_new[1] + v_new[2] * v_new[2])
        rv = reference_velocity[b]
        slow = (
            speed < stall_speed
            and d_goal > arrival_radius
            and np.sqrt(rv[0] * rv[0] + rv[1] * rv[1] + rv[2] * rv[2]) < stall_speed
        )
        timer = stall_timer[b] + dt if slow else 0.0
        new_stall = timer >= stall_time and not escaping[b]
        esc = ((escaping[b] or new_stall) and speed < 4 * max(stall_speed, 1e-3)) or new_stall
        if update[b]:
            for c in range(3):
                out_position[b, c] = position[b, c] + dt * v_new[c]
                out_velocity[b, c] = v_new[c]
                out_acceleration[b, c] = (v_new[c] - velocity[b, c]) / dt
            out_k_rep[b] = k_new
            out_stall_timer[b] = timer
            out_stalls[b] = stalls[b] + (1 if new_stall else 0)
            out_escaping[b] = esc
        else:
            for c in range(3):
                out_position[b, c] = position[b, c]
                out_velocity[b, c] = velocity[b, c]
                out_acceleration[b, c] = acceleration[b, c]
            out_k_rep[b] = k_rep[b]
            out_stall_timer[b] = stall_timer[b]
            out_stalls[b] = stalls[b]
            out_escaping[b] = escaping[b]


def planner_step(
    params,
    state,
    goal: Array,
    reference_velocity: Array,
    obstacles,
    time: Array,
    envelope: Array,
    dt: float,
    mask: Array | None,
) -> dict[str, Array]:
    """``Planner.step``'s new state as a dict of ``PlannerState``'s fields (B, ...)."""
    B = state.position.shape[0]

    c = contiguous
    values = kept_per(_parameter_rows, params, lambda: _parameter_row(params))
    out = {
        "position": np.empty((B, 3)),
        "velocity": np.empty((B, 3)),
        "acceleration": np.empty((B, 3)),
        "k_rep": np.empty(B),
        "stall_timer": np.empty(B),
        "stalls": np.empty(B, dtype=np.int64),
        "escaping": np.empty(B, dtype=np.bool_),
    }
    _planner_step(
        B,
        c(state.position),
        c(state.velocity),
        c(state.acceleration),
        c(state.k_rep),
        c(state.stall_timer),
        c(state.stalls, np.int64),
        c(state.escaping, np.bool_),
        as_rows(goal, (B, 3)),
        as_rows(reference_velocity, (B, 3)),
        as_rows(envelope, (B,)),
        constant((B,), True, np.bool_) if mask is None else c(mask, np.bool_),  # every scene steps
        c(obstacles.centers(time)),
        c(obstacles.velocities(time)),
        obstacles.radius,
        obstacles.half_height,
        obstacles.is_cylinder,
        obstacles.active,
        values,
        params.method == "sapf",
        float(params.exponent),
        float(dt),
        *out.values(),
    )
    return out


#: each PlannerParams' numbers as the kernel reads them, kept per parameter set (it is frozen)
_parameter_rows: dict[int, tuple] = {}


def _parameter_row(params) -> Array:
    values = (
        params.attraction_gain,
        params.goal_radius,
        params.max_speed,
        params.lookahead,
        params.min_distance,
        params.influence_radius,
        params.escape_gain,
        params.response_time,
        params.accel_limit,
        params.safe_distance,
        params.learning_rate,
        params.reverse_speed,
        params.forward_speed,
        params.band,
        params.arrival_radius,
        params.stall_speed,
        params.stall_time,
    )
    row = np.array(values, dtype=np.float64)
    row.setflags(write=False)
    return row


@_jit
def _scale_step(scale, rate, accel, target, rows, w, dt, min_scale):  # pragma: no cover - compiled
    for b in range(scale.shape[0]):
        if not rows[b]:
            continue
        a = w * w * (target[b] - scale[b]) - 2 * w * rate[b]
        new_rate = rate[b] + dt * a
        new_scale = scale[b] + dt * new_rate
        if new_scale < min_scale:
            new_scale = min_scale
            if new_rate < 0:
                new_rate = 0.0
        accel[b] = (new_rate - rate[b]) / dt
        scale[b] = new_scale
        rate[b] = new_rate


def scale_step(
    scale: Array,
    rate: Array,
    accel: Array,
    target: Array,
    rows: Array | None,
    bandwidth: float,
    dt: float,
    min_scale: float,
) -> tuple[Array, Array, Array]:
    """``Guidance.step``'s second-order filter of the formation scale towards ``target`` (B,):
    the new (scale, rate, acceleration), each (B,), for the scenes in ``rows`` (B,) (all when
    None); the others keep theirs."""
    scale, rate, accel = scale.copy(), rate.copy(), accel.copy()
    B = scale.shape[0]
    _scale_step(
        scale,
        rate,
        accel,
        as_rows(target, (B,)),
        np.ones(B, dtype=np.bool_) if rows is None else as_rows(rows, (B,), np.bool_),
        float(bandwidth),
        float(dt),
        float(min_scale),
    )
    return scale, rate, accel
