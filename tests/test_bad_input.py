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
        # the onboard sensors and the navigation filter (issue 34)
        ("disturbances.onboard.attitude_std=1", "OnboardSensors.attitude_std must be at most"),
        ("disturbances.onboard.attitude_std=-0.1", "OnboardSensors.attitude_std must be finite and >= 0"),
        ("disturbances.onboard.rate_std=abc", "OnboardSensors.rate_std must be a number"),
        ("disturbances.onboard.dvl_std=100", "OnboardSensors.dvl_std must be at most"),
        ("disturbances.onboard.dvl_dropout=1", "OnboardSensors.dvl_dropout is a probability below 1"),
        ("disturbances.onboard.fix_period=1e300", "OnboardSensors.fix_period must be at most"),
        ("disturbances.onboard.gps=1", "unknown scenario key 'disturbances.onboard.gps'; valid keys of onboard"),
        ("navigation.method=ekf", "NavigationParams.method must be one of"),
        ("navigation.current_std=0", "NavigationParams.current_std must be a finite positive number"),
        ("navigation.current_std=100", "NavigationParams.current_std must be at most"),
        ("navigation.current_drift=maybe", "NavigationParams.current_drift must be true or false"),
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


# ---------------------------------------------------------------------------- issue 33: types, sizes, settings
@pytest.mark.parametrize(
    "variables",
    [
        {"ESCORT_ENV_THREADS": "abc"},
        {"ESCORT_ENV_THREADS": "100000"},
        {"ESCORT_ENV_SPIN_US": "inf"},
        {"ESCORT_ENV_SPIN_US": "nan"},
        {"ESCORT_ENV_WAIT_US": "-3"},
    ],
)
def test_a_bad_thread_setting_is_one_warning_not_a_crash_at_import(variables):
    import os
    import subprocess
    import sys

    code = (
        "import numpy as np, escort_env\n"
        "from escort_env.core.compiled import rows\n"
        "env = escort_env.vector_env(num_scenes=300, scenario='spiral')\n"
        "env.seed(0); env.reset(); env.step(np.zeros((env.num_envs, 3)))\n"
        "print(rows.THREADS)\n"
    )
    out = subprocess.run(
        [sys.executable, "-W", "always::RuntimeWarning", "-c", code],
        env={**os.environ, **variables},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    name = next(iter(variables))
    assert name in out.stderr and "RuntimeWarning" in out.stderr, out.stderr
    assert 1 <= int(out.stdout.split()[-1]) <= 256


@pytest.mark.parametrize("value", ["no", "false", 1, None, [True]])
def test_a_boolean_field_takes_true_or_false_only(value):
    from escort_env.task.spec import EscortSpec

    with pytest.raises(ValueError, match="hov_is_agent must be true or false"):
        EscortSpec.make("spiral", hov_is_agent=value)
    with pytest.raises(ValueError, match="must be true or false"):
        escort_env.parallel_env(hov_is_agent=value)
    with pytest.raises(ValueError, match="reconfig.enabled|ReconfigParams.enabled"):
        escort_env.make_scenario("spiral").with_overrides({"reconfig.enabled": value})


def test_an_integer_too_large_for_any_field_names_the_field():
    from escort_env.scenarios import make_scenario

    with pytest.raises(ValueError, match="Scenario.duration must be a number within"):
        make_scenario("spiral").replace(duration=int("9" * 400))


def test_a_data_file_with_a_duplicate_key_or_deep_nesting_is_refused_in_one_line(tmp_path):
    from escort_env.config import load_config, parse_override
    from escort_env.scenarios import Scenario

    twice = tmp_path / "twice.yaml"
    twice.write_text("name: a\nduration: 5\nduration: 50\n")
    with pytest.raises(ValueError, match="'duration' appears twice"):
        Scenario.from_file(twice)
    twice_json = tmp_path / "twice.json"
    twice_json.write_text('{"name": "a", "name": "b"}')
    with pytest.raises(ValueError, match="'name' appears twice"):
        Scenario.from_file(twice_json)
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 5000 + "]" * 5000)
    with pytest.raises(ValueError, match="nests deeper than"):
        Scenario.from_file(deep)
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text("a: &a [1, 1, 1, 1, 1, 1, 1, 1]\nb: &b [*a, *a, *a, *a, *a, *a, *a, *a]\nc: [*b, *b, *b, *b]\n")
    with pytest.raises(ValueError, match="aliases"):
        load_config(bomb)
    with pytest.raises(ValueError, match="override 'duration=\\[1,': its value is not a YAML value"):
        parse_override("duration=[1,")


