"""The residual's safety layer: which residuals it scales, by how much, and that in closed loop it
keeps a hostile residual off the obstacles."""

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from escort_env.core.physics.dynamics import VehicleParams, hand_jacobian, inverse_hand_jacobian
from escort_env.core.physics.obstacles import Obstacle
from escort_env.core.physics.sim import InitialConditions, Sim
from escort_env.core.physics.state import SimParams
from escort_env.fronts.safety import SafetyLayer
from training.envs import EnvOptions, make_venv
from training.evaluate import run_episodes

INERTIA = (10.0, 1.0, 1.0)


def _sim(gap: float, velocity: float = 0.0):
    """One vehicle at rest or surging along +x, level, an obstacle sphere ahead whose surface is
    ``gap`` metres from the vehicle's hull; a second vehicle far behind."""
    L = VehicleParams().hand_length  # the centre is L behind the hand point at the origin
    sim = Sim(
        1,
        InitialConditions(
            hand_positions=((0.0, 0.0, 0.0), (-50.0, 0.0, 0.0)),
            position_noise=0.0,
            attitude="aligned",
            heading=0.0,
            initial_surge=(velocity, 0.0),
        ),
        SimParams(collision_radius=0.5),
        obstacles=[Obstacle(center=(-L + 0.5 + gap + 2.0, 0.0, 0.0), radius=2.0)],
    )
    sim.reset(seed=0)
    return sim


def _residual_for(sim, accel):
    """The τ̄ whose hand acceleration (T M̄⁻¹ τ̄) is ``accel`` for vehicle 0: M̄ J accel."""
    s = sim.state
    J = inverse_hand_jacobian(s.pitch[:, :1], s.yaw[:, :1], sim.hand_length[:, :1])
    return np.einsum("baij,baj->bai", J, np.asarray(accel, dtype=float)[None, None]) * np.array(INERTIA)


def test_the_hand_acceleration_the_layer_reads_is_the_residual_s():
    sim = _sim(10.0)
    tau = _residual_for(sim, (1.0, 0.2, -0.3))
    s = sim.state
    T = hand_jacobian(s.pitch[:, :1], s.yaw[:, :1], sim.hand_length[:, :1])
    np.testing.assert_allclose(np.einsum("baij,baj->bai", T, tau / np.array(INERTIA))[0, 0], (1.0, 0.2, -0.3))


@pytest.mark.parametrize(
    "gap, towards, expected",
    [
        (10.0, True, 1.0),  # beyond the margin: untouched
        (2.5, True, 0.75),  # a quarter into the 2 m margin that ends 1 m (the reserve) out, at rest
        (2.5, False, 1.0),  # pushing away from the obstacle: untouched
        (1.2, True, 0.1),
        (0.8, True, 0.0),  # inside the reserve: the expert's alone
    ],
)
def test_a_residual_towards_an_obstacle_fades_over_the_margin(gap, towards, expected):
    sim = _sim(gap)
    layer = SafetyLayer(margin=2.0, inertia=INERTIA, t_brake=2.0)
    tau = _residual_for(sim, (1.0 if towards else -1.0, 0.0, 0.0))
    assert layer.factors(sim, tau, np.array([0]))[0, 0] == pytest.approx(expected, abs=1e-9)
    scaled = layer.apply(sim, tau, np.array([0]))
    np.testing.assert_allclose(scaled, tau * expected)  # scaled, never redirected or enlarged


