"""Rigidity graph (docs/equations.md §2) against finite differences and rank arguments."""

import itertools

import numpy as np
import pytest

from escort_env.core.control.formation import cube_formation, tetrahedron_formation, triangle_formation
from escort_env.core.control.rigidity import (
    apply_rigidity,
    apply_rigidity_transpose,
    edge_function,
    is_infinitesimally_rigid,
    is_minimally_rigid,
    minimally_rigid_edges,
    regularized_pinv_apply,
    rigidity_gram,
    rigidity_matrix,
    rigidity_rank,
)


def test_rigidity_matrix_is_half_the_jacobian_of_the_edge_function(rng):
    cube = cube_formation()
    p = cube.offsets + rng.normal(scale=0.5, size=cube.offsets.shape)
    R = rigidity_matrix(p, cube.edges)
    n = len(p)
    h = 1e-6
    fd = np.zeros_like(R)
    for c in range(3 * n):
        dp = np.zeros(3 * n)
        dp[c] = h
        fd[:, c] = (
            edge_function(p + dp.reshape(n, 3), cube.edges) - edge_function(p - dp.reshape(n, 3), cube.edges)
        ) / (2 * h)
    np.testing.assert_allclose(R, 0.5 * fd, atol=1e-6)


def test_translations_are_in_the_kernel(rng):
    cube = cube_formation()
    p = rng.normal(size=(4, 9, 3)) * 5
    R = rigidity_matrix(p, cube.edges)
    for _ in range(5):
        mu = rng.normal(size=3)
        np.testing.assert_allclose(R @ np.tile(mu, 9), 0.0, atol=1e-10)


def test_cube_with_hov_has_21_edges_of_rank_21():
    cube = cube_formation()
    assert cube.num_vehicles == 9
    assert cube.edges.shape == (21, 2)
    assert int(rigidity_rank(cube.offsets, cube.edges)) == 21 == 3 * 9 - 6
    assert is_minimally_rigid(cube.offsets, cube.edges)
    # Every vehicle, the HOV included, is in the graph.
    assert set(cube.edges.ravel()) == set(range(9))


@pytest.mark.parametrize("formation, edges", [(tetrahedron_formation(), 9), (triangle_formation(), 3)])
def test_other_formations_are_minimally_rigid(formation, edges):
    assert formation.edges.shape == (edges, 2)
    assert is_minimally_rigid(formation.offsets, formation.edges)


def test_rank_checks_flag_flexible_and_redundant_graphs(rng):
    p = rng.normal(size=(6, 3))
    full = np.array(list(itertools.combinations(range(6), 2)))
    assert is_infinitesimally_rigid(p, full)
    assert not is_minimally_rigid(p, full)  # 15 edges > 3n − 6 = 12
    edges = minimally_rigid_edges(p)
    assert len(edges) == 12 and is_minimally_rigid(p, edges)
    assert not is_infinitesimally_rigid(p, edges[:-1])


def test_minimally_rigid_edges_rejects_flat_point_sets():
    square = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], dtype=float)
    with pytest.raises(ValueError, match="coplanar"):
        minimally_rigid_edges(square)


def test_matrix_free_products_match_the_dense_matrix(rng):
    cube = cube_formation()
    p = rng.normal(size=(3, 9, 3)) * 5
    R = rigidity_matrix(p, cube.edges)
    v = rng.normal(size=(3, 9, 3))
    lam = rng.normal(size=(3, 21))
    np.testing.assert_allclose(
        apply_rigidity(p, cube.edges, v), np.einsum("blc,bc->bl", R, v.reshape(3, -1)), atol=1e-10
    )
    np.testing.assert_allclose(
        apply_rigidity_transpose(p, cube.edges, lam).reshape(3, -1), np.einsum("blc,bl->bc", R, lam), atol=1e-10
    )
    np.testing.assert_allclose(rigidity_gram(p, cube.edges), R @ np.swapaxes(R, -1, -2), atol=1e-9)


def test_regularized_solve_matches_the_pseudo_inverse_at_a_generic_framework(rng):
    cube = cube_formation()
    p = cube.offsets + rng.normal(scale=0.3, size=(9, 3))
    x = rng.normal(size=21)
    R = rigidity_matrix(p, cube.edges)
    exact = (R.T @ np.linalg.solve(R @ R.T, x)).reshape(9, 3)
    ours = regularized_pinv_apply(p, cube.edges, x)
    np.testing.assert_allclose(ours, exact, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(ours.reshape(-1), np.linalg.pinv(R) @ x, rtol=1e-4, atol=1e-6)


def _degenerate_frameworks(rng):
    cube = cube_formation()
    base = cube.offsets.copy()
    collinear = np.zeros((9, 3))
    collinear[:, 0] = np.arange(9.0)
    coplanar = base.copy()
    coplanar[:, 2] = 0.0
    coincident = base.copy()
    coincident[3] = coincident[7]
    all_same = np.zeros((9, 3))
    nearly = coplanar + rng.normal(scale=1e-9, size=coplanar.shape)
    return {
        "collinear": collinear,
        "coplanar": coplanar,
        "coincident": coincident,
        "all_same": all_same,
        "nearly_coplanar": nearly,
    }


@pytest.mark.parametrize("case", ["collinear", "coplanar", "coincident", "all_same", "nearly_coplanar"])
@pytest.mark.parametrize("damping", [1e-2, 1e-4])
def test_regularized_solve_is_finite_and_bounded_near_degenerate_frameworks(rng, case, damping):
    cube = cube_formation()
    p = _degenerate_frameworks(rng)[case]
    x = rng.normal(size=(50, 21)) * 10
    out = regularized_pinv_apply(np.broadcast_to(p, (50, 9, 3)), cube.edges, x, damping=damping)
    assert np.all(np.isfinite(out))
    bound = np.linalg.norm(x, axis=-1) / (2 * damping)
    assert np.all(np.linalg.norm(out.reshape(50, -1), axis=-1) <= bound * (1 + 1e-9))


def test_regularized_solve_rejects_nonpositive_damping():
    cube = cube_formation()
    with pytest.raises(ValueError, match="damping"):
        regularized_pinv_apply(cube.offsets, cube.edges, np.zeros(21), damping=0.0)


@pytest.mark.parametrize("edges", [[[0, 0]], [[0, 9]], np.zeros((3, 3), dtype=int), [[0.5, 1]]])
def test_bad_edges_raise(edges):
    with pytest.raises(ValueError, match="edge"):
        edge_function(np.zeros((9, 3)), np.asarray(edges))
