"""The dead-reckoning navigation filter against ground truth (``core.sensing.navigation``).

Synthetic vehicles move with a known velocity through the water u(t) in a current that is a
random walk of σ_c, exactly the filter's model; fixes come at 100, 10 or 1 Hz, the DVL drops out
for seconds. The filter must be consistent (the normalised estimation error squared averaged
over many scenes inside its χ² interval, Bar-Shalom et al., *Estimation with Applications to
Tracking and Navigation*, §5.4), its error must stay at its own σ, and an outage must grow P and
a returning DVL shrink it back.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

import escort_env
from escort_env.core.sensing.navigation import DeadReckoningFilter

DT = 0.01
SIGMA_P, SIGMA_V, SIGMA_C = 0.15, 0.1, 0.02
SCENES = 200  # independent runs: the NEES average is over them


def _simulate(steps: int, fix_every: int = 1, velocity: bool = True, outage: tuple[int, int] | None = None, seed=0):
    """Run the filter along synthetic truth; the (T, B) NEES of each axis's (p, c), the position
    errors (T, B, 3), the filter's own position σ (T, B) and the DVL mask."""
    rng = np.random.default_rng(seed)
    B, n = SCENES, 1
    p = rng.uniform(-10, 10, (B, n, 3))
    c = rng.normal(0, 0.1, (B, n, 3))
    phase = rng.uniform(0, 2 * np.pi, (B, n, 3))
    u = lambda k: np.sin(0.3 * k * DT + phase)  # noqa: E731 - a smooth velocity through the water [m/s]

    def readings(p, c, k):
        z_p = p + SIGMA_P * rng.standard_normal(p.shape)
        z_v = u(k) + c + SIGMA_V * rng.standard_normal(p.shape) if velocity else None
        return z_p, z_v

    f = DeadReckoningFilter(DT, SIGMA_C, hold_accel=5.0)
    f.reset(*readings(p, c, 0), u(0), SIGMA_P, SIGMA_V if velocity else None)
    nees, errors, sigmas, dvl_mask = [], [], [], []
    for k in range(1, steps + 1):
        # truth: ṗ = u + c, integrated finely; c a random walk
        for j in range(10):
            t = (k - 1) * DT + j * DT / 10
            p = p + DT / 10 * (np.sin(0.3 * t + phase) + c)
        c = c + SIGMA_C * np.sqrt(DT) * rng.standard_normal(c.shape)
        dvl = np.ones((B, n), dtype=bool)
        if outage is not None and outage[0] <= k < outage[1]:
            dvl[:] = False
        fix = np.full((B, n), k % fix_every == 0)
        f.update(*readings(p, c, k), u(k), SIGMA_P, SIGMA_V if velocity else None, fix=fix, dvl=dvl)
        P = f.covariance
        pp, pc, cc = P[..., 0, 0], P[..., 0, 1], P[..., 1, 1]
        ep, ec = f.position - p, f.current - c
        det = pp * cc - pc**2
        # x̃ᵀ P⁻¹ x̃ per axis, summed over the three axes: χ² with 6 degrees of freedom per scene
        nees.append(
            ((cc[..., None] * ep**2 - 2 * pc[..., None] * ep * ec + pp[..., None] * ec**2) / det[..., None]).sum(-1)
        )
        errors.append(ep)
        sigmas.append(np.sqrt(pp))
        dvl_mask.append(dvl[0, 0])
    return np.array(nees)[..., 0], np.array(errors)[:, :, 0], np.array(sigmas)[..., 0], np.array(dvl_mask)


def _inside_chi2(nees: np.ndarray, fraction: float = 0.95) -> float:
    """The share of ticks whose NEES averaged over the scenes lies in the 99 % χ²(6N)/N interval."""
    dof, N = 6, nees.shape[1]
    low, high = chi2.ppf([0.005, 0.995], dof * N) / N
    mean = nees.mean(axis=1)
    return float(np.mean((mean >= low) & (mean <= high)))


