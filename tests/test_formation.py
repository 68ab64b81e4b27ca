"""Formations, affine reconfiguration and the hull test (docs/equations.md §4)."""

import numpy as np
import pytest
from scipy.spatial import Delaunay

from escort_env.core.control.formation import (
    cube_formation,
    desired_distances,
    desired_positions,
    make_formation,
    min_safe_scale,
    scale_matrices,
    smooth_scaling,
    target_inside_hull,
    triangle_formation,
)


def test_cube_geometry():
    cube = cube_formation(edge_length=10.0)
    np.testing.assert_array_equal(cube.offsets[-1], 0.0)
    np.testing.assert_allclose(np.linalg.norm(cube.offsets[:-1], axis=-1), 5 * np.sqrt(3))
    np.testing.assert_allclose(cube.offsets[:-1].mean(axis=0), 0.0, atol=1e-12)  # HOV at the centre


def test_triangle_matches_the_pool():
    tri = triangle_formation()
    d = {tuple(sorted(e)): v for e, v in zip(tri.edges.tolist(), tri.nominal_distances)}
    assert d[(0, 2)] == pytest.approx(6.0) and d[(1, 2)] == pytest.approx(6.0) and d[(0, 1)] == pytest.approx(10.0)
    with pytest.raises(ValueError, match="impossible triangle"):
        triangle_formation(d_leader=4.0, d_followers=10.0)


def test_unknown_formation_is_a_clear_error():
    with pytest.raises(ValueError, match="expected one of"):
        make_formation("dodecahedron")


def _affine(t):
    """A smooth time-varying affine map (scaling, rotation about z and shear)."""
    s = 1.0 + 0.3 * np.sin(0.7 * t)
    c, si = np.cos(0.4 * t), np.sin(0.4 * t)
    rot = np.array([[c, -si, 0], [si, c, 0], [0, 0, 1]])
    shear = np.array([[1, 0.2 * np.sin(t), 0], [0, 1, 0], [0, 0, 1]])
    return s * rot @ shear


def test_distance_rates_match_finite_differences():
    cube = cube_formation()
    h = 1e-6
    for t in (0.0, 0.8, 2.5):
        A = _affine(t)
        A_dot = (_affine(t + h) - _affine(t - h)) / (2 * h)
        d, d_dot = desired_distances(cube.offsets, cube.edges, A, A_dot)
        d_plus, _ = desired_distances(cube.offsets, cube.edges, _affine(t + h), A_dot)
        d_minus, _ = desired_distances(cube.offsets, cube.edges, _affine(t - h), A_dot)
        np.testing.assert_allclose(d_dot, (d_plus - d_minus) / (2 * h), atol=1e-7)
        pos = desired_positions(cube.offsets, A)
        e = cube.edges
        np.testing.assert_allclose(d, np.linalg.norm(pos[e[:, 0]] - pos[e[:, 1]], axis=-1), rtol=1e-12)


def test_smooth_scaling_is_c1_with_the_right_ends():
    t = np.linspace(-1, 6, 7001)
    s, s_dot = smooth_scaling(t, t_start=1.0, duration=3.0, s_from=1.0, s_to=0.6)
    assert s[0] == 1.0 and s[-1] == pytest.approx(0.6)
    np.testing.assert_allclose(np.gradient(s, t), s_dot, atol=1e-5)
    assert abs(s_dot[0]) < 1e-12 and abs(s_dot[-1]) < 1e-12
    assert np.all(np.abs(np.diff(s_dot)) < 1e-3)  # no jump in ṡ
    A, A_dot = scale_matrices(s, s_dot)
    assert A.shape == (7001, 3, 3)
    cube = cube_formation()
    d, d_dot = desired_distances(cube.offsets, cube.edges, A, A_dot)
    np.testing.assert_allclose(d, s[:, None] * cube.nominal_distances, rtol=1e-12)
    np.testing.assert_allclose(d_dot, s_dot[:, None] * cube.nominal_distances, atol=1e-12)


def test_min_safe_scale_keeps_every_pair_apart():
    cube = cube_formation()
    s = min_safe_scale(cube.offsets, d_safe=3.0)
    pts = s * cube.offsets
    i, j = np.triu_indices(9, 1)
    assert np.linalg.norm(pts[i] - pts[j], axis=-1).min() == pytest.approx(3.0)


def test_hull_test_agrees_with_scipy_delaunay(rng):
    cube = cube_formation()
    escorts = cube.offsets[:-1] + rng.normal(scale=1.0, size=(300, 8, 3))
    targets = rng.uniform(-7, 7, size=(300, 3))
    ours = target_inside_hull(escorts, targets)
    ref = np.array([Delaunay(e).find_simplex(t) >= 0 for e, t in zip(escorts, targets)])
    assert ours.shape == (300,)
    assert np.array_equal(ours, ref)
    assert 0 < ours.sum() < 300  # the sample has both cases


def test_hull_test_degenerate_cases():
    cube = cube_formation()
    assert target_inside_hull(cube.offsets[:-1], np.zeros(3))
    flat = cube.offsets[:-1].copy()
    flat[:, 2] = 0.0
    assert not target_inside_hull(flat, np.zeros(3))
    assert not target_inside_hull(cube.offsets[:3], np.zeros(3))  # fewer than 4 escorts
    assert not target_inside_hull(np.zeros((8, 3)), np.zeros(3))  # coincident escorts
    # margin: the centre is 5 m deep inside the 10 m cube
    assert target_inside_hull(cube.offsets[:-1], np.zeros(3), margin=4.9)
    assert not target_inside_hull(cube.offsets[:-1], np.zeros(3), margin=5.1)
