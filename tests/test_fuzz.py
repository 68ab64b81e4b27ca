"""Fuzz the simulator: random and adversarial states and inputs never produce NaN or inf;
bad input is a ValueError that says what was expected."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import escort_env
from escort_env.core.physics.dynamics import euler_lagrange, inverse_hand_jacobian, regressor
from escort_env.core.physics.obstacles import Obstacle
from escort_env.core.physics.sim import Sim
from escort_env.core.physics.state import InitialConditions, SimParams

OBSTACLES = [
    Obstacle(center=(0.0, 0.0, 0.0), radius=3.0),
    Obstacle("cylinder", center=(4.0, 4.0, 0.0), radius=1.0, height=10.0),
    Obstacle.circling(center=(-5.0, 0.0, 2.0), radius=2.0),
]

floats = st.floats(allow_nan=False, allow_infinity=False, width=64)


def _finite(state, sim):
    arrays_ = (
        state.center,
        state.pitch,
        state.yaw,
        state.body_velocity,
        state.applied_input,
        state.obstacle_clearance,
        sim.hand_position,
        sim.hand_velocity,
        sim.kinetic_energy,
    )
    return all(np.all(np.isfinite(a)) for a in arrays_)


def _controller_view_finite(sim):
    s = sim.state
    J = inverse_hand_jacobian(s.pitch, s.yaw, sim.hand_length)
    M, C, D = euler_lagrange(
        s.pitch, s.yaw, s.body_velocity[..., 1], s.body_velocity[..., 2], escort_env.VehicleParams()
    )
    Y = regressor(
        s.pitch,
        s.yaw,
        s.body_velocity[..., 1],
        s.body_velocity[..., 2],
        sim.hand_velocity,
        sim.hand_velocity,
        sim.hand_velocity,
    )
    return all(np.all(np.isfinite(a)) for a in (J, M, C, D, Y))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    center=arrays(np.float64, (2, 9, 3), elements=st.floats(-1e5, 1e5)),
    pitch=arrays(np.float64, (2, 9), elements=st.floats(-1e3, 1e3)),
    yaw=arrays(np.float64, (2, 9), elements=st.floats(-1e3, 1e3)),
    eta=arrays(np.float64, (2, 9, 3), elements=st.floats(-1e3, 1e3)),
    tau=arrays(np.float64, (2, 9, 3), elements=floats),
    integrator=st.sampled_from(["exact", "rk4", "semi_implicit"]),
)
def test_random_states_and_inputs_stay_finite(center, pitch, yaw, eta, tau, integrator):
    sim = escort_env.make_sim(
        num_scenes=2,
        obstacles=OBSTACLES,
        sim={"integrator": integrator, "pitch_restoring": 1.0 if integrator != "exact" else 0.0},
    )
    sim.set_state(center, pitch, yaw, eta)
    for _ in range(3):
        state = sim.step(tau)
        assert _finite(state, sim)
        assert np.all(np.abs(state.pitch) <= sim.params.pitch_limit)
    assert _controller_view_finite(sim)


ADVERSARIAL_PITCH = [np.pi / 2, -np.pi / 2, np.pi, -np.pi, 3 * np.pi / 2, np.nextafter(np.pi / 2, 0), 1e3 * np.pi]


@pytest.mark.parametrize("pitch", ADVERSARIAL_PITCH)
@pytest.mark.parametrize("integrator", ["exact", "rk4", "semi_implicit"])
def test_pitch_at_and_beyond_vertical(pitch, integrator, rng):
    sim = escort_env.make_sim(num_scenes=3, sim={"integrator": integrator})
    s = sim.reset(seed=0)
    sim.set_state(s.center, np.full((3, 9), pitch), s.yaw, rng.normal(size=(3, 9, 3)))
    limits = np.array(sim.params.actuator_limits)
    for _ in range(200):
        tau = rng.choice([-1.0, 1.0], size=(3, 9, 3)) * limits * 10  # saturating bang-bang
        state = sim.step(tau)
        assert _finite(state, sim)
    assert _controller_view_finite(sim)


@pytest.mark.parametrize("case", ["coincident", "collinear", "coplanar", "far_apart"])
def test_degenerate_placements(case, rng):
    sim = escort_env.make_sim(num_scenes=1, obstacles=OBSTACLES)
    center = np.zeros((1, 9, 3))
    if case == "collinear":
        center[0, :, 0] = np.arange(9.0) * 0.1
    elif case == "coplanar":
        center[0, :, :2] = rng.normal(size=(9, 2))
    elif case == "far_apart":
        center[0] = rng.uniform(-1e6, 1e6, size=(9, 3))
    sim.set_state(center, np.zeros((1, 9)), np.zeros((1, 9)), np.zeros((1, 9, 3)))
    for _ in range(50):
        state = sim.step(rng.normal(size=(1, 9, 3)) * 1e300)
        assert _finite(state, sim)
    if case != "far_apart":
        assert state.vehicle_contact.any()


def test_initial_attitudes_from_the_papers_range_stay_finite():
    """The paper draws pitch in [0, 2π); through a whole episode nothing blows up."""
    sim = escort_env.make_sim(num_scenes=32)
    sim.reset(seed=11)
    rng = np.random.default_rng(0)
    limits = np.array(sim.params.actuator_limits)
    for _ in range(300):
        state = sim.step(rng.uniform(-1, 1, size=(32, 9, 3)) * limits)
    assert _finite(state, sim) and _controller_view_finite(sim)


# ----------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "tau, match",
    [
        (np.zeros((2, 9)), r"tau_bar must have shape \(2, 9, 3\)"),
        (np.zeros((1, 9, 3)), r"tau_bar must have shape \(2, 9, 3\)"),
        (np.zeros((2, 8, 3)), r"tau_bar must have shape \(2, 9, 3\)"),
        (np.full((2, 9, 3), np.nan), "tau_bar must be finite"),
        (np.full((2, 9, 3), np.inf), "tau_bar must be finite"),
    ],
)
def test_bad_inputs_raise_clear_errors(tau, match):
    sim = escort_env.make_sim(num_scenes=2)
    with pytest.raises(ValueError, match=match):
        sim.step(tau)


def test_nan_in_one_entry_names_the_index():
    sim = escort_env.make_sim(num_scenes=2)
    tau = np.zeros((2, 9, 3))
    tau[1, 4, 2] = np.nan
    with pytest.raises(ValueError, match=r"at index \[1, 4, 2\]"):
        sim.step(tau)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(center=np.zeros((2, 9, 2))), "center must have shape"),
        (dict(pitch=np.full((2, 9), np.nan)), "pitch must be finite"),
        (dict(center=np.full((2, 9, 3), 1e7)), "positions must lie within"),
        (dict(body_velocity=np.full((2, 9, 3), 1e4)), "body velocities must lie within"),
    ],
)
def test_bad_states_raise_clear_errors(kwargs, match):
    sim = escort_env.make_sim(num_scenes=2)
    args = dict(
        center=np.zeros((2, 9, 3)), pitch=np.zeros((2, 9)), yaw=np.zeros((2, 9)), body_velocity=np.zeros((2, 9, 3))
    )
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        sim.set_state(**args)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(control_dt=0.0), "control_dt"),
        (dict(substeps=0), "substeps"),
        (dict(substeps=2.5), "substeps"),
        (dict(integrator="euler"), "integrator must be one of"),
        (dict(actuator_limits=(1.0, 1.0)), "actuator_limits"),
        (dict(actuator_limits=(1.0, np.inf, 1.0)), "actuator_limits"),
        (dict(pitch_limit=np.pi / 2), "pitch_limit"),
        (dict(current=(0, 0, np.nan)), "current"),
    ],
)
def test_bad_sim_params_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SimParams(**kwargs)


def test_bad_sim_construction_raises():
    init = InitialConditions(hand_positions=((0, 0, 0),))
    with pytest.raises(ValueError, match="num_scenes"):
        Sim(0, init)
    with pytest.raises(ValueError, match="sequence of 1"):
        Sim(1, init, vehicle=[escort_env.VehicleParams()] * 2)
    with pytest.raises(ValueError, match="hand_positions"):
        InitialConditions(hand_positions=((0, 0),))
    with pytest.raises(ValueError, match="attitude"):
        InitialConditions(hand_positions=((0, 0, 0),), attitude="upside-down")
    with pytest.raises(ValueError, match="seed must be"):
        Sim(2, init).reset(seed=[1, 2, 3])
