"""The batched simulator: energy, terminal speed, batching, current, saturation, safety, contacts."""

import pickle

import numpy as np
import pytest

import escort_env
from escort_env.core.physics.dynamics import VehicleParams
from escort_env.core.physics.integrate import (
    ATTITUDE,
    BODY_VELOCITY,
    CENTER,
    PITCH,
    PITCH_RATE,
    STATE_SIZE,
    YAW,
    pack,
    unpack,
)
from escort_env.core.physics.obstacles import Obstacle
from escort_env.core.physics.sim import Sim
from escort_env.core.physics.state import InitialConditions, SimParams, normalize_attitude


def one_vehicle(params=None, vehicle=None, obstacles=(), num_scenes=1, **initial):
    init = InitialConditions(hand_positions=((0.0, 0.0, 0.0),), position_noise=0.0, attitude="aligned", **initial)
    return Sim(num_scenes, init, params or SimParams(), vehicle, obstacles)


@pytest.mark.parametrize("integrator", ["exact", "rk4", "semi_implicit"])
def test_zero_input_kinetic_energy_decreases_monotonically(rng, integrator):
    D = np.array([[0.5, 0.05, 0.0], [0.02, 0.05, 0.01], [0.0, 0.01, 0.8]])
    vehicles = [VehicleParams(), VehicleParams(damping=0.5 * (D + D.T))]
    for vehicle in vehicles:
        sim = escort_env.make_sim(num_scenes=4, sim={"integrator": integrator}, vehicle=vehicle)
        sim.reset(seed=1)
        eta = rng.uniform(-1, 1, size=(4, 9, 3)) * [2.0, 1.0, 3.0]
        s = sim.state
        sim.set_state(s.center, s.pitch, s.yaw, eta)
        energy = [sim.kinetic_energy]
        for _ in range(300):
            sim.step(np.zeros((4, 9, 3)))
            energy.append(sim.kinetic_energy)
        energy = np.array(energy)
        assert np.all(np.diff(energy, axis=0) <= 1e-15)
        assert np.all(energy[-1] < energy[0])


def test_constant_surge_force_reaches_the_analytic_terminal_speed():
    """m v̇ = F − D̄11 v: v(t) = F/D̄11 (1 − exp(−D̄11 t / m)), terminal F/D̄11 = 2 m/s for 1 N."""
    params = SimParams(control_dt=0.1, substeps=10)
    sim = one_vehicle(params)
    start = sim.state.center.copy()
    vp = VehicleParams()
    F = 1.0
    tau = np.array([[[F, 0.0, 0.0]]])
    speeds = []
    for _ in range(2000):  # 200 s = 10 time constants
        speeds.append(sim.step(tau).body_velocity[0, 0, 0])
    t = np.arange(1, 2001) * 0.1
    analytic = F / vp.damping[0][0] * (1 - np.exp(-vp.damping[0][0] * t / vp.mass))
    np.testing.assert_allclose(speeds, analytic, atol=1e-9)
    assert speeds[-1] == pytest.approx(2.0, abs=1e-4)
    # It moved straight ahead at that speed profile, and nothing else moved.
    distance = F / 0.5 * (t[-1] - vp.mass / 0.5 * (1 - np.exp(-0.5 * t[-1] / vp.mass)))
    moved = sim.state.center[0, 0] - start[0, 0]
    assert moved[0] == pytest.approx(distance, rel=1e-9)
    np.testing.assert_allclose(moved[1:], 0.0, atol=1e-12)
    np.testing.assert_allclose(sim.state.body_velocity[0, 0, 1:], 0.0, atol=1e-12)


def test_default_substeps_follow_the_analytic_speed_closely():
    sim = one_vehicle()
    tau = np.array([[[5.0, 0.0, 0.0]]])
    for _ in range(500):
        sim.step(tau)
    assert sim.state.body_velocity[0, 0, 0] == pytest.approx(10.0 * (1 - np.exp(-0.05 * 5.0)), rel=1e-10)


