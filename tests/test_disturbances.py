"""Each disturbance does measurably what it says."""

import numpy as np
import pytest

import escort_env
from baselines import make_expert
from escort_env.core.physics.sim import InitialConditions, Sim
from escort_env.core.sensing.disturbances import (
    DISTURBANCE_PRESETS,
    CurrentField,
    DisturbanceConfig,
    ModelMismatch,
    SensorNoise,
    make_disturbances,
)
from escort_env.scenarios import make_scenario
from escort_env.tools.episode import run_scenario


def unpowered(field):
    sim = Sim(1, InitialConditions(hand_positions=((0.0, 0.0, 10.0),), position_noise=0.0, attitude="aligned"))
    sim.set_current_field(field)
    return sim


def test_gusty_sheared_current_carries_an_unpowered_vehicle():
    field = CurrentField(
        uniform=(0.2, -0.1, 0.0),
        gust=(0.1, 0.0, 0.05),
        gust_frequency=0.5,
        shear=0.01,
        shear_depth=0.0,
        shear_direction=(0.0, 1.0, 0.0),
    )
    sim = unpowered(field)
    start = sim.state.center[0, 0].copy()
    for _ in range(1000):
        sim.step(np.zeros((1, 1, 3)))
    t = 10.0
    z = start[2] + 0.05 * (1 - np.cos(0.5 * t)) / 0.5  # the vertical gust moves the vehicle, and the shear with it
    expected_x = start[0] + 0.2 * t + 0.1 * (1 - np.cos(0.5 * t)) / 0.5
    assert sim.state.center[0, 0, 0] == pytest.approx(expected_x, abs=1e-9)
    assert sim.state.center[0, 0, 2] == pytest.approx(z, abs=1e-9)
    # y: −0.1 t + shear ∫ z dt
    ts = np.linspace(0, t, 100001)
    zs = start[2] + 0.05 * (1 - np.cos(0.5 * ts)) / 0.5
    expected_y = start[1] - 0.1 * t + 0.01 * np.trapezoid(zs, ts)
    assert sim.state.center[0, 0, 1] == pytest.approx(expected_y, abs=1e-6)


def test_vortex_turns_an_unpowered_vehicle_round_its_axis():
    field = CurrentField(vortex_strength=20.0, vortex_center=(0.0, 10.0, 0.0), vortex_core=2.0)
    sim = unpowered(field)
    radius0 = np.linalg.norm(sim.state.center[0, 0, :2] - [0.0, 10.0])
    for _ in range(2000):
        sim.step(np.zeros((1, 1, 3)))
    radius = np.linalg.norm(sim.state.center[0, 0, :2] - [0.0, 10.0])
    assert radius == pytest.approx(radius0, rel=1e-6)  # a pure rotation of the water
    speed = np.linalg.norm(sim.hand_velocity[0, 0])
    assert speed == pytest.approx(20.0 / (2 * np.pi * radius0) * (1 - np.exp(-(radius0**2) / 4.0)), rel=1e-6)
    assert np.all(np.isfinite(field.velocity(np.zeros((1, 1, 3)) + [0.0, 10.0, 0.0], np.zeros(1))))


def test_noise_has_the_configured_standard_deviation():
    noise = SensorNoise(position_std=0.15, velocity_std=0.1)
    rngs = [np.random.default_rng(k) for k in range(200)]
    p, v = np.zeros((200, 9, 3)), np.ones((200, 9, 3))
    samples = [noise.apply(p, v, rngs) for _ in range(20)]
    dp = np.stack([s[0] for s in samples])
    dv = np.stack([s[1] for s in samples]) - 1.0
    assert dp.std() == pytest.approx(0.15, rel=0.02) and abs(dp.mean()) < 0.005
    assert dv.std() == pytest.approx(0.1, rel=0.02)


def test_actuator_lag_is_first_order():
    sim = Sim(1, InitialConditions(hand_positions=((0.0, 0.0, 0.0),), position_noise=0.0, attitude="aligned"))
    sim.set_actuator_lag(0.1)
    command = np.array([[[10.0, 2.0, -1.0]]])
    applied = []
    for _ in range(30):
        applied.append(sim.step(command).applied_input[0, 0].copy())
    t = np.arange(1, 31) * 0.01
    np.testing.assert_allclose(np.array(applied), command[0, 0] * (1 - np.exp(-t / 0.1))[:, None], rtol=1e-12)
    with pytest.raises(ValueError, match="lag"):
        sim.set_actuator_lag(-1.0)


def test_model_mismatch_is_drawn_per_episode_and_vehicle_within_its_spread():
    scenario = make_scenario("spiral").replace(disturbances=DisturbanceConfig(mismatch=ModelMismatch(0.2, 0.2, 0.3)))
    from escort_env.world import World

    world = World(scenario, 2)
    sim = world.sim
    world.reset(seed=[3, 4])
    first = sim.inertia_diag.copy()
    assert np.all(np.abs(first[..., 0] / 10.0 - 1) <= 0.2) and len(np.unique(first[..., 0])) == 18
    assert np.all(np.abs(sim.damping[..., 0, 0] / 0.5 - 1) <= 0.3)
    world.reset(seed=[3, 4])
    np.testing.assert_array_equal(sim.inertia_diag, first)  # same seed, same draw
    world.reset(seed=[5, 6])
    assert not np.array_equal(sim.inertia_diag, first)
    np.testing.assert_array_equal(sim.hand_length, 0.5)  # geometry is known


