"""The RLlib front (``training.rllib_env``, ``training.rllib``): RLlib's known pitfalls, one test each,
the residual adapter against the residual VecEnv, and PPO on a local Ray with two env runners
(train, checkpoint, resume). Tiny settings: a few seconds per Ray build on a 2-core machine."""

from __future__ import annotations

import csv
import importlib
import math
import sys

import numpy as np
import pytest

from tests.extras import need

ray = need("ray")

from ray.rllib.env.env_context import EnvContext  # noqa: E402

from escort_env.fronts.parallel import EscortParallelEnv  # noqa: E402
from escort_env.fronts.residual import ResidualConfig, ResidualVecEnv  # noqa: E402
from training.rllib import (  # noqa: E402
    RLlibConfig,
    _reachable,
    build_config,
    checkpoints,
    rllib_throughput,
    train_rllib,
)
from training.rllib_env import BatchedEscortEnv, EscortRLlibEnv, RowAgents, make_venv  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore:.*Overriding environment rllib-multi-agent-env-v0")

TINY = {"max_cycles": 20, "train_batch_size": 80, "minibatch_size": 64, "num_epochs": 1, "net_arch": (16,)}


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield
    ray.shutdown()


def _zeros(env: EscortRLlibEnv) -> dict:
    return {a: np.zeros(3, np.float32) for a in env.agents}


# ---------------------------------------------------------------------------- the pitfalls
@pytest.mark.parametrize("mode", ["scratch", "residual"])
def test_spaces_come_from_possible_agents_and_the_hov_can_be_an_agent(mode):
    env = EscortRLlibEnv({"mode": mode, "max_cycles": 10, "hov_is_agent": True})
    assert env.agents == []  # before reset: RLlib's PettingZoo wrapper would build its spaces from this
    assert env.possible_agents[-1] == "hov" and len(env.possible_agents) == 9
    assert set(env.observation_spaces) == set(env.action_spaces) == set(env.possible_agents)
    for a in env.possible_agents:
        assert env.get_observation_space(a).dtype == np.float32
        assert env.get_action_space(a).shape == (3,)
    obs, _ = env.reset(seed=0)
    assert set(obs) == set(env.possible_agents)
    if mode == "residual":  # the agent-type flag that lets one shared policy tell the HOV apart
        assert obs["hov"][-1] == 1.0 and obs["escort_0"][-1] == 0.0


def test_resets_are_seeded_per_copy_and_reproducible():
    def episode_seeds(worker: int, seed: int | None, episodes: int = 3) -> list[int]:
        env = EscortRLlibEnv(EnvContext({"mode": "scratch", "max_cycles": 2}, worker_index=worker))
        env.reset(seed=seed)
        seeds = [env.episode_seed]
        for _ in range(episodes - 1):
            env.reset()  # RLlib resets every episode but the first without a seed
            seeds.append(env.episode_seed)
        return seeds

    assert episode_seeds(1, 7) == episode_seeds(1, 7)  # reproducible, the unseeded resets too
    # RLlib seeds sub-env i of runner w with seed + w + i: runner 1's env 1 and runner 2's env 0 get
    # the same seed, yet must not play the same episodes
    copies = [episode_seeds(w, 0 + w + i) for w, i in [(1, 0), (1, 1), (2, 0), (2, 1)]]
    assert len({s for c in copies for s in c}) == 12
    env = EscortRLlibEnv({"mode": "scratch", "max_cycles": 2})
    obs_a, _ = env.reset(seed=5)
    obs_b, _ = env.reset(seed=5)
    np.testing.assert_array_equal(obs_a["escort_3"], obs_b["escort_3"])


@pytest.mark.parametrize("mode", ["scratch", "residual"])
def test_every_step_returns_fresh_dicts_and_arrays(mode):
    env = EscortRLlibEnv({"mode": mode, "max_cycles": 30})
    obs0, infos0 = env.reset(seed=1)
    first = env.step(_zeros(env))
    kept = {a: o.copy() for a, o in first[0].items()}
    for d in first[1:]:
        d["__all__"] = True  # what RLlib does to the dicts an env returns
    for o in first[0].values():
        o[:] = np.nan  # and a connector may write into arrays
    second = env.step(_zeros(env))
    assert not second[2]["__all__"] and not second[3]["__all__"]
    assert all(np.isfinite(o).all() for o in second[0].values())
    for old, new in zip(first, second):
        assert old is not new
    arrays = list(second[0].values()) + list(obs0.values())
    assert not any(np.shares_memory(x, y) for k, x in enumerate(arrays) for y in arrays[k + 1 :])
    assert not np.array_equal(kept["escort_0"], second[0]["escort_0"])  # the scene moved on