def test_a_batch_steps_exactly_like_single_scenes(rng):
    B, steps = 8, 60
    batch = escort_env.make_sim(num_scenes=B, obstacles=[Obstacle(center=(3.0, 2.0, 1.0), radius=2.0)])
    batch.reset(seed=100)
    singles = [
        escort_env.make_sim(num_scenes=1, obstacles=[Obstacle(center=(3.0, 2.0, 1.0), radius=2.0)]) for _ in range(B)
    ]
    for b, sim in enumerate(singles):
        sim.reset(seed=100 + b)
    limits = np.array(batch.params.actuator_limits)
    for _ in range(steps):
        tau = rng.uniform(-1, 1, size=(B, 9, 3)) * limits * 0.2
        state = batch.step(tau)
        for b, sim in enumerate(singles):
            single = sim.step(tau[b : b + 1])
            for name in (
                "center",
                "pitch",
                "yaw",
                "body_velocity",
                "obstacle_contact",
                "vehicle_contact",
                "obstacle_clearance",
                "collision_count",
            ):
                assert np.array_equal(getattr(state, name)[b : b + 1], getattr(single, name)), name


def test_seeds_and_masked_reset():
    sim = escort_env.make_sim(num_scenes=3)
    first = sim.reset(seed=7).copy()
    again = sim.reset(seed=7).copy()
    assert np.array_equal(first.center, again.center)
    other = escort_env.make_sim(num_scenes=3)
    other.reset(seed=[7, 8, 9])
    assert np.array_equal(other.state.center, first.center)
    sim.step(np.zeros((3, 9, 3)))
    moved = sim.state.copy()
    sim.reset(mask=np.array([False, True, False]))
    assert np.array_equal(sim.state.center[[0, 2]], moved.center[[0, 2]])
    assert not np.array_equal(sim.state.center[1], moved.center[1])
    assert sim.state.time.tolist() == [moved.time[0], 0.0, moved.time[2]]
    with pytest.raises(ValueError, match="mask must be a boolean array of shape"):
        sim.reset(mask=np.array([True, False]))


def test_paper_initial_conditions():
    sim = escort_env.make_sim(num_scenes=16)
    sim.reset(seed=0)
    cfg = escort_env.make_config()
    desired = np.asarray(cfg.initial_conditions().hand_positions)
    err = sim.hand_position - desired
    assert np.all(np.abs(err) <= 0.5 + 1e-12)
    np.testing.assert_allclose(sim.state.body_velocity[0, :, 0], (0, 0.15, 0.45, 0.35, 0.35, 0.5, 0.25, 0.35, 0.25))
    assert np.all(np.abs(sim.state.pitch) <= sim.params.pitch_limit)


def test_uniform_current_carries_an_unpowered_vehicle():
    current = (0.3, -0.2, 0.05)
    sim = one_vehicle(SimParams(current=current))
    start = sim.state.center.copy()
    for _ in range(200):
        sim.step(np.zeros((1, 1, 3)))
    np.testing.assert_allclose(sim.state.center[0, 0] - start[0, 0], np.array(current) * 2.0, atol=1e-12)
    np.testing.assert_allclose(sim.hand_velocity[0, 0], current, atol=1e-12)


def test_actuator_saturation():
    sim = one_vehicle()
    limits = np.array(sim.params.actuator_limits)
    state = sim.step(np.array([[[1e9, -1e9, 3.0]]]))
    np.testing.assert_allclose(state.applied_input[0, 0], [limits[0], -limits[1], 3.0])


def test_pitch_envelope_holds_under_full_pitch_torque():
    sim = one_vehicle()
    limit = sim.params.pitch_limit
    for _ in range(300):
        state = sim.step(np.array([[[0.0, 1e6, 0.0]]]))
        assert abs(state.pitch[0, 0]) <= limit
    assert state.pitch[0, 0] == pytest.approx(limit)
    assert state.pitch_limited[0, 0]
    assert state.body_velocity[0, 0, 1] == 0.0


