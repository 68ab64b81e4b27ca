"""Per-episode disturbance magnitudes (``Scenario.disturbance_magnitude``): validation, seeding,
and each disturbance axis scaled per scene as documented."""

from __future__ import annotations

import numpy as np
import pytest

from escort_env.core.sensing.disturbances import AcousticChannel, AcousticLink, CurrentField, ModelMismatch, SensorNoise
from escort_env.scenarios import Scenario, make_scenario
from escort_env.world import World


def randomised(low: float, high: float, preset: str = "harsh", name: str = "spiral") -> Scenario:
    return make_scenario(name).with_overrides([f"disturbances={preset}", f"disturbance_magnitude=[{low}, {high}]"])


def test_default_is_the_preset_as_it_is():
    scenario = make_scenario("spiral").with_overrides(["disturbances=realistic"])
    assert scenario.disturbance_magnitude == (1.0, 1.0) and not scenario.randomises_disturbances
    world = World(scenario, 3)
    world.reset(seed=[0, 1, 2])
    np.testing.assert_array_equal(world.magnitude, 1.0)
    assert world.sim.integrator.current_magnitude is None and world.channel.delays is None


@pytest.mark.parametrize(
    "value", ["[1.0]", "[2.0, 1.0]", "[-0.5, 1.0]", "[0.0, 9.0]", "[0.0, .nan]", "banana", "[0, 1, 2]"]
)
def test_bad_magnitude_ranges_are_refused_with_the_rule(value):
    with pytest.raises(ValueError, match="disturbance_magnitude must be \\(low, high\\)"):
        make_scenario("spiral").with_overrides([f"disturbance_magnitude={value}"])


def test_a_scenario_file_may_set_it():
    scenario = Scenario.from_dict({"name": "x", "disturbances": "mild", "disturbance_magnitude": [0.5, 2]})
    assert scenario.disturbance_magnitude == (0.5, 2.0) and scenario.randomises_disturbances


def test_magnitudes_are_drawn_per_episode_from_each_scenes_seed():
    world = World(randomised(0.2, 1.8), 6)
    world.reset(seed=list(range(6)))
    first = world.magnitude.copy()
    assert np.all((first >= 0.2) & (first <= 1.8)) and len(np.unique(first)) == 6
    world.reset(seed=list(range(6)))
    np.testing.assert_array_equal(world.magnitude, first)  # seeded: the same draws
    other = World(randomised(0.2, 1.8), 6)
    other.reset(seed=[0, 1, 2, 100, 101, 102])
    np.testing.assert_array_equal(other.magnitude[:3], first[:3])  # a scene's draw is its seed's alone
    mask = np.array([True, False, False, False, False, True])
    world.reset(mask=mask)  # a new episode in scenes 0 and 5 only, unseeded
    assert np.all(world.magnitude[~mask] == first[~mask]) and np.all(world.magnitude[mask] != first[mask])
    np.testing.assert_array_equal(world.sim.integrator.current_magnitude, world.magnitude)


def test_sensor_noise_sigma_scales_per_scene():
    noise = SensorNoise(position_std=0.2, velocity_std=0.1)
    p, v = np.zeros((3, 4, 3)), np.ones((3, 4, 3))
    scale = np.array([0.0, 1.0, 2.5])

    def draw(s):
        return noise.apply(p, v, [np.random.default_rng(b) for b in range(3)], s)

    plain, scaled = draw(None), draw(scale)
    for a, b in zip(plain, scaled):
        np.testing.assert_allclose(
            b - (v if a is plain[1] else p), (a - (v if a is plain[1] else p)) * scale[:, None, None]
        )


def test_mismatch_spreads_scale_and_stay_below_one():
    m = ModelMismatch(mass=0.4, inertia=0.3, damping=0.6)
    half, triple = m.scaled(0.5), m.scaled(3.0)
    np.testing.assert_allclose([half.mass, half.inertia, half.damping], [0.2, 0.15, 0.3])
    np.testing.assert_allclose([triple.mass, triple.inertia, triple.damping], [0.95, 0.9, 0.95])
    assert not m.scaled(0.0).active
    world = World(randomised(0.0, 2.0), 8)
    world.reset(seed=list(range(8)))
    nominal = world._nominal_vehicles[0].mass
    spread = world.disturbances.mismatch.mass
    for b in range(8):
        factor = world.sim.inertia_diag[b, :, 0] / nominal
        assert np.all(np.abs(factor - 1) <= min(spread * world.magnitude[b], 0.95) + 1e-12)


