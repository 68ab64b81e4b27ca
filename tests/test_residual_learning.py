"""Residual learning's pieces: the zero-mean start, the critic burn-in, the HOV as a residual
agent on its autopilot, the observation window."""

import dataclasses

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from escort_env.fronts.residual import ResidualConfig, ResidualVecEnv
from training.envs import frozen_escorts
from training.models import actor_parameters, exploration_report, new_model
from training.train import TrainConfig, train


def _venv(**kw):
    cfg = dict(num_scenes=2, scenario="spiral", overrides=("disturbances=realistic",), max_cycles=200)
    config = ResidualConfig(**(cfg | kw))
    venv = ResidualVecEnv(config, escorts=frozen_escorts(config.escort_policy))
    venv.seed(11)
    return venv


def _roll(venv, act, decisions=12):
    venv.seed(11)  # SB3 reseeds the environment it is built on
    obs = venv.reset()
    for _ in range(decisions):
        obs, *_ = venv.step(act(obs))
    return venv.task.world.sim.hand_position.copy()


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_zero_initialised_residual_is_exactly_the_expert(algo):
    venv = _venv(hov_is_agent=True)
    model = new_model(TrainConfig(algo=algo, buffer_size=1000), venv)
    obs = np.random.default_rng(0).normal(size=(64,) + venv.observation_space.shape).astype(np.float32) * 5
    assert np.all(model.predict(obs, deterministic=True)[0] == 0.0)
    with_policy = _roll(venv, lambda o: model.predict(o, deterministic=True)[0])
    expert = _roll(_venv(hov_is_agent=True), lambda o: np.zeros((len(o), 3)))
    np.testing.assert_array_equal(with_policy, expert)
    # without zero_init the same model's mean is not zero: the test above is not vacuous
    other = new_model(TrainConfig(algo=algo, buffer_size=1000, zero_init=False), venv)
    assert np.abs(other.predict(obs, deterministic=True)[0]).max() > 1e-3


def test_hov_residual_with_zero_residual_is_the_plain_residual_env_and_acts_on_the_hov():
    plain = _roll(_venv(), lambda o: np.zeros((len(o), 3)))
    hov = _venv(hov_is_agent=True)
    assert hov.agents_per_scene == plain.shape[1]  # every vehicle is a row, the HOV last
    np.testing.assert_array_equal(_roll(hov, lambda o: np.zeros((len(o), 3))), plain)
    obs = hov.reset()
    assert np.all(obs.reshape(2, -1, obs.shape[-1])[:, :-1, -1] == 0)  # agent-type flag: escorts 0,
    assert np.all(obs.reshape(2, -1, obs.shape[-1])[:, -1, -1] == 1)  # the HOV 1

    def push_hov(o):
        a = np.zeros((len(o), 3))
        a[hov.agents_per_scene - 1 :: hov.agents_per_scene, 0] = 1.0  # full surge residual on the HOV
        return a

    moved = _roll(_venv(hov_is_agent=True), push_hov)
    assert np.abs(moved[:, -1] - plain[:, -1]).max() > 1e-3