@pytest.mark.parametrize("mode", ["scratch", "residual"])
def test_observations_are_float32_inside_their_space_through_a_whole_episode(mode):
    env = EscortRLlibEnv({"mode": mode, "max_cycles": 15})
    obs, _ = env.reset(seed=2)
    rng = np.random.default_rng(0)
    done, steps = False, 0
    while not done:
        for a, o in obs.items():
            assert o.dtype == np.float32 and env.observation_spaces[a].contains(o), a
        obs, rewards, terms, truncs, _ = env.step({a: rng.uniform(-1, 1, 3).astype(np.float32) for a in env.agents})
        assert all(isinstance(r, float) and math.isfinite(r) for r in rewards.values())
        done, steps = terms["__all__"] or truncs["__all__"], steps + 1
    assert truncs["__all__"] and not terms["__all__"] and env.agents == []
    assert steps == (15 if mode == "scratch" else 3)  # residual: 5 control ticks per decision

    class Float64(_Stub):
        def reset(self, seed=None, options=None):
            obs, infos = super().reset(seed)
            return {a: o.astype(np.float64) for a, o in obs.items()}, infos

    obs, _ = EscortRLlibEnv(inner=Float64()).reset(seed=0)
    assert all(o.dtype == np.float32 for o in obs.values())  # cast, not left for RLlib to reject
    wrong = Float64()
    wrong.reset = lambda seed=None, options=None: ({"a": np.zeros(5), "b": np.zeros(2)}, {})
    with pytest.raises(ValueError, match="outside its space"):
        EscortRLlibEnv(inner=wrong).reset(seed=0)


class _Stub:
    """A parallel-API env whose agent ``b`` terminates after 2 steps and ``a`` is truncated after 4."""

    possible_agents = ["a", "b"]

    def __init__(self) -> None:
        import gymnasium

        self.space = gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.agents: list[str] = []
        self.t = 0

    def observation_space(self, agent):
        return self.space

    def action_space(self, agent):
        return self.space

    def reset(self, seed=None, options=None):
        self.agents, self.t = list(self.possible_agents), 0
        return {a: np.zeros(2, np.float32) for a in self.agents}, {a: {} for a in self.agents}

    def step(self, actions):
        assert set(actions) == set(self.agents)
        self.t += 1
        live = list(self.agents)
        terms = {a: a == "b" and self.t == 2 for a in live}
        truncs = {a: a == "a" and self.t == 4 for a in live}
        self.agents = [a for a in live if not (terms[a] or truncs[a])]
        obs = {a: np.full(2, 0.1 * self.t, np.float32) for a in live}
        return obs, {a: 1.0 for a in live}, terms, truncs, {a: {} for a in live}


def test_agents_that_leave_early_get_nothing_more_and_all_is_set_at_the_end():
    env = EscortRLlibEnv(inner=_Stub())
    env.reset(seed=0)
    _, _, terms, truncs, _ = env.step({"a": [0, 0], "b": [0, 0]})
    assert terms == {"a": False, "b": False, "__all__": False} and not truncs["__all__"]
    obs, rewards, terms, truncs, _ = env.step({"a": [0, 0], "b": [0, 0]})
    assert terms["b"] and not terms["__all__"] and set(obs) == {"a", "b"}  # b's last observation
    assert env.agents == ["a"]
    with pytest.raises(ValueError, match="not live"):
        env.step({"a": [0, 0], "b": [0, 0]})
    obs, rewards, terms, truncs, _ = env.step({"a": [0, 0]})
    assert set(obs) == set(rewards) == {"a"} and not terms["__all__"]
    obs, rewards, terms, truncs, _ = env.step({"a": [0, 0]})
    assert truncs["a"] and truncs["__all__"] and not terms["__all__"] and env.agents == []
    with pytest.raises(ValueError, match="reset"):
        env.step({"a": [0, 0]})


# ---------------------------------------------------------------------------- the residual adapter
@pytest.mark.parametrize("hov", [False, True])
def test_residual_adapter_with_a_zero_policy_is_the_residual_env_with_a_zero_residual(hov):
    config = {"mode": "residual", "max_cycles": 40, "hov_is_agent": hov, "reward": {}, "max_edge_error": 20.0}
    env = EscortRLlibEnv({**config, "overrides": []})  # the residual env's defaults
    obs, _ = env.reset(seed=3)
    venv = ResidualVecEnv(ResidualConfig(num_scenes=1, max_cycles=40, hov_is_agent=hov))
    venv.seed(env.episode_seed)
    rows = venv.reset()
    names = env.possible_agents
    for _ in range(8):
        np.testing.assert_array_equal(np.stack([obs[a] for a in names]), rows)
        obs, rewards, terms, truncs, _ = env.step(_zeros(env))
        rows, venv_rewards, dones, infos = venv.step(np.zeros((venv.num_envs, 3)))
        np.testing.assert_allclose([rewards[a] for a in names], venv_rewards, rtol=1e-6)
    assert truncs["__all__"] and dones.all()
    np.testing.assert_array_equal(np.stack([obs[a] for a in names]), [i["terminal_observation"] for i in infos])


