"""The exact integrator: closed forms against scipy's matrix exponential, and whole steps against
finely substepped RK4."""

import numpy as np
import pytest
from scipy.linalg import expm

import escort_env
from escort_env.core.physics.exact import (
    gauss_legendre,
    lag_response,
    lag_response_integral,
    phi1,
    phi2,
    response_coefficients,
)
from escort_env.core.physics.obstacles import Obstacle

RATES = [0.0, 1e-9, 1e-4, 0.05, 0.8, 10.0, 26.7, 100.0, 400.0]
INSTANTS = [1e-6, 1e-3, 0.01, 0.3]


def augmented(d, lam, s):
    """exp(A s) of z = [a, η, ∫η, a_c]: ȧ = λ(a_c − a), η̇ = a − dη, (∫η)˙ = η."""
    A = np.array([[-lam, 0, 0, lam], [1, -d, 0, 0], [0, 1, 0, 0], [0, 0, 0, 0]], dtype=float)
    return expm(A * s)


@pytest.mark.parametrize("d", RATES)
@pytest.mark.parametrize("s", INSTANTS)
def test_closed_forms_match_the_matrix_exponential(d, s):
    # Without lag (λ = 0, a ≡ a_c): η(s) and ∫η from unit η₀ and unit a_c.
    E = augmented(d, 0.0, s)
    eta0_col, ac_col = E[:, 1], E[:, 0] + E[:, 3]
    np.testing.assert_allclose([np.exp(-d * s), phi1(d, s)], [eta0_col[1], ac_col[1]], rtol=1e-11, atol=1e-300)
    np.testing.assert_allclose([phi1(d, s), phi2(d, s)], [eta0_col[2], ac_col[2]], rtol=1e-11, atol=1e-300)
    for lag in (0.02, 1.0 / d if d > 1e-3 else 0.1, (1.0 / d) * (1 + 1e-7) if d > 1e-3 else 0.5):
        lam = 1.0 / lag
        E = augmented(d, lam, s)
        # a(0) = a_c + 1 → the unit e^{−λs} part is column a minus column a_c's share
        r_ref, big_r_ref = E[1, 0], E[2, 0]
        np.testing.assert_allclose(lag_response(d, lam, s), r_ref, rtol=1e-9, atol=1e-300)
        np.testing.assert_allclose(lag_response_integral(d, lam, s), big_r_ref, rtol=1e-9, atol=1e-300)


def test_gauss_legendre_integrates_polynomials_exactly():
    nodes, weights = gauss_legendre(4, 0.01)
    for k in range(8):
        assert np.sum(weights * nodes**k) == pytest.approx(0.01 ** (k + 1) / (k + 1), rel=1e-12)


def test_coefficients_broadcast_over_scenes_vehicles_and_channels():
    c = response_coefficients(np.full((2, 9, 3), 0.5), 0.1, np.array([0.005, 0.01]))
    assert c.decay.shape == c.p1.shape == c.p2.shape == c.r.shape == c.big_r.shape == (2, 9, 3, 2)
    assert response_coefficients(np.ones((1, 1, 3)), 0.0, np.array([0.01])).r is None


def _pair(rng, lag=0.0, current=(0.0, 0.0, 0.0), B=6, field=None):
    sims = []
    for integrator, substeps in (("exact", 10), ("rk4", 200)):
        sim = escort_env.make_sim(
            num_scenes=B, sim={"integrator": integrator, "substeps": substeps, "current": current}
        )
        sim.set_actuator_lag(lag)
        sim.set_current_field(field)
        sims.append(sim)
    state = sims[0].reset(seed=3)
    eta = rng.normal(size=(B, 9, 3)) * np.array([1.0, 0.3, 1.0])
    for sim in sims:
        sim.set_state(state.center, 0.5 * np.tanh(state.pitch), state.yaw, eta)
    return sims


@pytest.mark.parametrize("lag, current", [(0.0, (0.0, 0.0, 0.0)), (0.1, (0.3, -0.2, 0.05)), (0.0375, (0.0, 0.0, 0.0))])
def test_exact_steps_match_fine_rk4(rng, lag, current):
    exact, fine = _pair(rng, lag, current)
    for _ in range(50):
        tau = rng.uniform(-1, 1, (6, 9, 3)) * np.array([100.0, 2.0, 1.0])
        a, b = exact.step(tau), fine.step(tau)
    assert not a.pitch_limited.any()
    np.testing.assert_allclose(a.center, b.center, atol=1e-9)
    np.testing.assert_allclose(a.body_velocity, b.body_velocity, atol=1e-10)
    np.testing.assert_allclose(a.pitch, b.pitch, atol=1e-11)
    np.testing.assert_allclose(np.cos(a.yaw - b.yaw), 1.0, atol=1e-18)
    np.testing.assert_allclose(a.applied_input, b.applied_input, rtol=1e-12)