def test_gain_form_with_zero_action_is_the_expert_and_the_hov_acts_through_its_waypoint_gain():
    plain = _roll(_venv(), lambda o: np.zeros((len(o), 3)))
    gain = _venv(hov_is_agent=True, residual_form="gain")
    np.testing.assert_array_equal(_roll(gain, lambda o: np.zeros((len(o), 3))), plain)
    expert_tau = np.array([[[0.5, -0.2, 0.1]] * gain.agents_per_scene])
    action = np.full((1, gain.agents_per_scene, 3), 0.25)  # already scaled: gain 1.25
    command = gain._command(expert_tau, action)
    np.testing.assert_allclose(command[:, :-1], 1.25 * expert_tau[:, :-1])  # escorts: the scaled law
    np.testing.assert_array_equal(command[:, -1], 0.0)  # the HOV: no torque residual

    A = gain.agents_per_scene

    def raise_hov_gain(o):
        a = np.zeros((len(o), 3))
        a[A - 1 :: A, 0] = 1.0  # k_t × (1 + residual_bound)
        return a

    moved = _venv(hov_is_agent=True, residual_form="gain")
    rolled = _roll(moved, raise_hov_gain)
    np.testing.assert_allclose(moved.task.world.waypoint_gain, 1.0 + moved.config.residual_bound)
    assert np.abs(rolled[:, -1] - plain[:, -1]).max() > 1e-3  # the HOV's path changed
    moved.reset()
    np.testing.assert_array_equal(moved.task.world.waypoint_gain, 1.0)  # a new episode: the scenario's k_t
    # the HOV's lever with a bound of its own: k_t × (1 + hov_gain_bound), the escorts' bound kept
    own = _venv(hov_is_agent=True, residual_form="gain", hov_gain_bound=1.0)
    _roll(own, raise_hov_gain, decisions=2)
    np.testing.assert_allclose(own.task.world.waypoint_gain, 2.0)
    assert own.config.residual_bound == moved.config.residual_bound
    with pytest.raises(ValueError, match="hov_gain_bound"):
        ResidualConfig(hov_gain_bound=1.5)


def test_observation_window_shifts_and_restarts_with_the_episode():
    venv = _venv(history=3, max_cycles=20)
    single = _venv().observation_space.shape[0]
    assert venv.observation_space.shape == (3 * single,)
    first = venv.reset().reshape(venv.num_envs, 3, single)
    np.testing.assert_array_equal(first[:, 0], first[:, 2])  # filled with the first observation
    second = venv.step(np.zeros((venv.num_envs, 3)))[0].reshape(venv.num_envs, 3, single)
    np.testing.assert_array_equal(second[:, 1], first[:, 2])  # shifted by one decision
    np.testing.assert_array_equal(second[:, 0], first[:, 2])
    for _ in range(3):  # 20 ticks = 4 decisions of 5: the episode ends, the scenes restart
        obs, _, dones, infos = venv.step(np.zeros((venv.num_envs, 3)))
    assert dones.all()
    restarted = obs.reshape(venv.num_envs, 3, single)
    np.testing.assert_array_equal(restarted[:, 0], restarted[:, 2])
    terminal = infos[0]["terminal_observation"].reshape(3, single)
    assert not np.array_equal(terminal[0], terminal[2])  # the ended episode's own window
    with pytest.raises(ValueError, match="history"):
        ResidualConfig(history=0)


def test_critic_burn_in_freezes_the_actor_and_only_the_actor(tmp_path):
    cfg = TrainConfig(
        num_scenes=2,
        episode_seconds=1.0,
        total_steps=2 * 8 * 16 * 2,
        n_steps=16,
        batch_size=64,
        n_epochs=2,
        eval_every=0,
        checkpoint_every=0,
        critic_burn_in=10**6,
        progress_bar=False,
        out=str(tmp_path / "run"),
    )
    from training.runs import load_policy

    train(cfg)
    model, _ = load_policy(tmp_path / "run" / "final")
    fresh = new_model(cfg, _venv(max_cycles=100, num_scenes=2, overrides=("disturbances=realistic",)))
    for before, after in zip(actor_parameters(fresh), actor_parameters(model)):
        np.testing.assert_array_equal(after.detach().numpy(), before.detach().numpy())
    value_before = [p.detach().numpy().copy() for p in fresh.policy.value_net.parameters()]
    value_after = [p.detach().numpy() for p in model.policy.value_net.parameters()]
    assert any(not np.array_equal(a, b) for a, b in zip(value_before, value_after))


def test_exploration_is_reported_as_fractions_of_the_limits():
    text = exploration_report(TrainConfig(residual_bound=0.2, log_std_init=np.log(0.5)))
    assert "0.200 of the actuator limits" in text and "0.100 of the limits" in text
    gain = exploration_report(TrainConfig(residual_form="gain", residual_bound=0.6, log_std_init=np.log(0.5)))
    assert "scaled by 1 ± 0.600" in gain and "0.300 of the expert's gain" in gain


