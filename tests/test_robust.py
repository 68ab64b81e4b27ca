"""The expert's robustness mechanisms, each against an independent computation.

Bounded adaptation (projection, σ-modification, freezing), the weighted formation term, the
navigation filter, thruster-lag compensation, delays in seconds and the graded presets.
"""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest
import scipy.linalg

import escort_env
from baselines import make_expert
from escort_env.core.control.actuation import LagCompensator
from escort_env.core.control.adaptive import GAIN_PRESETS, Gains, ParameterEstimator, adaptation_frozen, tracking_input
from escort_env.core.physics.dynamics import VehicleParams, hand_jacobian, parameter_vector, regressor
from escort_env.core.sensing.disturbances import DISTURBANCE_PRESETS, AcousticLink, make_disturbances
from escort_env.core.sensing.estimation import NavigationFilter, NavigationParams, steady_state_gain
from escort_env.scenarios import make_scenario
from escort_env.task.spec import EscortSpec
from escort_env.tools.episode import run_policy
from escort_env.world import World

PHI0 = parameter_vector(VehicleParams())


def _random_tracking_args(rng, shape=(4, 3)):
    return dict(
        pitch=rng.uniform(-1, 1, shape),
        yaw=rng.uniform(-3, 3, shape),
        body_velocity=rng.normal(size=shape + (3,)),
        hand_velocity=rng.normal(size=shape + (3,)),
        hand_length=np.full(shape, 0.5),
        v_ref=rng.normal(size=shape + (3,)),
        v_ref_dot=rng.normal(size=shape + (3,)),
    )