@pytest.mark.parametrize(
    "obstacle",
    [
        {"velocity": [1e300, -1e300, 1e300]},
        {"velocity": [1e12, 0, 0]},
        {"amplitude": [1e6, 0, 0], "angular_frequency": 0.1},
        {"amplitude": [10, 0, 0], "angular_frequency": 1e9},
        {"amplitude": [10, 10, 0], "angular_frequency": 5.0},  # 70 m/s
    ],
)
def test_an_obstacle_faster_than_any_vessel_is_refused_where_it_is_given(tmp_path, obstacle):
    import json

    from escort_env.scenarios import Scenario

    path = tmp_path / "fast.json"
    path.write_text(json.dumps({"name": "fast", "obstacles": [{"center": [30, 30, 30], "radius": 2, **obstacle}]}))
    with pytest.raises(ValueError, match="Obstacle"):
        Scenario.from_file(path)


def test_reward_weights_keep_every_reward_finite_in_float32():
    from escort_env.core.physics.state import MAX_POSITION
    from escort_env.core.rules.reward import RewardWeights, agent_rewards

    with pytest.raises(ValueError, match="RewardWeights.formation must be at most 1e\\+06"):
        escort_env.vector_env(num_scenes=2, reward_weights={"formation": 1e308, "tracking": 1e308})
    with pytest.raises(ValueError, match="RewardWeights.tracking"):
        escort_env.parallel_env(reward_weights={"tracking": 1e38})
    top = RewardWeights(**{k: RewardWeights.MAX_WEIGHT for k in ("formation", "tracking", "control", "collision")})
    worst = 2 * np.sqrt(3) * MAX_POSITION  # the farthest two vehicles can be apart
    incidence = np.ones((8, 12))
    rewards, _ = agent_rewards(
        top,
        np.full((4, 12), worst),
        incidence,
        np.full(4, worst),
        np.ones((4, 8, 3)),
        np.ones((4, 8), dtype=bool),
        np.zeros(4, dtype=bool),
    )
    assert np.all(np.isfinite(rewards.astype(np.float32))) and np.abs(rewards).max() < 1e21


def test_a_seed_out_of_range_and_actions_that_are_not_real_numbers_are_refused_at_once():
    venv = escort_env.vector_env(num_scenes=2)
    for seed in (2**70, -1, 1.5):
        with pytest.raises(ValueError, match="seed must be an integer from 0 to 2\\*\\*62"):
            venv.seed(seed)
    venv.seed(0)
    venv.reset()
    for actions in (np.full((venv.num_envs, 3), 0.1 + 0.5j), np.full((venv.num_envs, 3), "0.5")):
        with pytest.raises(ValueError, match="actions must be real numbers"):
            venv.step(actions)
    env = escort_env.parallel_env()
    env.reset(seed=0)
    acts = {a: np.zeros(3) for a in env.agents}
    acts["escort_0"] = np.array([0.1j, 0, 0])
    with pytest.raises(ValueError, match="action of 'escort_0' must be real numbers"):
        env.step(acts)
    acts["escort_0"] = ["0.1", "0", "0"]
    with pytest.raises(ValueError, match="action of 'escort_0' must be real numbers"):
        env.step(acts)


def test_work_beyond_the_budget_is_refused_up_front_with_the_numbers(monkeypatch):
    from escort_env.core import validation
    from escort_env.scenarios import make_scenario
    from escort_env.tools.cli import main

    with pytest.raises(ValueError, match="SimParams.control_dt must be at least 0.0001 s"):
        make_scenario("spiral").with_overrides(["duration=0.05", "sim.control_dt=1e-12"])
    assert main(["run", "--scenario", "spiral", "--set", "duration=1e7", "sim.control_dt=0.001", "--quiet"]) == 2
    with pytest.raises(ValueError, match="exceed the batch budget of 65536.*ESCORT_ENV_MAX_SCENES"):
        escort_env.vector_env(num_scenes=10**6)
    monkeypatch.setattr(validation, "MAX_EPISODE_STEPS", 50)
    with pytest.raises(ValueError, match="an episode of 2e\\+04 control periods exceeds the budget of 50"):
        escort_env.parallel_env(scenario="spiral")


@pytest.mark.parametrize(
    "override, named",
    [
        ("vehicle.damping=[[1, 0], [0, 1, 0], [0, 0, 1]]", "VehicleParams.damping"),
        ("duration=" + "9" * 400, "Scenario.duration"),
        ("sim.current=[1e6, 0, 0]", "SimParams.current"),
        ("vehicle.mass=1e-300", "VehicleParams.mass"),
    ],
)
def test_a_bad_value_names_its_key(override, named):
    from escort_env.scenarios import make_scenario

    with pytest.raises(ValueError, match=named):
        make_scenario("spiral").with_overrides([override])