def test_acoustic_delay_and_dropout_scale_per_scene():
    link = AcousticLink(delay=0.2, dropout=0.2)
    channel = AcousticChannel(link, 0.01)
    B, n = 4, 3
    scale = np.array([0.0, 0.5, 1.0, 2.0])
    channel.reset()
    channel.set_magnitude(scale)
    np.testing.assert_array_equal(channel.delays, [0, 10, 20, 40])
    np.testing.assert_allclose(channel.dropouts, [0.0, 0.1, 0.2, 0.4])
    rngs = [np.random.default_rng(b) for b in range(B)]
    arrivals = np.zeros((B, n, n))
    steps = 600
    off_diagonal = ~np.eye(n, dtype=bool)
    for k in range(steps):
        message = np.full((B, n, 16), float(k))
        received = channel.transmit(message, rngs)
        if k >= 50:
            arrivals += received.arrived
            for b in range(B):
                got = received.arrived[b] & off_diagonal
                # what arrives was sent exactly that scene's delay ago
                assert np.all(received.held[b][got][:, 0] == k - channel.delays[b])
                assert np.all(received.age[b][got] == channel.delays[b])
    lost = 1 - arrivals[:, off_diagonal].mean(axis=-1) / (steps - 50)
    np.testing.assert_allclose(lost, channel.dropouts, atol=0.05)
    assert lost[0] == 0.0


def test_the_current_field_scales_per_scene_on_every_integrator_path():
    """A batch whose scenes scale the field by m moves as batches with the field itself scaled by
    m: the closed form, the substeps near the pitch envelope, and the RK4 integrator."""
    from escort_env.core.physics.sim import InitialConditions, Sim
    from escort_env.core.physics.state import INTEGRATORS, SimParams

    field = CurrentField(uniform=(0.2, -0.1, 0.05), gust=(0.1, 0.05, 0.0), gust_frequency=0.5, shear=0.01)
    scale = np.array([0.0, 0.5, 2.0])
    rng = np.random.default_rng(3)
    B, n = 3, 4
    initial = InitialConditions(hand_positions=tuple(map(tuple, rng.normal(size=(n, 3)) * 3)))
    for integrator in INTEGRATORS:
        params = SimParams(integrator=integrator)
        pitch = np.full((B, n), params.pitch_limit - 0.01)  # at the envelope: the substep path
        pitch[:, :2] = 0.1
        state = (rng.normal(size=(B, n, 3)) * 3, pitch, rng.uniform(-3, 3, (B, n)), rng.normal(size=(B, n, 3)) * 0.2)
        tau = rng.uniform(-1, 1, (20, B, n, 3)) * np.array(params.actuator_limits) * 0.3
        batch = Sim(B, initial, params)
        batch.set_current_field(field)
        batch.set_current_magnitude(scale)
        batch.set_state(*state)
        for t in tau:
            batch.step(t)
        for b, m in enumerate(scale):
            one = Sim(B, initial, params)
            one.set_current_field(
                CurrentField(
                    uniform=tuple(m * np.array(field.uniform)),
                    gust=tuple(m * np.array(field.gust)),
                    gust_frequency=field.gust_frequency,
                    shear=m * field.shear,
                )
            )
            one.set_state(*state)
            for t in tau:
                one.step(t)
            for name in ("center", "pitch", "yaw", "body_velocity"):
                np.testing.assert_allclose(
                    getattr(batch.state, name)[b], getattr(one.state, name)[b], rtol=1e-9, atol=1e-9, err_msg=name
                )


def test_a_randomised_episode_runs_under_the_expert_without_nan():
    from baselines import make_expert
    from escort_env.tools.episode import run_scenario

    scenario = randomised(0.0, 1.5, "harsh", "static_obstacles").replace(duration=5.0)
    metrics, arrays = run_scenario(scenario, make_expert, [0, 1, 2], progress=False)
    assert all(np.all(np.isfinite(a)) for a in arrays.values())
    assert all(np.isfinite(m["tracking_rmse_m"]) and m["collisions"] == 0 for m in metrics)


def test_training_randomises_its_scenes_and_keeps_the_evaluation_on_the_preset():
    from training.config import TrainConfig
    from training.train import _train_venv

    cfg = TrainConfig(
        mixture=("spiral:harsh", "static_obstacles:mild"), disturbance_magnitude=[0, 1.1], num_scenes=4, n_steps=8
    )
    assert cfg.disturbance_magnitude == (0.0, 1.1)
    venv = _train_venv(cfg)
    for part in venv.venv.parts:
        world = part.task.world
        assert world.scenario.disturbance_magnitude == (0.0, 1.1)
        part.seed(3)
        part.reset()
        assert np.all((world.magnitude >= 0) & (world.magnitude <= 1.1)) and np.all(world.magnitude != 1.0)
    assert not make_scenario(cfg.scenario).with_overrides(cfg.overrides).randomises_disturbances
    with pytest.raises(ValueError, match="disturbance_magnitude"):
        TrainConfig(disturbance_magnitude=(2.0, 1.0))
