"""The vehicle model of docs/equations.md §1 against independent computations."""

import numpy as np
import pytest

from escort_env.core.physics.dynamics import (
    VehicleParams,
    body_acceleration,
    euler_lagrange,
    hand_force_to_body,
    hand_jacobian,
    hand_position,
    hand_velocity,
    heading,
    inverse_hand_jacobian,
    parameter_vector,
    regressor,
)

from .conftest import random_attitudes

N = 200


def random_params(rng) -> VehicleParams:
    D = rng.uniform(-0.2, 0.2, (3, 3))
    D = D @ D.T + np.diag(rng.uniform(0.05, 1.0, 3))  # positive definite, not diagonal
    return VehicleParams(
        mass=rng.uniform(5, 20),
        inertia_pitch=rng.uniform(0.1, 2),
        inertia_yaw=rng.uniform(0.01, 0.5),
        damping=D,
        hand_length=rng.uniform(0.2, 1.5),
    )


def test_defaults_are_the_papers():
    p = VehicleParams()
    assert (p.mass, p.inertia_pitch, p.inertia_yaw, p.hand_length) == (10.0, 0.8, 0.03, 0.5)
    np.testing.assert_array_equal(p.damping_matrix, np.diag([0.5, 0.05, 0.8]))


def test_jacobian_times_its_inverse_is_identity(rng):
    theta, phi = random_attitudes(rng, N, max_pitch=1.5)
    L = rng.uniform(0.1, 2.0, N)
    T = hand_jacobian(theta, phi, L)
    J = inverse_hand_jacobian(theta, phi, L)
    assert T.shape == J.shape == (N, 3, 3)
    np.testing.assert_allclose(J @ T, np.broadcast_to(np.eye(3), (N, 3, 3)), atol=1e-10)
    np.testing.assert_allclose(T @ J, np.broadcast_to(np.eye(3), (N, 3, 3)), atol=1e-10)
    # det T = −L² cos θ (docs/equations.md §1.2): singular exactly at θ = ±90°.
    np.testing.assert_allclose(np.linalg.det(T), -(L**2) * np.cos(theta), rtol=1e-10)


def test_hand_jacobian_is_the_derivative_of_the_hand_position(rng):
    """ṗ = T η (eq. 6) against central differences of p = c + L u (eq. 5) along (3a)."""
    theta, phi = random_attitudes(rng, N)
    L = rng.uniform(0.1, 2.0, N)
    eta = rng.normal(size=(N, 3))
    center = rng.normal(size=(N, 3))

    def p_at(h):
        c = center + h * eta[:, 0, None] * heading(
            theta, phi
        )  # ċ = v u, first order is enough for a central difference of p
        return hand_position(c, theta + h * eta[:, 1], phi + h * eta[:, 2], L)

    h = 1e-6
    fd = (p_at(h) - p_at(-h)) / (2 * h)
    T = hand_jacobian(theta, phi, L)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", T, eta), fd, atol=1e-8)
    np.testing.assert_allclose(hand_velocity(theta, phi, eta, L), fd, atol=1e-8)


def test_hand_force_maps_through_the_transpose(rng):
    theta, phi = random_attitudes(rng, N)
    L = rng.uniform(0.1, 2.0, N)
    tau = rng.normal(size=(N, 3))
    tau_bar = hand_force_to_body(theta, phi, tau, L)
    J = inverse_hand_jacobian(theta, phi, L)
    # τ = Jᵀ τ̄ (eq. 9)
    np.testing.assert_allclose(np.einsum("nji,nj->ni", J, tau_bar), tau, atol=1e-10)


def _matrices_independently(theta, phi, theta_dot, phi_dot, params, h=1e-6):
    """M, C, D from J built by matrix products, J̇ by central differences."""
    L = params.hand_length
    J = inverse_hand_jacobian(theta, phi, L)
    J_dot = (
        inverse_hand_jacobian(theta + h * theta_dot, phi + h * phi_dot, L)
        - inverse_hand_jacobian(theta - h * theta_dot, phi - h * phi_dot, L)
    ) / (2 * h)
    Mbar = np.diag(params.inertia_diag)
    Dbar = params.damping_matrix
    Jt = np.swapaxes(J, -1, -2)
    return Jt @ Mbar @ J, Jt @ Mbar @ J_dot, Jt @ Dbar @ J


