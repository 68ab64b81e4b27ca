"""ResidualVecEnv: with a zero residual it is the expert; the residual is scaled, held and clipped."""

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import functools

from baselines import RGSAPFExpert, make_expert
from escort_env.fronts.residual import ResidualConfig, ResidualVecEnv
from escort_env.scenarios import make_scenario
from escort_env.tools.episode import run_scenario


def test_zero_residual_reproduces_the_expert_on_the_core():
    steps, period = 700, 5
    venv = ResidualVecEnv(ResidualConfig(num_scenes=2, scenario="seamount", decision_period=period, max_cycles=steps))
    venv.seed(3)
    venv.reset()
    infos = None
    for _ in range(steps // period):
        _, _, dones, infos = venv.step(np.zeros((venv.num_envs, 3)))
    assert dones.all()
    scenario = make_scenario("seamount").replace(duration=steps * 0.01)

    class Normalised(RGSAPFExpert):
        def act(self, obs):  # τ̄ rounded through the [-1, 1] scale, as in the environment
            return super().act(obs) / self.limits * self.limits

    core, _ = run_scenario(scenario, functools.partial(make_expert, policy_class=Normalised), [3, 4])
    for b in range(2):
        got = infos[b * venv.agents_per_scene]["episode_metrics"]
        for key in ("formation_rmse_m", "tracking_rmse_m", "collisions", "escort_path_length_m"):
            assert got[key] == pytest.approx(core[b][key], rel=1e-9, abs=1e-12), key


def test_residual_is_scaled_held_and_observations_carry_the_expert_action():
    venv = ResidualVecEnv(num_scenes=1, scenario="spiral", decision_period=4, residual_bound=0.1)
    venv.seed(0)
    obs = venv.reset()
    size = venv.task.layout.size
    assert obs.shape == (8, size + 3)
    assert np.all(np.abs(obs[:, size:]) <= 1.0)  # the expert's τ̄ as a fraction of the limits
    sent, experts = [], [obs[:, size:].reshape(1, 8, 3).astype(float)]
    step, expert_tau = venv.task.step, venv._expert_tau
    venv.task.step = lambda tau, **kw: (sent.append(tau.copy()), step(tau, **kw))[1]
    venv._expert_tau = lambda: (experts.append(expert_tau()), experts[-1])[1]
    action = np.zeros((8, 3))
    action[0] = [1.0, -1.0, 0.5]
    action[3] = [-0.4, 0.2, 0.0]
    venv.step(action)
    assert len(sent) == 4  # one decision = 4 control ticks, the expert recomputed at each
    for tick, tau in enumerate(sent):
        expected = np.clip(experts[tick] + 0.1 * action.reshape(1, 8, 3), -1.0, 1.0)
        np.testing.assert_allclose(tau, expected, atol=1e-6)  # float32 observation of tick 0's τ̄
    assert not np.allclose(sent[0], sent[-1])  # the expert's part changes, the residual is held
    with pytest.raises(ValueError, match=r"shape \(8, 3\)"):
        venv.step(np.zeros((7, 3)))
    with pytest.raises(ValueError, match="decision_period"):
        ResidualConfig(decision_period=0)
    with pytest.raises(ValueError, match="residual_bound"):
        ResidualConfig(residual_bound=2.0)


def test_ppo_collects_rollouts_and_updates_its_policy_on_the_residual_env():
    """What this checks is plumbing, not learning (that takes minutes: README, training): PPO's
    rollouts hold the residual env's observations, expert action included, and an update moves
    every layer of the policy to finite values."""
    import torch
    from stable_baselines3 import PPO

    venv = ResidualVecEnv(num_scenes=2, scenario="spiral", decision_period=5, record_metrics=False)
    venv.seed(0)
    model = PPO("MlpPolicy", venv, n_steps=8, batch_size=64, n_epochs=1, seed=0, device="cpu")
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(total_timesteps=2 * 8 * 16)
    assert model.num_timesteps == 256
    obs = model.rollout_buffer.observations  # (n_steps · rows, size): flattened by the update
    size = venv.task.layout.size
    assert obs.shape == (8 * 16, size + 3)
    assert np.all(np.abs(obs[..., size:]) <= 1.0) and np.any(obs[..., size:] != 0.0)  # the expert's τ̄
    after = list(model.policy.parameters())
    assert all(torch.isfinite(p).all() for p in after)
    assert any(not torch.equal(a, b) for a, b in zip(before, after))


def test_residual_penalty_prices_each_agents_own_action_per_tick_in_training_only():
    """−w·‖a‖² per control tick on each agent's own action, nothing else changed; evaluation
    environments (``make_venv(evaluation=True)``) leave it out; a negative weight is refused."""
    from training.envs import EnvOptions, make_venv

    period, w = 4, 0.05
    rewards = []
    for penalty in (0.0, w):
        venv = ResidualVecEnv(
            ResidualConfig(num_scenes=2, scenario="spiral", decision_period=period, residual_penalty=penalty)
        )
        venv.seed(5)
        venv.reset()
        action = np.zeros((venv.num_envs, 3))
        action[1] = [0.5, -0.2, 0.1]
        action[9] = [-1.0, 0.0, 0.3]
        rewards.append(venv.step(action)[1].astype(float))
    price = period * w * np.sum(action**2, axis=-1)
    np.testing.assert_allclose(rewards[0] - rewards[1], price, rtol=1e-5, atol=1e-5)
    assert price[1] > 0 and price[0] == 0
    evaluation = make_venv(EnvOptions(episode_seconds=1.0, residual_penalty=w), 1, evaluation=True)
    assert evaluation.config.residual_penalty == 0.0
    with pytest.raises(ValueError, match="residual_penalty"):
        ResidualConfig(residual_penalty=-1.0)


@pytest.mark.parametrize("history", [1, 3])
def test_observing_only_the_decision_ticks_changes_nothing(history):
    """The environment observes the task only at a decision's last tick (and where a scene ends),
    with one observation per row straight into the next window; every row, reward, done and
    terminal observation equals what observing every tick and copying gives, through episodes
    that end in the middle of a decision (13 ticks, 5 per decision) under the acoustic link."""
    from escort_env.task.escort_task import EscortTask

    def run(eager: bool):
        venv = ResidualVecEnv(
            ResidualConfig(
                num_scenes=3,
                scenario="spiral",
                decision_period=5,
                max_cycles=13,
                history=history,
                overrides=("disturbances=realistic",),
                message_ages=True,
            )
        )
        if eager:  # the old way: every tick observed, the rows copied into the window
            step = venv.task.step
            venv.task.step = lambda tau, **kw: step(tau, **{**kw, "observe": True})
            venv._observe_into_window = lambda: (venv.task.observe(), None)
        venv.seed(5)
        out = [venv.reset()]
        rng = np.random.default_rng(0)
        for _ in range(8):
            obs, rewards, dones, infos = venv.step(rng.uniform(-1, 1, (venv.num_envs, 3)))
            out += [obs.copy(), rewards, dones]
            out += [i["terminal_observation"] for i in infos if "terminal_observation" in i]
        return out, venv

    lazy, venv = run(False)
    eager, _ = run(True)
    assert isinstance(venv.task, EscortTask)
    assert len(lazy) == len(eager) and len(lazy) > 3 * 8 + 1  # some episodes ended
    for a, b in zip(lazy, eager):
        np.testing.assert_array_equal(a, b)