@pytest.mark.parametrize("fix_every", [1, 10, 100], ids=["fixes at 100 Hz", "10 Hz", "1 Hz"])
def test_the_filter_is_consistent_and_its_error_is_its_own_sigma(fix_every):
    nees, errors, sigmas, _ = _simulate(3000, fix_every=fix_every)
    settled = slice(500, None)
    assert _inside_chi2(nees[settled]) >= 0.95
    rms = np.sqrt(np.mean(errors[settled] ** 2))
    own = np.sqrt(np.mean(sigmas[settled] ** 2))
    assert 0.85 * own <= rms <= 1.15 * own, (rms, own)
    # far below the fixes' own noise (dead reckoning is what carries the position between them)
    assert rms < 0.5 * SIGMA_P


def test_without_a_velocity_sensor_the_fixes_alone_estimate_the_current():
    nees, errors, sigmas, _ = _simulate(3000, fix_every=10, velocity=False)
    assert _inside_chi2(nees[1000:]) >= 0.95
    assert np.sqrt(np.mean(errors[1000:] ** 2)) < 0.5 * SIGMA_P


def test_a_dvl_outage_grows_the_filters_sigma_and_its_return_shrinks_it_back():
    start, end = 1000, 1300  # a 3 s outage
    nees, errors, sigmas, dvl = _simulate(2500, fix_every=10, outage=(start, end))
    before = sigmas[start - 50 : start].mean()
    worst = sigmas[start:end].max()
    assert worst > 1.5 * before  # σ grows while the velocity is held
    assert np.argmax(sigmas[: end + 100].mean(axis=1)) >= end - 100  # ... until the DVL returns
    assert sigmas[-100:].mean() < 1.1 * before  # and comes back down
    # the error grew with it, and stayed inside the filter's own (grown) σ
    outage_error = np.sqrt(np.mean(errors[start:end] ** 2, axis=(1, 2)))
    assert np.all(outage_error <= 3 * sigmas[start:end].mean(axis=1))
    assert np.sqrt(np.mean(errors[-500:] ** 2)) < 1.2 * np.sqrt(np.mean(errors[500:start] ** 2))


def test_the_world_runs_it_and_its_velocity_is_far_better_than_the_constant_velocity_filters():
    """In the loop (the expert, `realistic`, 6 s): the velocity each vehicle reports is a tenth as
    wrong, the position no worse."""
    from escort_env.policy import make_expert
    from escort_env.task.spec import EscortSpec
    from escort_env.tools.episode import step_policy
    from escort_env.world import World

    errors = {}
    for method in ("constant_velocity", "dead_reckoning"):
        scenario = escort_env.make_scenario("spiral").with_overrides(
            ["disturbances=realistic", "duration=6", f"navigation.method={method}"]
        )
        world = World(scenario, 4)
        expert = make_expert(EscortSpec.make(scenario), 4)
        world.reset(seed=[5, 6, 7, 8])
        expert.reset()
        ep, ev = [], []
        for t in range(600):
            step_policy(world, expert)
            if t >= 200:
                ep.append(world.measured[0] - world.sim.hand_position)
                ev.append(world.measured[1] - world.sim.hand_velocity)
        errors[method] = (np.sqrt(np.mean(np.square(ep))), np.sqrt(np.mean(np.square(ev))))
    (p_cv, v_cv), (p_dr, v_dr) = errors["constant_velocity"], errors["dead_reckoning"]
    assert v_dr < 0.2 * v_cv, errors
    assert p_dr < 1.05 * p_cv, errors


def _world(overrides, num_scenes=2, seed=3):
    from escort_env.world import World

    world = World(escort_env.make_scenario("spiral").with_overrides(overrides), num_scenes)
    world.reset(seed=[seed + b for b in range(num_scenes)])
    return world


def _hold_expert_step(world):
    from escort_env.policy import make_expert
    from escort_env.task.spec import EscortSpec
    from escort_env.tools.episode import step_policy

    expert = make_expert(EscortSpec.make(world.scenario), world.num_scenes)
    expert.reset()
    return lambda: step_policy(world, expert)


