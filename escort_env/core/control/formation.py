"""Nominal formations, affine reconfiguration and the escort (convex hull) test (docs/equations.md §4).

A formation is a nominal shape ``p°`` of n hand positions relative to the HOV, which is the
last vehicle (index ``n − 1``) and sits at the origin of the shape, plus a minimally rigid
edge set chosen by rank (``rigidity.minimally_rigid_edges``). Under an affine map ``A(t)``
the desired positions are ``p*_i(t) = A(t) p°_i`` and the desired distances of eq. 15 are

    d_ij(t) = ‖A(t) (p°_i − p°_j)‖,   ḋ_ij(t) = (A Δ°)·(Ȧ Δ°) / d_ij.

The paper passes obstacles by scaling, ``A = s(t) I``; ``smooth_scaling`` gives a C²
schedule for ``s`` and ``min_safe_scale`` the least ``s`` that keeps every pair ``d_safe``
apart.
"""

from __future__ import annotations

import functools
import itertools
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..compiled import hull as hull_kernels
from ..compiled.dispatch import accelerated
from ..validation import coerce_fields
from .rigidity import as_edges, minimally_rigid_edges

Array = np.ndarray

__all__ = [
    "Formation",
    "cube_formation",
    "tetrahedron_formation",
    "triangle_formation",
    "FORMATIONS",
    "make_formation",
    "desired_positions",
    "desired_distances",
    "smooth_scaling",
    "scale_matrices",
    "min_safe_scale",
    "target_inside_hull",
]


@dataclass(frozen=True, eq=False)
class Formation:
    """A nominal formation.

    Attributes:
        name: short name.
        offsets: nominal hand positions p° relative to the HOV, (n, 3) [m]; row n − 1 is the
            HOV and is the origin.
        edges: minimally rigid edge set (3n − 6, 2) of vehicle index pairs.
    """

    name: str
    offsets: Array
    edges: Array

    def __post_init__(self) -> None:
        coerce_fields(self)
        offsets = np.asarray(self.offsets, dtype=float)
        if offsets.ndim != 2 or offsets.shape[1] != 3 or len(offsets) < 3:
            raise ValueError(f"formation offsets must be (n >= 3, 3), got {offsets.shape}")
        if not np.all(np.isfinite(offsets)):
            raise ValueError("formation offsets must be finite")
        if np.any(offsets[-1] != 0.0):
            raise ValueError(f"the HOV (last row of offsets) must sit at the origin, got {offsets[-1].tolist()}")
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "edges", as_edges(self.edges, len(offsets)))
        self.offsets.setflags(write=False)
        self.edges.setflags(write=False)

    @property
    def num_vehicles(self) -> int:
        """n, escorts plus the HOV."""
        return len(self.offsets)

    @property
    def num_escorts(self) -> int:
        """n − 1."""
        return len(self.offsets) - 1

    @property
    def target_index(self) -> int:
        """Index of the HOV (always n − 1)."""
        return len(self.offsets) - 1

    @property
    def nominal_distances(self) -> Array:
        """d_ij at A = I, (l,) [m]."""
        return np.linalg.norm(self.offsets[self.edges[:, 0]] - self.offsets[self.edges[:, 1]], axis=-1)

    @property
    def min_pair_distance(self) -> float:
        """Least distance between any two vehicles of the nominal shape [m]."""
        i, j = np.triu_indices(self.num_vehicles, k=1)
        return float(np.linalg.norm(self.offsets[i] - self.offsets[j], axis=-1).min())

    @classmethod
    def from_offsets(cls, name: str, offsets: Array) -> "Formation":
        """Build a formation and choose its minimally rigid edges by rank."""
        offsets = np.asarray(offsets, dtype=float)
        try:
            edges = minimally_rigid_edges(offsets)
        except ValueError as err:
            raise ValueError(f"impossible formation {name!r}: {err}") from None
        return cls(name=name, offsets=offsets, edges=edges)


def cube_formation(edge_length: float = 10.0) -> Formation:
    """The paper's escort (§5.1, Fig. 4): 8 AUVs on the corners of a cube, HOV at its centre.

    The paper gives no size; 10 m edges (≈ 8.7 m between the HOV and each escort) fit the
    65 × 65 × 55 m space with room to manoeuvre. n = 9, 21 edges.
    """
    _check_size("edge_length", edge_length)
    half = 0.5 * edge_length
    corners = np.array(list(itertools.product((-half, half), repeat=3)))
    return Formation.from_offsets("cube", np.vstack((corners, np.zeros(3))))


