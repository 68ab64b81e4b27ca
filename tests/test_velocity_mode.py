"""The velocity action mode: an action is a hand velocity, held for a decision and tracked by
each vehicle's own loop (``core.control.velocity_loop``)."""

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from escort_env import escort_v0
from escort_env.fronts.residual import ResidualVecEnv
from escort_env.fronts.vector import EscortVecEnv
from escort_env.task.escort_task import EscortTask
from escort_env.task.spec import EscortSpec


def _task(scenes=2, **options):
    spec = EscortSpec.make("spiral", max_cycles=600, action_mode="velocity", terminate_on_contact=False, **options)
    task = EscortTask(spec, scenes)
    task.reset(seed=3)
    return task


def test_each_hand_point_follows_its_held_velocity_command():
    task = _task()
    B, A = task.num_scenes, task.num_agents
    rng = np.random.default_rng(0)
    action = rng.uniform(-0.5, 0.5, (B, A, 3))
    for _ in range(60):  # 6 s of one command (the vehicles turn first), nominal plant, exact sensors
        task.step(action, observe=False)
    velocity = task.world.sim.hand_velocity[:, task.vehicles]
    np.testing.assert_allclose(velocity, task.spec.max_speed * action, atol=0.01)
    assert int(task.steps[0]) == 60 * task.spec.decision_period


def test_zero_actions_bring_every_escort_to_rest_and_rewards_sum_over_the_decision():
    task = _task(decision_period=5)
    zero = np.zeros((task.num_scenes, task.num_agents, 3))
    for _ in range(120):  # 6 s
        r = task.step(zero)
    assert np.abs(task.world.sim.hand_velocity[:, task.vehicles]).max() < 0.01
    # a held command is the same command every tick: one decision's reward is its ticks' sum
    single = _task(decision_period=1)
    rewards = [single.step(zero).reward for _ in range(600)]
    np.testing.assert_allclose(r.reward, np.sum(rewards[-5:], axis=0), rtol=1e-9)
    np.testing.assert_array_equal(single.world.sim.hand_position, task.world.sim.hand_position)


def test_an_episode_that_ends_within_a_decision_stops_collecting_reward_and_reports_its_tick():
    spec = EscortSpec.make("spiral", max_cycles=25, action_mode="velocity", decision_period=10)
    task = EscortTask(spec, 2)
    task.reset(seed=1)
    zero = np.zeros((2, task.num_agents, 3))
    results = [task.step(zero) for _ in range(3)]  # ticks 10, 20, 30: truncated at 25
    assert not results[1].truncated.any() and results[2].truncated.all()


def test_the_pettingzoo_and_vector_fronts_pass_their_checks_in_velocity_mode():
    env = escort_v0.parallel_env(scenario="spiral", max_cycles=200, action_mode="velocity")
    parallel_api_test(env, num_cycles=15)
    venv = EscortVecEnv(num_scenes=2, scenario="spiral", max_cycles=100, action_mode="velocity")
    venv.seed(0)
    obs = venv.reset()
    obs, rewards, dones, _ = venv.step(np.zeros((venv.num_envs, 3)))
    assert obs.shape[0] == rewards.shape[0] == venv.num_envs and np.all(np.isfinite(rewards))


@pytest.mark.parametrize(
    "options, match",
    [
        ({"action_mode": "thrust"}, "action_mode"),
        ({"action_mode": "velocity", "decision_period": 0}, "decision_period"),
        ({"action_mode": "velocity", "max_speed": -1.0}, "max_speed"),
        ({"action_mode": "velocity", "velocity_gain": float("nan")}, "velocity_gain"),
    ],
)
def test_bad_velocity_options_are_refused_by_name(options, match):
    with pytest.raises(ValueError, match=match):
        EscortSpec.make("spiral", **options)


def test_the_residual_environment_needs_force_mode():
    with pytest.raises(ValueError, match="action_mode"):
        ResidualVecEnv(spec=EscortSpec.make("spiral", max_cycles=50, action_mode="velocity"), num_scenes=1)


