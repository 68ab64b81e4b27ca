"""The RG-SAPF expert (eq. 46): closed-form v̇_f, the rigidity constraint, closed-loop convergence."""

import numpy as np
import pytest

import escort_env
from baselines import RGSAPFExpert, formation_reference
from escort_env.core.control.adaptive import pitch_guard
from escort_env.core.control.formation import cube_formation
from escort_env.core.control.rigidity import rigidity_matrix
from escort_env.core.guidance.guidance import Route
from escort_env.core.rules.predicates import edge_errors
from escort_env.scenarios import Scenario
from escort_env.tools.episode import run_policy, step_policy
from escort_env.world import World


def _trajectory(rng):
    f = cube_formation()
    p0 = f.offsets + rng.normal(scale=0.5, size=(9, 3))
    v, a = rng.normal(size=(2, 9, 3))
    d0 = f.nominal_distances

    def at(t):
        s, sd, sdd = 1 + 0.1 * np.sin(t), 0.1 * np.cos(t), -0.1 * np.sin(t)
        p, pd = (p0 + v * t + 0.5 * a * t * t)[None], (v + a * t)[None]
        return p, pd, (s * d0)[None], (sd * d0)[None], ((sd**2 + s * sdd) * d0**2)[None]

    return f, at


@pytest.mark.parametrize("controlled", [np.arange(9), np.arange(8)], ids=["all", "escorts"])
def test_closed_form_vf_rate_matches_finite_differences(rng, controlled):
    f, at = _trajectory(rng)
    w = lambda t: np.array([[0.3 * np.sin(t), 0.2, 0.1 * t]])  # noqa: E731
    w_dot = lambda t: np.array([[0.3 * np.cos(t), 0.0, 0.1]])  # noqa: E731

    def vf(t):
        p, pd, d, dd, dvd = at(t)
        return formation_reference(p, pd, f.edges, controlled, d, dd, dvd, w(t), w_dot(t), 2.0, 1e-2)

    t, h = 0.7, 1e-6
    _, v_f_dot, _, _ = vf(t)
    fd = (vf(t + h)[0] - vf(t - h)[0]) / (2 * h)
    np.testing.assert_allclose(v_f_dot, fd, atol=1e-6 * np.abs(v_f_dot).max())


def test_formation_velocity_solves_the_rigidity_equation(rng):
    """R v_f = −k_v β + d_v (46b), for the full law and for escorts around a moving HOV."""
    f, at = _trajectory(rng)
    p, pd, d, dd, dvd = at(0.3)
    R = rigidity_matrix(p, f.edges)[0]
    # full law: any translation w leaves R v_f unchanged
    v_f, _, rt_beta, beta = formation_reference(
        p, pd, f.edges, np.arange(9), d, dd, dvd, np.ones((1, 3)), np.zeros((1, 3)), 2.0, 1e-4
    )
    g = -2.0 * beta[0] + d[0] * dd[0]
    np.testing.assert_allclose(R @ v_f[0].ravel(), g, atol=1e-6 * np.abs(g).max())
    np.testing.assert_allclose(rt_beta[0].ravel(), R.T @ beta[0], atol=1e-9)
    # escorts only: with the HOV moving at its measured velocity the constraint still holds
    v_e, _, _, beta = formation_reference(
        p, pd, f.edges, np.arange(8), d, dd, dvd, pd[:, 8], np.zeros((1, 3)), 2.0, 1e-4
    )
    full = np.concatenate((v_e[0], pd[0, 8:9]))
    np.testing.assert_allclose(R @ full.ravel(), g, atol=1e-6 * np.abs(g).max())


def test_pitch_guard_only_acts_beyond_its_angle():
    tau = np.array([[1.0, 5.0, 0.3], [1.0, 5.0, 0.3], [1.0, -5.0, 0.3]])
    out = pitch_guard(tau, np.array([0.5, 1.2, 1.2]), np.array([0.0, 0.4, 0.4]), 1.0, 50.0, 10.0)
    np.testing.assert_array_equal(out[0], tau[0])
    assert out[1, 1] == pytest.approx(-50.0 * 0.2 - 10.0 * 0.4)  # outward demand dropped, spring + damper
    assert out[2, 1] == pytest.approx(-5.0 - 50.0 * 0.2 - 10.0 * 0.4)  # inward demand kept
    np.testing.assert_array_equal(out[:, [0, 2]], tau[:, [0, 2]])