def tetrahedron_formation(radius: float = 5.0) -> Formation:
    """4 escorts on a regular tetrahedron around the target (the pool's 4 + 1 hardware).

    ``radius`` is the escort-to-target distance [m]. n = 5, 9 edges.
    """
    _check_size("radius", radius)
    vertices = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=float) / np.sqrt(3.0)
    return Formation.from_offsets("tetrahedron", np.vstack((radius * vertices, np.zeros(3))))


def triangle_formation(d_leader: float = 6.0, d_followers: float = 10.0) -> Formation:
    """The pool experiment's triangle (§6): a leader (the target, last) and 2 followers.

    d12 = d13 = ``d_leader`` (6 m), d23 = ``d_followers`` (10 m); the followers trail the leader
    in the horizontal plane. n = 3, 3 edges.
    """
    _check_size("d_leader", d_leader)
    _check_size("d_followers", d_followers)
    half = 0.5 * d_followers
    if d_leader <= half:
        raise ValueError(f"impossible triangle: d_leader ({d_leader}) must exceed half of d_followers ({half})")
    back = np.sqrt(d_leader**2 - half**2)
    offsets = np.array([[-back, half, 0.0], [-back, -half, 0.0], [0.0, 0.0, 0.0]])
    return Formation.from_offsets("triangle", offsets)


def _check_size(name: str, value: float) -> None:
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"formation {name} must be a finite positive length in metres, got {value!r}")


FORMATIONS: dict[str, Callable[..., Formation]] = {
    "cube": cube_formation,
    "tetrahedron": tetrahedron_formation,
    "triangle": triangle_formation,
}


def make_formation(name: str, **kwargs: float) -> Formation:
    """Build a named formation (``cube``, ``tetrahedron``, ``triangle``)."""
    if name not in FORMATIONS:
        raise ValueError(f"unknown formation {name!r}; expected one of {sorted(FORMATIONS)}")
    return FORMATIONS[name](**kwargs)


def desired_positions(offsets: Array, A: Array) -> Array:
    """p*_i = A p°_i relative to the HOV, (..., n, 3) for A of shape (..., 3, 3)."""
    A = np.asarray(A, dtype=float)
    return np.einsum("...ab,nb->...na", A, np.asarray(offsets, dtype=float))


def desired_distances(offsets: Array, edges: Array, A: Array, A_dot: Array) -> tuple[Array, Array]:
    """d_ij(t) and ḋ_ij(t) of eq. 15 under p* = A(t) p°.

    Args:
        offsets: nominal shape (n, 3) [m].
        edges: (l, 2).
        A, A_dot: affine map and its time derivative, (..., 3, 3) [-, 1/s].

    Returns:
        (d, d_dot), each (..., l) [m, m/s].
    """
    offsets = np.asarray(offsets, dtype=float)
    e = as_edges(edges, len(offsets))
    delta = offsets[e[:, 0]] - offsets[e[:, 1]]
    a_delta = np.einsum("...ab,lb->...la", np.asarray(A, dtype=float), delta)
    a_dot_delta = np.einsum("...ab,lb->...la", np.asarray(A_dot, dtype=float), delta)
    d = np.linalg.norm(a_delta, axis=-1)
    d_dot = np.sum(a_delta * a_dot_delta, axis=-1) / np.maximum(d, 1e-12)
    return d, d_dot


def smooth_scaling(t: Array, t_start: float, duration: float, s_from: float, s_to: float) -> tuple[Array, Array]:
    """Scale s(t) moving from ``s_from`` to ``s_to`` over [t_start, t_start + duration].

    Quintic smoothstep, so s is C² (ṡ and s̈ vanish at both ends). Returns (s, ṡ) [-, 1/s].
    """
    if not duration > 0:
        raise ValueError(f"duration must be positive seconds, got {duration!r}")
    x = np.clip((np.asarray(t, dtype=float) - t_start) / duration, 0.0, 1.0)
    shape = x**3 * (10.0 - 15.0 * x + 6.0 * x**2)
    shape_rate = 30.0 * x**2 * (1.0 - x) ** 2 / duration
    return s_from + (s_to - s_from) * shape, (s_to - s_from) * shape_rate


