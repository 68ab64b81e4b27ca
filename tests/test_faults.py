"""The thruster fault (``core.physics.faults``): what fails, when, by how much, reproducibly per seed."""

import numpy as np
import pytest

from escort_env.core.physics.faults import ThrusterFault
from escort_env.scenarios import make_scenario
from escort_env.world import World

LIMITS = np.array([200.0, 20.0, 5.0])


def _world(*overrides, scenes=3):
    scenario = make_scenario("spiral").with_overrides(["disturbances.fault.probability=1", *overrides])
    world = World(scenario, scenes)
    world.reset(seed=list(range(11, 11 + scenes)))
    return world


def test_from_its_onset_the_failed_channel_delivers_its_fraction_of_the_saturated_command():
    world = _world("disturbances.fault.onset=[0.1, 0.1]")
    f = world.fault
    assert np.all((f.factor >= 0.3) & (f.factor <= 0.7)) and np.all(f.vehicle < world.sim.num_vehicles - 1)
    n = world.sim.num_vehicles
    command = np.tile(np.array([0.5, -0.25, 2.0]), (3, n - 1, 1)) * LIMITS  # yaw beyond its limit: saturated
    scenes = np.arange(3)
    failed_ticks = 0
    for _ in range(20):
        failed = world.sim.state.time >= f.onset  # the tick's start decides
        world.advance(command)
        applied = world.sim.state.applied_input  # no lag: what the thrusters gave over the tick
        want = np.clip(command, -LIMITS, LIMITS)
        want[scenes[failed], f.vehicle[failed], f.channel[failed]] *= f.factor[failed]
        np.testing.assert_allclose(applied[:, : n - 1], want, rtol=1e-12)
        failed_ticks += failed.all()
    assert 9 <= failed_ticks <= 10


def test_a_fault_is_drawn_per_scene_and_seed_and_reproducible():
    a, b = _world(), _world()
    for key in ("vehicle", "channel", "factor", "onset"):
        np.testing.assert_array_equal(getattr(a.fault, key), getattr(b.fault, key))
    assert len({(v, c) for v, c in zip(a.fault.vehicle, a.fault.channel)}) > 1 or len(set(a.fault.factor)) == 3
    assert np.all((a.fault.onset >= 5.0) & (a.fault.onset <= 25.0))
    never = _world("disturbances.fault.probability=0.0")
    assert never.fault is None


def test_draw_takes_as_many_numbers_whether_or_not_the_episode_fails():
    for p in (0.0, 1.0):
        rng = np.random.default_rng(5)
        ThrusterFault(probability=p).draw(rng, 8)
        assert rng.random() == pytest.approx(np.random.default_rng(5).random(6)[-1])
    assert ThrusterFault(probability=0.0).draw(np.random.default_rng(0), 8)[3] == np.inf


@pytest.mark.parametrize(
    "override, names",
    [
        ("disturbances.fault.probability=1.5", "probability"),
        ("disturbances.fault.probability=nan", "probability"),
        ("disturbances.fault.effectiveness=[0, 0.5]", "effectiveness"),
        ("disturbances.fault.effectiveness=[0.5, 1.2]", "effectiveness"),
        ("disturbances.fault.effectiveness=[0.7, 0.3]", "effectiveness"),
        ("disturbances.fault.effectiveness=0.5", "effectiveness"),
        ("disturbances.fault.onset=[-1, 3]", "onset"),
        ("disturbances.fault.onset=[30, 5]", "onset"),
        ("disturbances.fault.onset=[1, 1e9]", "onset"),
        ("disturbances.fault.when=3", "when"),
    ],
)
def test_a_fault_out_of_range_is_a_one_line_error_naming_it(override, names):
    with pytest.raises(ValueError, match=names) as caught:
        make_scenario("spiral").with_overrides([override])
    assert "\n" not in str(caught.value)


def test_the_varying_preset_changes_within_an_episode_and_the_expert_survives_it():
    from escort_env.core.sensing.disturbances import DISTURBANCE_PRESETS
    from escort_env.policy import make_expert
    from escort_env.tools.episode import run_scenario

    v = DISTURBANCE_PRESETS["varying"]
    assert v.fault.active and v.acoustic.per_pair and v.acoustic.burst_enter > 0
    assert v.current.gust_frequency > 0 and v.current.vortex_strength > 0 and v.onboard.active
    scenario = make_scenario("static_obstacles").with_overrides(["disturbances=varying", "duration=8"])
    metrics, _ = run_scenario(scenario, make_expert, [0, 1], progress=False)
    assert all(np.isfinite(m["formation_rmse_m"]) and m["collisions"] == 0 for m in metrics)
