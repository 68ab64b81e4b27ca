"""A residual policy's robustness curves (``training.robustness``) beside the expert's."""

import functools
import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from baselines import make_expert
from escort_env.scenarios import make_scenario
from escort_env.tools import robustness
from training.robustness import add_residual, main, residual_curves
from training.train import TrainConfig, train


@pytest.fixture(scope="module")
def zero_residual(tmp_path_factory):
    """A saved gain-form residual whose actor never left its zero start (the critic burn-in
    covers the whole run): it plays the expert exactly."""
    out = tmp_path_factory.mktemp("zero") / "run"
    cfg = TrainConfig(
        num_scenes=2,
        episode_seconds=1.0,
        total_steps=2 * 8 * 16,
        n_steps=16,
        batch_size=64,
        n_epochs=1,
        eval_every=0,
        checkpoint_every=0,
        critic_burn_in=10**6,
        residual_form="gain",
        message_ages=True,
        progress_bar=False,
        out=str(out),
    )
    train(cfg)
    return out / "final"


def test_a_zero_residual_draws_the_expert_curve_on_the_same_episodes(zero_residual):
    seeds, seconds, values = [20000, 20001], 6.0, {"delay": [0.0, 0.5]}
    scenario = make_scenario("spiral").with_overrides([f"duration={seconds}"])
    expert = robustness.sweep(
        scenario, {"default": functools.partial(make_expert, gains="default")}, seeds, ["delay"], values, False
    )
    curves = residual_curves(zero_residual, "spiral", seeds, seconds, values, progress=False)
    for mine, theirs in zip(curves["delay"], expert["axes"]["delay"]["policies"]["default"]):
        assert mine["value"] == theirs["value"]
        assert mine["formation_rmse_m"] == pytest.approx(theirs["formation_rmse_m"], rel=1e-9, abs=1e-12)
        assert mine["collisions"] == theirs["collisions"]
    merged = add_residual(expert, curves)
    assert list(merged["axes"]["delay"]["policies"]) == ["default", "residual"]
    with pytest.raises(ValueError, match="values differ"):
        add_residual(expert, {"delay": curves["delay"][:1]})


def test_the_command_adds_the_residual_to_a_written_sweep(zero_residual, tmp_path, capsys):
    seeds = [20000, 20001]
    scenario = make_scenario("spiral").with_overrides(["duration=6"])
    sweep = robustness.sweep(scenario, {"default": make_expert}, seeds, ["loss"], {"loss": [0.0, 0.3]}, False)
    sweep["seconds"] = 6.0
    path = tmp_path / "robustness.json"
    robustness.write_json(sweep, path)
    assert main(["--residual", str(zero_residual), "--into", str(path), "--quiet"]) == 0
    written = json.loads(path.read_text())
    points = written["axes"]["loss"]["policies"]["residual"]
    assert [p["value"] for p in points] == [0.0, 0.3]
    assert np.isfinite([p["formation_rmse_m"] for p in points]).all()
    assert (tmp_path / "robustness.png").is_file()
    assert "message loss: residual formation RMSE" in capsys.readouterr().out
    with pytest.raises(ValueError, match="consecutive"):
        residual_curves(zero_residual, "spiral", [1, 3], 6.0, {"loss": [0.0]}, progress=False)
    with pytest.raises(ValueError, match="unknown robustness axis"):
        residual_curves(zero_residual, "spiral", seeds, 6.0, {"wind": [0.0]}, progress=False)


def test_escort_env_robustness_draws_a_residual_beside_the_expert(zero_residual, tmp_path):
    from escort_env.tools.cli import main as cli

    out = tmp_path / "sweep"
    args = ["robustness", "--axes", "loss", "--seeds", "2", "--seconds", "6", "--gains", "default", "--quiet"]
    assert cli([*args, "--residual", str(zero_residual), "--out", str(out)]) == 0
    result = json.loads((out / "robustness.json").read_text())
    assert result["seconds"] == 6.0 and result["overrides"] == []
    curves = result["axes"]["loss"]["policies"]
    assert list(curves) == ["default", "residual"]
    for mine, theirs in zip(curves["residual"], curves["default"]):  # the zero residual is the expert
        assert mine["formation_rmse_m"] == pytest.approx(theirs["formation_rmse_m"], rel=1e-9, abs=1e-12)
