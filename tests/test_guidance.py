"""Guidance: spiral reference, formation reconfiguration, HOV autopilot."""

import numpy as np
import pytest

from escort_env.core.control.formation import cube_formation, min_safe_scale
from escort_env.core.guidance.guidance import Guidance, ReconfigParams, Route
from escort_env.core.guidance.planner import PlannerParams
from escort_env.core.physics.obstacles import Obstacle, ObstacleField
from escort_env.core.rules.metrics import episode_metrics


def test_spiral_reference_is_consistent():
    route = Route(kind="spiral")
    t = np.linspace(0, 30, 3001)
    p, v, a = route.reference(t)
    np.testing.assert_allclose(np.gradient(p, t, axis=0)[1:-1], v[1:-1], atol=1e-4)
    np.testing.assert_allclose(np.gradient(v, t, axis=0)[1:-1], a[1:-1], atol=5e-4)  # a has a kink at the ramp end
    assert np.linalg.norm(v[0]) == 0.0  # starts at rest, ramps up smoothly
    assert np.all(np.abs(np.diff(a, axis=0)) < 1e-3)  # no jump in acceleration


def test_formation_shrinks_through_a_gap_smoothly_and_never_below_the_safe_scale():
    """A fence of pillars across the path, 18 m between surfaces: the cube (envelope radius
    9.2 m) cannot pass at full size and there is no way round."""
    f = cube_formation()
    obstacles = ObstacleField.build(
        [Obstacle("cylinder", center=(40.0, y, 20.0), radius=3.0, height=80.0) for y in (-60, -36, -12, 12, 36, 60)], 1
    )
    g = Guidance(f, Route(kind="goal", goal=(80.0, 0.0, 20.0)), PlannerParams(), ReconfigParams(), 1, 0.05, 0.5)
    g.reset(np.array([[0.0, 0.0, 20.0]]), np.zeros(1))
    scale, rate, clearance = [], [], []
    for k in range(3000):
        out = g.step(np.array([k * 0.05]), obstacles)
        scale.append(out.scale[0])
        rate.append(out.scale_rate[0])
        sdf, _ = obstacles.signed_distance(out.waypoint[:, None, :], np.zeros(1))
        clearance.append(sdf.min() - g.envelope()[0])
    scale, rate = np.array(scale), np.array(rate)
    assert scale.min() < 0.8  # it did shrink for the gap
    assert scale.min() >= g.min_scale >= min_safe_scale(f.offsets, 2 * 0.5 + 1.0) - 1e-12
    assert np.abs(np.diff(rate)).max() < 0.01  # ṡ continuous (C¹ scale)
    assert np.linalg.norm(out.waypoint[0] - [80.0, 0.0, 20.0]) < 1.0  # and got through
    assert scale[-1] == pytest.approx(1.0, abs=1e-3)  # back to nominal in open water


def test_impossible_reconfiguration_is_a_clear_error():
    f = cube_formation(edge_length=1.0)
    with pytest.raises(ValueError, match="impossible formation"):
        Guidance(f, Route(), PlannerParams(), ReconfigParams(), 1, 0.01, hull_radius=0.5)


def test_metrics_on_a_known_episode():
    """Two escorts and a HOV moving in a straight line at 1 m/s with a constant 0.2 m edge error."""
    T, dt = 101, 0.1
    t = (np.arange(T) + 1) * dt
    hov = np.stack((t, np.zeros(T), np.zeros(T)), axis=-1)
    pos = np.stack((hov + [0, 5.2, 0], hov + [0, -5, 0], hov), axis=1)[:, None]  # (T, 1, 3, 3)
    edges = np.array([[0, 2], [1, 2], [0, 1]])
    d = np.broadcast_to([5.0, 5.0, 10.2], (T, 1, 3))
    m = episode_metrics(
        t[:, None],
        pos,
        pos,
        hov[:, None] + [0.3, 0, 0],
        d,
        edges,
        np.ones((T, 1, 3, 3)),
        np.full((T, 1), 4.0),
        np.zeros((T, 1), dtype=bool),
        dt,
        has_obstacles=True,
        goal=np.array([[10.0, 0.0, 0.0]]),
    )[0]
    assert m["formation_max_error_m"] == pytest.approx(0.2)
    assert m["formation_rmse_m"] == pytest.approx(0.2 / np.sqrt(3))
    assert m["convergence_time_s"] is None and m["escort_ratio"] is None
    assert m["tracking_rmse_m"] == pytest.approx(0.3)
    assert m["target_path_length_m"] == pytest.approx(10.0)
    assert m["escort_path_length_m"] == pytest.approx(20.0)
    assert m["control_energy"] == pytest.approx(9 * T * dt)
    assert m["goal_reached"] and m["time_to_goal_s"] == pytest.approx(8.0)
    assert m["min_obstacle_clearance_m"] == 4.0 and m["collisions"] == 0
    assert m["min_vehicle_separation_m"] == pytest.approx(5.0)