def test_the_paper_preset_is_eq_46d_as_printed():
    """ϕ̂(0) = 0, no projection, no freezing: the estimator's step equals the pure gradient law."""
    rng = np.random.default_rng(0)
    g = GAIN_PRESETS["paper"]
    est = ParameterEstimator((4, 3), PHI0, g)
    assert np.all(est.phi_hat == 0)
    est.phi_hat = rng.normal(scale=1e3, size=(4, 3, 12))  # far outside any box
    args = _random_tracking_args(rng)
    # eq. 46a and 46d written out from the regressor and T (τ̄ = Tᵀ τ), independently of the module
    a = args
    v_err_ref = a["hand_velocity"] - a["v_ref"]
    Y_ref = regressor(
        a["pitch"], a["yaw"], a["body_velocity"][..., 1], a["body_velocity"][..., 2],
        a["hand_velocity"], a["v_ref"], a["v_ref_dot"],
    )  # fmt: skip
    tau_hand = -g.k_a * v_err_ref + np.einsum("...ij,...j->...i", Y_ref, est.phi_hat)
    T = hand_jacobian(a["pitch"], a["yaw"], a["hand_length"])
    tau_ref = np.einsum("...ji,...j->...i", T, tau_hand)
    phi_ref = est.phi_hat - g.gamma * 0.01 * np.einsum("...ji,...j->...i", Y_ref, v_err_ref)
    tau, Y, v_err = tracking_input(**args, phi_hat=est.phi_hat, k_a=g.k_a)
    est.update(Y, v_err, 0.01)
    np.testing.assert_allclose(tau, tau_ref, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(est.phi_hat, phi_ref)


def test_projection_never_moves_the_estimate_away_from_a_true_phi_inside_the_box():
    """The Lyapunov property of the projection: for ϕ ∈ Π, ‖Proj(x) − ϕ‖ ≤ ‖x − ϕ‖ (Γ = γ I)."""
    rng = np.random.default_rng(1)
    g = Gains()
    est = ParameterEstimator((64,), PHI0, g)
    for _ in range(20):
        true = rng.uniform(est.lower, est.upper, (64, 12))
        est.phi_hat = rng.uniform(est.lower, est.upper, (64, 12))
        Y = rng.normal(scale=50, size=(64, 3, 12))
        v_err = rng.normal(size=(64, 3))
        unprojected = est.phi_hat - g.gamma * 0.01 * np.einsum("bji,bj->bi", Y, v_err)
        est.update(Y, v_err, 0.01)
        assert np.all(est.phi_hat >= est.lower) and np.all(est.phi_hat <= est.upper)
        assert np.all(
            np.linalg.norm(est.phi_hat - true, axis=-1) <= np.linalg.norm(unprojected - true, axis=-1) + 1e-12
        )
    half = g.adapt_bound * np.abs(PHI0) + g.adapt_floor
    np.testing.assert_allclose(est.upper - est.lower, 2 * half)


def test_sigma_modification_decays_to_nominal_in_closed_form_and_frozen_rows_keep_their_estimate():
    g = dataclasses.replace(Gains(), adapt_sigma=2.0, adapt_bound=None)
    est = ParameterEstimator((2,), PHI0, g)
    est.phi_hat = PHI0 + 1.0
    zero_y, zero_v = np.zeros((2, 3, 12)), np.zeros((2, 3))
    for _ in range(50):
        est.update(zero_y, zero_v, 0.01, frozen=np.array([False, True]))
    np.testing.assert_allclose(est.phi_hat[0] - PHI0, (1 - g.gamma * g.adapt_sigma * 0.01) ** 50)  # forward Euler
    np.testing.assert_allclose(est.phi_hat[1], PHI0 + 1.0)


def test_adaptation_freezes_exactly_where_the_input_saturates_the_guard_acts_or_the_view_is_stale():
    g, limits = Gains(), np.array([200.0, 20.0, 5.0])
    tau = np.array([[[10.0, 1.0, 1.0], [250.0, 1.0, 1.0], [10.0, 1.0, -5.5], [10.0, 1.0, 1.0]]])
    pitch = np.array([[0.1, 0.1, 0.1, g.guard_angle + 0.01]])
    frozen = adaptation_frozen(g, tau, pitch, limits)
    np.testing.assert_array_equal(frozen, [[False, True, True, True]])
    stale = adaptation_frozen(g, tau, pitch, limits, message_age=np.array([[0.2, g.stale_after + 0.1]]))
    assert stale.all()
    assert adaptation_frozen(GAIN_PRESETS["plain"], tau, pitch, limits) is None  # the printed law never freezes


def test_the_formation_weight_is_scale_free():
    """κ (ℓ/d̄)²: the stiffness 2κσ²(R) of a formation scaled by s is independent of s."""
    g = Gains(cross_weight=0.2, cross_length=10.0)
    d = np.array([[10.0, 10.0, 14.1]])
    for s in (0.5, 1.0, 3.0):
        assert g.cross_scale(s * d)[0] * s**2 == pytest.approx(g.cross_scale(d)[0])
    assert GAIN_PRESETS["paper"].cross_scale(d)[0] == 1.0


def test_estimates_stay_inside_their_bounds_for_200_s_under_realistic():
    """The default expert and the HOV's autopilot, 200 s of the spiral under ``realistic``."""
    scenario = make_scenario("spiral").replace(duration=200.0, disturbances="realistic")
    world = World(scenario, 1)
    spec = EscortSpec.make(scenario)
    expert = make_expert(spec, 1)
    world.reset(seed=4242)
    expert.reset()
    history = run_policy(world, expert, 20000)
    phi = np.asarray(history.phi_hat)  # (T, B, R, 12)
    box = ParameterEstimator((1,), PHI0, Gains())
    assert np.all(phi >= box.lower - 1e-12) and np.all(phi <= box.upper + 1e-12)
    hov = world.autopilot.estimator
    assert np.all(hov.phi_hat >= hov.lower) and np.all(hov.phi_hat <= hov.upper)
    assert np.all(np.isfinite(world.sim.hand_position))


def test_lag_compensator_tracks_the_simulators_thrust_exactly_and_closes_the_gap_at_its_rate():
    lag, dt, response = 0.1, 0.01, 0.02
    limits = np.array([200.0, 20.0, 5.0])
    sim = escort_env.make_sim(num_scenes=1)
    sim.set_actuator_lag(lag)
    sim.reset(seed=0)
    comp = LagCompensator((1, 9), lag, response, dt, limits)
    rng = np.random.default_rng(2)
    demand = rng.uniform(-0.3, 0.3, (1, 9, 3)) * limits
    for k in range(30):
        before = comp.applied.copy()
        tau = comp.command(demand)
        sim.step(tau)
        np.testing.assert_allclose(comp.applied, sim.state.applied_input, atol=1e-9)
        if k < 5 and np.all(np.abs(tau) < limits):  # unclipped: the gap closes by 1 − e^{−Δt/T_r}
            np.testing.assert_allclose(demand - comp.applied, (demand - before) * np.exp(-dt / response), atol=1e-9)
    one = demand[0]
    assert LagCompensator((1,), 0.0, response, dt, limits).command(one) is one  # no lag: unchanged


def test_navigation_filter_gain_is_the_riccati_fixed_point_and_beats_the_raw_sensor():
    dt, sp, sv, sa = 0.01, 0.15, 0.1, 5.0
    K = steady_state_gain(dt, sp, sv, sa)
    F = np.array([[1.0, dt], [0.0, 1.0]])
    G = np.array([[0.5 * dt * dt], [dt]])
    Q, R = sa**2 * G @ G.T, np.diag([sp**2, sv**2])
    P = np.eye(2)
    for _ in range(20000):  # the Riccati recursion, iterated to its fixed point
        prior = F @ P @ F.T + Q
        gain = prior @ np.linalg.inv(prior + R)
        P = (np.eye(2) - gain) @ prior
    np.testing.assert_allclose(K, gain, rtol=1e-6)
    # ground truth: a vehicle accelerating smoothly, read with the sensor's noise
    rng = np.random.default_rng(3)
    t = np.arange(3000) * dt
    truth_p = np.stack([np.sin(0.3 * t), 0.5 * t, np.cos(0.2 * t)], -1)[:, None, None]
    truth_v = np.stack([0.3 * np.cos(0.3 * t), 0.5 + 0 * t, -0.2 * np.sin(0.2 * t)], -1)[:, None, None]
    nav = NavigationFilter(dt, sp, sv, NavigationParams(accel_std=sa))
    nav.reset(truth_p[0], truth_v[0])
    errors = []
    for k in range(1, len(t)):
        p, _ = nav.update(truth_p[k] + sp * rng.standard_normal(3), truth_v[k] + sv * rng.standard_normal(3))
        errors.append(p - truth_p[k])
    rms = np.sqrt(np.mean(np.square(errors[100:])))
    assert rms < sp / 3  # the sensor's σ is 0.15 m
    # and the filter's own posterior covariance predicts that error
    posterior = (np.eye(2) - K) @ scipy.linalg.solve_discrete_are(F.T, np.eye(2), Q, R)
    assert rms == pytest.approx(np.sqrt(posterior[0, 0]), rel=0.25)


def test_views_behind_a_lossy_link_stay_close_to_the_truth():
    """Per receiver and sender: 30 % of the messages lost, 0.2 s late, σ = 0.15 m. Every
    receiver's estimate of every vehicle (the filtered message extrapolated by its age) stays
    within 1.5 m of the truth over 20 s and within 0.3 m on average; measured: up to 1.1 m where a
    hand point swings round its vehicle's centre (a turning vehicle, which dead reckoning
    along the velocity cannot follow), 0.04 m for each vehicle's own navigation solution."""
    scenario = make_scenario("spiral").with_overrides(
        ["duration=20", "disturbances=pool", "disturbances.acoustic.delay=0.2", "disturbances.acoustic.dropout=0.3"]
    )
    world = World(scenario, 2)
    expert = make_expert(EscortSpec.make(scenario), 2)
    world.reset(seed=[9100, 9101])
    expert.reset()
    worst_error = worst_disagreement = 0.0
    errors = []
    R = world.receivers(False)
    for k in range(2000):
        views = world.expert_input()
        truth = world.sim.hand_position.copy()
        run_policy(world, expert, 1)
        if k < 100 or not np.all(views.complete):
            continue
        seen = views.input.hand_position.reshape(2, R, -1, 3)
        error = np.linalg.norm(seen - truth[:, None], axis=-1)
        errors.append(error.mean())
        worst_error = max(worst_error, float(error.max()))
        worst_disagreement = max(worst_disagreement, float(np.max(np.ptp(seen, axis=1))))
    assert worst_error < 1.5 and np.mean(errors) < 0.3, (worst_error, np.mean(errors))
    assert worst_disagreement < 1.5, worst_disagreement


@pytest.mark.parametrize(
    "key, value, words",
    [
        ("disturbances.actuator_lag", -0.1, "actuator_lag"),
        ("disturbances.noise.position_std", -1.0, "position_std"),
        ("disturbances.acoustic.dropout", 1.5, "[0, 1)"),
        ("disturbances.acoustic.dropout", -0.1, "[0, 1)"),
        ("disturbances.acoustic.delay", -0.2, "delay"),
        ("disturbances.mismatch.mass", 1.2, "below 1"),
    ],
)
def test_disturbance_values_out_of_range_are_errors_naming_the_key(key, value, words):
    with pytest.raises(ValueError, match=re.escape(words)):
        make_scenario("spiral").with_overrides([f"{key}={value}"])


def test_delays_are_seconds_whatever_the_control_period():
    link = AcousticLink(delay=0.2)
    assert link.periods(0.01) == 20 and link.periods(0.005) == 40 and link.periods(0.02) == 10


def test_presets_are_graded_on_every_axis():
    mild, real, harsh = (make_disturbances(n) for n in ("mild", "realistic", "harsh"))

    def axes(d):
        return np.array(
            [
                np.linalg.norm(d.current.uniform),
                np.linalg.norm(d.current.gust),
                d.noise.position_std,
                d.noise.velocity_std,
                d.mismatch.mass,
                d.mismatch.damping,
                d.actuator_lag,
                d.acoustic.delay,
                d.acoustic.dropout,
            ]
        )

    assert np.all(axes(mild) < axes(real)) and np.all(axes(real) < axes(harsh))
    assert set(DISTURBANCE_PRESETS) >= {"none", "mild", "realistic", "harsh", "pool"}
    assert harsh.actuator_lag == 0.25 and harsh.acoustic.delay == 0.5 and harsh.acoustic.dropout == 0.3
    # the onboard instruments' own grades (``disturbances.onboard=NAME``), strictly on every axis
    from escort_env.core.sensing.disturbances import ONBOARD

    def instruments(o):
        return np.array([o.attitude_std, o.rate_std, o.dvl_std, o.dvl_dropout, o.fix_period])

    grades = [instruments(ONBOARD[k]) for k in ("exact", "mild", "realistic", "harsh")]
    assert all(np.all(a < b) for a, b in zip(grades, grades[1:]))
    # each open-water preset carries the instruments of its own grade; calm water and the pool exact ones
    assert all(DISTURBANCE_PRESETS[k].onboard == ONBOARD[k] for k in ("mild", "realistic", "harsh"))
    assert not DISTURBANCE_PRESETS["none"].onboard.active and not DISTURBANCE_PRESETS["pool"].onboard.active


def test_robustness_command_writes_strict_json_and_a_figure(tmp_path):
    """``escort-env robustness`` on a tiny budget: every point present, valid JSON, a figure; the
    robust expert no worse than the printed law under a thruster lag."""
    import json

    from escort_env.tools.cli import main

    out = tmp_path / "rob"
    args = ["robustness", "--axes", "lag", "--seeds", "1", "--seconds", "6", "--quiet", "--out", str(out)]
    assert main(args) == 0
    result = json.loads((out / "robustness.json").read_text(), parse_constant=lambda c: pytest.fail(c))
    lag = result["axes"]["lag"]
    assert lag["values"] == [0.0, 0.1, 0.2, 0.4] and set(lag["policies"]) == {"plain", "default"}
    robust, plain = (np.array([p["formation_rmse_m"] for p in lag["policies"][k]]) for k in ("default", "plain"))
    assert np.all(robust <= plain)
    assert (out / "robustness.png").stat().st_size > 10_000
    with pytest.raises(ValueError, match="unknown robustness axis"):
        from escort_env.tools.robustness import sweep

        sweep(make_scenario("spiral"), {}, [0], axes=["storm"])


def test_the_hovs_data_obey_the_link_and_its_broadcast_comes_from_its_navigation_solution():
    scenario = make_scenario("spiral").with_overrides(
        ["disturbances=pool", "disturbances.acoustic.delay=0.05", "sim.control_dt=0.005", "sim.substeps=5"]
    )
    world = World(scenario, 2)
    assert world.channel.delay == 10  # 0.05 s at 5 ms
    expert = make_expert(EscortSpec.make(scenario), 2)
    world.reset(seed=[31, 32])
    expert.reset()
    accel, scale = [], []
    for _ in range(40):
        accel.append(world._hov_accel.copy())
        scale.append(world.guide.scale.copy())
        views = world.expert_input()
        run_policy(world, expert, 1)
    R = world.receivers(False)
    sent = np.repeat(accel[-1 - 10], R, axis=0)  # the HOV's acceleration as it was 10 periods ago
    np.testing.assert_allclose(views.input.target_accel, sent)
    e_t, _ = world.broadcast()
    hov = world.hov
    np.testing.assert_allclose(e_t, world.guide.waypoint - world.measured[0][:, hov])
    assert not np.allclose(world.measured[0][:, hov], world.sim.hand_position[:, hov])  # a noisy sensor
    assert np.all(np.isfinite(views.input.distance))


@pytest.mark.parametrize("sp, sv", [(0.15, 0.1), (0.15, 0.0), (0.0, 0.1), (0.0, 0.0), (100.0, 0.0)])
def test_navigation_filter_forgets_a_wrong_start_even_with_a_noise_free_channel(sp, sv):
    """A filter must correct any start error. Without the noise floors a noise-free velocity
    gave the position readings zero weight (a wrong position was kept forever) and a
    noise-free position left a pole at -1 (a wrong velocity oscillated forever)."""
    dt, sa = 0.01, 5.0
    K = steady_state_gain(dt, sp, sv, sa)
    F = np.array([[1.0, dt], [0.0, 1.0]])
    poles = np.abs(np.linalg.eigvals((np.eye(2) - K) @ F))
    assert poles.max() < 1.0 and K[0, 0] > 0.0
    rng = np.random.default_rng(5)
    t = np.arange(6000) * dt
    truth_p = np.stack([np.sin(0.3 * t), 0.5 * t, np.cos(0.2 * t)], -1)[:, None, None]
    truth_v = np.stack([0.3 * np.cos(0.3 * t), 0.5 + 0 * t, -0.2 * np.sin(0.2 * t)], -1)[:, None, None]
    nav = NavigationFilter(dt, sp, sv, NavigationParams(accel_std=sa))
    nav.reset(truth_p[0] + 1.0, truth_v[0] + 0.5)  # 1 m and 0.5 m/s off on every axis
    for k in range(1, len(t)):
        p, v = nav.update(truth_p[k] + sp * rng.standard_normal(3), truth_v[k] + sv * rng.standard_normal(3))
    # forgotten: what is left is the readings' noise, filtered
    assert np.abs(p - truth_p[-1]).max() < max(0.05, sp / 2)
    assert np.abs(v - truth_v[-1]).max() < max(0.05, sv)
