"""The PettingZoo environment against the ecosystem's own conformance suites, plus our checks."""

import functools
import pickle

import numpy as np
import pytest
from pettingzoo.test import api_test, max_cycles_test, parallel_api_test, render_test, state_test

from escort_env import escort_v0
from escort_env.scenarios import SCENARIOS


def make(scenario, target, **kwargs):
    return escort_v0.parallel_env(
        scenario=scenario, hov_is_agent=target, max_cycles=kwargs.pop("max_cycles", 60), **kwargs
    )


# The project names the HOV agent "hov"; PettingZoo would prefer "<descriptor>_<number>".
@pytest.mark.filterwarnings("ignore:We recommend agents to be named")
@pytest.mark.parametrize("target", [False, True], ids=["escorts", "with_hov"])
@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_parallel_and_aec_api(scenario, target):
    parallel_api_test(make(scenario, target), num_cycles=60)
    aec = escort_v0.env(scenario=scenario, hov_is_agent=target, max_cycles=40)
    api_test(aec, num_cycles=40)


@pytest.mark.parametrize("target", [False, True], ids=["escorts", "with_hov"])
@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_state(scenario, target):
    state_test(
        escort_v0.env(scenario=scenario, hov_is_agent=target, max_cycles=20),
        make(scenario, target, max_cycles=20),
        num_cycles=10,
    )


def test_max_cycles():
    max_cycles_test(escort_v0)


