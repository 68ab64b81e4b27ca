"""The step's small kernels against their numpy references: the envelope check, the contact
broad phase and the formation-scale filter (the rest: ``test_compiled.py``)."""

from __future__ import annotations

import numpy as np
import pytest

from escort_env.core import compiled
from escort_env.core.obstacles import Obstacle, ObstacleField
from escort_env.core.state import SimParams
from tests.test_compiled import both

pytestmark = pytest.mark.skipif(not compiled.available(), reason="numba is not installed")


def test_envelope_check_equals_reference_with_nan_inf_and_out_of_range():
    from escort_env.core.sim import InitialConditions, Sim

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


@pytest.mark.parametrize("pairs", [True, False])
def test_contact_broad_phase_equals_reference(pairs):
    from escort_env.core.sim import InitialConditions, Sim

    rng = np.random.default_rng(12)
    B, n = 30, 5 if pairs else 1
    sim = Sim(B, InitialConditions(hand_positions=tuple(map(tuple, rng.normal(size=(n, 3)) * 4))), SimParams())
    contacts = sim.contacts
    i, j = contacts._pairs
    seen = set()
    for _ in range(200):
        # the least clearance and gap drawn per trial, so that both answers come up
        clearance = rng.uniform(-0.3, 1.5) + rng.uniform(0, 3.0, (B, n))
        travel = rng.uniform(0, 0.3, (B, n))
        obstacle_travel = rng.uniform(0, 0.2, B)
        gap = rng.uniform(-0.3, 1.5) + rng.uniform(0, 4.0, (B, len(i)))
        ref = (
            bool(np.any(clearance - travel - obstacle_travel[:, None] <= 0.0)),
            bool(len(i) and np.any(gap - travel[:, i] - travel[:, j] <= 0.0)),
        )
        fast = compiled.near_contact(clearance, travel, obstacle_travel, gap, i, j)
        assert fast == ref
        seen.add(ref)
    assert len(seen) >= (3 if pairs else 2)  # both answers of each test were exercised


def test_formation_scale_filter_equals_reference():
    """Guidance.step's scale filter, kernel against numpy: masked scenes, the floor, obstacles
    near and far (the target scale moves between the floor and 1)."""
    from escort_env.core.formation import cube_formation
    from escort_env.core.guidance import Guidance, ReconfigParams, Route
    from escort_env.core.planner import PlannerParams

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
            out += [o.scale, o.scale_rate, o.scale_accel, o.waypoint]
        return out

    rng_masks = [None if k % 3 else rng.uniform(size=B) < 0.7 for k in range(300)]
    ref, fast = both(run)
    for r, f in zip(ref, fast):
        np.testing.assert_array_equal(f, r)
    scales = np.array(ref[0::4])
    assert scales.min() < 0.999 and scales.max() == 1.0  # the filter moved


def test_formation_reference_lanes_equal_the_scene_by_scene_kernel_bit_for_bit():
    """The lane kernel (LANES scenes per block, scenes innermost) does each scene's arithmetic in
    the scalar kernel's order: whole blocks, the tail after them and a scene whose Cholesky
    fails (coincident vehicles, no damping: the LU fallback) all give the same bits."""
    from baselines.rg_sapf import _controlled_incidence
    from escort_env.core.compiled import formation as control
    from escort_env.core.rigidity import minimally_rigid_edges

    rng = np.random.default_rng(14)
    B, n = 2 * control.LANES + 5, 9
    nominal = rng.normal(size=(n, 3)) * 4
    edges = minimally_rigid_edges(nominal).astype(np.int64)
    l = len(edges)
    for damping in (0.05, 0.0):
        p = nominal + rng.normal(size=(B, n, 3)) * 0.3
        p[3] = p[3, 0]  # every vehicle of scene 3 at one point: G = 0
        args = [
            p,
            rng.normal(size=(B, n, 3)),
            edges,
            *_controlled_incidence(edges, np.arange(n - 1), n),
            np.linalg.norm(nominal[edges[:, 0]] - nominal[edges[:, 1]], axis=-1) * rng.uniform(0.9, 1.1, (B, 1)),
            rng.normal(size=(B, l)) * 0.1,
            rng.normal(size=(B, l)) * 0.1,
            rng.normal(size=(B, 3)),
            rng.normal(size=(B, 3)),
            0.4,
            damping,
        ]
        outs = [[np.empty((B, n - 1, 3)) for _ in range(3)] + [np.empty((B, l))] for _ in range(2)]
        with np.errstate(all="ignore"):
            control._formation_reference(B, *args, *outs[0])
            control._formation_reference_lanes(B, *args, *outs[1])
        for scalar, lanes in zip(*outs):
            np.testing.assert_array_equal(lanes, scalar)
        assert np.isfinite(outs[0][0][np.arange(B) != 3]).all()


