"""The acoustic link's range and burst terms (``core.sensing.acoustic``): a pair's delay and loss
from the range between sender and receiver, and Gilbert-Elliott bursts of loss."""

import numpy as np
import pytest

from escort_env.core.sensing.acoustic import AcousticChannel, AcousticLink
from escort_env.scenarios import make_scenario

# three vehicles on a line: 0 at the origin, 1 at 10 m, 2 at 30 m
POSITIONS = np.array([[[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [30.0, 0.0, 0.0]]])


def _run(link: AcousticLink, periods: int, seed: int = 0):
    channel = AcousticChannel(link, 0.01)
    rng = [np.random.default_rng(seed)]
    out = []
    for k in range(periods):
        out.append(channel.transmit(np.full((1, 3, 1), float(k)), rng, POSITIONS))
    return out


def test_a_pairs_delay_grows_with_its_range():
    # 0.05 s + 0.005 s/m: 0.1 s (10 periods) over 10 m, 0.15 s over 20 m, 0.2 s over 30 m
    received = _run(AcousticLink(delay=0.05, range_delay=0.005), 40)
    for k, r in enumerate(received):
        for (i, j), d in {(0, 1): 10, (1, 0): 10, (1, 2): 15, (0, 2): 20}.items():
            if k >= d:
                assert r.arrived[0, i, j] and r.held[0, i, j, 0] == k - d and r.age[0, i, j] == d
            else:
                assert not r.ever[0, i, j]
        assert r.held[0, 2, 2, 0] == k  # its own state is always current


def test_a_pairs_loss_grows_with_its_range():
    received = _run(AcousticLink(dropout=0.05, range_dropout=0.01), 4000, seed=3)
    arrived = np.array([r.arrived[0] for r in received])
    lost = 1.0 - arrived.mean(axis=0)
    # 0.05 + 0.01 r: 0.15 at 10 m, 0.25 at 20 m, 0.35 at 30 m; 4000 draws: σ ≈ 0.008
    for (i, j), p in {(0, 1): 0.15, (1, 2): 0.25, (0, 2): 0.35, (2, 0): 0.35}.items():
        assert lost[i, j] == pytest.approx(p, abs=0.03)


def test_bursts_lose_the_gilbert_elliott_fraction_in_runs_of_the_mean_length():
    enter, leave = 0.02, 0.1  # bad a sixth of the time, bursts of 10 periods on average
    received = _run(AcousticLink(burst_enter=enter, burst_exit=leave, burst_dropout=1.0), 20000, seed=5)
    lost = ~np.array([r.arrived[0, 0, 1] for r in received])
    assert lost.mean() == pytest.approx(enter / (enter + leave), abs=0.03)
    edges = np.flatnonzero(np.diff(lost.astype(int)))
    runs = np.diff(edges)[(0 if lost[edges[0] + 1] else 1) :: 2]  # lengths of the lost runs
    assert runs.mean() == pytest.approx(1.0 / leave, rel=0.2)


def test_a_range_link_in_the_world_runs_the_expert_and_stays_finite():
    from escort_env.policy import make_expert
    from escort_env.tools.episode import run_scenario

    scenario = make_scenario("spiral").with_overrides(
        ["duration=8", "disturbances.acoustic.delay=0.1", "disturbances.acoustic.range_dropout=0.02"]
        + ["disturbances.acoustic.burst_enter=0.01", "disturbances.acoustic.burst_exit=0.2"]
    )
    metrics, _ = run_scenario(scenario, make_expert, [0, 1], progress=False)
    assert all(np.isfinite(m["formation_rmse_m"]) for m in metrics)
    with pytest.raises(ValueError, match="positions"):
        AcousticChannel(AcousticLink(range_delay=0.001), 0.01).transmit(np.zeros((1, 2, 1)), [None])


@pytest.mark.parametrize(
    "override, name",
    [
        ("range_delay=-0.1", "range_delay"),
        ("range_delay=1", "range_delay"),
        ("range_dropout=nan", "range_dropout"),
        ("burst_enter=1.5", "burst_enter"),
        ("burst_enter=0.1 burst_exit=0", "burst_exit"),
        ("burst_dropout=2", "burst_dropout"),
    ],
)
def test_a_link_term_out_of_range_is_a_one_line_error_naming_it(override, name):
    with pytest.raises(ValueError, match=name) as caught:
        make_scenario("spiral").with_overrides([f"disturbances.acoustic.{o}" for o in override.split()])
    assert "\n" not in str(caught.value)
