"""One description of a training environment (``training.envs.EnvOptions``): an SB3 run and an RLlib
run given the same options train on the same environment, stepped alike; every default is written
once; the old names of renamed options still work, with a warning."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from escort_env.fronts.residual import ResidualConfig, ResidualOptions, ResidualVecEnv
from tests.extras import need
from training.config import TrainConfig
from training.envs import EnvOptions, make_venv

OPTIONS = {
    "residual": {
        "mode": "residual",
        "overrides": ("disturbances=harsh",),
        "episode_seconds": 0.4,
        "hov_is_agent": True,
        "residual_form": "gain",
        "hov_gain_bound": 0.5,
        "residual_bound": 0.5,
        "message_ages": True,
        "residual_gate": 0.02,
        "history": 2,
        "decision_period": 3,
        "reward": {"escort": 1.5, "tracking": 3.0},
        "max_edge_error": 0.3,
    },
    "scratch": {
        "mode": "scratch",
        "scenario": "static_obstacles",
        "episode_seconds": 0.3,
        "hov_is_agent": True,
        "reward": {"escort": 0.5},
        "terminate_on_contact": False,
    },
}


@pytest.mark.parametrize("mode", sorted(OPTIONS))
def test_an_sb3_and_an_rllib_environment_of_the_same_options_step_alike(mode):
    """``make_venv`` of a ``TrainConfig`` and ``EscortRLlibEnv`` of an ``RLlibConfig`` with the same
    environment options: the same observations, rewards and episode ends under the same actions,
    bit for bit, over a whole episode and into the next."""
    need("ray")
    from training.rllib import RLlibConfig
    from training.rllib_env import EscortRLlibEnv

    options = OPTIONS[mode]
    sb3 = make_venv(TrainConfig(**options, num_scenes=1), 1)
    rllib = EscortRLlibEnv(RLlibConfig(**options, num_env_runners=0).env_config())
    agents = rllib.possible_agents
    assert len(agents) == sb3.num_envs and agents[-1] == "hov"  # the escorts and the HOV
    rng = np.random.default_rng(0)
    ends = 0
    for episode in range(2):
        obs, _ = rllib.reset(seed=episode)
        sb3.seed(rllib.episode_seed)
        rows = sb3.reset()
        np.testing.assert_array_equal(np.stack([obs[a] for a in agents]), rows.astype(np.float32))
        done = False
        while not done:
            actions = rng.uniform(-1, 1, (len(agents), 3))
            obs, rewards, terms, truncs, _ = rllib.step(dict(zip(agents, actions)))
            rows, sb3_rewards, dones, infos = sb3.step(actions)
            done = bool(terms["__all__"] or truncs["__all__"])
            assert done == bool(dones.all()) and dones.all() == dones.any()
            if done:
                rows = np.stack([info["terminal_observation"] for info in infos])
                ends += 1
            np.testing.assert_array_equal(np.stack([obs[a] for a in agents]), rows.astype(np.float32))
            np.testing.assert_array_equal([rewards[a] for a in agents], sb3_rewards)
    assert ends == 2


def test_every_default_of_a_training_environment_is_written_once():
    """``TrainConfig`` and ``RLlibConfig`` take the environment's fields, and their defaults, from
    ``EnvOptions``; ``ResidualConfig`` takes the residual's from ``ResidualOptions``: neither
    redeclares one."""
    need("ray")
    from training.rllib import RLlibConfig

    env = {f.name for f in dataclasses.fields(EnvOptions)}
    residual = {f.name for f in dataclasses.fields(ResidualOptions)}
    for cls, base, names in ((TrainConfig, EnvOptions, env), (RLlibConfig, EnvOptions, env)):
        assert issubclass(cls, base)
        assert not names & set(cls.__dict__.get("__annotations__", {})), cls
    assert issubclass(ResidualConfig, ResidualOptions)
    assert not residual & set(ResidualConfig.__dict__.get("__annotations__", {}))
    assert TrainConfig().env_options() == RLlibConfig().env_options() == EnvOptions()


def test_a_residual_environment_takes_its_task_once():
    """A ready spec and a second description of the task in the config is an error, not one of them
    silently ignored."""
    from escort_env.task.spec import EscortSpec

    spec = EscortSpec.make("spiral", max_cycles=5)
    ResidualVecEnv(ResidualConfig(num_scenes=1), spec=spec)
    with pytest.raises(ValueError, match="either as a spec or as ResidualConfig fields.*scenario"):
        ResidualVecEnv(ResidualConfig(num_scenes=1, scenario="static_obstacles"), spec=spec)


def test_the_old_names_of_the_hov_as_an_agent_still_work_with_a_warning(tmp_path):
    from baselines import make_expert
    from escort_env.task.spec import EscortSpec

    with pytest.warns(DeprecationWarning, match="'hov_residual' is now called 'hov_is_agent'"):
        assert TrainConfig(hov_residual=True).hov_is_agent
    with pytest.warns(DeprecationWarning, match="'target_is_agent' is now called 'hov_is_agent'"):
        spec = EscortSpec.make("spiral", target_is_agent=True)
    assert spec.hov_is_agent and spec.agents[-1] == "hov"
    with pytest.warns(DeprecationWarning):
        assert spec.target_is_agent
    with pytest.warns(DeprecationWarning, match="'control_target'"):
        assert make_expert(spec, 1, control_target=False).hov_is_agent is False
    with pytest.warns(DeprecationWarning, match="'hov_residual'"):
        assert ResidualConfig(hov_residual=True).hov_is_agent
    with pytest.raises(TypeError, match="one keyword"):
        TrainConfig(hov_residual=True, hov_is_agent=True)
    saved = {**TrainConfig().to_json(), "hov_residual": True}
    del saved["hov_is_agent"]
    (tmp_path / "config.json").write_text(json.dumps(saved))  # a run saved before the rename
    with pytest.warns(DeprecationWarning):
        assert TrainConfig.from_json(json.loads((tmp_path / "config.json").read_text())).hov_is_agent
    with pytest.warns(DeprecationWarning):
        assert EnvOptions.from_config({"target_is_agent": True}).hov_is_agent


def test_environment_options_are_checked_with_a_clear_error():
    with pytest.raises(ValueError, match="EnvOptions.mode must be one of"):
        EnvOptions(mode="sideways")
    with pytest.raises(ValueError, match="TrainConfig.residual_gate must be 0 outside mode='residual'"):
        TrainConfig(mode="scratch", residual_gate=0.1)
    with pytest.raises(ValueError, match="unknown EnvOptions keys \\['speed'\\]"):
        EnvOptions.from_config({"speed": 3})
    with pytest.raises(ValueError, match="make_venv builds from EnvOptions"):
        make_venv({"mode": "residual"}, 1)
