"""Bad values and blow-ups: a clear error naming the field, or a finite, documented outcome."""

import dataclasses

import numpy as np
import pytest

import escort_env
from escort_env.core.physics.sim import Sim


def _episode(env, steps: int, rng) -> dict:
    """Random full-range actions until the episode ends; every observation and state() checked."""
    obs, infos = env.reset(seed=0)
    for _ in range(steps):
        actions = {a: rng.uniform(-1, 1, 3).astype(np.float32) for a in env.agents}
        obs, rewards, term, trunc, infos = env.step(actions)
        assert np.all(np.isfinite(env.state()))
        for agent, o in obs.items():
            assert np.all(np.isfinite(o)) and env.observation_space(agent).contains(o)
            assert np.isfinite(rewards[agent])
        if not env.agents:
            break
    return infos


def test_an_unstable_integrator_step_is_refused_with_what_would_be_stable():
    # the probe: 1 s control period, one RK4 substep: the state overflowed to inf at step 9
    probe = ["sim.control_dt=1.0", "sim.integrator=rk4", "sim.substeps=1"]
    with pytest.raises(ValueError, match=r"unstable.*set sim.substeps >= 10 .* or sim.integrator=exact"):
        escort_env.parallel_env(scenario="static_obstacles", overrides=probe)
    # what it suggests runs, finite throughout (random full-range actions, no formation cut-off)
    env = escort_env.parallel_env(
        scenario="static_obstacles", overrides=probe[:2] + ["sim.substeps=10"], max_edge_error=float("inf")
    )
    _episode(env, 50, np.random.default_rng(0))


def test_the_simulator_holds_a_diverging_scene_still_and_flags_it():
    from escort_env.config import make_config

    cfg = make_config()
    sim = Sim(2, cfg.initial_conditions(), cfg.sim, cfg.vehicle)
    sim.reset(seed=1)
    advance = sim.integrator.advance

    def blow_up(*args):  # scene 1's integration overflows, as an unstable step would
        motion = advance(*args)
        center, eta = motion.center.copy(), motion.body_velocity.copy()
        center[1, 2] = np.inf
        eta[1, 3, 0] = np.nan
        return dataclasses.replace(motion, center=center, body_velocity=eta)

    sim.integrator.advance = blow_up
    before = sim.state.center.copy()
    after = sim.step(np.zeros((2, sim.num_vehicles, 3)))
    assert sim.diverged.tolist() == [False, True]
    np.testing.assert_array_equal(after.center[1], before[1])
    assert np.all(after.body_velocity[1] == 0) and np.all(np.isfinite(after.body_velocity))
    assert not np.array_equal(after.center[0], before[0])  # the other scene moved on
    sim.reset(mask=np.array([False, True]))
    assert not sim.diverged.any()


@pytest.mark.parametrize(
    "override, names",
    [
        ("formation.scale=1e300", "FormationSpec.scale"),
        ("sim.actuator_limits=[1e300,1e300,1e300]", "SimParams.actuator_limits"),
        ("disturbances.noise.position_std=1e300", "SensorNoise.position_std"),
        ("disturbances.current.uniform=[1e300,0,0]", "CurrentField.uniform"),
        ("initial.position_noise=1e300", "InitialConditions.position_noise"),
        ("sim.control_dt=1e300", "SimParams.control_dt"),
        ("duration=abc", "Scenario.duration must be a number"),
        ("duration=true", "Scenario.duration must be a number"),
        ("planner.max_speed=abc", "PlannerParams.max_speed"),
        ("random_field.count=-1", "RandomField.count"),
        ("random_field.count=abc", "RandomField.count"),
        ("random_field.count=100000", "RandomField.count"),
        ("random_field.radius_range=[5,2]", "RandomField.radius_range"),
        ("vehicle.mass=ten", "VehicleParams.mass must be a number"),
        ("start=5", "Scenario.start"),
        ("sim=5", "config key 'sim' is a section"),
        ("sim.substeps=10000000", "SimParams.substeps"),
        ("vehicle.mass=1e300", "VehicleParams.mass must be at most"),
        ("vehicle.hand_length=1e300", "VehicleParams.hand_length must be at most"),
        ("disturbances.actuator_lag=1e300", "DisturbanceConfig.actuator_lag must be at most"),
        ("disturbances.acoustic.delay=1e300", "AcousticLink.delay must be at most"),
        ("autopilot.k_t=1e300", "Gains.k_t must be at most"),
        ("duration=1e300", "Scenario.duration must be at most"),
    ],
)
def test_bad_and_absurd_values_are_refused_naming_the_field(override, names):
    with pytest.raises(ValueError, match=names.replace(".", r"\.")):
        escort_env.parallel_env(scenario="random", overrides=[override])


