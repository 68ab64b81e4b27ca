"""EscortTorchRLEnv: TorchRL's spec checks, step-for-step equal to B separate PettingZoo
environments (autoresets included), a collector's batches, clear errors."""

from __future__ import annotations

import importlib
import sys

import numpy as np
import pytest

from tests.extras import need

need("torchrl")

import torch  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from escort_env import escort_v0  # noqa: E402
from escort_env.extras import MissingExtraError  # noqa: E402
from escort_env.fronts.torchrl import EscortTorchRLEnv  # noqa: E402


@pytest.mark.parametrize("options", [{}, {"hov_is_agent": True, "scenario": "static_obstacles"}])
def test_check_env_specs_passes(options):
    env = EscortTorchRLEnv(num_scenes=3, max_cycles=4, seed=0, **options)
    check_env_specs(env, break_when_any_done="both")  # 3 steps with, and across, a reset
    A = len(env.group_map["agents"])
    assert A == (9 if options else 8) and env.batch_size == (3,)
    td = env.reset()
    assert td["agents", "observation"].shape == (3, A, env.task.layout.size)
    assert td["state"].shape == (3,) + env.task.state_space.shape
    assert env.full_action_spec["agents", "action"].shape == (3, A, 3)
    assert (env.full_action_spec["agents", "action"].space.low == -1).all()


@pytest.mark.parametrize("scenario, overrides", [("spiral", ()), ("random", ("disturbances=realistic",))])
def test_equals_separate_parallel_envs_step_for_step(scenario, overrides):
    B, steps, cycles, seed = 3, 30, 12, 5  # short episodes: the partial-reset path is compared too
    env = EscortTorchRLEnv(B, scenario, cycles, overrides=list(overrides), record_metrics=True)
    env.set_seed(seed)
    singles = [
        escort_v0.parallel_env(scenario=scenario, max_cycles=cycles, overrides=list(overrides)) for _ in range(B)
    ]
    agents = singles[0].possible_agents
    assert env.group_map == {"agents": agents}

    def stacked(d):
        return np.stack([d[a] for a in agents])

    td = env.reset()
    for b, single in enumerate(singles):
        o, _ = single.reset(seed=seed + b)
        np.testing.assert_array_equal(td["agents", "observation"][b].numpy(), stacked(o))
        np.testing.assert_allclose(td["state"][b].numpy(), single.state(), rtol=1e-6)
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(steps):
        actions = rng.uniform(-1.2, 1.2, (B, len(agents), 3)).astype(np.float32)  # beyond ±1: both clip
        td["agents", "action"] = torch.from_numpy(actions)
        td, td_next = env.step_and_maybe_reset(td)
        nxt = td["next"]
        for b, single in enumerate(singles):
            o, r, te, tr, inf = single.step({a: actions[b, k] for k, a in enumerate(agents)})
            np.testing.assert_allclose(nxt["agents", "observation"][b].numpy(), stacked(o), rtol=1e-6, atol=1e-6)
            np.testing.assert_allclose(nxt["agents", "reward"][b, :, 0].numpy(), stacked(r), rtol=1e-6, atol=1e-6)
            done_b = te[agents[0]] or tr[agents[0]]
            assert bool(nxt["terminated"][b]) == te[agents[0]] and bool(nxt["truncated"][b]) == tr[agents[0]]
            assert bool(nxt["done"][b]) == done_b and nxt["agents", "done"][b].all() == done_b
            if done_b:
                ended += 1
                mine = [m for m in list(env.finished_episodes)[-B:] if m["scene"] == b][-1]
                np.testing.assert_equal({"scene": b, **inf[agents[0]]["episode_metrics"]}, mine)  # NaN == NaN
                o, _ = single.reset()  # autoreset: the next episode from the scene's own generator
                assert not td_next["done"][b]
            np.testing.assert_allclose(td_next["agents", "observation"][b].numpy(), stacked(o), rtol=1e-6, atol=1e-6)
        td = td_next
    assert ended >= B  # every scene went through at least one partial reset


def test_rollout_and_collector_restart_scenes_as_they_end():
    from torchrl.collectors import SyncDataCollector

    env = EscortTorchRLEnv(4, "spiral", max_cycles=5, seed=0)
    rollout = env.rollout(12, break_when_any_done=False)
    assert rollout.batch_size == (4, 12)
    assert rollout["next", "truncated"][:, [4, 9]].all() and rollout["next", "done"].sum() == 8
    assert torch.isfinite(rollout["next", "agents", "reward"]).all()
    collector = SyncDataCollector(
        lambda: EscortTorchRLEnv(4, "spiral", max_cycles=5, seed=1), None, frames_per_batch=48, total_frames=96
    )
    batches = list(collector)
    collector.shutdown()
    assert len(batches) == 2 and all(b.numel() == 48 for b in batches)
    assert batches[0]["next", "agents", "reward"].shape == (4, 12, 8, 1)
    assert batches[1]["next", "done"].any()


def test_bad_actions_give_clear_errors():
    env = EscortTorchRLEnv(2, "spiral", max_cycles=5)
    td = env.reset()
    td["agents", "action"] = torch.zeros(2, 8, 3)
    td["agents", "action"][1, 3, 2] = float("nan")
    with pytest.raises(ValueError, match=r"finite.*scene 1, agent 'escort_3', component 2"):
        env.step(td)
    td = env.reset()
    td.set(("agents", "action"), torch.zeros(2, 8, 2))
    with pytest.raises(ValueError, match=r"shape \(2, 8, 3\)"):
        env.step(td)
    with pytest.raises(ValueError, match="no \\('agents', 'action'\\)"):
        env.step(env.reset())
    with pytest.raises(ValueError, match="before reset"):
        EscortTorchRLEnv(1, "spiral").rand_step()
    with pytest.raises(ValueError, match="non-negative"):
        env.set_seed(-1)
    with pytest.raises(ValueError, match="unknown task option"):
        EscortTorchRLEnv(1, "spiral", no_such_option=1)


def test_a_missing_torchrl_names_the_extra(monkeypatch):
    for module in ("tensordict", "torchrl", "torchrl.envs", "torchrl.data"):
        monkeypatch.setitem(sys.modules, module, None)  # import of these now raises ModuleNotFoundError
    monkeypatch.delitem(sys.modules, "escort_env.fronts.torchrl")
    with pytest.raises(MissingExtraError, match=r"pip install 'escort-env\[torchrl\]'"):
        importlib.import_module("escort_env.fronts.torchrl")
