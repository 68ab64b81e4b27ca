"""A thruster lag the controllers do not know (``DisturbanceConfig.assumed_lag``)."""

import numpy as np
import pytest

from escort_env.policy import make_expert
from escort_env.scenarios import make_scenario
from escort_env.task.spec import EscortSpec
from escort_env.tools.episode import run_scenario
from escort_env.world import World


def _compensators(*overrides):
    scenario = make_scenario("spiral").with_overrides(["disturbances.actuator_lag=0.25", *overrides])
    world = World(scenario, 2)
    expert = make_expert(EscortSpec.make(scenario), 2)
    return world, expert.compensator.lag, world.autopilot.compensator.lag


def test_by_default_the_compensators_know_the_true_lag():
    world, escorts, hov = _compensators()
    assert world.sim.actuator_lag == escorts == hov == 0.25


def test_an_assumed_lag_reaches_the_controllers_and_not_the_plant():
    world, escorts, hov = _compensators("disturbances.assumed_lag=0.1")
    assert world.sim.actuator_lag == 0.25
    assert escorts == hov == 0.1
    world, escorts, hov = _compensators("disturbances.assumed_lag=0.1", "disturbances.assumed_lag=null")
    assert escorts == hov == 0.25


def test_an_assumed_lag_changes_the_closed_loop_and_a_true_one_restores_it():
    def run(*overrides):
        scenario = make_scenario("spiral").with_overrides(["duration=6", "disturbances.actuator_lag=0.25", *overrides])
        return run_scenario(scenario, make_expert, [3], progress=False)[0][0]["formation_rmse_m"]

    known, told_true, wrong = run(), run("disturbances.assumed_lag=0.25"), run("disturbances.assumed_lag=0.0")
    assert known == told_true
    assert np.isfinite(wrong) and wrong != known


@pytest.mark.parametrize("value", ["-0.1", "61", "nan", "abc", "true", "[0.1]"])
def test_an_impossible_assumed_lag_is_refused(value):
    with pytest.raises(ValueError, match="assumed_lag"):
        make_scenario("spiral").with_overrides([f"disturbances.assumed_lag={value}"])