def spiral_rollout(
    preset, control_dt, substeps, seeds, attitude="random", hov_is_agent=False, sim_params=None, **initial
):
    route = Route(kind="spiral")
    start = route.reference(np.zeros(1))[0][0]
    cfg = escort_env.make_config(
        sim={"control_dt": control_dt, "substeps": substeps, **(sim_params or {})},
        initial={"start": tuple(start), "attitude": attitude, **initial},
    )
    world = World(Scenario("spiral_test", config=cfg, route=route, start=tuple(start)), len(seeds))
    formation = world.formation
    expert = RGSAPFExpert(
        formation,
        len(seeds),
        control_dt,
        preset,
        hov_is_agent=hov_is_agent,
        actuator_limits=cfg.sim.actuator_limits,
    )
    world.reset(seed=list(seeds))
    return Loop(world, expert), formation


class Loop:
    """The expert driving a world (what ``run_scenario`` does, step by step)."""

    def __init__(self, world, policy):
        self.world, self.policy, self.sim = world, policy, world.sim

    def run(self, steps):
        return run_policy(self.world, self.policy, steps)

    def step(self):
        step_policy(self.world, self.policy)

    def expert_input(self):
        return self.world.expert_input(self.policy.hov_is_agent)


def settle_time(errors, dt, tol=0.1):
    """Per scene: the time from which every edge error stays below tol (inf if never)."""
    above = (errors > tol).any(axis=-1)  # (T, B)
    out = []
    for b in range(above.shape[1]):
        idx = np.flatnonzero(above[:, b])
        out.append(0.0 if idx.size == 0 else (np.inf if idx[-1] == len(above) - 1 else (idx[-1] + 1) * dt))
    return np.array(out)


def test_paper_gains_at_1ms_converge_within_two_seconds_from_level_starts():
    """docs/equations.md §3.5: the paper's gains at a 1 ms control period, closed-form v̇_f, full law."""
    rollout, f = spiral_rollout("paper", 0.001, 1, seeds=[0, 1, 2], attitude="aligned", hov_is_agent=True)
    h = rollout.run(4000).arrays()
    err = edge_errors(h["hand_position"], h["distance"], f.edges)
    assert np.all(settle_time(err, 0.001) < 1.5)
    track = np.linalg.norm(h["waypoint"] - h["hand_position"][:, :, 8], axis=-1)
    assert track.max() < 1.5 and np.all(np.isfinite(err))


def test_default_gains_reproduce_the_papers_4_s_claim_from_random_attitudes():
    """Paper §5.2, Fig. 6a: every edge error below 0.1 m within 4 s. Pitch and yaw drawn in
    [0, 2π) as the paper does, the full law over all 9 vehicles, the default preset at its
    10 ms control period."""
    rollout, f = spiral_rollout("default", 0.01, 10, seeds=[0, 1, 2, 3, 4, 5], hov_is_agent=True)
    h = rollout.run(1000).arrays()
    err = edge_errors(h["hand_position"], h["distance"], f.edges)
    settle = settle_time(err, 0.01)
    assert np.all(settle < 4.0), settle
    track = np.linalg.norm(h["waypoint"] - h["hand_position"][:, :, 8], axis=-1)
    assert track.max() < 1.5 and track[-1].max() < 0.3
    assert not np.any(h["contact"])


def test_escorts_around_the_autopiloted_hov_converge():
    """The environment's arrangement: the HOV on its own autopilot, the expert on the escorts.

    Measured (seeds 0-23): 24 of 24 settle within 4 s, the slowest in 3.8 s (escorts that
    start facing away from the HOV's path must turn around first).
    """
    rollout, f = spiral_rollout("default", 0.01, 10, seeds=[0, 1, 2, 3])
    h = rollout.run(1500).arrays()
    err = edge_errors(h["hand_position"], h["distance"], f.edges)
    assert np.all(settle_time(err, 0.01) < 4.0)
    track = np.linalg.norm(h["waypoint"] - h["hand_position"][:, :, 8], axis=-1)
    assert track.max() < 1.5 and track[-1].max() < 0.3
    assert not np.any(h["contact"])