def test_render_modes():
    render_test(functools.partial(escort_v0.env, scenario="static_obstacles", max_cycles=5))
    env = make("spiral", False, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    env.close()
    env.close()  # twice is fine


def test_many_renders_do_not_leak_figures():
    import matplotlib.pyplot as plt

    env = make("dynamic_obstacles", False, render_mode="rgb_array", max_cycles=300)
    env.reset(seed=0)
    before = len(plt.get_fignums())
    for _ in range(1000):
        if not env.agents:
            env.reset()
        env.step({a: env.action_space(a).sample() for a in env.agents})
        frame = env.render()
        assert len(plt.get_fignums()) <= before + 1
    assert frame.shape[2] == 3 and frame.dtype == np.uint8
    assert len(plt.get_fignums()) <= before + 1
    env.close()
    assert len(plt.get_fignums()) <= before


def test_spaces_are_cached_and_observations_inside_them():
    env = make("seamount", True)
    obs, _ = env.reset(seed=1)
    for agent in env.possible_agents:
        assert env.observation_space(agent) is env.observation_space(agent)
        assert env.action_space(agent) is env.action_space(agent)
        assert obs[agent].dtype == np.float32 and env.observation_space(agent).contains(obs[agent])
    assert env.state().dtype == np.float32 and env.state_space.contains(env.state())
    layout = env.layout
    assert layout.slices["obstacles"].stop == layout.size == env.observation_space("hov").shape[0]


def test_observation_blocks_hold_what_the_table_says():
    env = make("seamount", False)
    obs, _ = env.reset(seed=0)
    sl = env.layout.slices
    sim = env.world.sim
    o = obs["escort_0"]
    np.testing.assert_allclose(
        o[sl["attitude"]][:2], [np.sin(sim.state.pitch[0, 0]), np.cos(sim.state.pitch[0, 0])], rtol=1e-6
    )
    np.testing.assert_allclose(o[sl["hand_velocity"]], sim.hand_velocity[0, 0], rtol=1e-5, atol=1e-6)
    first = o[sl["neighbours"]][:9]
    j = env.task.table[0][0, 0]
    np.testing.assert_allclose(first[:3], sim.hand_position[0, j] - sim.hand_position[0, 0], rtol=1e-5, atol=1e-5)
    assert first[8] == 1.0
    obstacle = o[sl["obstacles"]][:8]
    assert np.all(obstacle == 0.0)  # the seamount's surface is 32 m away: beyond the 30 m sensor range
    far = make("seamount", False, sensor_range=60.0)
    obs, _ = far.reset(seed=0)
    obstacle = obs["escort_0"][sl["obstacles"]][:8]
    assert obstacle[7] == 1.0 and obstacle[6] == pytest.approx(18.0)
    np.testing.assert_allclose(obstacle[:3], np.array([32.5, 32.5, 0.0]) - far.world.sim.hand_position[0, 0], rtol=1e-5)


def test_bad_input_gets_clear_errors():
    env = make("spiral", False)
    env.reset(seed=0)
    good = {a: np.zeros(3, dtype=np.float32) for a in env.agents}
    with pytest.raises(ValueError, match="unknown agent 'escort_99'"):
        env.step({**good, "escort_99": np.zeros(3)})
    with pytest.raises(ValueError, match=r"must have shape \(3,\)"):
        env.step({**good, "escort_0": np.zeros(4)})
    with pytest.raises(ValueError, match="must be finite"):
        env.step({**good, "escort_0": np.array([np.nan, 0, 0])})
    with pytest.raises(ValueError, match="no action for agent"):
        env.step({a: v for a, v in good.items() if a != "escort_3"})
    with pytest.raises(ValueError, match="unknown agent"):
        env.observation_space("dolphin")
    with pytest.raises(ValueError, match="unknown scenario"):
        escort_v0.parallel_env(scenario="trench")
    with pytest.raises(ValueError, match="render_mode"):
        escort_v0.parallel_env(render_mode="ascii")


@pytest.mark.parametrize("disturbances", [(), ("disturbances=pool", "disturbances.acoustic.delay=0.2")])
def test_expert_metrics_agree_with_the_core(disturbances):
    """The expert acting through the environment (on its observations' measurements and, behind
    an acoustic link, on every vehicle's delayed view) gives the metrics of the expert on the core."""
    from baselines import RGSAPFExpert, make_expert
    from escort_env.scenarios import make_scenario
    from escort_env.tools.episode import run_scenario

    steps = 700
    scenario = make_scenario("seamount").replace(duration=steps * 0.01).with_overrides(list(disturbances))

    class Normalised(RGSAPFExpert):
        """The expert with its τ̄ rounded through the env's [-1, 1] action scale, as in the env."""

        def act(self, obs):
            return super().act(obs) / self.limits * self.limits

    core, _ = run_scenario(scenario, functools.partial(make_expert, policy_class=Normalised), [4])
    env = escort_v0.parallel_env(scenario=scenario, max_cycles=steps)
    env.reset(seed=4)
    expert = make_expert(env.task_spec, 1)  # behind the acoustic link: one copy per escort, on its own view
    limits = np.array(env.config.sim.actuator_limits)
    while env.agents:
        tau = expert.act(env.expert_input())[0] / limits
        _, _, _, _, infos = env.step({a: tau[i] for i, a in enumerate(env.agents)})
    episode = infos["escort_0"]["episode_metrics"]
    for key in (
        "formation_rmse_m",
        "tracking_rmse_m",
        "escort_ratio",
        "min_obstacle_clearance_m",
        "collisions",
        "target_path_length_m",
        "escort_path_length_m",
        "steps",
    ):
        expected = core[0][key]
        assert (
            (episode[key] is None) if expected is None else episode[key] == pytest.approx(expected, rel=1e-9, abs=1e-12)
        ), key
    if disturbances:  # the delayed view costs accuracy but the expert still holds the formation
        assert episode["formation_rmse_m"] < 1.0 and episode["collisions"] == 0


def test_long_rollouts_are_deterministic_and_survive_pickling():
    def rollout(env, steps, seed_actions):
        rng = np.random.default_rng(seed_actions)
        out = []
        for _ in range(steps):
            if not env.agents:
                env.reset()
            acts = {a: rng.uniform(-1, 1, 3).astype(np.float32) for a in env.agents}
            obs, rew, te, tr, _ = env.step(acts)
            out.append(
                (
                    np.concatenate([obs[a] for a in sorted(obs)]),
                    sorted(rew.items()),
                    sorted(te.items()),
                    sorted(tr.items()),
                )
            )
        return out

    a, b, c = (make("dynamic_obstacles", False, max_cycles=400) for _ in range(3))
    a.reset(seed=5), b.reset(seed=5), c.reset(seed=6)
    ra, rb, rc = rollout(a, 1000, 0), rollout(b, 1000, 0), rollout(c, 50, 0)
    for x, y in zip(ra, rb):
        assert np.array_equal(x[0], y[0]) and x[1:] == y[1:]
    assert not np.array_equal(ra[0][0], rc[0][0])
    clone = pickle.loads(pickle.dumps(a))
    assert all(
        np.array_equal(x[0], y[0]) and x[1:] == y[1:] for x, y in zip(rollout(a, 100, 1), rollout(clone, 100, 1))
    )