def test_closing_speed_counts_ahead_and_the_speed_cap_stops_speeding_up():
    layer = SafetyLayer(margin=2.0, inertia=INERTIA, t_brake=2.0, speed_cap=2.0)
    # 7 m away closing at 1 m/s: 7 − 2·1 = 5 m left, beyond margin and reserve; at 2.5 m/s, 2 m: 0.5
    for speed, expected in ((1.0, 1.0), (2.5, 0.5)):
        sim = _sim(7.0, velocity=speed)
        tau = _residual_for(sim, (0.0, 0.0, 1.0))  # sideways-up: not towards the obstacle
        assert layer.factors(sim, tau, np.array([0]))[0, 0] == pytest.approx(1.0)
        tau = _residual_for(sim, (1.0, 0.0, 0.0))  # towards it and speeding up
        want = min(expected, np.clip(2.0 - speed / 2.0, 0, 1))
        assert layer.factors(sim, tau, np.array([0]))[0, 0] == pytest.approx(want, abs=1e-6)
    with pytest.raises(ValueError, match="margin"):
        SafetyLayer(margin=0.0, inertia=INERTIA)
    with pytest.raises(ValueError, match="edge_slack"):
        SafetyLayer(margin=2.0, inertia=INERTIA, edge_slack=0.0)
    with pytest.raises(ValueError, match="reserve"):
        SafetyLayer(margin=2.0, inertia=INERTIA, reserve=-0.1)


@pytest.mark.parametrize(
    "desired, push, expected",
    [
        (49.5, 1.0, 0.5),  # the 50 m edge stretched by 0.5 m, pulled further apart: half of the 1 m slack left
        (49.5, -1.0, 1.0),  # pushed back towards its length: untouched
        (50.5, -1.0, 0.5),  # compressed by 0.5 m and pushed closer
        (50.5, 1.0, 1.0),
        (48.0, 1.0, 0.0),  # already 2 m out of shape
    ],
)
def test_a_residual_that_pulls_a_formation_edge_out_of_shape_fades_over_the_slack(desired, push, expected):
    sim = _sim(10.0)  # the obstacle 10 m ahead: beyond the margin
    layer = SafetyLayer(margin=2.0, inertia=INERTIA, edge_slack=1.0)
    tau = _residual_for(sim, (push, 0.0, 0.0))  # vehicle 0 along ±x, away from / towards vehicle 1 at −50 m
    formation = (np.array([[0, 1]]), np.array([[desired]]))
    assert layer.factors(sim, tau, np.array([0]), formation)[0, 0] == pytest.approx(expected, abs=1e-9)
    assert layer.factors(sim, tau, np.array([0]))[0, 0] == pytest.approx(1.0)  # without the formation: off


def _hostile(venv):
    """Every agent's residual at full bound straight at its nearest obstacle (hand acceleration)."""
    task = venv.task
    sim, vehicles = task.world.sim, task.vehicles
    inertia = np.asarray(task.spec.config.vehicle.inertia_diag)

    def act(obs):
        s = sim.state
        normal, _ = next(SafetyLayer._hazards(sim, s.center[:, vehicles], vehicles))
        J = inverse_hand_jacobian(s.pitch[:, vehicles], s.yaw[:, vehicles], sim.hand_length[:, vehicles])
        a = np.einsum("baij,baj->bai", J, -normal) * inertia / task.limits
        return (a / np.abs(a).max(axis=-1, keepdims=True)).reshape(-1, 3)

    return act


def test_in_closed_loop_the_layer_keeps_a_hostile_residual_off_the_obstacles():
    clearance = {}
    for margin in (0.0, 2.0):
        options = EnvOptions(
            scenario="static_obstacles", episode_seconds=60.0, residual_bound=0.7, safety_margin=margin
        )
        venv = make_venv(options, 4, evaluation=True)
        venv.seed(7200)
        out = run_episodes(venv, _hostile(venv))
        clearance[margin] = [m["min_obstacle_clearance_m"] for m in out["metrics"]]
        if margin:
            assert all(m["collisions"] == 0 for m in out["metrics"])
    # measured: without the layer 0.11-1.03 m, with it 1.58-2.55 m (the expert alone: 1.91-2.49 m). On 16
    # further seeds (7300-7315) no contact under either navigation filter, least clearance 1.57 m
    # (the expert alone: 1.47 m); without the edge guard vehicles touched one another in 2-3 of them.
    assert min(clearance[0.0]) < 0.5
    assert min(clearance[2.0]) > 1.5
