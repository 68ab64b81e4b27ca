"""The step's small kernels against their numpy references: the envelope check, the contact
broad phase and the formation-scale filter (the rest: ``test_compiled.py``)."""

from __future__ import annotations

import contextlib

import numpy as np
import pytest

from escort_env.core import compiled
from escort_env.core.physics.obstacles import FAR_DISTANCE, Obstacle, ObstacleField
from escort_env.core.physics.state import SimParams
from tests.kernels import both

pytestmark = pytest.mark.skipif(not compiled.available(), reason="numba is not installed")


def test_envelope_check_equals_reference_with_nan_inf_and_out_of_range():
    from escort_env.core.physics.sim import InitialConditions, Sim

    rng = np.random.default_rng(11)
    B, n = 40, 4
    sim = Sim(B, InitialConditions(hand_positions=tuple(map(tuple, rng.normal(size=(n, 3))))), SimParams())
    env = Sim.ENVELOPE
    center = rng.normal(size=(B, n, 3)) * 10
    eta = rng.normal(size=(B, n, 3))
    pitch, yaw = rng.uniform(-1, 1, (B, n)), rng.uniform(-3, 3, (B, n))
    # one fault per scene from 1 on: each kind of value the check must catch, and a value on its bound
    center[1, 0, 2] = np.nan
    center[2, 3, 0] = -np.inf
    center[3, 1, 1] = 1.01 * env["position"]
    center[4, 1, 1] = env["position"]  # on the bound: inside
    eta[5, 2, 0] = 2 * env["speed"]
    eta[6, 0, 1] = -2 * env["rate"]
    eta[7, 3, 2] = np.nan
    pitch[8, 1] = np.inf
    yaw[9, 2] = np.nan
    eta[10, 1, 0] = env["rate"]  # a surge between the rate bound and the speed bound: inside
    ref, fast = both(sim._outside_envelope, center, eta, pitch, yaw)
    np.testing.assert_array_equal(fast, ref)
    assert fast.dtype == np.bool_ and fast.shape == (B,)
    assert fast[[1, 2, 3, 5, 6, 7, 8, 9]].all() and not fast[[0, 4, 10]].any() and not fast[11:].any()