def test_hov_tracking_term_is_the_hov_agent_s_alone():
    venv = _venv(hov_is_agent=True)
    venv.reset()
    terms = {}
    original = venv.task.step

    def step(*args, **kw):
        result = original(*args, **kw)
        terms["tracking"] = result.reward_terms["tracking"].copy()
        terms["reward"] = result.reward.copy()
        return result

    venv.task.step = step
    venv.config = dataclasses.replace(venv.config, decision_period=1)  # one tick: one set of terms
    _, rewards, _, _ = venv.step(np.zeros((venv.num_envs, 3)))
    rewards = rewards.reshape(2, -1)
    assert np.all(terms["tracking"] < 0)  # the HOV is off its reference: the term is live
    np.testing.assert_allclose(rewards[:, :-1], (terms["reward"] - terms["tracking"])[:, :-1], rtol=1e-6)
    np.testing.assert_allclose(rewards[:, -1], terms["reward"][:, -1], rtol=1e-6)


def test_mixture_trains_across_presets_with_distinct_seeds():
    from escort_env.fronts.mixture import MixtureVecEnv, parse_mixture

    parts = [_venv(overrides=(f"disturbances={p}",)) for p in ("mild", "harsh")]
    mix = MixtureVecEnv(parts)
    assert mix.num_envs == sum(p.num_envs for p in parts)
    seeds = mix.seed(5)
    assert len(set(seeds[:: parts[0].agents_per_scene])) == 4  # four scenes, four seeds
    obs = mix.reset()
    assert obs.shape == (mix.num_envs,) + parts[0].observation_space.shape
    actions = np.zeros((mix.num_envs, 3))
    actions[: parts[0].num_envs] = 0.5  # the first part's rows only
    obs, rewards, dones, infos = mix.step(actions)
    assert len(infos) == mix.num_envs and rewards.shape == (mix.num_envs,)
    with pytest.raises(ValueError, match="SCENARIO:PRESET"):
        parse_mixture(["spiral:nonsense"])
    with pytest.raises(ValueError, match="same spaces"):
        MixtureVecEnv([_venv(), _venv(history=2)])


def test_part_rewards_scale_each_mixture_part_by_its_own_returns():
    """``part_rewards``: each part wrapped in its own reward-only VecNormalize (observations
    untouched), whose scale follows that part's returns alone; refused without a mixture."""
    from stable_baselines3.common.vec_env import VecNormalize

    from training.config import TrainConfig
    from training.train import _train_venv

    cfg = TrainConfig(
        mixture=("spiral:none", "spiral:harsh"), part_rewards=True, num_scenes=2, episode_seconds=2.0, message_ages=True
    )
    venv = _train_venv(cfg).venv  # inside the VecMonitor
    assert all(isinstance(p, VecNormalize) and p.norm_reward and not p.norm_obs for p in venv.parts)
    venv.seed(0)
    first = venv.reset()
    assert np.array_equal(first[: venv.parts[0].num_envs], venv.parts[0].venv._last_rows)  # obs as they are
    for _ in range(3):
        venv.step(np.full((venv.num_envs, 3), 0.5))
    calm, rough = (p.ret_rms.var for p in venv.parts)
    assert calm != rough  # each part's own statistics
    with pytest.raises(ValueError, match="part_rewards"):
        TrainConfig(part_rewards=True)


def test_state_dependent_exploration_is_passed_to_the_algorithm():
    venv = _venv()
    for algo in ("ppo", "sac"):
        model = new_model(TrainConfig(algo=algo, use_sde=True, sde_sample_freq=20, buffer_size=1000), venv)
        assert model.use_sde and model.sde_sample_freq == 20
        obs = np.random.default_rng(1).normal(size=(16,) + venv.observation_space.shape).astype(np.float32)
        assert np.all(model.predict(obs, deterministic=True)[0] == 0.0)  # zero-initialised there too


