"""``escort-env tune`` and the tuned gain presets it writes (``escort_env.tuned``)."""

from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np
import pytest

import escort_env
from escort_env.core.control.adaptive import GAIN_PRESETS, Gains
from escort_env.tools import tune
from escort_env.tuned import read_preset, resolve_autopilot, resolve_gains, tuned_presets


def test_the_search_starts_at_the_default_and_multiplies_within_its_box():
    escorts, hov = tune.candidate(np.zeros(len(tune.PARAMETERS)))
    assert escorts == GAIN_PRESETS["default"] and hov == GAIN_PRESETS["default"]
    escorts, hov = tune.candidate(np.full(len(tune.PARAMETERS), 10.0))  # beyond the box: clipped to ×4
    assert escorts.k_a == 4 * GAIN_PRESETS["default"].k_a and hov.k_t == 4 * GAIN_PRESETS["default"].k_t
    assert escorts.output_scale == 4.0


def test_output_scale_scales_what_the_law_sends():
    from escort_env.policy import make_expert
    from escort_env.task.spec import EscortSpec
    from escort_env.world import World

    scenario = escort_env.make_scenario("spiral")
    world = World(scenario, 2)
    world.reset(seed=[0, 1])
    spec = EscortSpec.make(scenario)
    tau = {}
    for scale in (1.0, 0.5):
        expert = make_expert(spec, 2, gains=dataclasses.replace(GAIN_PRESETS["default"], output_scale=scale))
        expert.reset()
        tau[scale] = expert.act(world.expert_input())
    np.testing.assert_allclose(tau[0.5], 0.5 * tau[1.0], rtol=1e-12, atol=1e-12)


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """A tiny search (one condition, one seed, 7 s, three candidates) through the command's own function."""
    folder = tmp_path_factory.mktemp("gains")
    parser = argparse.ArgumentParser()
    tune.add_arguments(parser)
    args = parser.parse_args(
        ["--scenarios", "spiral", "--seeds", "1", "--seconds", "7", "--budget", "3", "--popsize", "3"]
        + ["--workers", "1", "--name", "tuned-test", "--out", str(folder), "--quiet"]
    )
    assert tune.run_from_args(args) == 0
    return folder / "tuned-test.json"


def test_a_search_keeps_the_best_candidate_never_worse_than_the_default(written):
    found = json.loads(written.read_text())["found"]
    assert found["objective"] <= found["objective_default"] == pytest.approx(1.0)
    assert found["evaluations"] == 4 and found["seeds"] == [7000] and found["conditions"] == ["spiral:realistic"]
    assert set(found["multipliers"]) == {f"{w}.{n}" for w, n in tune.PARAMETERS}


def test_a_written_preset_is_a_gain_preset_for_the_escorts_and_the_hov(written, monkeypatch):
    monkeypatch.setenv("ESCORT_ENV_GAINS", str(written.parent))
    preset = read_preset(written)
    assert "tuned-test" in tuned_presets()
    assert resolve_gains("tuned-test") == preset.escorts and resolve_autopilot("tuned-test") == preset.hov
    scenario = escort_env.make_scenario("spiral").with_overrides(["autopilot=tuned-test"])
    assert scenario.autopilot == preset.hov
    env = escort_env.parallel_env(scenario="spiral", overrides=["autopilot=tuned-test"], max_cycles=5)
    env.reset(seed=0)
    from escort_env.policy import make_expert

    expert = make_expert(env.task.spec, 1, gains="tuned-test")
    assert expert.gains == preset.escorts


def test_bad_presets_and_names_are_one_line_errors(tmp_path, monkeypatch):
    with pytest.raises(ValueError, match="unknown gain preset 'tuned-nowhere'; expected one of"):
        resolve_gains("tuned-nowhere")
    bad = tmp_path / "tuned-bad.json"
    bad.write_text(json.dumps({"escorts": {"k_z": 1.0}, "hov": {}}))
    with pytest.raises(ValueError, match="tuned-bad.json: escorts: unknown Gains field 'k_z'"):
        read_preset(bad)
    bad.write_text(json.dumps({"escorts": {"k_a": -1.0}, "hov": {}}))
    with pytest.raises(ValueError, match="Gains.k_a must be a finite positive number"):
        read_preset(bad)
    parser = argparse.ArgumentParser()
    tune.add_arguments(parser)
    with pytest.raises(ValueError, match="--name must start with 'tuned-'"):
        tune.run_from_args(parser.parse_args(["--name", "../evil"]))
    assert isinstance(resolve_gains(None), Gains)


def test_evaluate_sets_the_tuned_expert_beside_the_default_where_a_preset_is_tuned(written, tmp_path, monkeypatch):
    pytest.importorskip("stable_baselines3")
    from training.evaluate import evaluate

    (tmp_path / "tuned-none.json").write_text(written.read_text())
    monkeypatch.setenv("ESCORT_ENV_GAINS", str(tmp_path))
    results = evaluate(None, None, ["spiral"], ["none", "mild"], seed=0, episodes=1, seconds=6.0, progress=False)
    assert set(results["spiral"]["none"]) == {"expert", "expert-tuned"}
    assert set(results["spiral"]["mild"]) == {"expert"}  # no tuned-mild: no column
    tuned, default = (results["spiral"]["none"][k]["episodes"][0] for k in ("expert-tuned", "expert"))
    assert tuned["formation_rmse_m"] != default["formation_rmse_m"]


def test_a_robustness_sweep_runs_a_tuned_preset_with_its_hov_autopilot(monkeypatch):
    from escort_env.tools import cli, robustness

    seen = {}

    def record(world, make, seeds, progress=None):
        seen[make.keywords["gains"]] = world.autopilot
        return [], {}

    monkeypatch.setattr(robustness, "run_scenario", record)
    monkeypatch.setattr(robustness, "summarize_episodes", lambda metrics: {})
    scenario = escort_env.make_scenario("spiral")
    policies = {name: cli.policy_factory("rg-sapf", name)[0] for name in ("default", "tuned-harsh")}
    robustness.sweep(
        scenario,
        policies,
        [0],
        axes=["lag"],
        values={"lag": [0.0]},
        policy_overrides={"tuned-harsh": ["autopilot=tuned-harsh"]},
    )
    assert seen["tuned-harsh"] == resolve_autopilot("tuned-harsh") != seen["default"] == scenario.autopilot


def test_the_objective_prices_worse_tracking_only_and_refuses_bad_weights():
    ref = {"a": {"formation_rmse_m": 0.2, "tracking_rmse_m": 0.1, "collisions": 0.0}}
    better = {"a": {"formation_rmse_m": 0.1, "tracking_rmse_m": 0.05, "collisions": 0.0}}
    worse = {"a": {"formation_rmse_m": 0.1, "tracking_rmse_m": 0.15, "collisions": 1.0}}
    assert tune._objective(better, ref, 0.5, 2.0) == pytest.approx(0.5)  # better tracking earns nothing
    assert tune._objective(worse, ref, 0.5, 2.0) == pytest.approx(0.5 + 2.0 * 0.5 + 0.5)
    for bad in ({"tracking_weight": -1.0}, {"collision_weight": float("nan")}):
        with pytest.raises(ValueError, match="weight must be a finite number"):
            tune.tune([("spiral", "realistic")], [7000], 1.0, budget=1, **bad)
