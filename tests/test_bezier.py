"""Tests of planners.bezier (paper eq. (1)) against scipy's BPoly, finite differences and identities."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.interpolate import BPoly

from planners.bezier import (
    bernstein_basis,
    bezier_derivative_matrix,
    bezier_evaluate,
    bezier_points_derivative,
)

RNG = np.random.default_rng(12345)
TAU = np.linspace(0.0, 1.0, 41)


def _random_points(degree: int, dim: int, lead: tuple[int, ...] = ()) -> np.ndarray:
    return RNG.normal(scale=10.0, size=lead + (degree + 1, dim))


@pytest.mark.parametrize("degree", [0, 1, 2, 5, 12, 31])
def test_basis_matches_binomial_formula(degree: int) -> None:
    basis = bernstein_basis(degree, TAU)
    assert basis.shape == (len(TAU), degree + 1)
    expected = np.array(
        [[math.comb(degree, i) * t**i * (1 - t) ** (degree - i) for i in range(degree + 1)] for t in TAU]
    )
    np.testing.assert_allclose(basis, expected, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("degree", [0, 1, 3, 5, 31])
def test_partition_of_unity_and_nonnegativity(degree: int) -> None:
    tau = RNG.random(200)
    basis = bernstein_basis(degree, tau)
    np.testing.assert_allclose(basis.sum(axis=-1), 1.0, atol=1e-13)
    assert np.all(basis >= 0.0)


def test_basis_accepts_any_tau_shape() -> None:
    tau = RNG.random((4, 7))
    basis = bernstein_basis(5, tau)
    assert basis.shape == (4, 7, 6)
    np.testing.assert_allclose(basis[2], bernstein_basis(5, tau[2]), rtol=1e-15)


@pytest.mark.parametrize("degree", [1, 3, 5, 31])
def test_evaluate_matches_scipy_bpoly_all_orders(degree: int) -> None:
    dim = 3
    cp = _random_points(degree, dim)
    reference = BPoly(cp[:, None, :], [0.0, 1.0])
    for order in range(degree + 2):
        ours = bezier_evaluate(cp, TAU, order)
        theirs = reference(TAU, nu=order)
        assert ours.shape == (len(TAU), dim)
        scale = max(1.0, np.abs(theirs).max())
        np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-10 * scale)


@pytest.mark.parametrize("order", [1, 2, 3])
@pytest.mark.parametrize("degree", [3, 5, 9])
def test_derivatives_match_central_differences(degree: int, order: int) -> None:
    cp = _random_points(degree, 2)
    tau = np.linspace(0.05, 0.95, 19)
    h = 1e-4
    lower = bezier_evaluate(cp, tau - h, order - 1)
    upper = bezier_evaluate(cp, tau + h, order - 1)
    fd = (upper - lower) / (2 * h)
    exact = bezier_evaluate(cp, tau, order)
    np.testing.assert_allclose(exact, fd, rtol=0, atol=1e-5 * max(1.0, np.abs(exact).max()))


def test_endpoint_interpolation_and_end_derivatives() -> None:
    degree = 5
    cp = _random_points(degree, 2)
    ends = np.array([0.0, 1.0])
    np.testing.assert_allclose(bezier_evaluate(cp, ends), cp[[0, -1]], rtol=0, atol=1e-12)
    first = bezier_evaluate(cp, ends, 1)
    np.testing.assert_allclose(first[0], degree * (cp[1] - cp[0]), atol=1e-11)
    np.testing.assert_allclose(first[1], degree * (cp[-1] - cp[-2]), atol=1e-11)
    second = bezier_evaluate(cp, ends, 2)
    np.testing.assert_allclose(second[0], degree * (degree - 1) * (cp[2] - 2 * cp[1] + cp[0]), atol=1e-10)


def test_batched_control_points_evaluate_like_single_curves() -> None:
    cp = _random_points(5, 2, lead=(4, 3))
    out = bezier_evaluate(cp, TAU, 2)
    assert out.shape == (4, 3, len(TAU), 2)
    np.testing.assert_allclose(out[2, 1], bezier_evaluate(cp[2, 1], TAU, 2), rtol=1e-14)


def test_scalar_curve_degree_31_like_time_scaling() -> None:
    q = RNG.normal(size=(32, 1))
    tau = np.linspace(0, 1, 101)
    reference = BPoly(q[:, None, :], [0.0, 1.0])
    np.testing.assert_allclose(bezier_evaluate(q, tau, 1), reference(tau, nu=1), atol=1e-9)


def test_points_derivative_is_the_derivative_curve() -> None:
    cp = _random_points(5, 2, lead=(3,))
    d = bezier_points_derivative(cp)
    assert d.shape == (3, 5, 2)
    np.testing.assert_allclose(bezier_evaluate(d, TAU), bezier_evaluate(cp, TAU, 1), atol=1e-11)
    constant = np.ones((1, 2))
    np.testing.assert_array_equal(bezier_points_derivative(constant), np.zeros((1, 2)))


def test_derivative_matrix_is_linear_map_on_control_points() -> None:
    degree = 31
    q = RNG.normal(size=degree + 1)
    for order in (0, 1, 2):
        matrix = bezier_derivative_matrix(degree, TAU, order)
        assert matrix.shape == (len(TAU), degree + 1)
        expected = bezier_evaluate(q[:, None], TAU, order)[:, 0]
        np.testing.assert_allclose(matrix @ q, expected, rtol=1e-12, atol=1e-9)
    np.testing.assert_array_equal(bezier_derivative_matrix(3, TAU, 4), np.zeros((len(TAU), 4)))


def test_order_above_degree_is_zero() -> None:
    cp = _random_points(2, 2)
    np.testing.assert_array_equal(bezier_evaluate(cp, TAU, 3), np.zeros((len(TAU), 2)))


@pytest.mark.parametrize(
    "tau",
    [np.array([-0.1, 0.5]), np.array([0.5, 1.0 + 1e-9]), np.array([np.nan]), np.array([np.inf])],
)
def test_tau_outside_unit_interval_or_not_finite_raises(tau: np.ndarray) -> None:
    with pytest.raises(ValueError, match="tau"):
        bezier_evaluate(_random_points(3, 2), tau)
    with pytest.raises(ValueError, match="tau"):
        bernstein_basis(3, tau)


def test_bad_inputs_raise() -> None:
    cp = _random_points(3, 2)
    with pytest.raises(ValueError, match="tau"):
        bezier_evaluate(cp, np.full((2, 2), 0.5))
    with pytest.raises(ValueError, match="control_points"):
        bezier_evaluate(np.ones(4), TAU)
    with pytest.raises(ValueError, match="control_points"):
        bezier_evaluate(np.ones((0, 2)), TAU)
    with pytest.raises(ValueError, match="control_points"):
        bezier_evaluate(np.array([[0.0, np.nan]]), TAU)
    with pytest.raises(TypeError, match="control_points"):
        bezier_evaluate(np.array([["a", "b"]]), TAU)
    with pytest.raises(TypeError, match="control_points"):
        bezier_evaluate(cp.astype(complex), TAU)
    with pytest.raises(ValueError, match="order"):
        bezier_evaluate(cp, TAU, -1)
    with pytest.raises(TypeError, match="order"):
        bezier_evaluate(cp, TAU, 1.0)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="order"):
        bezier_evaluate(cp, TAU, True)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="degree"):
        bernstein_basis(-1, TAU)
    with pytest.raises(TypeError, match="degree"):
        bernstein_basis(2.0, TAU)  # type: ignore[arg-type]
