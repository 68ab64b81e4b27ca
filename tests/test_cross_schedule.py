"""κ scheduled on the measured age of the held messages (``Gains.cross_schedule="measured"``)."""

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

from escort_env.core.control.adaptive import GAIN_PRESETS, Gains
from escort_env.policy import make_expert
from escort_env.scenarios import make_scenario
from escort_env.task.spec import EscortSpec


def _expert(schedule: str):
    spec = EscortSpec.make(make_scenario("spiral").with_overrides(["disturbances.acoustic.delay=0.2"]))
    expert = make_expert(spec, 2, gains=dataclasses.replace(GAIN_PRESETS["default"], cross_schedule=schedule))
    return expert.policy  # behind the link: one copy per receiver (PerReceiverPolicy), the law inside


def test_measured_schedule_weighs_kappa_by_the_mean_age_of_the_held_messages():
    ages = np.array([[0.0, 0.2, 0.2, 0.2], [0.6, 0.0, 0.6, 0.6]])  # [s], each view's own entry 0
    obs = SimpleNamespace(message_age=ages)
    nominal, measured = _expert("nominal"), _expert("measured")
    tau_ref = GAIN_PRESETS["default"].cross_delay
    assert nominal._delay_factor(obs) == pytest.approx(1.0 / (1.0 + 0.2 / tau_ref))  # the configured 0.2 s
    np.testing.assert_allclose(measured._delay_factor(obs)[:, 0, 0], 1.0 / (1.0 + np.array([0.2, 0.6]) / tau_ref))
    assert measured._delay_factor(SimpleNamespace(message_age=None)) == nominal.cross_factor  # no link: nominal


def test_an_unknown_schedule_is_refused():
    with pytest.raises(ValueError, match="cross_schedule"):
        Gains(cross_schedule="age")