def scale_matrices(s: Array, s_dot: Array) -> tuple[Array, Array]:
    """A = s I and Ȧ = ṡ I, each (..., 3, 3)."""
    eye = np.eye(3)
    return np.asarray(s, dtype=float)[..., None, None] * eye, np.asarray(s_dot, dtype=float)[..., None, None] * eye


def min_safe_scale(offsets: Array, d_safe: float) -> float:
    """Least scale s such that every pair of vehicles of s·p° is at least ``d_safe`` apart."""
    offsets = np.asarray(offsets, dtype=float)
    i, j = np.triu_indices(len(offsets), k=1)
    closest = np.linalg.norm(offsets[i] - offsets[j], axis=-1).min()
    if closest <= 0:
        raise ValueError("two vehicles of the nominal formation coincide; no scale separates them")
    return float(d_safe / closest)


@functools.lru_cache(maxsize=None)
def _triples(k: int) -> Array:
    tri = np.array(list(itertools.combinations(range(k), 3)), dtype=np.int64)
    tri.setflags(write=False)
    return tri


def target_inside_hull(escorts: Array, target: Array, margin: float = 0.0) -> Array:
    """Whether the target lies strictly inside the escorts' convex hull (eq. 19).

    Every plane through three escorts that has all escorts on one side is a supporting plane
    of the hull; the target is inside when it is at least ``margin`` [m] on the inner side of
    all of them. A flat hull (coplanar escorts, or fewer than 4) contains nothing.
    Vectorised over the ``C(k, 3)`` triples, so cheap for the few escorts of a formation.

    Args:
        escorts: (..., k, 3) [m].
        target: (..., 3) [m].
        margin: required depth inside the hull [m].

    Returns:
        bool array (...).
    """
    escorts = np.asarray(escorts, dtype=float)
    target = np.asarray(target, dtype=float)
    k = escorts.shape[-2]
    batch = np.broadcast_shapes(escorts.shape[:-2], target.shape[:-1])
    if k < 4:
        return np.zeros(batch, dtype=bool)
    return _inside_hull(escorts, target, _triples(k), margin, batch)


def _hull_kernel(escorts: Array, target: Array, tri: Array, margin: float, batch: tuple[int, ...]) -> Array:
    k = escorts.shape[-2]
    if escorts.shape[:-2] != batch:  # broadcast_to only where needed: it costs µs per call
        escorts = np.broadcast_to(escorts, batch + (k, 3))
    if target.shape[:-1] != batch:
        target = np.broadcast_to(target, batch + (3,))
    flat_escorts, flat_target = escorts.reshape(-1, k, 3), target.reshape(-1, 3)
    return hull_kernels.inside_hull(flat_escorts, flat_target, tri, margin).reshape(batch)


@accelerated(_hull_kernel)
def _inside_hull(escorts: Array, target: Array, tri: Array, margin: float, batch: tuple[int, ...]) -> Array:
    """``target_inside_hull`` for k ≥ 4 escorts (..., k, 3), target (..., 3) and the triples
    ``tri`` (C(k, 3), 3), broadcast to ``batch``."""
    a, b, c = (escorts[..., tri[:, m], :] for m in range(3))
    normal = np.cross(b - a, c - a)
    norm = np.linalg.norm(normal, axis=-1)
    span = np.ptp(escorts, axis=-2).max(axis=-1)[..., None]
    valid = norm > 1e-9 * np.maximum(span, 1e-12) ** 2
    unit = normal / np.where(valid, norm, 1.0)[..., None]
    side = np.einsum("...mc,...kc->...mk", unit, escorts) - np.sum(unit * a, axis=-1)[..., None]
    tol = 1e-9 * np.maximum(span, 1e-12)
    below = np.all(side <= tol[..., None], axis=-1) & valid  # escorts on the −normal side
    above = np.all(side >= -tol[..., None], axis=-1) & valid
    t_side = np.einsum("...mc,...c->...m", unit, target) - np.sum(unit * a, axis=-1)
    depth_ok = margin if margin > 0 else 0.0
    ok_below = ~below | (t_side < -depth_ok)
    ok_above = ~above | (t_side > depth_ok)
    inside = np.all(ok_below & ok_above, axis=-1) & np.any(below | above, axis=-1)
    # A flat hull has planes with escorts on both sides, and the strict tests above then fail.
    return np.broadcast_to(inside, batch)
