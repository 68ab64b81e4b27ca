"""Kernel of the HOV-in-hull test (eq. 19): row by row, or HULL_LANES rows at a time
(reference: ``formation.target_inside_hull``)."""

from __future__ import annotations

import numpy as np

from .jit_options import jit as _jit
from .rows import rows_kernel as _rows

Array = np.ndarray

__all__ = ["inside_hull", "HULL_LANES"]


@_jit
def _inside_hull_rows(lo, hi, escorts, target, triples, margin, out):  # pragma: no cover - compiled
    k = escorts.shape[1]
    depth = margin if margin > 0.0 else 0.0
    for r in range(lo, hi):
        span = 0.0
        for c in range(3):
            lo = escorts[r, 0, c]
            hi = lo
            for q in range(1, k):
                v = escorts[r, q, c]
                if v < lo:
                    lo = v
                if v > hi:
                    hi = v
            if hi - lo > span:
                span = hi - lo
        s = span if span > 1e-12 else 1e-12
        tol = 1e-9 * s
        flat = 1e-9 * (s * s)
        inside = True
        supported = False
        tx, ty, tz = target[r, 0], target[r, 1], target[r, 2]
        for m in range(triples.shape[0]):
            ia, ib, ic = triples[m, 0], triples[m, 1], triples[m, 2]
            ax, ay, az = escorts[r, ia, 0], escorts[r, ia, 1], escorts[r, ia, 2]
            ux, uy, uz = escorts[r, ib, 0] - ax, escorts[r, ib, 1] - ay, escorts[r, ib, 2] - az
            vx, vy, vz = escorts[r, ic, 0] - ax, escorts[r, ic, 1] - ay, escorts[r, ic, 2] - az
            nx = uy * vz - uz * vy
            ny = uz * vx - ux * vz
            nz = ux * vy - uy * vx
            norm = np.sqrt(nx * nx + ny * ny + nz * nz)
            if not norm > flat:
                continue  # a degenerate triple supports nothing
            nx, ny, nz = nx / norm, ny / norm, nz / norm
            offset = nx * ax + ny * ay + nz * az
            below = True
            above = True
            for q in range(k):
                side = nx * escorts[r, q, 0] + ny * escorts[r, q, 1] + nz * escorts[r, q, 2] - offset
                if not side <= tol:
                    below = False
                if not side >= -tol:
                    above = False
                if not (below or above):
                    break  # escorts on both sides: not a supporting plane, whatever the rest
            if below or above:
                supported = True
            t_side = nx * tx + ny * ty + nz * tz - offset
            if (below and not t_side < -depth) or (above and not t_side > depth):
                inside = False
                break
        out[r] = inside and supported


_inside_hull = _rows(_inside_hull_rows)

#: Rows per block of the hull test's lane kernel (as ``formation.LANES``: 64 amortises the
#: vectoriser's checks on the short inner loops).
HULL_LANES = 64


@_rows
def _inside_hull_lanes(lo, hi, escorts, target, triples, margin, out):  # pragma: no cover - compiled
    """``_inside_hull_rows`` for HULL_LANES rows at a time, rows innermost, each row's arithmetic
    in the same order; the scalar kernel's early exits become masks (they change no answer:
    the first skips side tests of a plane already known not to support, the second stops once
    the answer is False). The rows after the last whole block go through the scalar kernel."""
    k = escorts.shape[1]
    W = HULL_LANES
    depth = margin if margin > 0.0 else 0.0
    E = np.empty((k, 3, W))
    T = np.empty((3, W))
    tol = np.empty(W)
    flat = np.empty(W)
    inside = np.empty(W, dtype=np.bool_)
    supported = np.empty(W, dtype=np.bool_)
    below = np.empty(W, dtype=np.bool_)
    above = np.empty(W, dtype=np.bool_)
    valid = np.empty(W, dtype=np.bool_)
    nx = np.empty(W)
    ny = np.empty(W)
    nz = np.empty(W)
    offset = np.empty(W)
    whole = lo + (hi - lo) // W * W
    for r0 in range(lo, whole, W):
        for x in range(W):
            for c in range(3):
                T[c, x] = target[r0 + x, c]
                for q in range(k):
                    E[q, c, x] = escorts[r0 + x, q, c]
        for x in range(W):
            span = 0.0
            for c in range(3):
                low = E[0, c, x]
                high = low
                for q in range(1, k):
                    v = E[q, c, x]
                    low = v if v < low else low
                    high = v if v > high else high
                span = high - low if high - low > span else span
            s = span if span > 1e-12 else 1e-12
            tol[x] = 1e-9 * s
            flat[x] = 1e-9 * (s * s)
            inside[x] = True
            supported[x] = False
        for m in range(triples.shape[0]):
            ia, ib, ic = triples[m, 0], triples[m, 1], triples[m, 2]
            for x in range(W):
                ax, ay, az = E[ia, 0, x], E[ia, 1, x], E[ia, 2, x]
                ux, uy, uz = E[ib, 0, x] - ax, E[ib, 1, x] - ay, E[ib, 2, x] - az
                vx, vy, vz = E[ic, 0, x] - ax, E[ic, 1, x] - ay, E[ic, 2, x] - az
                cx = uy * vz - uz * vy
                cy = uz * vx - ux * vz
                cz = ux * vy - uy * vx
                norm = np.sqrt(cx * cx + cy * cy + cz * cz)
                valid[x] = norm > flat[x]
                nx[x], ny[x], nz[x] = cx / norm, cy / norm, cz / norm
                offset[x] = nx[x] * ax + ny[x] * ay + nz[x] * az
                below[x] = True
                above[x] = True
            for q in range(k):
                for x in range(W):
                    side = nx[x] * E[q, 0, x] + ny[x] * E[q, 1, x] + nz[x] * E[q, 2, x] - offset[x]
                    below[x] = below[x] and side <= tol[x]
                    above[x] = above[x] and side >= -tol[x]
            for x in range(W):
                if valid[x]:
                    supported[x] = supported[x] or below[x] or above[x]
                    t_side = nx[x] * T[0, x] + ny[x] * T[1, x] + nz[x] * T[2, x] - offset[x]
                    if (below[x] and not t_side < -depth) or (above[x] and not t_side > depth):
                        inside[x] = False
        for x in range(W):
            out[r0 + x] = inside[x] and supported[x]
    if whole < hi:
        _inside_hull_rows(whole, hi, escorts, target, triples, margin, out)


def inside_hull(escorts: Array, target: Array, triples: Array, margin: float) -> Array:
    """``formation.target_inside_hull`` for escorts (N, k, 3) and targets (N, 3): (N,) bool."""
    out = np.empty(escorts.shape[0], dtype=np.bool_)
    kernel = _inside_hull_lanes if len(out) >= HULL_LANES else _inside_hull
    kernel(len(out), np.ascontiguousarray(escorts), np.ascontiguousarray(target), triples, float(margin), out)
    return out


# ---------------------------------------------------------------------------- obstacle distances