def test_numbers_written_as_strings_are_read_as_numbers():
    # YAML 1.1 reads 5e-3 (no dot) as a string; the dataclasses take it as the number it spells
    from escort_env.core.physics.state import SimParams

    assert SimParams(control_dt="5e-3").control_dt == 0.005
    env = escort_env.parallel_env(scenario="spiral", overrides=["duration=1e3"])
    assert env.unwrapped.task.spec.scenario.duration == 1000.0


@pytest.mark.parametrize("seed", [-1, 1.5, "a", True, [-1], {"x": 1}])
def test_bad_seeds_are_clear_errors(seed):
    env = escort_env.parallel_env(scenario="spiral")
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=seed)


def test_calls_before_reset_say_so_and_a_rendered_env_pickles():
    import pickle

    env = escort_env.parallel_env(scenario="spiral", render_mode="rgb_array")
    for call in (env.state, lambda: env.step({a: np.zeros(3) for a in env.possible_agents}), env.render):
        with pytest.raises(ValueError, match=r"before reset\(\): call reset\(\) first"):
            call()
    env.reset(seed=0)
    assert env.render().ndim == 3
    copy = pickle.loads(pickle.dumps(env))
    np.testing.assert_array_equal(copy.state(), env.state())
    env.close()


@pytest.mark.parametrize(
    "options, says",
    [({"num_obstacles": 10**6}, "num_obstacles must be at most"), ({"num_obstacles": -1}, "num_obstacles")],
)
def test_observation_sizes_are_bounded(options, says):
    with pytest.raises(ValueError, match=says):
        escort_env.parallel_env(scenario="spiral", **options)


def _alias_bomb(levels: int = 7) -> str:
    text, previous = 'a: &a ["x", "x", "x", "x", "x", "x", "x", "x", "x"]\n', "a"
    for name in "bcdefghij"[:levels]:
        text += f"{name}: &{name} [" + ", ".join([f"*{previous}"] * 9) + "]\n"
        previous = name
    return text + "name: bomb\n"


@pytest.mark.parametrize(
    "content, says",
    [
        (_alias_bomb().encode(), "aliases"),
        (b"name: x\nduration: 10\n\xff\xfe", "not UTF-8"),
        (b"name: [unclosed\n", "not valid"),
        (b"- a list\n", "must hold a mapping"),
        (b"#" * (2 << 20), "at most"),
    ],
)
def test_scenario_files_are_read_within_bounds(tmp_path, content, says):
    from escort_env.scenarios import Scenario

    path = tmp_path / "scene.yaml"
    path.write_bytes(content)
    with pytest.raises(ValueError, match=says):
        Scenario.from_file(path)
    with pytest.raises(ValueError, match="not a file"):
        Scenario.from_file(tmp_path)


def test_scientific_notation_in_a_scenario_file_is_a_number(tmp_path):
    from escort_env.scenarios import Scenario

    path = tmp_path / "spiral.yaml"
    path.write_text("name: fast\nduration: 1e3\nconfig:\n  sim:\n    control_dt: 5e-3\n")
    scenario = Scenario.from_file(path)
    assert scenario.duration == 1000.0 and scenario.config.sim.control_dt == 0.005