@pytest.mark.parametrize("margin", [0.0, 0.3])
def test_hull_lanes_equal_the_row_by_row_kernel(margin):
    """The hull test's lane kernel gives the row-by-row kernel's answers: whole blocks and the
    tail, targets in and out, coincident escorts, a flat hull, a NaN target."""
    from escort_env.core.compiled import hull as geometry
    from escort_env.core.formation import _triples, cube_formation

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
    equals the reference's product with the incidence, also for an agent without edges; an
    incidence that is not 0/1 goes to the product."""
    from escort_env.core.reward import RewardWeights, agent_rewards

    rng = np.random.default_rng(21)
    B, A, l = 300, 8, 21
    incidence = (rng.uniform(size=(A, l)) < 0.3).astype(float)
    incidence[3] = 0.0  # an agent that touches no edge
    args = (
        RewardWeights(),
        rng.uniform(0, 3, (B, l)),
        incidence,
        rng.uniform(0, 2, B),
        rng.uniform(-1, 1, (B, A, 3)),
        rng.uniform(size=(B, A)) < 0.1,
        rng.uniform(size=B) < 0.5,
    )
    (ref, ref_terms), (fast, fast_terms) = both(agent_rewards, *args)
    np.testing.assert_allclose(fast_terms["formation"], ref_terms["formation"], rtol=1e-14, atol=0)
    np.testing.assert_allclose(fast, ref, rtol=1e-14, atol=1e-15)
    assert (fast_terms["formation"][:, 3] == 0).all()
    weighted = incidence * 0.5  # not 0/1: the product, in both paths
    (ref, _), (fast, _) = both(agent_rewards, args[0], args[1], weighted, *args[3:])
    np.testing.assert_array_equal(fast, ref)
    assert compiled.edge_sums(args[1], weighted) is None


def test_fused_rewards_give_the_references_bits_and_step_aside_for_other_inputs():
    """All five terms and the total in one kernel: the numpy reference's bits (its sums in its
    order), for every term; float32 actions (a user's own front) go to the numpy path."""
    from escort_env.core.reward import RewardWeights, agent_rewards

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
    assert compiled.agent_rewards((1.0,) * 5, *args[1:]) is not None  # the kernel is what runs
    (ref, ref_terms), (fast, fast_terms) = both(agent_rewards, *args)
    assert list(fast_terms) == list(ref_terms)
    for name in ref_terms:
        np.testing.assert_array_equal(fast_terms[name].view(np.int64), ref_terms[name].view(np.int64), err_msg=name)
    np.testing.assert_array_equal(fast.view(np.int64), ref.view(np.int64))
    single = args[:4] + (actions.astype(np.float32),) + args[5:]
    assert compiled.agent_rewards((1.0,) * 5, *single[1:]) is None
    (ref, _), (fast, _) = both(agent_rewards, *single)
    np.testing.assert_array_equal(fast, ref)


@pytest.mark.parametrize("ramp_time", [10.0, 0.0])
def test_spiral_reference_equals_reference(ramp_time):
    """The spiral route's reference kernel gives the numpy reference's bits: before, at and after
    the ramp, at t = 0, and at long times (large angles)."""
    from escort_env.core.guidance import Route

    route = Route(kind="spiral", radius=12.5, angular_rate=0.07, climb_rate=-0.2, phase=0.3, ramp_time=ramp_time)
    rng = np.random.default_rng(5)
    t = np.concatenate(([0.0, ramp_time, ramp_time * 0.5, 1e-9], rng.uniform(0, 30, 40), rng.uniform(1e3, 1e5, 8)))
    ref, fast = both(route.reference, t)
    for r, f in zip(ref, fast):
        np.testing.assert_array_equal(f, r)
    one = both(route.reference, t[5:6])  # B = 1, as the single environment asks
    for r, f in zip(*one):
        np.testing.assert_array_equal(f, r)


def test_heading_wrap_and_input_saturation_give_the_references_bits():
    """``wrap_angles`` is ``state.wrap_angle`` to the bit (at ±π, multiples of 2π, ±0, huge
    angles); ``saturate_finite`` is the step's clip, and finds the first non-finite value."""
    from escort_env.core.state import wrap_angle

    rng = np.random.default_rng(23)
    special = [np.pi, -np.pi, 0.0, -0.0, 3 * np.pi, -3 * np.pi, 2 * np.pi, -2 * np.pi, 1e300, -1e300]
    special += [np.nextafter(np.pi, 0), np.nextafter(-np.pi, 0), np.pi * 1e10, 7.5e-320]
    angles = np.concatenate([rng.normal(size=3000) * 10, rng.normal(size=3000) * 1e7, special])
    angles = angles[: len(angles) // 9 * 9].reshape(-1, 9)
    with compiled.disabled():
        reference = wrap_angle(angles)
    np.testing.assert_array_equal(compiled.wrap_angles(angles).view(np.int64), reference.view(np.int64))
    np.testing.assert_array_equal(wrap_angle(angles).view(np.int64), reference.view(np.int64))  # its dispatch
    limits = np.array([400.0, 200.0, 200.0])
    tau = rng.normal(size=(50, 9, 3)) * 300
    tau[0, 0] = [-0.0, 0.0, 400.0]
    out, bad = compiled.saturate_finite(tau, limits)
    assert bad == -1
    np.testing.assert_array_equal(out.view(np.int64), np.minimum(np.maximum(tau, -limits), limits).view(np.int64))
    tau[7, 2, 1] = np.inf
    assert compiled.saturate_finite(tau, limits)[1] == np.ravel_multi_index((7, 2, 1), tau.shape)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_sim_step_names_a_non_finite_input_with_the_kernels_on(bad):
    from escort_env.core.sim import InitialConditions, Sim

    sim = Sim(3, InitialConditions(hand_positions=((0.0, 0.0, 0.0), (2.0, 0.0, 0.0))), SimParams())
    tau = np.zeros((3, 2, 3))
    tau[2, 1, 0] = bad
    with pytest.raises(ValueError, match=r"tau_bar must be finite; found .* at index \[2, 1, 0\]"):
        sim.step(tau)
    sim.step(np.zeros((3, 2, 3), dtype=np.float32))  # another dtype: the numpy path, no error