def test_message_ages_are_each_agents_view_of_the_link_in_seconds():
    plain = _venv(max_cycles=40)
    venv = _venv(max_cycles=40, message_ages=True, overrides=("disturbances=harsh",))
    n = venv.task.world.sim.num_vehicles
    assert venv.observation_space.shape[0] == plain.observation_space.shape[0] + n - 1
    obs = venv.reset()
    for _ in range(4):  # 20 ticks behind the harsh link (0.5 s delay, 30 % lost)
        obs, *_ = venv.step(np.zeros((venv.num_envs, 3)))
    world = venv.task.world
    dt = world.control_dt
    ages = obs.reshape(venv.num_scenes, venv.agents_per_scene, -1)[..., -(n - 1) :]
    for a, i in enumerate(venv.task.vehicles):
        others = [j for j in range(n) if j != i]
        np.testing.assert_allclose(ages[:, a], (world.received.age[:, i, others] * dt).astype(np.float32))
    assert (ages > 0).all()  # every message is late behind the link
    # without an acoustic link every message is fresh: zeros
    fresh = _venv(max_cycles=40, message_ages=True, overrides=())
    assert fresh.task.world.received is None
    np.testing.assert_array_equal(fresh.reset()[:, -(n - 1) :], 0.0)


def test_navigation_state_is_each_agents_own_filter_sigma_and_last_fix_innovation():
    plain = _venv(max_cycles=400)
    venv = _venv(max_cycles=400, navigation_state=True, message_ages=True)
    n = venv.task.world.sim.num_vehicles
    assert venv.observation_space.shape[0] == plain.observation_space.shape[0] + n - 1 + 4
    obs = venv.reset()
    state = obs.reshape(venv.num_scenes, venv.agents_per_scene, -1)[..., -4:]
    np.testing.assert_array_equal(state[..., 1:], 0.0)  # no fix has been compared yet
    for _ in range(30):  # 1.5 s: every vehicle has had a fix under realistic (one a second)
        obs, *_ = venv.step(np.zeros((venv.num_envs, 3)))
    nav = venv.task.world.navigation
    state = obs.reshape(venv.num_scenes, venv.agents_per_scene, -1)[..., -4:]
    vehicles = venv.task.vehicles
    np.testing.assert_allclose(state[..., 0], nav.position_std()[:, vehicles].astype(np.float32))
    np.testing.assert_allclose(state[..., 1:], nav.innovation[:, vehicles].astype(np.float32))
    assert np.all(state[..., 0] > 0) and np.all(np.abs(state[..., 1:]).max(axis=-1) > 0)
    # the innovation is what a fix found against the dead reckoning: of the fixes' own size
    assert 0.02 < float(np.sqrt(np.mean(state[..., 1:] ** 2))) < 0.5
    exact = _venv(max_cycles=40, navigation_state=True, overrides=())
    assert exact.task.world.navigation is None
    np.testing.assert_array_equal(exact.reset()[:, -4:], 0.0)


def test_message_ages_travel_from_the_training_config_to_its_environments():
    from training.envs import EnvOptions, make_venv

    cfg = TrainConfig(message_ages=True, residual_form="gain", episode_seconds=1.0)
    venv = make_venv(cfg, 1)
    assert venv.config.message_ages and venv.config.residual_form == "gain"
    assert make_venv(cfg, 1, evaluation=True).config.message_ages
    saved = EnvOptions.from_config({"mode": "residual"}, strict=False)  # a run from before the field
    assert saved.message_ages is False