def test_presets_and_errors():
    assert make_disturbances("none") == DisturbanceConfig()
    realistic = make_disturbances("realistic")
    assert realistic.noise.active and realistic.mismatch.active and realistic.actuator_lag > 0
    assert not realistic.current.is_uniform
    with pytest.raises(ValueError, match="unknown disturbance preset"):
        make_disturbances("storm")
    with pytest.raises(ValueError, match="below 1"):
        ModelMismatch(mass=1.5)
    sc = make_scenario("spiral").with_overrides(["disturbances=realistic", "disturbances.noise.position_std=0.3"])
    assert sc.disturbances.noise.position_std == 0.3 and sc.disturbances.actuator_lag == 0.1
    with pytest.raises(ValueError, match="valid keys of noise"):
        make_scenario("spiral").with_overrides(["disturbances.noise.sigma=1"])
    assert set(DISTURBANCE_PRESETS) == {"none", "pool", "mild", "realistic", "harsh", "varying", "varying-exact"}


def test_expert_on_delayed_views_keeps_the_formation_by_dead_reckoning():
    """Every vehicle runs eq. 46 on its own view, extrapolating each held message by its age.
    At 0.1 s of delay the formation RMSE stays below 0.1 m (seamount, 30 s); at 0.2 s no collision."""
    for delay, seeds in ((0.1, [0, 1]), (0.2, [1])):
        scenario = (
            make_scenario("seamount").replace(duration=30.0).with_overrides([f"disturbances.acoustic.delay={delay}"])
        )
        metrics, _ = run_scenario(scenario, make_expert, seeds)
        for m in metrics:
            assert m["collisions"] == 0
            if delay == 0.1:
                assert m["formation_rmse_m"] < 0.1


def test_expert_under_the_realistic_preset_stays_finite():
    """Under everything at once (current, noise, mismatch, 0.1 s thruster lag, the acoustic link)
    the default expert (bounded adaptation, κ, navigation filter, lag compensation) holds the
    formation, and the simulation stays finite."""
    scenario = make_scenario("seamount").replace(duration=30.0, disturbances="realistic")
    metrics, arrays = run_scenario(scenario, make_expert, [0, 1])
    assert all(np.all(np.isfinite(a)) for a in arrays.values() if a.dtype.kind == "f")
    for m in metrics:
        assert m["collisions"] == 0 and m["formation_rmse_m"] < 0.15 and m["escort_ratio"] >= 0.99
    env = escort_env.parallel_env(scenario="spiral", overrides=["disturbances=realistic"], max_cycles=20)
    obs, _ = env.reset(seed=0)
    assert all(np.all(np.isfinite(o)) for o in obs.values())


def test_acoustic_messages_arrive_exactly_delay_later_and_dropped_ones_are_masked():
    from escort_env.core.sensing.disturbances import AcousticChannel, AcousticLink

    channel = AcousticChannel(AcousticLink(delay=0.03), 0.01)
    rng = [np.random.default_rng(0)]
    for k in range(10):
        r = channel.transmit(np.full((1, 2, 1), float(k)), rng)
        held, arrived, known = r.held, r.arrived, r.ever
        if k >= 3:
            assert r.age[0, 0, 1] == 3 and r.age[0, 0, 0] == 0  # messages carry their age
        if k < 3:
            assert not arrived[0, 0, 1] and not known[0, 0, 1] and held[0, 0, 1, 0] == 0.0
        else:
            assert arrived[0, 0, 1] and held[0, 0, 1, 0] == k - 3  # sent 3 periods ago
        assert held[0, 0, 0, 0] == k  # its own state is always current
    lossy = AcousticChannel(AcousticLink(dropout=0.5), 0.01)
    rng = [np.random.default_rng(1)]
    lost = 0
    last = np.zeros(1)
    for k in range(400):
        r = lossy.transmit(np.full((1, 2, 1), float(k)), rng)
        held, arrived = r.held, r.arrived
        if arrived[0, 1, 0]:
            assert held[0, 1, 0, 0] == k
            last = held[0, 1, 0]
        else:
            lost += 1
            np.testing.assert_array_equal(held[0, 1, 0], last)  # held, never invented
    assert 160 < lost < 240  # about half


def test_acoustic_dropout_reaches_the_observation_masks():
    env = escort_env.parallel_env(
        scenario="spiral",
        max_cycles=50,
        overrides=["disturbances.acoustic.delay=0.05", "disturbances.acoustic.dropout=0.5"],
    )
    obs, _ = env.reset(seed=0)
    sl = env.layout.slices
    first = obs["escort_0"][sl["neighbours"]].reshape(-1, 9)
    assert np.all(first[:, 8] == 0.0) and np.all(first[:, :6] == 0.0)  # nothing heard yet
    assert np.all(obs["escort_0"][sl["broadcast"]] == 0.0)
    masks = []
    for _ in range(30):
        obs, *_ = env.step({a: np.zeros(3, dtype=np.float32) for a in env.agents})
        masks.append(obs["escort_0"][sl["neighbours"]].reshape(-1, 9)[:, 8])
    masks = np.array(masks)
    real = env.task.table[2][0]
    assert np.all(masks[:4, real] == 0.0)  # the first messages land after 5 periods
    later = masks[10:, real]
    assert 0.3 < later.mean() < 0.7
