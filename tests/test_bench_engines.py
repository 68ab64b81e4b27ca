"""The engines' throughput table of ``escort-env bench`` runs and reports every engine (tiny sizes:
a smoke test of the report, not a timing)."""

from __future__ import annotations

import math

from escort_env.tools.bench_engines import bench_engines, format_engines
from tests.extras import need

need("torchrl")


def test_the_engines_table_has_every_engine_and_its_ratio():
    calls = []

    def fake_rllib(runners, per_runner, seconds, scenario):
        calls.append((runners, per_runner, scenario))
        return {"env_steps_per_s": 100.0, "agent_steps_per_s": 800.0}

    report = bench_engines(batch_sizes=(4,), steps=3, rllib_throughput=fake_rllib, rllib_runs=((0, 2), (2, 2)))
    at_4 = [r["engine"] for r in report["batched"] if r["num_scenes"] == 4]
    assert at_4 == ["sb3", "torchrl"] and calls == [(0, 2, "spiral"), (2, 2, "spiral")]
    assert [r["num_scenes"] for r in report["batched"]] == [2, 4, 4]  # SB3 also at RLlib's 2 scenes
    assert all(math.isfinite(r["scene_steps_per_s"]) and r["scene_steps_per_s"] > 0 for r in report["batched"])
    assert [r["num_scenes"] for r in report["rllib"]] == [2, 4]  # all runners' scenes together
    text = format_engines(report)
    for label in ("sb3: EscortVecEnv.step", "torchrl: EscortTorchRLEnv.rollout", "SyncDataCollector", "rllib: 2 env"):
        assert label in text


def test_a_missing_engine_is_a_line_not_a_gap():
    report = bench_engines(batch_sizes=(2,), steps=2, rllib_throughput=None)
    assert "rllib" in format_engines(report) and "not measured" in format_engines(report)
