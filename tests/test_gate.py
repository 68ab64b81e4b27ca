"""The residual's gate (``escort_env.fronts.gate``): its ramp in closed form, the measured edge error
against the simulator's own, a closed gate leaving the expert's loop exactly as it is, an open
one leaving the residual as it is, and the configuration's checks."""

from __future__ import annotations

import numpy as np
import pytest

from escort_env.core.rules.predicates import edge_errors
from escort_env.fronts.gate import gate_factor, measured_edge_error
from escort_env.fronts.residual import ResidualConfig, ResidualVecEnv
from training.config import TrainConfig


def test_gate_is_off_below_the_threshold_full_from_twice_it_and_a_ramp_between():
    e0 = 0.04
    error = np.array([0.0, 0.02, e0, 1.25 * e0, 1.5 * e0, 2 * e0, 10.0])
    np.testing.assert_allclose(gate_factor(error, e0), [0, 0, 0, 0.25, 0.5, 1.0, 1.0], atol=1e-12)


def test_measured_edge_error_is_the_largest_error_of_the_agents_own_edges():
    """Without noise or acoustic link the observation's relative positions are the true ones:
    the measured error of each agent is the largest |‖p_j − p_i‖ − d_ij| over its edges
    (``predicates.edge_errors``), to the observation's float32."""
    env = ResidualVecEnv(ResidualConfig(num_scenes=3, scenario="spiral"))
    env.seed(3)
    env.reset()
    for _ in range(3):
        env.step(np.random.default_rng(0).uniform(-1, 1, (env.num_envs, 3)))
    task = env.task
    observation = task.observe()
    measured = measured_edge_error(observation, task.layout)
    world = task.world
    truth = edge_errors(world.sim.hand_position, world.guide.distance, world.formation.edges)
    own = np.where(task.incidence[None] > 0, truth[:, None, :], 0.0).max(axis=-1)
    np.testing.assert_allclose(measured, own, rtol=1e-5, atol=1e-5)
    assert own.min() > 0


@pytest.mark.parametrize("hov_is_agent", [False, True])
def test_a_closed_gate_leaves_the_experts_loop_and_an_open_one_the_residual(hov_is_agent):
    """With a threshold no error reaches the loop is the expert's, bit for bit, whatever the
    actions; with a threshold every error passes (twice it below the least error) it is the
    ungated residual's."""
    rng = np.random.default_rng(7)
    options = {"num_scenes": 2, "scenario": "spiral", "residual_form": "gain", "residual_bound": 0.5}
    options["hov_is_agent"] = hov_is_agent

    def run(gate: float, actions: list[np.ndarray]) -> list[np.ndarray]:
        env = ResidualVecEnv(ResidualConfig(residual_gate=gate, **options))
        env.seed(11)
        out = [env.reset()]
        for a in actions:
            obs, reward, _, _ = env.step(a)
            out += [obs, reward]
        return out

    env = ResidualVecEnv(ResidualConfig(**options))
    actions = [rng.uniform(-1, 1, (env.num_envs, 3)).astype(np.float32) for _ in range(6)]
    zeros = [np.zeros_like(a) for a in actions]
    for closed, expert in zip(run(1.0e6, actions), run(0.0, zeros)):
        np.testing.assert_array_equal(closed, expert)
    for opened, ungated in zip(run(1.0e-9, actions), run(0.0, actions)):
        np.testing.assert_array_equal(opened, ungated)
    assert not np.array_equal(run(0.0, actions)[-1], run(0.0, zeros)[-1])  # the residual does act


def test_gate_settings_are_checked():
    with pytest.raises(ValueError, match="residual_gate"):
        ResidualConfig(residual_gate=-0.1)
    with pytest.raises(ValueError, match="residual_gate"):
        ResidualConfig(residual_gate=float("nan"))
    with pytest.raises(ValueError, match="residual_gate"):
        TrainConfig(mode="scratch", residual_gate=0.1)
