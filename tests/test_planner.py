"""APF / SAPF planner (docs/equations.md §5): gains, bound requirements, GNWON, local minima, smoothness."""

import numpy as np
import pytest

from escort_env.core.guidance.planner import Planner, PlannerParams, attraction_gain, repulsive_gain_bounds
from escort_env.core.physics.obstacles import Obstacle, ObstacleField


def run(method, goal, obstacles, steps, dt=0.05, envelope=1.0, **kwargs):
    planner = Planner(PlannerParams(method=method, **kwargs), 1)
    planner.reset(np.zeros((1, 3)), np.zeros((1, 3)))
    field = ObstacleField.build(obstacles, 1)
    track = []
    for k in range(steps):
        st = planner.step(
            np.array([goal], dtype=float), np.zeros((1, 3)), field, np.array([k * dt]), np.array([envelope]), dt
        )
        track.append((st.position[0].copy(), st.velocity[0].copy(), st.acceleration[0].copy()))
    return planner, track


def test_attraction_gain_is_eq_26():
    p = PlannerParams(max_accel=0.2, goal_radius=5.0)
    assert p.attraction_gain == pytest.approx(np.sqrt(2 * 0.2 * 5.0) / 5.0)
    # the far-field speed k_att ρ_g stops within ρ_g at deceleration a_max: v² = 2 a ρ_g
    assert (p.attraction_gain * 5.0) ** 2 == pytest.approx(2 * 0.2 * 5.0)
    assert attraction_gain(0.1, 10.0) == pytest.approx(np.sqrt(2.0) / 10.0)


@pytest.mark.parametrize("method", ["sapf", "apf"])
@pytest.mark.parametrize("goal_distance", [3.0, 10.0, 40.0, 120.0])
def test_repulsive_gain_bounds_meet_both_requirements(method, goal_distance):
    p = PlannerParams(method=method)
    k_low, k_up = repulsive_gain_bounds(p, np.array([goal_distance]))
    h, rho0, rho_g = p.exponent, p.influence_radius, p.goal_radius
    g = max(goal_distance, rho_g) / rho_g

    def normal(k, d):
        return k * (1 / d - 1 / rho0) * g**h / d**2

    def goalward(k, d):
        return 0.0 if h == 0 else 0.5 * k * (1 / d - 1 / rho0) ** 2 * h * g ** (h - 1) / rho_g

    # lower bound: at d_safe, repulsion alone backs away at v_rev even with the goalward part against it
    net = normal(k_low[0], p.safe_distance) - goalward(k_low[0], p.safe_distance)
    if normal(1.0, p.safe_distance) > goalward(1.0, p.safe_distance):
        assert net == pytest.approx(p.reverse_speed, rel=1e-9)
    # upper bound: just inside ρ0 the waypoint still advances at v_fwd against the obstacle
    edge = rho0 - p.band
    attract = p.attraction_gain * min(goal_distance, rho_g)
    if k_up[0] > k_low[0]:
        assert attract - normal(k_up[0], edge) == pytest.approx(p.forward_speed, rel=1e-9)
    assert k_up[0] >= k_low[0] > 0


def test_gnwon_apf_stops_short_and_sapf_reaches_the_goal():
    """Goal 2 m from an obstacle's surface, well inside its influence radius."""
    obstacle = Obstacle(center=(30.0, 0.0, 0.0), radius=5.0)
    goal = (23.0, 0.0, 0.0)
    apf, _ = run("apf", goal, [obstacle], 6000)
    sapf, _ = run("sapf", goal, [obstacle], 6000)
    apf_gap = np.linalg.norm(apf.state.position[0] - goal)
    sapf_gap = np.linalg.norm(sapf.state.position[0] - goal)
    assert apf_gap > 1.0  # APF's equilibrium is short of the goal
    assert sapf_gap < 0.1


def test_local_minimum_apf_stalls_sapf_escapes_without_collision():
    """An obstacle straight between start and goal: the forces cancel on the axis."""
    obstacle = Obstacle(center=(25.0, 0.0, 0.0), radius=4.0)
    goal = (50.0, 0.0, 0.0)
    apf, _ = run("apf", goal, [obstacle], 4000)
    sapf, track = run("sapf", goal, [obstacle], 4000)
    assert np.linalg.norm(apf.state.position[0] - goal) > 20.0
    assert np.linalg.norm(sapf.state.position[0] - goal) < 0.1
    clearance = [np.linalg.norm(p - obstacle.center) - obstacle.radius - 1.0 for p, _, _ in track]
    assert min(clearance) > 0.0


def test_output_is_smooth_and_bounded():
    p = PlannerParams()
    obstacles = [Obstacle(center=(20.0, 3.0, 0.0), radius=4.0), Obstacle.circling(center=(35.0, -5.0, 0.0), radius=2.0)]
    _, track = run("sapf", (60.0, 0.0, 0.0), obstacles, 2000)
    v = np.array([t[1] for t in track])
    a = np.array([t[2] for t in track])
    assert np.linalg.norm(v, axis=-1).max() <= p.max_speed + 1e-12
    assert np.linalg.norm(a, axis=-1).max() <= p.accel_limit + 1e-9
    assert np.all(np.isfinite(v)) and np.all(np.isfinite(a))


def test_bad_planner_params():
    with pytest.raises(ValueError, match="method"):
        PlannerParams(method="rrt")
    with pytest.raises(ValueError, match="max_speed"):
        PlannerParams(max_speed=0.0)
    with pytest.raises(ValueError, match="safe_distance"):
        PlannerParams(safe_distance=9.0)


def test_lookahead_uses_the_closing_speed():
    """An obstacle coming at the waypoint pushes harder than the same obstacle moving away: the
    look-ahead shortens the distance by the closing speed −d(gap)/dt (checked by differencing)."""
    planner = Planner(PlannerParams(lookahead=2.0), 1)
    planner.reset(np.zeros((1, 3)), np.zeros((1, 3)))
    here, goal = np.zeros((1, 3)), np.array([[50.0, 0.0, 0.0]])
    push = {}
    for name, vy in (("approaching", -0.5), ("receding", 0.5), ("still", 0.0)):
        field = ObstacleField.build([Obstacle(center=(0.0, 8.0, 0.0), radius=3.0, velocity=(0.0, vy, 0.0))], 1)
        v_cmd, _ = planner.field(here, goal, np.zeros((1, 3)), field, np.zeros(1), np.zeros(1))
        push[name] = -v_cmd[0, 1]  # away from the obstacle, along −y
        gap = [field.signed_distance(here[:, None], np.array([t]))[0][0, 0, 0] for t in (0.0, 0.01)]
        assert (gap[0] - gap[1]) / 0.01 == pytest.approx(-vy, abs=1e-9)  # the closing speed
    assert push["approaching"] > push["still"] > 0
    assert push["receding"] == pytest.approx(push["still"])