def test_exact_steps_under_the_realistic_current_field_match_fine_rk4(rng):
    """Gust, shear and a vortex: the Gauss rule on the Hermite path stays within 1e-8 m of fine RK4."""
    from escort_env.core.sensing.disturbances import CurrentField

    field = CurrentField(
        uniform=(0.15, 0.1, 0.0),
        gust=(0.1, 0.05, 0.0),
        gust_frequency=0.5,
        shear=0.005,
        shear_depth=30.0,
        vortex_strength=20.0,
        vortex_center=(0.0, 0.0, 0.0),
        vortex_core=5.0,
    )
    exact, fine = _pair(rng, lag=0.1, field=field)
    for _ in range(100):
        tau = rng.uniform(-1, 1, (6, 9, 3)) * np.array([100.0, 2.0, 1.0])
        a, b = exact.step(tau), fine.step(tau)
    np.testing.assert_allclose(a.center, b.center, atol=1e-8)
    np.testing.assert_allclose(a.body_velocity, b.body_velocity, atol=1e-10)


def test_scenes_near_the_pitch_envelope_take_exact_substeps_alone(rng):
    B = 4
    exact = escort_env.make_sim(num_scenes=B)
    rk4 = escort_env.make_sim(num_scenes=B, sim={"integrator": "rk4"})
    s = exact.reset(seed=1)
    pitch = np.zeros((B, 9))
    pitch[1] = exact.params.pitch_limit  # scene 1 rides the envelope
    for sim in (exact, rk4):
        sim.set_state(s.center, pitch, s.yaw, np.zeros((B, 9, 3)))
    tau = np.zeros((B, 9, 3))
    tau[..., 1] = 20.0  # full nose-up torque
    for _ in range(20):
        a, b = exact.step(tau), rk4.step(tau)
    assert a.pitch_limited[1].all() and not a.pitch_limited[[0, 2, 3]].any()
    np.testing.assert_allclose(a.center, b.center, atol=1e-9)  # the same projections, substep by substep
    np.testing.assert_allclose(a.body_velocity, b.body_velocity, atol=1e-9)
    alone = escort_env.make_sim(num_scenes=1)
    alone.set_state(s.center[1:2], pitch[1:2], s.yaw[1:2], np.zeros((1, 9, 3)))
    for _ in range(20):
        c = alone.step(tau[1:2])
    np.testing.assert_array_equal(c.center[0], a.center[1])  # a scene's path does not depend on its batch


def test_exact_contacts_are_checked_at_the_substep_instants():
    """A 250 m/s vehicle crosses a 0.2 m obstacle between two control instants: still seen."""
    sim = escort_env.Sim(
        1,
        escort_env.core.physics.state.InitialConditions(
            hand_positions=((0.0, 0.0, 0.0),), position_noise=0.0, attitude="aligned"
        ),
        obstacles=[Obstacle(center=(1.6, 0.0, 0.0), radius=0.1)],
    )
    assert sim.params.integrator == "exact"
    sim.set_state(np.zeros((1, 1, 3)), np.zeros((1, 1)), np.zeros((1, 1)), np.array([[[250.0, 0, 0]]]))
    state = sim.step(np.zeros((1, 1, 3)))
    assert state.obstacle_clearance[0, 0] > 0 and state.obstacle_contact[0, 0]


def test_fallbacks_where_the_model_is_nonlinear():
    sim = escort_env.make_sim(num_scenes=1, sim={"pitch_restoring": 1.0})
    assert not sim.integrator.exact_applicable()
    D = np.diag([4.0, 1.0, 0.8])
    D[0, 1] = 0.1
    assert not escort_env.make_sim(
        num_scenes=1, vehicle=escort_env.VehicleParams(damping=D)
    ).integrator.exact_applicable()
    assert escort_env.make_sim(num_scenes=1).integrator.exact_applicable()