def test_hydrostatic_restoring_moment_levels_the_vehicle():
    """With −k sin θ the unpowered vehicle oscillates about level and its energy decays."""
    k = 2.0
    sim = one_vehicle(SimParams(pitch_restoring=k, control_dt=0.1, substeps=50))
    sim.set_state(np.zeros((1, 1, 3)), np.array([[0.6]]), np.zeros((1, 1)), np.zeros((1, 1, 3)))
    pitch, energy = [], []
    for _ in range(600):
        state = sim.step(np.zeros((1, 1, 3)))
        pitch.append(state.pitch[0, 0])
        energy.append(sim.kinetic_energy[0, 0] + k * (1 - np.cos(state.pitch[0, 0])))
    pitch = np.array(pitch)
    assert np.all(np.diff(energy) <= 1e-12)
    # Lightly damped (D̄22 = 0.05, I1 = 0.8): the envelope decays as exp(−D̄22 t / 2 I1).
    envelope = 0.6 * np.exp(-0.05 * 50.0 / (2 * 0.8))  # the window [50 s, 60 s] peaks near its start
    assert np.abs(pitch[-100:]).max() == pytest.approx(envelope, rel=0.1)
    assert abs(pitch[-100:].mean()) < 0.02


def test_attitude_folding_keeps_the_heading():
    theta = np.linspace(-2 * np.pi, 2 * np.pi, 101)
    phi = np.linspace(0, 7, 101)
    from escort_env.core.physics.dynamics import heading

    p2, y2, w2 = normalize_attitude(theta, phi, np.ones(101), pitch_limit=np.pi / 2 - 1e-12)
    np.testing.assert_allclose(heading(p2, y2), heading(theta, phi), atol=1e-9)
    assert np.all(np.abs(p2) <= np.pi / 2)


def test_obstacle_contact_is_reported():
    obstacle = Obstacle(center=(5.0, 0.0, 0.0), radius=1.0)
    sim = one_vehicle(obstacles=[obstacle])
    sim.set_state(np.zeros((1, 1, 3)), np.zeros((1, 1)), np.zeros((1, 1)), np.array([[[2.0, 0, 0]]]))
    hit_at = None
    for k in range(400):
        state = sim.step(np.array([[[1.0, 0, 0]]]))
        if state.obstacle_contact[0, 0] and hit_at is None:
            hit_at = k
    assert hit_at is not None
    # contact begins when the hull (0.5 m) reaches the surface, centre at x = 3.5 m
    assert state.collision_count[0] > 0


def test_fast_vehicles_do_not_tunnel_through_small_obstacles():
    """At 250 m/s a vehicle crosses a 0.2 m obstacle between two control instants."""
    obstacle = Obstacle(center=(1.6, 0.0, 0.0), radius=0.1)
    sim = one_vehicle(obstacles=[obstacle])
    sim.set_state(np.zeros((1, 1, 3)), np.zeros((1, 1)), np.zeros((1, 1)), np.array([[[250.0, 0, 0]]]))
    state = sim.step(np.zeros((1, 1, 3)))
    assert state.center[0, 0, 0] > 2.4  # beyond the obstacle at the control instant
    assert state.obstacle_clearance[0, 0] > 0  # clear again at the end
    assert state.obstacle_contact[0, 0]  # yet the crossing was seen


def test_vehicle_contacts_are_reported():
    init = InitialConditions(hand_positions=((0, 0, 0), (0.6, 0, 0), (5, 0, 0)), position_noise=0.0, attitude="aligned")
    sim = Sim(1, init)
    state = sim.state
    assert state.vehicle_contact[0].tolist() == [True, True, False]
    center = np.zeros((1, 3, 3))  # all coincident
    sim.set_state(center, np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3, 3)))
    state = sim.step(np.zeros((1, 3, 3)))
    assert state.vehicle_contact.all()
    assert np.all(np.isfinite(state.center))