@pytest.mark.parametrize("hov_policy", ["own", "constant"])
def test_hov_policy_gives_the_hov_and_the_escorts_weights_of_their_own(hov_policy):
    import torch
    from stable_baselines3.common.vec_env import VecNormalize

    from escort_env.fronts.residual import agent_type_column

    cfg = TrainConfig(
        hov_is_agent=True, hov_policy=hov_policy, residual_form="gain", net_arch=(), use_sde=False, batch_size=64
    )
    venv = _venv(hov_is_agent=True, residual_form="gain", history=2, message_ages=True)
    column = agent_type_column(venv)
    obs = venv.reset()
    A = venv.agents_per_scene
    np.testing.assert_array_equal(obs[:, column], np.tile([0.0] * (A - 1) + [1.0], venv.num_scenes))
    norm = VecNormalize(venv, norm_obs=True, norm_reward=False)
    assert agent_type_column(norm) == column
    model = new_model(cfg, norm)
    policy = model.policy
    D = obs.shape[1]
    hov = np.arange(venv.num_envs) % A == A - 1

    def mean(o):
        return policy.get_distribution(torch.as_tensor(norm.normalize_obs(o))).distribution.mean.clone()

    with torch.no_grad():
        policy.action_net.weight.normal_()
        before = mean(obs)
        policy.action_net.weight[:, D:] += 1.0  # the HOV's part only
        after = mean(obs)
        np.testing.assert_array_equal(after[~hov].numpy(), before[~hov].numpy())  # escorts untouched
        assert (after[hov] != before[hov]).all()
        other = venv.step(np.zeros((venv.num_envs, 3)))[0]  # another state
        moved = mean(other)
    if hov_policy == "constant":  # one action for the HOV whatever it observes
        np.testing.assert_allclose(moved[hov].numpy(), after[hov].numpy(), rtol=1e-6)
    else:
        assert not np.allclose(moved[hov].numpy(), after[hov].numpy())
    with pytest.raises(ValueError, match="needs the HOV as a residual agent"):
        TrainConfig(hov_policy=hov_policy)
    with pytest.raises(ValueError, match="hov_policy"):
        TrainConfig(hov_is_agent=True, hov_policy="separate")


def test_train_flags_with_a_none_default_parse_as_their_annotated_type():
    import argparse

    from training.train import add_arguments, config_from_args

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(
        ["--hov-gain-bound", "1.0", "--torch-threads", "2", "--hov-residual", "--escort-policy", "runs/x/best"]
    )
    cfg = config_from_args(args)
    assert cfg.hov_gain_bound == 1.0 and isinstance(cfg.hov_gain_bound, float)
    assert cfg.torch_threads == 2 and isinstance(cfg.torch_threads, int)
    assert cfg.escort_policy == "runs/x/best"


def test_frozen_escorts_act_as_their_own_policy_whatever_the_learner_sends():
    from training.evaluate import ESCORTS
    from training.frozen import FrozenPolicy

    shipped = str(ESCORTS)
    frozen = FrozenPolicy(shipped)
    opts = dict(
        residual_form="gain",
        residual_bound=frozen.config["residual_bound"],
        message_ages=True,
        overrides=("disturbances=harsh",),
        max_cycles=60,
    )
    alone = _venv(**opts)  # the shipped policy driving the escorts in its own environment
    beside = _venv(hov_is_agent=True, escort_policy=shipped, **opts)
    rng = np.random.default_rng(0)
    a, b = alone.reset(), beside.reset()
    A = beside.agents_per_scene
    for _ in range(6):
        noise = rng.uniform(-1, 1, (beside.num_envs, 3))
        noise[A - 1 :: A] = 0.0  # the HOV keeps its k_t; every escort row gets noise, ignored
        a, *_ = alone.step(frozen.act(a))
        b, *_ = beside.step(noise)
    np.testing.assert_array_equal(beside.task.world.sim.hand_position, alone.task.world.sim.hand_position)
    with pytest.raises(ValueError, match="needs hov_is_agent"):
        _venv(escort_policy=shipped, **opts)
    with pytest.raises(ValueError, match="message_ages"):
        _venv(hov_is_agent=True, escort_policy=shipped, **(opts | {"message_ages": False}))
