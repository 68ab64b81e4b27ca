"""Fuzz the PettingZoo environment: 10⁵ steps of random and extreme valid actions never give NaN
or inf in observations or rewards; bad input is a clear error and leaves the episode usable."""

import numpy as np
import pytest

from escort_env import escort_v0

# Four chunks of 25 000 steps (10⁵ in all), split so that pytest-xdist spreads them over cores.
CHUNKS = [
    ("spiral", False, ()),
    ("dynamic_obstacles", False, ("disturbances=pool",)),
    ("static_obstacles", True, ()),
    ("random", False, ("disturbances=realistic",)),
]
STEPS_PER_CHUNK = 25_000


def _action(rng, kind):
    if kind == 0:
        return rng.uniform(-1, 1, 3)
    if kind == 1:
        return rng.choice([-1.0, 1.0], 3)  # bang-bang at the limits
    if kind == 2:
        return rng.choice([-1.0, 1.0], 3) * 10.0 ** rng.uniform(0, 300, 3)  # far outside: clipped
    return np.zeros(3)


@pytest.mark.parametrize("scenario, hov_agent, overrides", CHUNKS, ids=[c[0] for c in CHUNKS])
def test_valid_actions_never_give_nan_or_inf(scenario, hov_agent, overrides):
    env = escort_v0.parallel_env(scenario=scenario, hov_is_agent=hov_agent, max_cycles=2000, overrides=list(overrides))
    rng = np.random.default_rng(len(scenario))
    obs, _ = env.reset(seed=0)
    space = env.observation_space(env.possible_agents[0])
    episodes, kind = 1, 0
    for step in range(STEPS_PER_CHUNK):
        if not env.agents:
            obs, _ = env.reset()
            episodes += 1
        if step % 50 == 0:
            kind = int(rng.integers(4))  # a policy style held for half a second
        obs, rewards, _, _, _ = env.step({a: _action(rng, kind) for a in env.agents})
        for a, o in obs.items():
            assert np.all(np.isfinite(o)) and space.contains(o), (step, a)
        assert all(np.isfinite(r) for r in rewards.values()), step
        assert np.all(np.isfinite(env.state()))
    assert episodes > 1


def test_bad_actions_are_clear_errors_and_leave_the_episode_usable():
    env = escort_v0.parallel_env(scenario="spiral", max_cycles=100)
    env.reset(seed=0)
    good = {a: np.zeros(3, dtype=np.float32) for a in env.agents}
    bad_inputs = [
        ({**good, "escort_0": np.array([np.nan, 0, 0])}, "finite"),
        ({**good, "escort_0": np.array([np.inf, 0, 0])}, "finite"),
        ({**good, "escort_0": np.zeros(4)}, r"shape \(3,\)"),
        ({**good, "escort_0": np.zeros((3, 1))}, r"shape \(3,\)"),
        ({**good, "escort_99": np.zeros(3)}, "unknown agent 'escort_99'"),
        ({a: v for a, v in good.items() if a != "escort_3"}, "no action for agent 'escort_3'"),
        ([np.zeros(3)] * len(good), "dict from agent name"),
    ]
    before = env.state().copy()
    for actions, message in bad_inputs:
        with pytest.raises(ValueError, match=message):
            env.step(actions)
    np.testing.assert_array_equal(env.state(), before)  # nothing advanced
    obs, *_ = env.step(good)
    assert all(np.all(np.isfinite(o)) for o in obs.values())