def test_pickle_round_trip_continues_identically(rng):
    sim = escort_env.make_sim(num_scenes=2)
    sim.reset(seed=3)
    clone = pickle.loads(pickle.dumps(sim))
    tau = rng.normal(size=(2, 9, 3))
    a, b = sim.step(tau), clone.step(tau)
    assert np.array_equal(a.center, b.center) and np.array_equal(a.body_velocity, b.body_velocity)


def test_moving_obstacle_contact_while_the_vehicle_stands_still():
    obstacle = Obstacle(center=(-3.0, 0.0, 0.0), radius=1.0, velocity=(1.0, 0.0, 0.0))
    sim = one_vehicle(obstacles=[obstacle])
    contact = False
    for _ in range(300):
        contact |= bool(sim.step(np.zeros((1, 1, 3))).obstacle_contact[0, 0])
    assert contact


def test_packed_derivative_is_the_vehicle_model(rng):
    """The simulator inlines eq. 3a/3b on a packed state for speed; hold it to dynamics' reference."""
    from escort_env.core.physics.dynamics import body_acceleration, heading

    D = np.array([[0.5, 0.05, 0.0], [0.02, 0.05, 0.01], [0.0, 0.01, 0.8]])
    sim = escort_env.make_sim(
        num_scenes=3,
        vehicle=VehicleParams(damping=0.5 * (D + D.T)),
        sim={"pitch_restoring": 1.5, "current": (0.1, -0.2, 0.05)},
    )
    x = pack(
        rng.normal(size=(3, 9, 3)),
        rng.uniform(-1.3, 1.3, (3, 9)),
        rng.uniform(-3, 3, (3, 9)),
        rng.normal(size=(3, 9, 3)),
    )
    tau = rng.normal(size=(3, 9, 3))
    dx = sim.integrator.derivative(x, tau / sim.inertia_diag, np.zeros(3))
    eta = x[..., BODY_VELOCITY]
    external = np.zeros_like(eta)
    external[..., 1] = -1.5 * np.sin(x[..., PITCH])
    np.testing.assert_allclose(
        dx[..., BODY_VELOCITY],
        body_acceleration(eta, tau, sim.inertia_diag, sim.damping, external),
        rtol=1e-12,
        atol=1e-12,
    )
    np.testing.assert_allclose(
        dx[..., CENTER], eta[..., :1] * heading(x[..., PITCH], x[..., YAW]) + [0.1, -0.2, 0.05], atol=1e-12
    )
    np.testing.assert_array_equal(dx[..., ATTITUDE], eta[..., 1:3])


def test_packed_state_layout_round_trips(rng):
    """pack then unpack returns the same arrays, and the named slices tile the packed state."""
    center, pitch, yaw, eta = (
        rng.normal(size=(2, 5, 3)),
        rng.normal(size=(2, 5)),
        rng.normal(size=(2, 5)),
        rng.normal(size=(2, 5, 3)),
    )
    x = pack(center, pitch, yaw, eta)
    assert x.shape == (2, 5, STATE_SIZE)
    for original, unpacked in zip((center, pitch, yaw, eta), unpack(x)):
        np.testing.assert_array_equal(unpacked, original)
    covered = np.zeros(STATE_SIZE, dtype=int)
    for index in (CENTER, PITCH, YAW, BODY_VELOCITY):
        covered[index] += 1
    assert covered.tolist() == [1] * STATE_SIZE
    np.testing.assert_array_equal(x[..., ATTITUDE], np.stack((pitch, yaw), axis=-1))
    np.testing.assert_array_equal(x[..., PITCH_RATE], eta[..., 1])
    np.testing.assert_array_equal(pack(*unpack(x)), x)
