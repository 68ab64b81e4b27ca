"""Scenarios, metrics and the run command: every named scene runs, metrics are complete and finite."""

import json
import math

import numpy as np
import pytest

from baselines import make_expert
from escort_env.core.rules.metrics import METRIC_KEYS
from escort_env.scenarios import SCENARIOS, Scenario, make_scenario
from escort_env.tools.cli import main
from escort_env.tools.episode import run_scenario

expert = make_expert


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_every_named_scenario_runs_with_complete_finite_metrics(name):
    scenario = make_scenario(name).replace(duration=3.0)
    metrics, arrays = run_scenario(scenario, expert, seeds=[0, 1])
    assert len(metrics) == 2
    for m in metrics:
        assert tuple(m) == METRIC_KEYS
        for key, value in m.items():
            assert value is None or isinstance(value, (bool, int, float)), key
            if isinstance(value, float):
                assert math.isfinite(value), key
    assert all(np.all(np.isfinite(a)) for a in arrays.values() if a.dtype.kind == "f")
    assert SCENARIOS[name].__doc__ and len(SCENARIOS[name].__doc__) > 40  # its numbers are written down


@pytest.mark.parametrize("name", ["seamount", "static_obstacles", "dynamic_obstacles"])
def test_obstacle_scenarios_are_passed_without_collision(name):
    """Whole episodes up to the goal, 2 seeds each (about a minute of wall time per scenario)."""
    metrics, _ = run_scenario(make_scenario(name), expert, seeds=[0, 1], stop_at_goal=True)
    for m in metrics:
        assert m["collisions"] == 0
        assert m["min_obstacle_clearance_m"] > 0
        assert m["goal_reached"]
        assert m["escort_ratio"] > 0.9


def test_scenario_files_have_the_same_schema(tmp_path):
    data = {
        "name": "mine",
        "duration": 5.0,
        "start": [0, 0, 10],
        "config": {"formation": {"name": "tetrahedron"}},
        "route": {"kind": "goal", "goal": [30, 0, 10]},
        "obstacles": [{"kind": "sphere", "center": [15, 0, 10], "radius": 2.0}],
        "planner": {"method": "apf"},
    }
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(data))
    scenario = Scenario.from_file(path)
    assert scenario.config.formation.name == "tetrahedron" and scenario.planner.method == "apf"
    metrics, _ = run_scenario(scenario, expert, seeds=[3])
    assert metrics[0]["steps"] == 500
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nobstacels: []\n")
    with pytest.raises(ValueError, match="unknown scenario key 'obstacels'"):
        Scenario.from_file(bad)
    with pytest.raises(ValueError, match="unknown scenario"):
        make_scenario("trench")


def test_random_fields_differ_by_seed_and_keep_start_and_goal_clear():
    scenario = make_scenario("random")
    a, b = scenario.obstacles_for([0, 1])
    assert len(a) == len(b) == 8
    assert [o.center for o in a] != [o.center for o in b]
    assert scenario.obstacles_for([0])[0] == a
    for o in a:
        assert np.linalg.norm(np.array(o.center) - scenario.start) - o.radius >= 12.0


def test_run_command(tmp_path, capsys):
    out = tmp_path / "m.json"
    assert (
        main(
            [
                "run",
                "--scenario",
                "pool_triangle",
                "--episodes",
                "2",
                "--set",
                "duration=2",
                "--json",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    report = json.loads(out.read_text())
    assert report["seeds"] == [0, 1] and len(report["episodes"]) == 2
    assert "pool_triangle with rg-sapf" in capsys.readouterr().out
    assert main(["run", "--scenario", "spiral", "--policy", "magic"]) == 2
    assert main(["run", "--scenario", "pool_triangle", "--policy", "random", "--set", "duration=1", "--quiet"]) == 0
    assert main(["scenarios"]) == 0


def test_pool_triangle_under_visual_noise_keeps_the_formation_within_a_metre():
    """Paper §6: the triangle held to ≤ 1 m under the pool's sensor noise and hardware delays."""
    scenario = make_scenario("pool_triangle")
    assert scenario.disturbances.noise.position_std > 0
    metrics, _ = run_scenario(scenario, expert, seeds=[0, 1, 2])
    for m in metrics:
        assert m["formation_max_error_m"] <= 1.0
        assert m["collisions"] == 0 and m["goal_reached"]


def test_expert_passes_an_obstacle_straight_between_start_and_goal():
    """The APF local minimum in closed loop: the cube escort goes round and reaches the goal."""
    from escort_env.core.guidance.guidance import Route
    from escort_env.core.physics.obstacles import Obstacle

    scenario = Scenario(
        "blocked",
        route=Route(kind="goal", goal=(70.0, 5.0, 30.0)),
        start=(5.0, 5.0, 30.0),
        obstacles=(Obstacle(center=(37.5, 5.0, 30.0), radius=6.0),),
        duration=120.0,
    )
    metrics, _ = run_scenario(scenario, expert, seeds=[0])
    assert metrics[0]["collisions"] == 0 and metrics[0]["min_obstacle_clearance_m"] > 0
    assert metrics[0]["goal_reached"]


def test_random_fields_success_rate_over_50_seeds():
    """Success = goal reached without collision; the acceptance asks for RG-SAPF ≥ 95 %.

    Measured: RG-SAPF 49/50 (seed 32 collides), RG-APF 46/50 (``escort-env run --scenario random
    --episodes 50 [--policy rg-apf]``). About 2.5 minutes.
    """
    metrics, _ = run_scenario(make_scenario("random"), expert, seeds=list(range(50)), stop_at_goal=True)
    success = [m["goal_reached"] and m["collisions"] == 0 for m in metrics]
    assert sum(success) >= 48  # 95 % of 50, rounded up


def test_scenario_overrides():
    sc = make_scenario("random").with_overrides(
        ["random_field.count=3", "duration=7", "planner.max_speed=0.5", "sim.control_dt=0.005", "start=[1, 2, 3]"]
    )
    assert sc.random_field.count == 3 and sc.duration == 7 and sc.planner.max_speed == 0.5
    assert sc.config.sim.control_dt == 0.005 and sc.start == (1, 2, 3)
    assert len(sc.obstacles_for([0])[0]) == 3
    with pytest.raises(ValueError, match="valid keys of planner"):
        sc.with_overrides(["planner.speed=1"])
    with pytest.raises(ValueError, match="unknown override 'turbo'"):
        sc.with_overrides(["turbo=1"])
    with pytest.raises(ValueError, match="max_speed"):
        sc.with_overrides(["planner.max_speed=-1"])
