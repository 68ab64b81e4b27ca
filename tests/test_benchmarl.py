"""The BenchMARL tasks: one per scenario, BenchMARL's experiment runs MAPPO and MASAC on them
(one short iteration each, CSV logs read back), bad configs and a missing extra fail clearly."""

from __future__ import annotations

import importlib
import math
import sys

import pytest

from tests.extras import need

need("benchmarl")

from escort_env.extras import MissingExtraError  # noqa: E402
from escort_env.fronts.benchmarl import EscortBenchmarlTask, learning_curve, run_benchmarl  # noqa: E402
from escort_env.scenarios import SCENARIOS  # noqa: E402

TINY = dict(num_envs=4, max_cycles=8, frames_per_batch=64, epochs=1, minibatch_size=32, num_cells=(16,))


def test_one_task_per_scenario_and_its_specs():
    assert {t.name.lower() for t in EscortBenchmarlTask} == set(SCENARIOS)
    task = EscortBenchmarlTask.STATIC_OBSTACLES.get_task({"max_cycles": 8, "overrides": [], "hov_is_agent": True})
    env = task.get_env_fun(num_envs=2, continuous_actions=True, seed=0, device="cpu")()
    assert env.batch_size == (2,) and task.max_steps(env) == 8
    assert task.group_map(env) == {"agents": [f"escort_{i}" for i in range(8)] + ["hov"]}
    assert task.observation_spec(env)["agents", "observation"].shape == (9, env.task.layout.size)
    assert set(task.observation_spec(env).keys()) == {"agents"}
    assert task.state_spec(env)["state"].shape == env.task.state_space.shape
    assert task.action_spec(env)["agents", "action"].shape == (9, 3)
    assert EscortBenchmarlTask.SPIRAL.get_from_yaml().config["max_cycles"] > 0


@pytest.mark.parametrize("algorithm", ["mappo", "ippo", "masac"])
def test_benchmarl_runs_an_iteration_on_an_escort_task(algorithm, tmp_path):
    folder = run_benchmarl(algorithm, "spiral", frames=64, seed=0, out=tmp_path, **TINY)
    curve = learning_curve(folder)
    assert curve["frames"] == [64.0]  # one iteration, its episodes (8 steps, 4 scenes, 2 each) ended and logged
    assert all(math.isfinite(r) for r in curve["reward"])


def test_bad_configs_fail_clearly(tmp_path):
    with pytest.raises(ValueError, match="unknown task option"):
        EscortBenchmarlTask.SPIRAL.get_task({"max_cycles": 8, "no_such_option": 1})
    with pytest.raises(ValueError, match="algorithm must be one of"):
        run_benchmarl("qmix", out=tmp_path, **TINY)
    with pytest.raises(ValueError, match="scenario must be one of"):
        run_benchmarl("mappo", "nowhere", out=tmp_path, **TINY)
    with pytest.raises(ValueError, match="continuous actions only"):
        EscortBenchmarlTask.SPIRAL.get_from_yaml().get_env_fun(1, False, 0, "cpu")


def test_a_missing_benchmarl_names_the_extra(monkeypatch):
    for module in ("benchmarl", "benchmarl.environments", "benchmarl.environments.common"):
        monkeypatch.setitem(sys.modules, module, None)
    monkeypatch.delitem(sys.modules, "escort_env.fronts.benchmarl")
    with pytest.raises(MissingExtraError, match=r"pip install 'escort-env\[benchmarl\]'"):
        importlib.import_module("escort_env.fronts.benchmarl")