def test_period_contact_pass_equals_the_references_and_its_broad_phase_covers_theirs():
    """``period_contacts`` against ``Contacts.obstacle_clearance``, ``Contacts.vehicle_gaps`` and
    the broad phase's numpy tests, on scenes where pairs sit just inside, on and just outside
    contact: the same clearances (bits) and contact flags; the broad phase says "near" wherever
    the reference does (and may say it a hair beyond, which changes no contact); both of its
    answers come up."""
    from escort_env.core.physics.contacts import Contacts
    from tests.test_compiled import _field

    rng = np.random.default_rng(12)
    n = 9
    # slots of one kind in every scene, and of either kind per scene; blocks of 64 scenes, whole and not
    mixed = [
        [
            Obstacle(
                kind=("sphere", "cylinder")[int(rng.integers(2))],
                center=tuple(rng.uniform(-15, 15, 3)),
                radius=float(rng.uniform(0.5, 4)),
                height=float(rng.uniform(1, 20)),
            )
            for _ in range(int(rng.integers(0, 5)))
        ]
        for _ in range(150)
    ]
    fields = [_field(48, rng), ObstacleField.build(mixed, 150), ObstacleField.build([], 20)]
    params = SimParams()
    r = params.collision_radius
    seen = set()
    for trial in range(60):
        field = fields[trial % 6 // 2]
        B = field.num_scenes
        contacts = Contacts(field, n, params)
        i, j = contacts._pairs
        planted = trial % 2 == 0
        if planted:
            center = rng.uniform(-12, 12, size=(B, n, 3))
        else:  # the vehicles 6 m apart on a line: no pair near
            center = np.arange(n)[None, :, None] * np.array([6.0, 0.0, 0.0]) + rng.uniform(-20, 20, (B, 1, 3))
        # pairs at exactly, just under and just over the contact distance 2r
        for b in range(0, B if planted else 0, 3):
            direction = rng.normal(size=3)
            direction /= np.linalg.norm(direction)
            distance = 2 * r * (1 + rng.choice([-1e-12, 0.0, 1e-12, -1e-3, 1e-3]))
            center[b, 1] = center[b, 0] + distance * direction
        time = rng.uniform(0, 100, B)
        travel = rng.uniform(0, 0.3, (B, n)) * rng.uniform(0, 2)
        obstacle_travel = rng.uniform(0, 0.2, B)
        with compiled.disabled():
            obstacle_ref, clearance_ref = contacts.obstacle_clearance(center, time)
            vehicle_ref, gap = contacts.vehicle_gaps(center)
        near_ref = (
            bool(np.any(clearance_ref - travel - obstacle_travel[:, None] <= 0.0)),
            bool(np.any(gap - travel[:, i] - travel[:, j] <= 0.0)),
        )
        obstacle, clearance, vehicle, *near = compiled.period_contacts(
            field, center, time, FAR_DISTANCE, r, travel, obstacle_travel, i, j
        )
        np.testing.assert_array_equal(clearance.view(np.int64), clearance_ref.view(np.int64))
        np.testing.assert_array_equal(obstacle, obstacle_ref)
        np.testing.assert_array_equal(vehicle, vehicle_ref)
        assert near[0] == near_ref[0] and (near[1] or not near_ref[1])
        # the squared test with its slack against the exact one, pair by pair
        d = np.linalg.norm(center[:, i] - center[:, j], axis=-1)
        exact = d - 2 * r - travel[:, i] - travel[:, j] <= 0.0
        assert near[1] == bool(exact.any()) or not near_ref[1]
        seen.add(tuple(near_ref))
        if planted:
            assert vehicle_ref.any() and not vehicle_ref.all()
    assert len({near for near, _ in seen}) == 2 and len({near for _, near in seen}) == 2


def test_a_near_miss_takes_the_substep_checks_with_the_kernels_on():
    """With the kernels on, a fast vehicle's pass by an obstacle goes through the substep checks
    (the fused pass's broad phase) and reports what the reference reports."""
    from escort_env.core.physics.contacts import Contacts
    from escort_env.core.physics.sim import InitialConditions, Sim

    field = [Obstacle(center=(2.25, 0.0, 0.0), radius=0.05)]  # between two period ends
    ic = InitialConditions(hand_positions=((0.0, 0.0, 0.0), (0.0, 30.0, 0.0)))
    results = []
    for on in (True, False):
        sim = Sim(1, ic, SimParams(), obstacles=field)
        level = np.zeros((1, 2))
        start = np.array([[[0.0, 0.0, 0.0], [0.0, 30.0, 0.0]]])
        sim.set_state(start, level, level, np.array([[[150.0, 0.0, 0.0], [0.0, 0.0, 0.0]]]))
        with contextlib.nullcontext() if on else compiled.disabled(), compiled.trace() as ran:
            hit, end_clearance = False, []
            for _ in range(5):  # 1.5 m per period: the 1.1 m contact zone fits between two ends
                state = sim.step(np.zeros((1, 2, 3)))
                hit |= bool(state.obstacle_contact[0, 0])
                end_clearance.append(state.obstacle_clearance[0, 0])
        results.append((hit, state.center.copy(), state.obstacle_clearance.copy()))
        assert bool(ran.ran(Contacts._end_contacts)) == on and bool(ran.ran(ObstacleField.clearance)) == on
        assert min(end_clearance) > 0.0  # no period ended in contact: only the substeps saw it
    assert results[0][0] and results[1][0]
    np.testing.assert_array_equal(results[0][1], results[1][1])
    np.testing.assert_array_equal(results[0][2], results[1][2])


def test_formation_scale_filter_equals_reference():
    """Guidance.step's scale filter and the distances scaled by it, kernels against numpy:
    masked scenes, the floor, obstacles near and far (the target scale moves between the floor
    and 1)."""
    from escort_env.core.control.formation import cube_formation
    from escort_env.core.guidance.guidance import Guidance, ReconfigParams, Route, scale_filter_step, scaled_distances
    from escort_env.core.guidance.planner import Planner, PlannerParams

    rng = np.random.default_rng(13)
    B = 16
    formation = cube_formation()
    field = ObstacleField.build([[Obstacle(center=(float(x), 0.0, 0.0), radius=2.0)] for x in rng.uniform(3, 30, B)], B)

    def run():
        g = Guidance(formation, Route(goal=(60.0, 0.0, 0.0)), PlannerParams(), ReconfigParams(), B, 0.01, 0.5)
        g.reset(np.zeros((B, 3)), np.zeros(B))
        time = np.zeros(B)
        out = []
        for k in range(300):
            mask = rng_masks[k]
            o = g.step(time, field, mask)
            time = time + 0.01
            out += [o.scale, o.scale_rate, o.scale_accel, o.waypoint, o.distance, o.distance_rate, o.dv_rate]
        return out

    rng_masks = [None if k % 3 else rng.uniform(size=B) < 0.7 for k in range(300)]
    ref, fast = both(run, ran=[Planner._advanced, scale_filter_step, scaled_distances, ObstacleField.clearance])
    for r, f in zip(ref, fast):
        assert f.shape == r.shape
        np.testing.assert_array_equal(f.view(np.int64), r.view(np.int64))
    scales = np.array(ref[0::7])
    assert scales.min() < 0.999 and scales.max() == 1.0  # the filter moved
    assert np.abs(np.array(ref[6::7])).max() > 0  # and with it the scaled distances' d/dt(d ḋ)


def test_formation_reference_lanes_equal_the_scene_by_scene_kernel_bit_for_bit():
    """The lane kernel (LANES scenes per block, scenes innermost) does each scene's arithmetic in
    the scalar kernel's order: whole blocks, the tail after them and a scene whose Cholesky
    fails (coincident vehicles, no damping: the LU fallback) all give the same bits, the lane
    kernel touching only the structural non-zeros of G, Ġ and the factor, for the escorts-only
    law and the full law (the HOV controlled too: a denser S)."""
    from escort_env.core.compiled import formation as control
    from escort_env.core.control.formation_law import controlled_incidence as _controlled_incidence
    from escort_env.core.control.rigidity import minimally_rigid_edges

    rng = np.random.default_rng(14)
    B, n = 2 * control.LANES + 5, 9
    nominal = rng.normal(size=(n, 3)) * 4
    edges = minimally_rigid_edges(nominal).astype(np.int64)
    l = len(edges)
    for damping, controlled in ((0.05, np.arange(n - 1)), (0.0, np.arange(n - 1)), (0.05, np.arange(n))):
        incidence = _controlled_incidence(edges, controlled, n)
        m = len(controlled)
        p = nominal + rng.normal(size=(B, n, 3)) * 0.3
        p[3] = p[3, 0]  # every vehicle of scene 3 at one point: G = 0
        args = [
            p,
            rng.normal(size=(B, n, 3)),
            edges,
            *incidence,
            np.linalg.norm(nominal[edges[:, 0]] - nominal[edges[:, 1]], axis=-1) * rng.uniform(0.9, 1.1, (B, 1)),
            rng.normal(size=(B, l)) * 0.1,
            rng.normal(size=(B, l)) * 0.1,
            rng.normal(size=(B, 3)),
            rng.normal(size=(B, 3)),
            0.4,
            damping,
        ]
        outs = [[np.empty((B, m, 3)) for _ in range(3)] + [np.empty((B, l))] for _ in range(2)]
        pattern = control.cholesky_pattern(incidence[1])
        with np.errstate(all="ignore"):
            control._formation_reference(B, *args, *outs[0])
            control._formation_reference_lanes(B, *args[:5], pattern, *args[5:], *outs[1])
        for scalar, lanes in zip(*outs):
            np.testing.assert_array_equal(lanes, scalar)
        assert np.isfinite(outs[0][0][np.arange(B) != 3]).all()


def test_cholesky_pattern_holds_every_non_zero_of_the_factor():
    """The factor of a positive definite matrix with S's zeros has no non-zero outside the pattern
    (LAPACK's factor of random such matrices), and the pattern is no fuller than it must be: each
    of its fill-ins is non-zero in those factors. The named scenarios' frameworks list their edges
    in an order that keeps the factor sparse (why the lane kernel skips the rest)."""
    from escort_env.core.compiled import formation as control
    from escort_env.core.control.formation_law import controlled_incidence as _controlled_incidence
    from escort_env.core.control.rigidity import minimally_rigid_edges

    rng = np.random.default_rng(5)
    n = 9
    edges = minimally_rigid_edges(rng.normal(size=(n, 3)) * 4).astype(np.int64)
    for controlled in (np.arange(n - 1), np.arange(n)):
        S = _controlled_incidence(edges, controlled, n)[1]
        pattern = control.cholesky_pattern(S).astype(bool)
        assert pattern.shape == S.shape and not np.triu(pattern, 1).any()
        assert pattern[np.tril(S != 0)].all()
        seen = np.zeros_like(pattern)
        for _ in range(5):
            P = rng.normal(size=(len(edges), 3))
            G = S * (P @ P.T) + 0.1 * np.eye(len(S))
            L = np.linalg.cholesky(G)
            assert np.all(L[~pattern] == 0.0)
            seen |= np.abs(L) > 1e-14
        np.testing.assert_array_equal(seen, pattern)
    from baselines import make_expert
    from escort_env.task.spec import EscortSpec

    for name in ("spiral", "static_obstacles"):
        expert = make_expert(EscortSpec.make(name), 1)
        S = expert._incidence[1]
        assert control.cholesky_pattern(S).sum() < 0.5 * len(S) * (len(S) + 1) / 2


@pytest.mark.parametrize("margin", [0.0, 0.3])
def test_hull_lanes_equal_the_row_by_row_kernel(margin):
    """The hull test's lane kernel gives the row-by-row kernel's answers: whole blocks and the
    tail, targets in and out, coincident escorts, a flat hull, a NaN target."""
    from escort_env.core.compiled import hull as geometry
    from escort_env.core.control.formation import _triples, cube_formation

    rng = np.random.default_rng(15)
    N, k = 2 * geometry.HULL_LANES + 7, 8
    escorts = cube_formation().offsets[:k][None] + rng.normal(size=(N, k, 3)) * 0.5
    target = rng.normal(size=(N, 3)) * 3
    escorts[5] = escorts[5, 0]
    escorts[7, :, 2] = 0.0
    target[9] = np.nan
    triples = _triples(k)
    scalar, lanes = np.empty(N, dtype=bool), np.empty(N, dtype=bool)
    with np.errstate(all="ignore"):
        geometry._inside_hull(N, escorts, target, triples, margin, scalar)
        geometry._inside_hull_lanes(N, escorts, target, triples, margin, lanes)
    np.testing.assert_array_equal(lanes, scalar)
    assert 0.3 < scalar.mean() < 0.95 and not scalar[[5, 7, 9]].any()


def test_reward_edge_sums_equal_the_product():
    """The rewards' formation term: each agent's own edges summed in a kernel (no BLAS call)
    equals the reference's product with the incidence to rounding (BLAS sums in its own order),
    also for an agent without edges; an incidence that is not 0/1 goes to the product."""
    from escort_env.core.rules.reward import own_edge_sums

    rng = np.random.default_rng(21)
    B, A, l = 300, 8, 21
    incidence = (rng.uniform(size=(A, l)) < 0.3).astype(float)
    incidence[3] = 0.0  # an agent that touches no edge
    errors = rng.uniform(0, 3, (B, l))
    ref, fast = both(own_edge_sums, errors, incidence)
    np.testing.assert_allclose(fast, ref, rtol=1e-14, atol=0)
    assert (fast[:, 3] == 0).all()
    weighted = incidence * 0.5  # not 0/1: the product, in both paths
    ref, fast = both(own_edge_sums, errors, weighted, ran=())
    np.testing.assert_array_equal(fast, ref)


def test_fused_rewards_match_the_reference_and_step_aside_for_other_inputs():
    """All five terms and the total in one kernel; float32 actions (a user's own front) go to the
    numpy path. Four terms are the reference's bits (their sums run in an order fixed by the
    code). The formation term's reference is ``edge_error**2 @ incidence.T``, a BLAS product
    whose summing order is chosen by the CPU's kernel (SIMD width, alignment): the kernel sums
    each agent's edges left to right, so the two agree to a few ulp, not to the bit (on an
    AMD EPYC without AVX-512, 2 of 2056 entries differ by 1 ulp); the total inherits that."""
    from escort_env.core.compiled import reward as reward_kernels
    from escort_env.core.rules.reward import RewardWeights, agent_rewards, own_edge_sums

    rng = np.random.default_rng(22)
    B, A, l = 257, 8, 21
    incidence = (rng.uniform(size=(A, l)) < 0.3).astype(float)
    incidence[5] = 0.0
    weights = RewardWeights(formation=1.3, tracking=0.07, control=0.011, collision=9.0, escort=0.2)
    actions = rng.uniform(-1, 1, (B, A, 3))
    actions[0] = 0.0
    actions[1] = -0.0
    args = (
        weights,
        rng.uniform(0, 3, (B, l)) * rng.uniform(0, 1, (B, 1)) ** 4,
        incidence,
        rng.uniform(0, 2, B),
        actions,
        (rng.uniform(size=(B, A + 1)) < 0.1)[:, :A],  # a strided view, as the task hands it
        rng.uniform(size=B) < 0.5,
    )
    (ref, ref_terms), (fast, fast_terms) = both(agent_rewards, *args)
    assert list(fast_terms) == list(ref_terms)
    for name in ref_terms:
        if name == "formation":
            np.testing.assert_array_max_ulp(fast_terms[name], ref_terms[name], maxulp=4)
        else:
            np.testing.assert_array_equal(fast_terms[name].view(np.int64), ref_terms[name].view(np.int64), err_msg=name)
    # the total is a sum of the terms: a few ulp of the largest term it adds
    largest = np.max([np.abs(term) for term in ref_terms.values()], axis=0)
    np.testing.assert_array_less(np.abs(fast - ref), 4 * np.spacing(largest) + np.finfo(float).tiny)
    single = args[:4] + (actions.astype(np.float32),) + args[5:]
    assert not reward_kernels.rewards_eligible(*single)
    (ref, _), (fast, _) = both(agent_rewards, *single, ran=[own_edge_sums])  # only the edge sums
    np.testing.assert_allclose(fast, ref, rtol=1e-14, atol=1e-15)


@pytest.mark.parametrize("ramp_time", [10.0, 0.0])
def test_spiral_reference_equals_reference(ramp_time):
    """The spiral route's reference kernel gives the numpy reference's bits: before, at and after
    the ramp, at t = 0, and at long times (large angles)."""
    from escort_env.core.guidance.guidance import Route

    route = Route(kind="spiral", radius=12.5, angular_rate=0.07, climb_rate=-0.2, phase=0.3, ramp_time=ramp_time)
    rng = np.random.default_rng(5)
    t = np.concatenate(([0.0, ramp_time, ramp_time * 0.5, 1e-9], rng.uniform(0, 30, 40), rng.uniform(1e3, 1e5, 8)))
    ref, fast = both(route.reference, t, ran=[Route._reference])
    for r, f in zip(ref, fast):
        np.testing.assert_array_equal(f, r)
    one = both(route.reference, t[5:6], ran=[Route._reference])  # B = 1, as the single environment asks
    for r, f in zip(*one):
        np.testing.assert_array_equal(f, r)


def test_heading_wrap_and_input_saturation_give_the_references_bits():
    """``wrap_angles`` is ``state.wrap_angle`` to the bit (at ±π, multiples of 2π, ±0, huge
    angles); ``saturate_finite`` is the step's clip and the fronts' action clip, and finds the
    first non-finite value (which the reference then names)."""
    from escort_env.core.physics.sim import InitialConditions, Sim
    from escort_env.core.physics.state import wrap_angle
    from escort_env.core.validation import unit_actions

    rng = np.random.default_rng(23)
    special = [np.pi, -np.pi, 0.0, -0.0, 3 * np.pi, -3 * np.pi, 2 * np.pi, -2 * np.pi, 1e300, -1e300]
    special += [np.nextafter(np.pi, 0), np.nextafter(-np.pi, 0), np.pi * 1e10, 7.5e-320]
    special += [np.nextafter(np.pi, 4), np.nextafter(-np.pi, -4), np.nextafter(np.pi, 0) - 2 * np.pi]
    # the kernel skips the remainder inside (0, 2π) after the shift: the common case, and its edges
    inside = rng.uniform(-np.pi, np.pi, size=3000)
    angles = np.concatenate([rng.normal(size=3000) * 10, rng.normal(size=3000) * 1e7, inside, special])
    angles = angles[: len(angles) // 9 * 9].reshape(-1, 9)
    ref, fast = both(wrap_angle, angles)
    np.testing.assert_array_equal(fast.view(np.int64), ref.view(np.int64))
    limits = (400.0, 200.0, 200.0)
    sim = Sim(
        50,
        InitialConditions(hand_positions=tuple((3.0 * k, 0.0, 0.0) for k in range(9))),
        SimParams(actuator_limits=limits),
    )
    tau = rng.normal(size=(50, 9, 3)) * 300
    tau[0, 0] = [-0.0, 0.0, 400.0]
    ref, fast = both(sim._saturated, tau)
    np.testing.assert_array_equal(fast.view(np.int64), ref.view(np.int64))
    actions = rng.normal(size=(450, 3)).astype(np.float32) * 2
    ref, fast = both(unit_actions, actions, 450)
    np.testing.assert_array_equal(fast.view(np.int64), ref.view(np.int64))
    tau[7, 2, 1] = np.inf
    assert compiled.saturate_finite(tau, np.array(limits))[1] == np.ravel_multi_index((7, 2, 1), tau.shape)
    for path in (contextlib.nullcontext(), compiled.disabled()):
        with path, pytest.raises(ValueError, match=r"tau_bar must be finite; found inf at index \[7, 2, 1\]"):
            sim._saturated(tau)
    actions[9, 1] = np.nan
    for path in (contextlib.nullcontext(), compiled.disabled()):
        with path, pytest.raises(ValueError, match=r"actions must be finite; found nan at row 9"):
            unit_actions(actions, 450)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_sim_step_names_a_non_finite_input_with_the_kernels_on(bad):
    from escort_env.core.physics.sim import InitialConditions, Sim

    sim = Sim(3, InitialConditions(hand_positions=((0.0, 0.0, 0.0), (2.0, 0.0, 0.0))), SimParams())
    tau = np.zeros((3, 2, 3))
    tau[2, 1, 0] = bad
    with pytest.raises(ValueError, match=r"tau_bar must be finite; found .* at index \[2, 1, 0\]"):
        sim.step(tau)
    sim.step(np.zeros((3, 2, 3), dtype=np.float32))  # another dtype: the numpy path, no error


@pytest.mark.parametrize("goal", [None, (5.0, -2.0, 1.0)])
def test_step_outcome_equals_its_reference_with_nan_and_ties(goal):
    """``predicates.step_outcome``, kernel against numpy: edge errors and their maximum (a NaN
    scene stays NaN, ties), tracking error, the goal test at its tolerance, contact flags."""
    from escort_env.core.control.formation import cube_formation
    from escort_env.core.rules.predicates import step_outcome

    rng = np.random.default_rng(31)
    formation = cube_formation()
    edges = formation.edges
    B, n = 70, formation.num_vehicles
    position = rng.normal(size=(B, n, 3)) * 5
    distance = rng.uniform(1, 8, (B, len(edges)))
    position[3, 2, 1] = np.nan  # a NaN edge error in the middle of scene 3's edges
    position[4] = 0.0  # every edge error of scene 4 equals its desired distance: no sign flips
    distance[4] = 2.0  # ... and ties everywhere
    waypoint = rng.normal(size=(B, 3)) * 5
    hov = n - 1
    if goal is not None:  # a scene on the tolerance, one inside, one outside
        position[10, hov] = np.array(goal) + [3.0, 0.0, 0.0]
        position[11, hov] = np.array(goal) + [0.0, 2.9, 0.0]
        position[12, hov] = np.array(goal) + [0.0, 0.0, -3.1]
    obstacle_contact = rng.random((B, n)) < 0.05
    vehicle_contact = rng.random((B, n)) < 0.05
    vehicles = np.arange(n - 1)
    args = (position, distance, edges, waypoint, hov, goal, 3.0, obstacle_contact, vehicle_contact, vehicles)
    ref, fast = both(step_outcome, *args)
    for name, r, f in zip(ref._fields, ref, fast):
        assert f.shape == r.shape and f.dtype == r.dtype, name
        np.testing.assert_array_equal(f, r, err_msg=name)
    assert np.isnan(fast.worst_edge[3]) and not np.isnan(fast.worst_edge[[0, 1, 2, 4]]).any()
    if goal is not None:
        assert fast.goal_reached[[10, 11]].all() and not fast.goal_reached[12]
    assert fast.contact.any() and fast.any_contact.any() and not fast.any_contact.all()


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_vec_env_action_check_and_clip_equal_the_reference(dtype):
    """``BatchVecEnv.step_async`` with the kernel: np.clip's values, in float64, for float32 and
    float64 actions (±0, the bounds, beyond them); a NaN still named by the reference's error."""
    import escort_env

    venv = escort_env.vector_env(num_scenes=3, scenario="spiral")
    venv.seed(0)
    venv.reset()
    rng = np.random.default_rng(41)
    actions = (rng.normal(size=(venv.num_envs, 3)) * 2).astype(dtype)
    actions[0] = [-0.0, 1.0, -1.0]
    taken = []
    for on in (True, False):
        with contextlib.nullcontext() if on else compiled.disabled():
            venv.step_async(actions)
            taken.append(venv._actions)
            venv._actions = None
    assert taken[0].dtype == taken[1].dtype == np.float64
    np.testing.assert_array_equal(taken[0].view(np.int64), taken[1].view(np.int64))
    actions[5, 1] = np.nan
    with pytest.raises(ValueError, match=r"actions must be finite; found nan at row 5"):
        venv.step_async(actions)


@pytest.mark.parametrize("per_scene", [False, True])
def test_desired_velocity_equals_its_reference_on_views(per_scene):
    """``target.desired_velocity`` (eq. 46c), kernel against numpy, for the HOV's rows as views
    into (B, n, 3) arrays and a gain that is one number or one per scene (B, 1)."""
    from escort_env.core.control.target import desired_velocity

    rng = np.random.default_rng(43)
    B, n = 97, 9  # from target.KERNEL_ROWS scenes on
    p, p_dot = rng.normal(size=(B, n, 3)) * 10, rng.normal(size=(B, n, 3))
    p_t, v_t, a_t = (rng.normal(size=(B, 3)) for _ in range(3))
    k_t = rng.uniform(0.2, 2.0, (B, 1)) if per_scene else 0.5
    ref, fast = both(desired_velocity, p_t, v_t, a_t, p[:, -1], p_dot[:, -1], k_t)
    for r, f in zip(ref, fast):
        np.testing.assert_array_equal(f.view(np.int64), r.view(np.int64))
