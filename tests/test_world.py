"""The world is the scenario's alone; every task rule has one definition; the message layout."""

import functools

import numpy as np
import pytest

from baselines import make_expert
from escort_env.core.control.adaptive import GAIN_PRESETS, Gains
from escort_env.core.rules.predicates import edge_errors, goal_reached, hov_escorted, tracking_error
from escort_env.core.sensing.messages import MESSAGE_SIZE, MessageField, compose_messages
from escort_env.policy import PerReceiverPolicy
from escort_env.scenarios import make_scenario
from escort_env.task.spec import EscortSpec
from escort_env.tools.episode import run_scenario
from escort_env.world import World


def test_the_hov_autopilot_and_planner_come_from_the_scenario_not_the_policy():
    sc = make_scenario("seamount").replace(duration=2.0)
    world = World(sc, 1)
    assert world.autopilot.gains == sc.autopilot == Gains()
    paper = sc.with_overrides(["autopilot=paper", "planner.method=apf"])
    assert World(paper, 1).autopilot.gains == GAIN_PRESETS["paper"]
    assert World(paper, 1).guidance.planner.params.method == "apf"
    assert sc.with_overrides(["autopilot.k_t=0.7"]).autopilot.k_t == 0.7
    with pytest.raises(ValueError, match="preset name"):
        sc.with_overrides(["autopilot=fast"])
    # the escorts' gains change the escorts, never the HOV's own law (before the redesign the
    # autopilot took the expert's preset): on an obstacle-free route the HOV's path is the same
    spiral = make_scenario("spiral").replace(duration=3.0)
    runs = [run_scenario(spiral, functools.partial(make_expert, gains=g), [0])[1] for g in ("default", "paper")]
    np.testing.assert_array_equal(runs[0]["hand_position"][:, :, -1], runs[1]["hand_position"][:, :, -1])
    assert not np.array_equal(runs[0]["hand_position"][:, :, :-1], runs[1]["hand_position"][:, :, :-1])


def test_make_expert_wraps_per_receiver_behind_an_acoustic_link_only():
    nominal = EscortSpec.make("spiral", max_cycles=10)
    linked = EscortSpec.make("spiral", ["disturbances=realistic"], max_cycles=10)
    assert not isinstance(make_expert(nominal, 2), PerReceiverPolicy)
    wrapped = make_expert(linked, 2)
    assert isinstance(wrapped, PerReceiverPolicy) and wrapped.receivers == 8 and wrapped.policy.num_scenes == 16
    full = make_expert(linked, 2, hov_is_agent=True)
    assert full.receivers == 9 and full.hov_is_agent


def test_edge_and_tracking_errors_against_loops():
    rng = np.random.default_rng(0)
    p = rng.normal(size=(3, 5, 3))
    edges = np.array([[0, 1], [1, 2], [2, 4], [3, 4]])
    d = rng.uniform(1, 2, size=(3, 4))
    expected = np.array([[abs(np.sqrt(np.sum((p[b, i] - p[b, j]) ** 2)) - d[b, k]) for k, (i, j) in enumerate(edges)]
                         for b in range(3)])  # fmt: skip
    np.testing.assert_allclose(edge_errors(p, d, edges), expected, rtol=1e-12)
    w = rng.normal(size=(3, 3))
    np.testing.assert_allclose(tracking_error(w, p[:, -1]), [np.sqrt(np.sum((w[b] - p[b, -1]) ** 2)) for b in range(3)])


def test_goal_reached_uses_the_routes_one_tolerance_everywhere():
    goal = np.array([1.0, 0.0, 0.0])
    assert goal_reached(np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0]]), goal, 0.5).tolist() == [False, True]
    assert goal_reached(np.zeros((2, 3)), None, 1.0).tolist() == [False, False]
    sc = make_scenario("pool_triangle").with_overrides(["route.goal_tolerance=6.0"])
    spec = EscortSpec.make(sc, max_cycles=6000)
    from escort_env.fronts.parallel import EscortParallelEnv

    env = EscortParallelEnv(spec=spec)
    env.reset(seed=0)
    expert = make_expert(env.task_spec, 1)
    limits = np.array(spec.actuator_limits)
    while env.agents:
        tau = expert.act(env.expert_input())[0] / limits
        _, _, _, _, infos = env.step({a: tau[i] for i, a in enumerate(env.agents)})
    info = infos["escort_0"]
    assert info["termination_reason"] == "goal"
    m = info["episode_metrics"]  # the metric says reached at the very step the episode ended
    assert m["goal_reached"] and m["time_to_goal_s"] == pytest.approx(m["sim_time_s"])


def test_hov_escorted_applies_from_four_escorts():
    cube = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)] + [[0, 0, 0]], dtype=float)
    assert hov_escorted(cube).item() is True
    outside = cube.copy()
    outside[-1] = [5.0, 0.0, 0.0]
    assert hov_escorted(outside).item() is False
    assert hov_escorted(np.zeros((2, 3, 3))) is None  # a leader and two followers: no hull


def test_message_layout_round_trips():
    rng = np.random.default_rng(1)
    p, v = rng.normal(size=(2, 2, 4, 3))
    e_t, v_d = rng.normal(size=(2, 2, 3))
    m = compose_messages(p, v, 3, e_t, v_d)
    assert m.shape == (2, 4, MESSAGE_SIZE)
    np.testing.assert_array_equal(m[..., MessageField.POSITION], p)
    np.testing.assert_array_equal(m[..., MessageField.VELOCITY], v)
    np.testing.assert_array_equal(m[:, 3, MessageField.BROADCAST], np.concatenate((e_t, v_d), axis=-1))
    assert not m[:, :3, MessageField.BROADCAST].any()  # only the HOV broadcasts


def test_world_reset_is_seeded_per_scene():
    a, b = World(make_scenario("random"), 3), World(make_scenario("random"), 1)
    a.reset(seed=10)
    b.reset(seed=12)
    np.testing.assert_array_equal(a.sim.hand_position[2], b.sim.hand_position[0])
    np.testing.assert_array_equal(a.sim.obstacles.radius[2], b.sim.obstacles.radius[0])  # its own field
    with pytest.raises(ValueError, match="sequence of 3"):
        a.reset(seed=[1, 2])