def test_the_vehicles_steer_on_their_instruments_which_are_exact_unless_the_scenario_says():
    exact = _world(["disturbances=none"])
    s = exact.sim.state
    assert exact.motion[0] is s.pitch and exact.motion[2] is s.body_velocity  # the truth itself
    noisy = _world(["disturbances=realistic", "disturbances.onboard=realistic"])
    s, (pitch, yaw, eta, trig) = noisy.sim.state, noisy.motion
    onboard = noisy.disturbances.onboard
    assert 0.5 * onboard.attitude_std < np.std(pitch - s.pitch) < 2 * onboard.attitude_std
    assert 0.5 * onboard.attitude_std < np.std(yaw - s.yaw) < 2 * onboard.attitude_std
    assert np.allclose(trig[..., 1], np.sin(pitch))  # the law's trigonometry is of what it measured
    assert not np.array_equal(eta, s.body_velocity)
    assert noisy.measured_input().pitch is pitch


def test_fixes_come_at_their_period_and_without_a_filter_each_vehicle_holds_its_last():
    world = _world(
        ["disturbances.noise.position_std=0.1", "disturbances.onboard.fix_period=0.1", "navigation.enabled=false"]
    )
    step = _hold_expert_step(world)
    readings = []
    for _ in range(30):
        step()
        readings.append(world.measured[0].copy())
    changed = np.any(np.diff(np.array(readings), axis=0) != 0, axis=-1)  # (29, B, n)
    per_vehicle = changed.sum(axis=0)
    assert np.all((per_vehicle >= 2) & (per_vehicle <= 3))  # 10 ticks apart: 2-3 fixes in 29 ticks
    # staggered: vehicle i's fixes i ticks after vehicle 0's
    first = np.argmax(changed[:, 0, :], axis=0)
    assert len(set(first.tolist())) == world.sim.num_vehicles


@pytest.mark.parametrize("period", [0.1, 1.0], ids=["fixes at 10 Hz", "1 Hz"])
def test_in_the_loop_the_filter_carries_the_position_between_fixes_and_through_dvl_outages(period):
    overrides = [
        "disturbances=realistic",
        "disturbances.onboard=realistic",
        "navigation.method=dead_reckoning",
        f"disturbances.onboard.fix_period={period}",
        "disturbances.onboard.dvl_dropout=0.3",
        "duration=10",
    ]
    world = _world(overrides, num_scenes=2)
    step = _hold_expert_step(world)
    errors, sigmas = [], []
    for t in range(1000):
        step()
        if t >= 300:
            errors.append(world.measured[0] - world.sim.hand_position)
            sigmas.append(world.navigation.position_std())
    rms = np.sqrt(np.mean(np.square(errors)))
    assert rms < world.disturbances.noise.position_std  # better than a fix, between fixes too
    # inside the filter's own σ (which knows nothing of the unmodelled mismatch in the loop)
    assert rms < 2.0 * np.sqrt(np.mean(np.square(sigmas)))


def test_an_agent_observes_its_own_attitude_and_body_velocity_as_its_instruments_give_them():
    import escort_env

    env = escort_env.parallel_env(scenario="spiral", overrides=["disturbances=realistic"], max_cycles=5)
    env.reset(seed=3)
    env.step({a: env.action_space(a).sample() * 0 for a in env.agents})
    task = env.task
    obs = task.observe()[0]
    attitude = obs[:, task.layout.slices["attitude"]]
    pitch, yaw, _, _ = task.world.motion
    truth = task.world.sim.state
    v = task.vehicles
    measured = np.stack((np.sin(pitch), np.cos(pitch), np.sin(yaw), np.cos(yaw)), axis=-1)[0, v]
    true = np.stack((np.sin(truth.pitch), np.cos(truth.pitch), np.sin(truth.yaw), np.cos(truth.yaw)), axis=-1)[0, v]
    np.testing.assert_allclose(attitude, measured, atol=1e-6)  # float32
    assert np.abs(attitude - true).max() > 1e-4  # the AHRS's 0.3° of noise, not the truth
