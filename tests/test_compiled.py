"""The compiled kernels (``core.compiled``) against their numpy references, one test per kernel.

Each reference is called with the kernels off (``compiled.disabled()``); the two must agree to
rounding (1e-12 relative; exactly for booleans and for what is computed in the same order).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from escort_env.core import compiled
from escort_env.core.control.adaptive import tracking_input
from escort_env.core.control.formation import _inside_hull, target_inside_hull
from escort_env.core.control.formation_law import formation_reference, reference_velocity
from escort_env.core.control.rigidity import minimally_rigid_edges
from escort_env.core.physics.contacts import Contacts
from escort_env.core.physics.dynamics import attitude_trig
from escort_env.core.physics.obstacles import Obstacle, ObstacleField
from escort_env.core.physics.state import SimParams
from escort_env.core.rules.observation import ObservationLayout, neighbour_table, observe
from escort_env.core.sensing.messages import MESSAGE_SIZE, MessageField, Received
from tests.kernels import assert_close, both, kernels_off, kernels_on

pytestmark = pytest.mark.skipif(not compiled.available(), reason="numba is not installed")


def plane_gap(escorts, target) -> float:
    """Least distance [m] from the target to a plane through three escorts."""
    best = np.inf
    for a, b, c in itertools.combinations(range(len(escorts)), 3):
        normal = np.cross(escorts[b] - escorts[a], escorts[c] - escorts[a])
        if np.linalg.norm(normal) > 0:
            best = min(best, abs(normal @ (target - escorts[a])) / np.linalg.norm(normal))
    return best


def test_inside_hull_equals_reference_random_and_degenerate():
    rng = np.random.default_rng(0)
    escorts = rng.normal(size=(4000, 8, 3)) * rng.uniform(0.01, 50.0, size=(4000, 1, 1))
    target = rng.normal(size=(4000, 3)) * 0.7 * escorts.std(axis=1)
    escorts[:200, :, 2] = 0.0  # flat hulls contain nothing
    escorts[200:300] = escorts[200:300, :1]  # all escorts at one point
    target[300:400] = escorts[300:400, 0]  # the target on a vertex
    target[400:500] = escorts[400:500, :3].mean(axis=1)  # on a face of three escorts
    escorts[500:510] = np.nan
    for margin in (0.0, 0.3):
        ref, fast = both(target_inside_hull, escorts, target, margin, ran=[_inside_hull])
        # A target on a face (to rounding) is decided by the last bit of a dot product, which
        # numpy's einsum and the kernel may round differently; everywhere else they agree.
        for r in np.flatnonzero(fast != ref):
            assert abs(plane_gap(escorts[r], target[r]) - margin) < 1e-9 * np.ptp(escorts[r], axis=0).max()
        assert np.mean(fast != ref) < 0.01
        assert 0.2 < ref[300:].mean() < 0.9  # both outcomes are exercised
    # broadcasting: one target against many hulls, and a batch of batches
    ref, fast = both(target_inside_hull, escorts.reshape(40, 100, 8, 3), np.zeros(3), ran=[_inside_hull])
    np.testing.assert_array_equal(fast, ref)
    assert fast.shape == (40, 100)


def _field(B: int, rng) -> ObstacleField:
    scenes = []
    for _ in range(B):
        obstacles = [
            Obstacle(
                kind=("sphere", "cylinder")[k % 2],
                center=tuple(rng.uniform(-20, 20, 3)),
                radius=float(rng.uniform(0.5, 5)),
                height=float(rng.uniform(1, 30)),
                velocity=tuple(rng.normal(size=3) * (k == 2)),
                amplitude=(1.0, 2.0, 0.5),
                angular_frequency=0.7 * (k == 3),
            )
            for k in range(int(rng.integers(1, 6)))
        ]
        scenes.append(obstacles)
    return ObstacleField.build(scenes, B)


def test_obstacle_distances_and_clearance_equal_reference():
    rng = np.random.default_rng(1)
    field = _field(64, rng)
    points = rng.uniform(-30, 30, size=(64, 9, 3))
    points[0, 0] = field.center0[0, 0]  # at a centre: inside, on the axis
    time = rng.uniform(0, 100, 64)
    ref, fast = both(field.signed_distance, points, time, normals=False)
    np.testing.assert_array_equal(fast[0], ref[0])
    assert fast[1] is None
    contacts = Contacts(field, 9, SimParams())
    ref, fast = both(contacts.obstacle_clearance, points, time, ran=[ObstacleField.clearance])
    np.testing.assert_array_equal(fast[1], ref[1])
    np.testing.assert_array_equal(fast[0], ref[0])
    assert ref[0].any() and not ref[0].all()


def observe_arguments(rng, edges, field, layout, sensor_range) -> tuple:
    """``observe``'s arguments for random states of the field's B scenes, the framework ``edges``
    of n vehicles, the escorts (all but the last) as the agents."""
    B, n, l = field.num_scenes, int(edges.max()) + 1, len(edges)
    return (
        np.arange(n - 1),
        rng.uniform(-1, 1, (B, n)),
        rng.uniform(-3, 3, (B, n)),
        rng.normal(size=(B, n, 3)),
        rng.uniform(-25, 25, (B, n, 3)),
        rng.normal(size=(B, n, 3)),
        rng.uniform(1, 5, (B, l)),
        rng.normal(size=(B, l)),
        rng.normal(size=(B, 3)),
        rng.normal(size=(B, 3)),
        neighbour_table(edges, n),
        field,
        rng.uniform(0, 50, B),
        layout,
        sensor_range,
    )


def test_observation_obstacle_block_equals_reference():
    rng = np.random.default_rng(2)
    B, n = 32, 9
    field = _field(B, rng)
    edges = minimally_rigid_edges(rng.normal(size=(n, 3)))
    table = neighbour_table(edges, n)
    for num_obstacles, sensor_range in ((3, 15.0), (8, 60.0), (1, 1e9)):
        layout = ObservationLayout(max_degree=table[0].shape[1], num_obstacles=num_obstacles)
        args = observe_arguments(rng, edges, field, layout, sensor_range)
        ref, fast = both(observe, *args)
        np.testing.assert_array_equal(fast, ref)
        # with the simulator's shared trigonometry (Sim.attitude_trig) the rows do not change
        shared = both(observe, *args, None, attitude_trig(args[1], args[2]))
        for rows in shared:
            np.testing.assert_array_equal(rows, ref)
        # behind the acoustic link: held, stale and never-heard neighbours (the kernel reads
        # the message fields at these offsets)
        assert (MessageField.POSITION, MessageField.VELOCITY) == (slice(0, 3), slice(3, 6))
        assert MessageField.BROADCAST == slice(6, 12)
        received = Received(
            held=rng.normal(size=(B, n, n, MESSAGE_SIZE)),
            arrived=rng.uniform(size=(B, n, n)) < 0.5,
            ever=rng.uniform(size=(B, n, n)) < 0.8,
            age=np.zeros((B, n, n)),
        )
        ref, fast = both(observe, *args, received)
        np.testing.assert_array_equal(fast, ref)
    # no obstacles at all
    empty = ObstacleField.build([], B)
    ref, fast = both(observe, *args[:11], empty, *args[12:])
    np.testing.assert_array_equal(fast, ref)


def test_formation_reference_equals_reference():
    rng = np.random.default_rng(3)
    B, n = 50, 9
    nominal = rng.normal(size=(n, 3)) * 4
    edges = minimally_rigid_edges(nominal)
    l = len(edges)
    p = nominal + rng.normal(size=(B, n, 3)) * 0.3
    for controlled in (np.arange(n - 1), np.arange(n)):
        args = (
            p,
            rng.normal(size=(B, n, 3)),
            edges,
            controlled,
            np.linalg.norm(nominal[edges[:, 0]] - nominal[edges[:, 1]], axis=-1) * rng.uniform(0.9, 1.1, (B, 1)),
            rng.normal(size=(B, l)) * 0.1,
            rng.normal(size=(B, l)) * 0.1,
            rng.normal(size=(B, 3)),
            rng.normal(size=(B, 3)),
            0.4,
            0.05,
        )
        ref, fast = both(formation_reference, *args, ran=[reference_velocity])
        assert_close(ref, fast, rtol=1e-9, atol=1e-9)


def test_tracking_input_equals_reference():
    rng = np.random.default_rng(4)
    shape = (40, 8)
    args = dict(
        pitch=rng.uniform(-1.3, 1.3, shape),
        yaw=rng.uniform(-4, 4, shape),
        body_velocity=rng.normal(size=shape + (3,)),
        hand_velocity=rng.normal(size=shape + (3,)),
        hand_length=rng.uniform(0.5, 2.0, shape),
        v_ref=rng.normal(size=shape + (3,)),
        v_ref_dot=rng.normal(size=shape + (3,)),
        phi_hat=rng.normal(size=shape + (12,)) * 50,
        k_a=30.0,
    )
    extra = rng.normal(size=shape + (3,))
    ref, fast = both(tracking_input, **args, extra=extra)
    assert_close(ref, fast)
    # the simulator's shared trigonometry gives the kernel's own values, bit for bit
    shared = both(tracking_input, **args, extra=extra, trig=attitude_trig(args["pitch"], args["yaw"]))
    for got, want in zip(shared, (ref, fast)):
        for a, b in zip(got, want):
            np.testing.assert_array_equal(a, b)
    ref, fast = both(tracking_input, **args)
    assert_close(ref, fast)
    # one vehicle per scene, as the HOV's autopilot calls it
    one = {k: (v[:, 0] if isinstance(v, np.ndarray) else v) for k, v in args.items()}
    ref, fast = both(tracking_input, **one)
    assert_close(ref, fast)


@pytest.mark.parametrize("lag", [0.0, 0.3])
@pytest.mark.parametrize("current", [False, True])
def test_exact_period_equals_reference(lag, current):
    from escort_env.core.physics.dynamics import VehicleParams
    from escort_env.core.physics.integrate import Integrator
    from escort_env.core.physics.sim import InitialConditions, Sim

    rng = np.random.default_rng(5)
    B, n = 16, 5
    initial = InitialConditions(hand_positions=tuple(map(tuple, rng.normal(size=(n, 3)) * 5)))
    vehicles = [
        VehicleParams(mass=float(rng.uniform(50, 150)), hand_length=float(rng.uniform(0.5, 2))) for _ in range(n)
    ]
    sims = [Sim(B, initial, SimParams(), vehicles) for _ in range(2)]
    center = np.arange(n)[None, :, None] * 3.0 + rng.normal(size=(B, n, 3))
    pitch, yaw = rng.uniform(-1.2, 1.2, (B, n)), rng.uniform(-3, 3, (B, n))
    eta = rng.normal(size=(B, n, 3)) * 0.3
    water = rng.normal(size=(B, 3)) * 0.3 if current else np.zeros((B, 3))
    for sim in sims:
        sim.set_actuator_lag(lag)
        sim.set_current(water)
        sim.set_state(center, pitch, yaw, eta)
    taus = rng.uniform(-1, 1, size=(30, B, n, 3)) * np.array(SimParams().actuator_limits)
    with kernels_off():
        for tau in taus:
            sims[0].step(tau)
    with kernels_on(Integrator._closed_form):
        for tau in taus:
            sims[1].step(tau)
    a, b = sims[0].state, sims[1].state
    for name in ("center", "pitch", "yaw", "body_velocity", "applied_input", "obstacle_clearance", "pitch_limited"):
        np.testing.assert_array_equal(getattr(b, name), getattr(a, name), err_msg=name)


@pytest.mark.parametrize("method", ["sapf", "apf"])
@pytest.mark.parametrize("exponent", [2.0, 1.5])
def test_planner_step_equals_reference(method, exponent):
    from escort_env.core.guidance.planner import Planner, PlannerParams

    rng = np.random.default_rng(6)
    B = 64
    field = _field(B, rng)
    params = PlannerParams(method=method, goal_exponent=exponent)
    planners = [Planner(params, B) for _ in range(2)]
    start = rng.uniform(-30, 30, (B, 3))
    start[:4] = field.center0[:4, 0]  # inside an obstacle, at its centre
    goal = rng.uniform(-30, 30, (B, 3))
    goal[4:8] = start[4:8]  # at the goal
    for planner in planners:
        planner.reset(start, np.full((B, 3), 0.1))
        planner.state.escaping[::3] = True
        planner.state.stall_timer[::5] = 2.99
    mask = rng.uniform(size=B) < 0.8
    ref_v = np.where(rng.uniform(size=(B, 1)) < 0.5, 0.0, rng.normal(size=(B, 3)))
    envelope = rng.uniform(1, 6, B)
    for step in range(40):
        time = np.full(B, 0.1 * step)
        with kernels_off():
            planners[0].step(goal, ref_v, field, time, envelope, 0.1, mask)
        with kernels_on(Planner._advanced):
            planners[1].step(goal, ref_v, field, time, envelope, 0.1, mask)
        for name, value in planners[0].state.__dict__.items():
            fast = getattr(planners[1].state, name)
            assert fast.dtype == value.dtype, name
            if exponent == 2.0:
                np.testing.assert_array_equal(fast, value, err_msg=f"{name} at step {step}")
            else:  # numpy's power and libm's round a fractional exponent differently
                np.testing.assert_allclose(fast, value, rtol=1e-12, atol=1e-12, err_msg=f"{name} at step {step}")
    assert planners[0].state.escaping.any() and (planners[0].state.k_rep != params.k_rep_init).any()
    # no obstacles at all
    empty = ObstacleField.build([], B)
    ref, fast = (Planner(params, B) for _ in range(2))
    with kernels_off():
        ref.step(goal, ref_v, empty, time, envelope, 0.1)
    with kernels_on(Planner._advanced):
        fast.step(goal, ref_v, empty, time, envelope, 0.1)
    np.testing.assert_array_equal(fast.state.velocity, ref.state.velocity)


@pytest.mark.parametrize("water", ["none", "uniform", "field"])
def test_hand_kinematics_and_vehicle_gaps_equal_reference(water):
    from escort_env.core.physics.sim import InitialConditions, Sim
    from escort_env.core.sensing.disturbances import CurrentField

    rng = np.random.default_rng(8)
    B, n = 12, 6
    initial = InitialConditions(hand_positions=tuple(map(tuple, rng.normal(size=(n, 3)) * 2)))
    sim = Sim(B, initial, SimParams())
    if water == "uniform":
        sim.set_current(rng.normal(size=(B, 3)) * 0.3)
    if water == "field":
        sim.set_current_field(CurrentField(gust=(0.2, 0.1, 0.0), gust_frequency=0.3, shear=0.01, vortex_strength=2.0))
    sim.set_state(
        rng.normal(size=(B, n, 3)) * 2,
        rng.uniform(-1.2, 1.2, (B, n)),
        rng.uniform(-3, 3, (B, n)),
        rng.normal(size=(B, n, 3)),
        time=rng.uniform(0, 10, B),
    )

    def kinematics():
        sim.state = sim.state  # drop what was derived from it
        return sim.hand_position, sim.hand_velocity, sim.attitude_trig

    ref, fast = both(kinematics, ran=[Sim._kinematics])
    # the shared trigonometry is the state's own, to the bit
    s = sim.state
    np.testing.assert_array_equal(
        ref[2], np.stack((np.cos(s.pitch), np.sin(s.pitch), np.cos(s.yaw), np.sin(s.yaw)), -1)
    )
    for r, f in zip(ref, fast):
        np.testing.assert_array_equal(f, r)
        assert not f.flags.writeable
    contacts = sim.contacts
    ref, fast = both(contacts.vehicle_gaps, sim.state.center)
    np.testing.assert_array_equal(fast[1], ref[1])
    np.testing.assert_array_equal(fast[0], ref[0])
    assert ref[0].any() and not ref[0].all()


def test_cholesky_and_lu_fallback_solve_like_numpy():
    from escort_env.core.compiled import formation as control

    rng = np.random.default_rng(9)
    A = rng.normal(size=(21, 21))
    spd = A @ A.T + 1e-4 * np.eye(21)
    rhs = rng.normal(size=21)
    L = spd.copy()
    assert control._cholesky(L)
    x = rhs.copy()
    control._cholesky_solve(L, x)
    np.testing.assert_allclose(x, np.linalg.solve(spd, rhs), rtol=1e-8)
    assert not control._cholesky(np.array([[1.0, 2.0], [2.0, 1.0]]))  # indefinite: the LU path
    LU, piv = A.copy(), np.empty(21, dtype=np.int64)
    control._lu_factor(LU, piv)
    x = rhs.copy()
    control._lu_solve(LU, piv, x)
    np.testing.assert_allclose(x, np.linalg.solve(A, rhs), rtol=1e-9)


@pytest.mark.parametrize("preset", ["default", "paper", "plain"])
def test_adaptive_tick_equals_reference(preset):
    from escort_env.core.control.adaptive import GAIN_PRESETS, ParameterEstimator
    from escort_env.core.physics.dynamics import VehicleParams, parameter_vector

    rng = np.random.default_rng(10)
    shape = (30, 8)
    gains = GAIN_PRESETS[preset]
    estimators = [ParameterEstimator(shape, parameter_vector(VehicleParams()), gains) for _ in range(5)]
    limits = np.array(SimParams().actuator_limits)
    for step in range(5):
        args = dict(
            pitch=rng.uniform(-1.4, 1.4, shape),
            yaw=rng.uniform(-4, 4, shape),
            body_velocity=rng.normal(size=shape + (3,)),
            hand_velocity=rng.normal(size=shape + (3,)),
            hand_length=np.full(shape, 1.0),
            v_ref=rng.normal(size=shape + (3,)),
            v_ref_dot=rng.normal(size=shape + (3,)) * 3,
            dt=0.01,
            extra=rng.normal(size=shape + (3,)) * 50,
            limits=limits if step % 2 else None,
            message_age=rng.uniform(0, 2, (shape[0], 9)) if step > 2 else None,
        )
        with kernels_off():
            ref = estimators[0].tick(**args)
        with kernels_on(ParameterEstimator.tick):
            fast = estimators[1].tick(**args)
            shared = estimators[2].tick(**args, trig=attitude_trig(args["pitch"], args["yaw"]))
            fast_clipped = estimators[3].tick(**args, saturate=True)
        with kernels_off():
            ref_clipped = estimators[4].tick(**args, saturate=True)
        # saturation inside the kernel: numpy's clip of the same τ̄, and the same adaptation
        lim = args["limits"]
        for clipped, plain in ((fast_clipped, fast), (ref_clipped, ref)):
            np.testing.assert_array_equal(clipped, plain if lim is None else np.minimum(np.maximum(plain, -lim), lim))
        if lim is not None:
            assert (np.abs(fast) > lim).any()  # the clip is not vacuous
        np.testing.assert_array_equal(estimators[3].phi_hat, estimators[1].phi_hat)
        np.testing.assert_array_equal(estimators[4].phi_hat, estimators[0].phi_hat)
        np.testing.assert_allclose(fast, ref, rtol=1e-12, atol=1e-9)
        np.testing.assert_array_equal(shared, fast)  # the shared trigonometry: the same bits
        np.testing.assert_array_equal(estimators[2].phi_hat, estimators[1].phi_hat)
        np.testing.assert_allclose(estimators[1].phi_hat, estimators[0].phi_hat, rtol=1e-12, atol=1e-12)
    moved = estimators[0].phi_hat != estimators[0].start
    assert moved.any() and (not gains.adapt_freeze or not moved.all())


def test_edge_deviation_equals_reference():
    from escort_env.core.rules.predicates import edge_deviation

    rng = np.random.default_rng(11)
    p = rng.normal(size=(40, 9, 3)) * 5
    edges = minimally_rigid_edges(rng.normal(size=(9, 3)))
    distance = rng.uniform(1, 8, (40, len(edges)))
    ref, fast = both(edge_deviation, p, distance, edges)
    np.testing.assert_array_equal(fast, ref)
    ref, fast = both(edge_deviation, p, distance[0], edges)  # one set of distances for every scene
    np.testing.assert_array_equal(fast, ref)


@pytest.mark.parametrize(
    "name, overrides",
    [("static_obstacles", []), ("dynamic_obstacles", []), ("spiral", ["disturbances=realistic"])],
)
def test_closed_loop_metrics_equal_with_kernels_on_and_off(name, overrides):
    """The whole closed loop (world, expert, metrics) over 5 s: the kernels change nothing beyond
    rounding (the expert's kernels sum in another order; everything else is bit-identical)."""
    from baselines import make_expert
    from escort_env.core.control.formation import _inside_hull
    from escort_env.core.guidance.planner import Planner
    from escort_env.core.physics.contacts import Contacts
    from escort_env.core.physics.sim import Sim
    from escort_env.scenarios import make_scenario
    from escort_env.tools.episode import run_scenario

    scenario = make_scenario(name).replace(duration=5.0).with_overrides(overrides)
    ref, fast = both(
        lambda: run_scenario(scenario, make_expert, [0, 1], progress=False)[0],
        ran=[Sim._kinematics, Sim._saturated, Contacts._end_contacts, Planner._advanced, _inside_hull],
    )
    for r, f in zip(ref, fast):
        for key, value in r.items():
            if key == "wall_time_s":
                continue
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                assert f[key] == value, key
                continue
            assert f[key] == pytest.approx(value, rel=1e-9, abs=1e-9), key