@pytest.mark.parametrize(
    "preset, control_dt, converges",
    [("paper", 0.005, True), ("paper", 0.05, False), ("default", 0.05, True), ("default", 0.1, False)],
)
def test_control_periods_each_preset_tolerates(preset, control_dt, converges):
    """The table in ``GAIN_PRESETS``' docs: where each preset settles (level starts, 5 s)."""
    substeps = int(round(control_dt / 0.001))
    rollout, f = spiral_rollout(preset, control_dt, substeps, seeds=[0, 1], attitude="aligned", hov_is_agent=True)
    h = rollout.run(int(round(5.0 / control_dt))).arrays()
    err = edge_errors(h["hand_position"], h["distance"], f.edges)
    assert np.all(np.isfinite(err))
    assert bool(np.all(settle_time(err, control_dt) < 5.0)) is converges


def test_rg_apf_is_the_same_law_in_a_world_with_the_apf_planner():
    from escort_env.tools.cli import POLICIES, load_policy_class

    assert load_policy_class("rg-apf") is load_policy_class("rg-sapf") is RGSAPFExpert
    assert POLICIES["rg-apf"].overrides == ("planner.method=apf",) and POLICIES["rg-sapf"].overrides == ()
    assert not hasattr(RGSAPFExpert, "planner_method")  # a policy configures nothing of the world
    with pytest.raises(ValueError, match="unknown gain preset"):
        RGSAPFExpert(cube_formation(), 1, 0.01, gains="fast")


def test_lyapunov_function_does_not_increase_along_a_spiral():
    """W_m = Σ ¼β² + ½ ṽᵀMṽ + ½ ϕ̃ᵀΓ⁻¹ϕ̃ (docs/equations.md §3.3) with Ẇ_m = −k_v βᵀβ − k_a ṽᵀṽ ≤ 0.

    Full law, the paper's gains at 1 ms (closest to the continuous-time design), level starts
    close to the formation (5 cm, at rest) so that neither the actuator limits nor the pitch
    guard act — the proof assumes neither; the true ϕ is known here.
    """
    from escort_env.core.physics.dynamics import VehicleParams, euler_lagrange, parameter_vector

    rollout, f = spiral_rollout(
        "paper",
        0.001,
        1,
        seeds=[0, 1],
        attitude="aligned",
        hov_is_agent=True,
        sim_params={"actuator_limits": (1e4, 1e4, 1e4)},
        position_noise=0.05,
        initial_surge=0.0,
    )
    expert = rollout.policy
    g = expert.gains
    phi_true = parameter_vector(VehicleParams())
    limits = np.array(rollout.sim.params.actuator_limits)
    W = []
    for _ in range(3000):
        obs = rollout.expert_input()
        hov = 8
        from escort_env.core.control.target import desired_velocity

        v_d, v_d_dot = desired_velocity(
            obs.waypoint,
            obs.waypoint_velocity,
            obs.waypoint_accel,
            obs.hand_position[:, hov],
            obs.hand_velocity[:, hov],
            g.k_t,
        )
        v_f, _, _, beta = formation_reference(
            obs.hand_position,
            obs.hand_velocity,
            f.edges,
            np.arange(9),
            obs.distance,
            obs.distance_rate,
            obs.dv_rate,
            v_d,
            v_d_dot,
            g.k_v,
            g.pinv_damping,
        )
        v_err = obs.hand_velocity - v_f
        M, _, _ = euler_lagrange(
            obs.pitch, obs.yaw, obs.body_velocity[..., 1], obs.body_velocity[..., 2], VehicleParams()
        )
        phi_err = expert.phi_hat - phi_true
        W.append(
            0.25 * np.sum(beta**2, axis=-1)
            + 0.5 * np.einsum("bni,bnij,bnj->b", v_err, M, v_err)
            + 0.5 * np.sum(phi_err**2, axis=(-1, -2)) / g.gamma
        )
        rollout.step()
        assert np.all(np.abs(rollout.sim.state.applied_input) < limits)  # no saturation
        assert np.all(np.abs(rollout.sim.state.pitch) < g.guard_angle)  # no guard
    W = np.array(W)
    increase = np.diff(W, axis=0).max(axis=0)
    assert np.all(increase <= 1e-3 * W[0])  # integration error only
    assert np.all(W[-1] < W[0])
