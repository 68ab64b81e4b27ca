"""EscortVecEnv: step-for-step equal to B separate PettingZoo environments, SB3's VecEnv contract,
and PPO collects and updates on it."""

import numpy as np
import pytest

import escort_env
from escort_env import escort_v0

pytest.importorskip("stable_baselines3")


@pytest.mark.parametrize("scenario, overrides", [("dynamic_obstacles", ()), ("random", ("disturbances=realistic",))])
def test_vec_env_equals_separate_parallel_envs_step_for_step(scenario, overrides):
    B, steps, cycles = 3, 120, 40  # short episodes: autoreset is part of the comparison
    venv = escort_env.vector_env(num_scenes=B, scenario=scenario, max_cycles=cycles, overrides=list(overrides))
    envs = [escort_v0.parallel_env(scenario=scenario, max_cycles=cycles, overrides=list(overrides)) for _ in range(B)]
    venv.seed(11)
    obs = venv.reset()
    A = venv.agents_per_scene
    singles = [env.reset(seed=11 + b)[0] for b, env in enumerate(envs)]
    agents = envs[0].possible_agents
    for b in range(B):
        np.testing.assert_array_equal(obs[b * A : (b + 1) * A], np.stack([singles[b][a] for a in agents]))
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(steps):
        actions = rng.uniform(-1, 1, (B * A, 3)).astype(np.float32)
        obs, rewards, dones, infos = venv.step(actions)
        for b, env in enumerate(envs):
            o, r, te, tr, inf = env.step({a: actions[b * A + k] for k, a in enumerate(agents)})
            rows = slice(b * A, (b + 1) * A)
            np.testing.assert_array_equal(rewards[rows], np.array([r[a] for a in agents], dtype=np.float32))
            done = te[agents[0]] or tr[agents[0]]
            assert np.all(dones[rows] == done)
            if done:
                ended += 1
                last = np.stack([o[a] for a in agents])
                np.testing.assert_array_equal(
                    np.stack([infos[i]["terminal_observation"] for i in range(b * A, (b + 1) * A)]), last
                )
                assert infos[b * A]["TimeLimit.truncated"] == (tr[agents[0]] and not te[agents[0]])
                assert infos[b * A]["episode_metrics"] == inf[agents[0]]["episode_metrics"]
                o = env.reset()[0]  # autoreset: the next episode from the scene's own generator
            np.testing.assert_array_equal(obs[rows], np.stack([o[a] for a in agents]))
    assert ended >= B  # every scene went through at least one autoreset


def test_vec_env_contract_and_clear_errors():
    from stable_baselines3.common.vec_env import VecNormalize

    venv = escort_env.vector_env(num_scenes=4, scenario="spiral", max_cycles=5)
    assert venv.num_envs == 4 * 8
    venv.seed(0)
    obs = venv.reset()
    assert obs.shape == (32,) + venv.observation_space.shape and obs.dtype == np.float32
    assert not np.array_equal(obs[0], obs[8])  # scenes differ
    for _ in range(5):
        obs, rewards, dones, infos = venv.step(np.zeros((32, 3), dtype=np.float32))
    assert dones.all() and all(i["TimeLimit.truncated"] for i in infos)
    with pytest.raises(ValueError, match=r"shape \(32, 3\)"):
        venv.step(np.zeros((31, 3)))
    bad = np.zeros((32, 3))
    bad[5, 1] = np.nan
    with pytest.raises(ValueError, match="row 5"):
        venv.step(bad)
    norm = VecNormalize(venv)
    norm.reset()
    norm.step(np.zeros((32, 3)))


def test_ppo_collects_rollouts_and_updates_its_policy_on_the_vec_env_with_16_scenes():
    """Plumbing, not learning: four PPO rollouts over 16 × 8 rows go through autoresets (the
    monitor counts the finished episodes) and every update leaves the policy finite and moved."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    venv = escort_env.vector_env(num_scenes=16, scenario="spiral", max_cycles=30, record_metrics=False)
    venv.seed(0)
    model = PPO(
        "MlpPolicy",
        VecMonitor(venv),
        n_steps=16,
        batch_size=256,
        n_epochs=1,
        seed=0,
        device="cpu",
        stats_window_size=1000,
    )
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(total_timesteps=4 * 16 * 8 * 16)  # 4 rollouts of 16 steps × 128 rows
    assert model.num_timesteps == 8192
    assert len(model.ep_info_buffer) >= 16 * 8  # every scene finished at least one 30-step episode
    assert all(np.isfinite(e["r"]) and e["l"] <= 30 for e in model.ep_info_buffer)
    after = list(model.policy.parameters())
    assert all(torch.isfinite(p).all() for p in after)
    assert any(not torch.equal(a, b) for a, b in zip(before, after))


def test_restart_after_next_step_wastes_one_step_then_starts_a_fresh_episode():
    venv = escort_env.vector_env(num_scenes=3, scenario="spiral", max_cycles=6)
    venv.seed(2)
    venv.reset()
    A = venv.agents_per_scene
    venv.step(np.zeros((venv.num_envs, 3)))
    venv.restart_after_next_step(np.array([False, True, False]))
    obs, rewards, dones, infos = venv.step(np.zeros((venv.num_envs, 3)))
    assert venv.task.steps.tolist() == [2, 0, 2]  # scene 1 was reset at the end of the step
    assert not dones.any() and not any(infos)  # a wasted step: no done, no terminal infos
    assert (rewards[A : 2 * A] == 0).all() and (rewards[:A] != 0).all()
    np.testing.assert_array_equal(obs[A : 2 * A], venv.task.observe()[1])
    for k in range(6):  # the fresh episode runs its full length
        _, _, dones, _ = venv.step(np.zeros((venv.num_envs, 3)))
        assert dones[A : 2 * A].all() == (k == 5)
    with pytest.raises(ValueError, match=r"\(3,\) bool mask"):
        venv.restart_after_next_step(np.ones(4, dtype=bool))
