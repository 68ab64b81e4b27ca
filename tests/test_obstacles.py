"""Obstacles: signed distances, normals and motion, against finite differences."""

import numpy as np
import pytest

from escort_env.core.physics.obstacles import FAR_DISTANCE, Obstacle, ObstacleField


def _field():
    return ObstacleField.build(
        [
            Obstacle("sphere", center=(0, 0, 0), radius=2.0),
            Obstacle("cylinder", center=(10, 0, 0), radius=1.5, height=6.0),
            Obstacle("sphere", center=(40, 10, 35), radius=3.0, velocity=(0.1, 0.2, 0.2)),
            Obstacle.circling(center=(55, 40, 40), radius=3.0),
        ],
        num_scenes=2,
    )


def test_signed_distance_known_values():
    f = _field()
    pts = np.array([[[0, 0, 5.0], [0, 0, 0.5], [10, 3, 0], [10, 0, 5.0], [12.5, 0, 4.0]]] * 2)
    d, _ = f.signed_distance(pts, np.zeros(2))
    assert d[0, 0, 0] == pytest.approx(3.0)
    assert d[0, 1, 0] == pytest.approx(-1.5)
    assert d[0, 2, 1] == pytest.approx(1.5)  # beside the cylinder
    assert d[0, 3, 1] == pytest.approx(2.0)  # above its cap
    assert d[0, 4, 1] == pytest.approx(np.hypot(1.0, 1.0))  # off its rim


def test_normals_are_the_gradient_of_the_distance(rng):
    f = _field()
    t = np.array([0.0, 3.7])
    pts = np.concatenate(
        [c[:, None, :] + rng.normal(scale=4.0, size=(2, 60, 3)) for c in f.centers(t).transpose(1, 0, 2)], axis=1
    )
    d, normal = f.signed_distance(pts, t)
    h = 1e-6
    for axis in range(3):
        dp = np.zeros(3)
        dp[axis] = h
        fd = (f.signed_distance(pts + dp, t)[0] - f.signed_distance(pts - dp, t)[0]) / (2 * h)
        # away from the cylinder's edges (where the gradient jumps)
        np.testing.assert_allclose(normal[..., axis], fd, atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(normal, axis=-1), 1.0, atol=1e-12)


def test_motion_velocity_matches_finite_differences():
    f = _field()
    h = 1e-6
    for t in (0.0, 1.3, 10.0):
        tt = np.full(2, t)
        fd = (f.centers(tt + h) - f.centers(tt - h)) / (2 * h)
        np.testing.assert_allclose(f.velocities(tt), fd, atol=1e-7)
    # the paper's obstacle 1 drifts at constant velocity, obstacle 2 moves at (cos t, sin t, 0)
    t = np.array([2.0, 2.0])
    np.testing.assert_allclose(f.velocities(t)[0, 2], (0.1, 0.2, 0.2))
    np.testing.assert_allclose(f.velocities(t)[0, 3], (np.cos(2.0), np.sin(2.0), 0.0), atol=1e-12)
    np.testing.assert_allclose(f.centers(np.zeros(2))[0, 3], (55, 40, 40))
    assert f.speed_bound()[0] == pytest.approx(max(np.linalg.norm((0.1, 0.2, 0.2)), np.sqrt(2)))


def test_per_scene_lists_are_padded_and_masked():
    f = ObstacleField.build([[Obstacle(radius=1.0)], []], num_scenes=2)
    d, n = f.signed_distance(np.zeros((2, 1, 3)) + 5.0, np.zeros(2))
    assert d[0, 0, 0] == pytest.approx(np.sqrt(75) - 1.0)
    assert d[1, 0, 0] == FAR_DISTANCE and np.all(n[1] == 0)
    assert f.is_static


def test_points_at_an_obstacle_centre_stay_finite():
    f = _field()
    d, n = f.signed_distance(f.centers(np.zeros(2)), np.zeros(2))
    assert np.all(np.isfinite(d)) and np.all(np.isfinite(n))


@pytest.mark.parametrize(
    "kwargs",
    [dict(kind="cube"), dict(radius=0.0), dict(center=(0, 0)), dict(velocity=(np.nan, 0, 0)), dict(height=-1.0)],
)
def test_bad_obstacles_raise(kwargs):
    with pytest.raises(ValueError, match="Obstacle|obstacle"):
        Obstacle(**kwargs)


def test_distances_without_normals_are_the_same_numbers(rng):
    """The distance-only path (contacts, guidance, observations) gives bit-identical distances."""
    fields = [
        [Obstacle(center=(0.0, 0.0, 0.0), radius=2.0), Obstacle(kind="cylinder", center=(5.0, 1.0, 0.0), radius=1.5)],
        [Obstacle.circling(center=(3.0, -2.0, 1.0), radius=1.0)],
        [],
    ]
    field = ObstacleField.build(fields, 3)
    points = rng.normal(scale=6.0, size=(3, 50, 3))
    points[0, 0] = (0.0, 0.0, 0.0)  # at a centre
    points[0, 1] = (5.0, 1.0, 0.0)  # on a cylinder's axis
    t = np.array([0.0, 3.7, 1.0])
    with_normals, normal = field.signed_distance(points, t)
    alone, none = field.signed_distance(points, t, normals=False)
    np.testing.assert_array_equal(alone, with_normals)
    assert none is None and normal.shape == alone.shape + (3,)