def test_scratch_adapter_equals_the_pettingzoo_env_it_stands_for():
    env = EscortRLlibEnv({"mode": "scratch", "max_cycles": 10, "reward": {}, "max_edge_error": 20.0, "overrides": []})
    wrapped = EscortRLlibEnv(inner=EscortParallelEnv("spiral", max_cycles=10))
    a, _ = env.reset(seed=4)
    b, _ = wrapped.reset(seed=4)
    rng = np.random.default_rng(1)
    for _ in range(10):
        for k in a:
            np.testing.assert_array_equal(a[k], b[k])
        actions = {k: rng.uniform(-1, 1, 3).astype(np.float32) for k in env.agents}
        a, ra, ta, ua, _ = env.step(actions)
        b, rb, tb, ub, _ = wrapped.step(actions)
        assert ra == pytest.approx(rb, rel=1e-6) and ta == tb and ua == ub


@pytest.mark.parametrize("mode", ["scratch", "residual"])
def test_batched_copies_are_single_scenes_and_restart_as_rllib_expects(mode):
    config = {"mode": mode, "max_cycles": 10, "reward": {}, "max_edge_error": 20.0}
    vec = BatchedEscortEnv(config, 3, worker_index=1)
    obs, _ = vec.reset(seed=5)
    assert len(obs) == vec.num_envs == 3 and len(set(vec.scene_seeds)) == 3
    singles = [RowAgents(make_venv(config, 1)) for _ in range(3)]
    for i, single in enumerate(singles):  # copy i is the scene a single env reset with its seed plays
        first, _ = single.reset(seed=vec.scene_seeds[i])
        for a in vec.agents:
            np.testing.assert_array_equal(obs[i][a], first[a])
    rng = np.random.default_rng(2)
    for _ in range(10 if mode == "scratch" else 2):
        actions = [{a: rng.uniform(-1, 1, 3).astype(np.float32) for a in vec.agents} for _ in range(3)]
        obs, rewards, terms, truncs, _ = vec.step(actions)
        for i, single in enumerate(singles):
            o, r, te, tr, _ = single.step(actions[i])
            for a in vec.agents:
                np.testing.assert_allclose(obs[i][a], o[a], rtol=1e-6, atol=1e-6)
            assert rewards[i] == pytest.approx(r, rel=1e-6) and terms[i]["__all__"] is False
    assert all(t["__all__"] and t["escort_0"] for t in truncs)  # max_cycles: truncated, every agent
    obs, rewards, terms, truncs, _ = vec.step([{}, {}, {}])  # RLlib sends no actions to finished copies
    assert all(r == {a: 0.0 for a in vec.agents} and not t["__all__"] for r, t in zip(rewards, terms))
    assert all(o[a].dtype == np.float32 and vec.single_observation_spaces[a].contains(o[a]) for o in obs for a in o)
    # the restart step is wasted, then the scenes are reset: the next episodes start from a reset
    # state and run their full max_cycles (not one decision fewer)
    assert (vec.venv.task.steps == 0).all()
    ticks = 1 if mode == "scratch" else config.get("decision_period", 5)
    decisions = -(-10 // ticks)
    for k in range(decisions):
        actions = [{a: rng.uniform(-1, 1, 3).astype(np.float32) for a in vec.agents} for _ in range(3)]
        obs, rewards, terms, truncs, _ = vec.step(actions)
        assert all(t["__all__"] == (k == decisions - 1) for t in truncs)
    again = BatchedEscortEnv(config, 3, worker_index=1)
    again.reset(seed=5)
    other = BatchedEscortEnv(config, 3, worker_index=2)
    other.reset(seed=5)
    assert again.scene_seeds == vec.scene_seeds and not set(other.scene_seeds) & set(vec.scene_seeds)


# ---------------------------------------------------------------------------- PPO on a local Ray
def test_ppo_with_two_env_runners_trains_checkpoints_and_resumes(local_ray, tmp_path):
    cfg = RLlibConfig(
        mode="scratch",
        iterations=2,
        num_env_runners=2,
        envs_per_runner=2,
        checkpoint_every=1,
        out=str(tmp_path),
        **TINY,
    )  # two copies per runner: one batched simulator each (BatchedEnvRunner)
    last = train_rllib(cfg, verbose=False)
    assert last["iteration"] == 2 and math.isfinite(last["episode_return_mean"])
    assert last["env_steps"] >= 2 * 80 and last["agent_steps"] == 8 * last["env_steps"]
    assert [p.name for p in checkpoints(tmp_path)] == ["iteration_000001", "iteration_000002"]
    with pytest.raises(ValueError, match="not empty"):
        train_rllib(cfg, verbose=False)
    again = train_rllib(RLlibConfig(**{**cfg.to_json(), "iterations": 3}), resume=True, verbose=False)
    assert again["iteration"] == 3 and again["env_steps"] > last["env_steps"]  # RLlib's counters restored
    with (tmp_path / "progress.csv").open() as f:
        assert [int(r["iteration"]) for r in csv.DictReader(f)] == [1, 2, 3]
    assert [p.name for p in checkpoints(tmp_path)] == ["iteration_000002", "iteration_000003"]


def test_env_runner_copies_play_distinct_reproducible_episodes(local_ray):
    cfg = RLlibConfig(mode="scratch", seed=11, num_env_runners=2, envs_per_runner=2, batched=False, out="", **TINY)
    algo = build_config(cfg).build_algo()
    try:
        got = algo.env_runner_group.foreach_env_runner(
            lambda r: (r.sample(num_timesteps=2), (r.worker_index, [e.unwrapped.episode_seed for e in r.env.envs]))[1],
            local_env_runner=False,
        )
    finally:
        algo.stop()
    seeds = [s for _, copies in got for s in copies]
    assert len(seeds) == 4 and len(set(seeds)) == 4
    for worker, copies in got:  # each copy's first episode is a function of (seed, runner, copy) alone
        for i, s in enumerate(copies):
            env = EscortRLlibEnv(EnvContext(cfg.env_config(), worker_index=worker))
            env.reset(seed=11 + worker + i)
            assert env.episode_seed == s


def test_one_residual_iteration_with_the_hov_as_an_agent_on_the_driver(local_ray, tmp_path):
    cfg = RLlibConfig(mode="residual", hov_is_agent=True, iterations=1, num_env_runners=0, out=str(tmp_path))
    cfg = RLlibConfig(**{**cfg.to_json(), **TINY, "train_batch_size": 16, "minibatch_size": 16, "envs_per_runner": 2})
    last = train_rllib(cfg, verbose=False)
    assert last["iteration"] == 1 and last["agent_steps"] == 9 * last["env_steps"]  # 8 escorts + the HOV
    rate = rllib_throughput(0, 1, seconds=0.5, mode="residual", max_cycles=20, net_arch=(16,))
    assert rate["env_steps"] > 0 and rate["control_steps_per_s"] == pytest.approx(5 * rate["env_steps_per_s"])


def test_clear_errors_for_bad_values(tmp_path):
    for bad, match in [
        ({"num_env_runners": -1}, "num_env_runners"),
        ({"envs_per_runner": 0}, "envs_per_runner"),
        ({"mode": "imitation"}, "mode"),
        ({"scenario": "nowhere"}, "nowhere"),
        ({"overrides": ("sim.control_dt=-1",)}, "control_dt"),
        ({"reward": {"bogus": 1.0}}, "bogus"),
        ({"net_arch": ()}, "net_arch"),
        ({"minibatch_size": 500, "train_batch_size": 100}, "minibatch_size"),
    ]:
        with pytest.raises(ValueError, match=match):
            RLlibConfig(**bad)
    with pytest.raises(ValueError, match="no Ray cluster answers"):
        _reachable("127.0.0.1:1")  # at once, where ray.init would retry for minutes
    from escort_env.tools.cli import main

    assert main(["train", "--engine", "rllib", "--iterations", "0", "--out", str(tmp_path / "x")]) == 2
    assert main(["train", "--engine", "rllib", "--out", str(tmp_path / "none"), "--resume"]) == 2


def test_a_missing_ray_names_the_extra_to_install(monkeypatch, capsys, tmp_path):
    from escort_env.extras import MissingExtraError

    for name in ("ray", "ray.rllib"):
        monkeypatch.setitem(sys.modules, name, None)  # what `import ray` does where it is not installed
    import training

    for name in ("rllib", "rllib_env", "train"):
        if hasattr(training, name):  # a fresh import rebinds the package's attribute: put the old one back after
            monkeypatch.setattr(training, name, getattr(training, name))
        monkeypatch.delitem(sys.modules, f"training.{name}", raising=False)
    with pytest.raises(MissingExtraError, match=r"pip install 'escort-env\[rllib\]'"):
        importlib.import_module("training.rllib_env")
    from escort_env.tools.cli import main

    # the CLI imports the SB3 trainer afresh (it never needs Ray), which hands --engine rllib on
    assert main(["train", "--engine", "rllib", "--out", str(tmp_path)]) == 2
    assert "escort-env[rllib]" in capsys.readouterr().err
    assert "ray" not in vars(sys.modules["training.train"])