def test_euler_lagrange_matrices_match_matrix_products(rng):
    params = random_params(rng)
    theta, phi = random_attitudes(rng, N)
    td, pd = rng.normal(size=(2, N))
    M, C, D = euler_lagrange(theta, phi, td, pd, params)
    M2, C2, D2 = _matrices_independently(theta, phi, td, pd, params)
    np.testing.assert_allclose(M, M2, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(C, C2, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(D, D2, rtol=1e-10, atol=1e-10)
    # Property 1: M symmetric positive definite.
    np.testing.assert_allclose(M, np.swapaxes(M, -1, -2), atol=1e-12)
    assert np.linalg.eigvalsh(M).min() > 0


@pytest.mark.parametrize("seed", range(3))
def test_regressor_reproduces_the_dynamics(seed):
    """Y ϕ = M μ̇ + C μ + D ṗ (eq. 10), relative error ≤ 1e-8 on random states."""
    rng = np.random.default_rng(seed)
    params = random_params(rng)
    theta, phi = random_attitudes(rng, N)
    td, pd = rng.normal(size=(2, N))
    p_dot, mu, mu_dot = rng.normal(size=(3, N, 3))
    M, C, D = euler_lagrange(theta, phi, td, pd, params)
    lhs = np.einsum("nij,nj->ni", M, mu_dot) + np.einsum("nij,nj->ni", C, mu) + np.einsum("nij,nj->ni", D, p_dot)
    Y = regressor(theta, phi, td, pd, p_dot, mu, mu_dot)
    assert Y.shape == (N, 3, 12)
    rhs = Y @ parameter_vector(params)
    rel = np.linalg.norm(lhs - rhs, axis=-1) / np.maximum(np.linalg.norm(lhs, axis=-1), 1e-300)
    assert rel.max() <= 1e-8


def test_regressor_does_not_depend_on_the_parameters(rng):
    """Y is 'known': two vehicles of different mass and L share it; only ϕ differs."""
    theta, phi = random_attitudes(rng, 10)
    td, pd = rng.normal(size=(2, 10))
    p_dot, mu, mu_dot = rng.normal(size=(3, 10, 3))
    Y = regressor(theta, phi, td, pd, p_dot, mu, mu_dot)
    for params in (random_params(rng), random_params(rng)):
        M, C, D = euler_lagrange(theta, phi, td, pd, params)
        lhs = np.einsum("nij,nj->ni", M, mu_dot) + np.einsum("nij,nj->ni", C, mu) + np.einsum("nij,nj->ni", D, p_dot)
        np.testing.assert_allclose(Y @ parameter_vector(params), lhs, rtol=1e-9, atol=1e-9)


def test_parameter_vector_order():
    p = VehicleParams(
        mass=10,
        inertia_pitch=0.8,
        inertia_yaw=0.03,
        damping=[[1.0, 0.1, 0.2], [0.1, 2.0, 0.3], [0.2, 0.3, 3.0]],
        hand_length=0.5,
    )
    phi = parameter_vector(p)
    L = 0.5
    D = p.damping_matrix
    expected = [
        10,
        0.8 / L**2,
        0.03 / L**2,
        D[0, 0],
        D[0, 1] / L,
        D[0, 2] / L,
        D[1, 0] / L,
        D[1, 1] / L**2,
        D[1, 2] / L**2,
        D[2, 0] / L,
        D[2, 1] / L**2,
        D[2, 2] / L**2,
    ]
    np.testing.assert_allclose(phi, expected)


def test_property_2_skew_symmetry(rng):
    """Ṁ − 2C is skew-symmetric, Ṁ by central differences along (θ̇, φ̇)."""
    params = random_params(rng)
    theta, phi = random_attitudes(rng, N)
    td, pd = rng.normal(size=(2, N))
    h = 1e-6
    M_plus = euler_lagrange(theta + h * td, phi + h * pd, td, pd, params)[0]
    M_minus = euler_lagrange(theta - h * td, phi - h * pd, td, pd, params)[0]
    M_dot = (M_plus - M_minus) / (2 * h)
    _, C, _ = euler_lagrange(theta, phi, td, pd, params)
    S = M_dot - 2 * C
    scale = np.abs(M_dot).max()
    np.testing.assert_allclose(S + np.swapaxes(S, -1, -2), 0.0, atol=1e-6 * scale)
    x = rng.normal(size=(N, 3))
    assert np.abs(np.einsum("ni,nij,nj->n", x, S, x)).max() < 1e-6 * scale


def test_body_acceleration_is_eq_3b(rng):
    params = random_params(rng)
    eta, tau = rng.normal(size=(2, 5, 3))
    acc = body_acceleration(eta, tau, params.inertia_diag, params.damping_matrix)
    expected = np.linalg.solve(np.diag(params.inertia_diag), (tau - eta @ params.damping_matrix.T).T).T
    np.testing.assert_allclose(acc, expected, rtol=1e-12)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(mass=0.0),
        dict(inertia_yaw=-1.0),
        dict(hand_length=float("nan")),
        dict(damping=((1, 0), (0, 1))),
        dict(damping=((-1, 0, 0), (0, 1, 0), (0, 0, 1))),
    ],
)
def test_bad_vehicle_params_raise(kwargs):
    with pytest.raises(ValueError, match="VehicleParams"):
        VehicleParams(**kwargs)


def test_vehicle_params_from_lists_equal_tuples():
    a = VehicleParams(damping=[[0.5, 0, 0], [0, 0.05, 0], [0, 0, 0.8]])
    assert a == VehicleParams()
    hash(a)
