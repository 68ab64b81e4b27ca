"""Gymnasium, stable-baselines3 and SuperSuit on the environment."""

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from gymnasium.utils.env_checker import check_env as gym_check_env  # noqa: E402
from stable_baselines3.common.env_checker import check_env as sb3_check_env  # noqa: E402

from escort_env.fronts.single_agent import SingleEscortEnv  # noqa: E402


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_single_escort_view_passes_gymnasium_and_sb3_checkers():
    gym_check_env(SingleEscortEnv(scenario="seamount", max_cycles=50), skip_render_check=True)
    sb3_check_env(SingleEscortEnv(scenario="spiral", max_cycles=50), warn=True)


def test_single_escort_view_is_seeded():
    a, b = SingleEscortEnv(max_cycles=30), SingleEscortEnv(max_cycles=30)
    oa, _ = a.reset(seed=3)
    ob, _ = b.reset(seed=3)
    assert np.array_equal(oa, ob)
    for _ in range(10):
        ra = a.step(np.array([0.1, 0.0, -0.1], dtype=np.float32))
        rb = b.step(np.array([0.1, 0.0, -0.1], dtype=np.float32))
        assert np.array_equal(ra[0], rb[0]) and ra[1] == rb[1]
    with pytest.raises(ValueError, match="unknown agent"):
        SingleEscortEnv(agent="escort_42")


def test_single_escort_view_works_under_realistic_disturbances():
    """Behind the acoustic link the other escorts' expert runs on each one's own delayed view
    (``make_expert`` wraps it): the learner given the expert's own action plays exactly the
    all-expert episode of the PettingZoo environment."""
    from baselines import make_expert
    from escort_env import escort_v0

    kwargs = {"scenario": "seamount", "max_cycles": 600, "overrides": ["disturbances=realistic"]}
    single = SingleEscortEnv(agent="escort_3", **kwargs)
    obs, _ = single.reset(seed=2)
    assert single.observation_space.contains(obs)
    shadow = make_expert(single.env.task_spec, 1)  # computes what the learner's expert row would be
    shadow.reset()
    limits = np.array(single.env.task_spec.actuator_limits)
    done = False
    while not done:
        action = (shadow.act(single.env.expert_input())[0, 3] / limits).astype(np.float32)
        obs, reward, terminated, truncated, info = single.step(action)
        assert np.isfinite(reward) and np.all(np.isfinite(obs))
        done = terminated or truncated
    got = info["episode_metrics"]
    env = escort_v0.parallel_env(**kwargs)
    env.reset(seed=2)
    expert = make_expert(env.task_spec, 1)
    expert.reset()
    while env.agents:
        tau = expert.act(env.expert_input())[0] / limits
        _, _, _, _, infos = env.step({a: tau[i].astype(np.float32) for i, a in enumerate(env.agents)})
    want = infos["escort_3"]["episode_metrics"]
    for key in ("formation_rmse_m", "tracking_rmse_m", "collisions", "escort_path_length_m", "steps"):
        assert got[key] == pytest.approx(want[key], rel=1e-9), key
    assert got["steps"] == 600 and got["collisions"] == 0


def test_supersuit_vector_env_trains_sb3_ppo_and_copies_differ():
    """SuperSuit's concat_vec_envs_v1 clones one env, RNG state included: seed the copies apart.

    SuperSuit 3.11's ConcatVecEnv has no ``seed()``, so ``PPO(..., seed=s)`` and the SB3 wrapper's
    ``reset(seed=s)`` fail on it. Workaround: ``vec.venv.reset(seed=s)`` (copy k gets s + k) and
    ``set_random_seed(s)`` for the model.
    """
    ss = pytest.importorskip("supersuit")
    from stable_baselines3 import PPO
    from stable_baselines3.common.utils import set_random_seed

    from escort_env import escort_v0

    env = escort_v0.parallel_env(scenario="pool_triangle", max_cycles=64)
    vec = ss.pettingzoo_env_to_vec_env_v1(env)
    vec = ss.concat_vec_envs_v1(vec, 2, num_cpus=0, base_class="stable_baselines3")
    obs, _ = vec.venv.reset(seed=7)  # the ConcatVecEnv: copy k is seeded 7 + k
    n = len(env.possible_agents)
    assert not np.array_equal(obs[:n], obs[n:])
    set_random_seed(0)
    model = PPO("MlpPolicy", vec, n_steps=64, batch_size=64, n_epochs=1, verbose=0)
    model.learn(total_timesteps=2048)
    assert model.num_timesteps >= 2048
    vec.close()