def test_torchrl_and_benchmarl_take_the_velocity_mode():
    from tests.extras import need

    need("torchrl")
    from torchrl.envs.utils import check_env_specs

    from escort_env.fronts.torchrl import EscortTorchRLEnv

    env = EscortTorchRLEnv(num_scenes=2, max_cycles=40, seed=0, action_mode="velocity", decision_period=10)
    check_env_specs(env, break_when_any_done="both")
    assert env.task.spec.max_steps == 4
    need("benchmarl")
    from escort_env.fronts.benchmarl import EscortBenchmarlTask

    config = {"max_cycles": 40, "overrides": [], "hov_is_agent": False, "action_mode": "velocity"}
    task = EscortBenchmarlTask.SPIRAL.get_task(config)
    made = task.get_env_fun(num_envs=2, continuous_actions=True, seed=0, device="cpu")()
    assert task.max_steps(made) == 4


def test_the_expert_in_velocity_mode_holds_the_formation_that_zero_actions_lose():
    from escort_env.policy import make_velocity_expert

    def rmse(act, **options):
        spec = EscortSpec.make("spiral", max_cycles=2000, action_mode="velocity", terminate_on_contact=False, **options)
        task = EscortTask(spec, 2)
        task.reset(seed=7)
        policy = make_velocity_expert(spec, 2)
        policy.reset()
        for _ in range(spec.max_steps):
            task.step(act(policy, task))
        return np.mean([m["formation_rmse_m"] for m in task.episode_metrics([0, 1])])

    expert = rmse(lambda policy, task: policy.act(task.expert_input()))
    zero = rmse(lambda policy, task: np.zeros((task.num_scenes, task.num_agents, 3)))
    assert expert < 0.1 and zero > 10 * expert, (expert, zero)
    # behind an acoustic link the same expert runs per receiver on its own view
    linked = rmse(lambda policy, task: policy.act(task.expert_input()), overrides=["disturbances.acoustic.delay=0.1"])
    assert np.isfinite(linked) and linked < 1.0


def test_random_velocity_commands_under_harsh_keep_everything_finite():
    spec = EscortSpec.make(
        "static_obstacles", ["disturbances=harsh"], max_cycles=1500, action_mode="velocity", terminate_on_contact=False
    )
    task = EscortTask(spec, 3)
    task.reset(seed=11)
    rng = np.random.default_rng(1)
    for _ in range(spec.max_steps):
        r = task.step(rng.choice([-1.0, 1.0], (3, task.num_agents, 3)))
        assert np.all(np.isfinite(r.observation)) and np.all(np.isfinite(r.reward))


def test_a_scratch_run_trains_and_evaluates_in_velocity_mode(tmp_path):
    pytest.importorskip("stable_baselines3")
    from training.envs import make_venv
    from training.train import TrainConfig, train

    cfg = TrainConfig(
        mode="scratch",
        action_mode="velocity",
        decision_period=10,
        num_scenes=1,
        episode_seconds=2.0,
        n_steps=16,
        batch_size=64,
        n_epochs=1,
        total_steps=256,
        eval_every=128,
        eval_seeds=(50,),
        eval_seconds=2.0,
        progress_bar=False,
        torch_threads=1,
        out=str(tmp_path / "run"),
    )
    venv = make_venv(cfg, 2)
    assert venv.task.spec.action_mode == "velocity" and venv.task.spec.decision_period == 10
    assert venv.task.spec.max_steps == 20  # 2 s in decisions of 0.1 s
    train(cfg)
    rows = (tmp_path / "run" / "evaluations.csv").read_text().splitlines()
    assert len(rows) >= 2 and (tmp_path / "run" / "final" / "model.zip").is_file()
    with pytest.raises(ValueError, match="action_mode"):
        TrainConfig(mode="residual", action_mode="velocity")