def test_adversarial_configurations_stay_finite_and_in_their_spaces():
    from tests.adversarial import fuzz

    out = fuzz(3_000, seed=7, episode_cap=200)  # `make fuzz` runs 10⁶ steps
    assert out["steps"] >= 3_000 and out["episodes"] >= 10


def test_navigation_gain_for_noise_levels_orders_of_magnitude_apart():
    import scipy.linalg

    from escort_env.core.sensing.estimation import _riccati_by_recursion, steady_state_gain

    dt = 0.01
    F = np.array([[1.0, dt], [0.0, 1.0]])
    G = np.array([[0.5 * dt * dt], [dt]])
    Q, R = 0.25 * (G @ G.T), np.diag([0.15**2, 0.1**2])
    reference = scipy.linalg.solve_discrete_are(F.T, np.eye(2), Q, R)
    np.testing.assert_allclose(_riccati_by_recursion(F, Q, R), reference, rtol=1e-10)
    K = steady_state_gain(dt, 100.0, 0.0, 0.5)  # scipy's solver fails on this pair (found by the fuzz)
    assert np.all(np.isfinite(K))
    # the (floored) exact velocity channel is trusted far more than the 100 m position one
    assert K[1, 1] > 0.5 and 0.0 < K[0, 0] < 1e-3


@pytest.mark.parametrize(
    "text, says",
    [
        ("name: null\nduration: 10\n", "name must be a non-empty string"),
        ("name: ''\n", "name must be a non-empty string"),
        ("name: x\nroute:\n  kind: spiral\n  radius: .nan\n", "Route.radius must be finite"),
        ("name: x\nconfig:\n  vehicle:\n    mass: ten\n", "VehicleParams.mass must be a number"),
    ],
)
def test_scenario_file_values_are_checked(tmp_path, text, says):
    from escort_env.scenarios import Scenario

    path = tmp_path / "scene.yaml"
    path.write_text(text)
    with pytest.raises(ValueError, match=says):
        Scenario.from_file(path)


def test_an_obstacle_too_large_to_mean_is_refused():
    from escort_env.core.physics.obstacles import Obstacle

    with pytest.raises(ValueError, match="Obstacle.radius must be at most"):
        Obstacle(center=(0.0, 0.0, 0.0), radius=1e30)  # put observations outside their space at reset


@pytest.mark.parametrize(
    "changes, says",
    [
        ({"gamma": 2.0}, "gamma"),
        ({"net_arch": (0,)}, "net_arch"),
        ({"episode_seconds": float("inf")}, "episode_seconds"),
        ({"torch_threads": -1}, "torch_threads"),
        ({"learning_rate": float("nan")}, "learning_rate"),
        ({"residual_bound": 1.5}, "residual_bound"),
        ({"mixture": ("spiral:nonsense",)}, "SCENARIO:PRESET"),
        ({"sde_sample_freq": -2}, "sde_sample_freq"),
    ],
)
def test_training_configuration_ranges(changes, says):
    pytest.importorskip("stable_baselines3")
    from training.config import TrainConfig

    with pytest.raises(ValueError, match=says):
        TrainConfig(**changes)


def test_a_controller_that_blows_up_is_named_not_the_simulator_input():
    from baselines import make_expert
    from escort_env.task.spec import EscortSpec
    from escort_env.tools.episode import step_policy
    from escort_env.world import World

    spec = EscortSpec.make("spiral")
    world = World(spec.scenario, 2)
    world.reset(seed=0)
    policy = make_expert(spec, 2)
    policy.reset()
    act = policy.act
    policy.act = lambda obs: act(obs) * np.where(np.arange(2)[:, None, None] == 1, np.nan, 1.0)
    with pytest.raises(ValueError, match=r"RGSAPFExpert computed a non-finite τ̄ for vehicle 0 of scene 1"):
        step_policy(world, policy)
