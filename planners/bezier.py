"""Bezier curves in Bernstein form, the paper's eq. (1), with exact derivatives.

A Bezier curve of degree ``n`` with control points ``p_0 .. p_n`` (each a point in R^d) is

    P(tau) = sum_i C(n, i) tau^i (1 - tau)^(n - i) p_i,   tau in [0, 1]          (1)

Control points are stored along axis -2 of an array of shape ``(..., n + 1, d)``, so a batch of
curves (candidates x segments x ...) is evaluated in one matrix product. Everything that does
not depend on the control points (the basis matrix at given ``tau``) is exposed separately by
:func:`bezier_derivative_matrix` so callers can precompute it once and reuse it, e.g. the time
scaling's scalar degree-31 ``Q(u)``, where the matrix is also the linear map from the decision
variables to ``Q(u_k)``, ``Q'(u_k)``.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

__all__ = [
    "bernstein_basis",
    "bezier_derivative_matrix",
    "bezier_points_derivative",
    "bezier_evaluate",
]


def _check_int(value: object, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an integer, got {type(value).__name__}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def _check_tau(tau: np.ndarray | float) -> np.ndarray:
    tau = np.asarray(tau, dtype=np.float64)
    if not np.isfinite(tau).all():
        raise ValueError("tau must be finite")
    if tau.size and (tau.min() < 0.0 or tau.max() > 1.0):
        raise ValueError(f"tau must lie in [0, 1], got values in [{tau.min()}, {tau.max()}]")
    return tau


@lru_cache(maxsize=128)
def _binomials(degree: int) -> np.ndarray:
    out = np.array([math.comb(degree, i) for i in range(degree + 1)], dtype=np.float64)
    out.flags.writeable = False
    return out


@lru_cache(maxsize=128)
def _difference_operator(degree: int, order: int) -> np.ndarray:
    # Control points of the order-th derivative are n!/(n-o)! * (o-th forward difference of p).
    falling = math.perm(degree, order)
    out = falling * np.diff(np.eye(degree + 1), n=order, axis=0)
    out.flags.writeable = False
    return out


def _basis_unchecked(degree: int, tau: np.ndarray) -> np.ndarray:
    # Powers by repeated products along a leading axis (contiguous slices) rather than
    # np.power or cumprod over a short trailing axis: several times faster for many tau, and
    # tau**0 = 1 exactly, which gives the exact endpoint values B_0(0) = B_n(1) = 1.
    t_pow = np.empty((degree + 1,) + tau.shape)
    s_pow = np.empty_like(t_pow)
    t_pow[0] = 1.0
    s_pow[0] = 1.0
    one_minus = 1.0 - tau
    for i in range(1, degree + 1):
        np.multiply(t_pow[i - 1], tau, out=t_pow[i])
        np.multiply(s_pow[i - 1], one_minus, out=s_pow[i])
    t_pow *= s_pow[::-1]
    t_pow *= _binomials(degree).reshape((degree + 1,) + (1,) * tau.ndim)
    return np.moveaxis(t_pow, 0, -1)


def bernstein_basis(degree: int, tau: np.ndarray) -> np.ndarray:
    """Bernstein basis C(n,i) tau^i (1-tau)^(n-i) of eq. (1): shape ``tau.shape + (degree + 1,)``."""
    degree = _check_int(degree, "degree", 0)
    return _basis_unchecked(degree, _check_tau(tau))


def bezier_derivative_matrix(degree: int, tau: np.ndarray, order: int = 0) -> np.ndarray:
    """Matrix M (k, degree+1) with M @ p = d^order/dtau^order of eq. (1) at ``tau`` (k,)."""
    degree = _check_int(degree, "degree", 0)
    order = _check_int(order, "order", 0)
    tau = _check_tau(tau)
    if tau.ndim > 1:
        raise ValueError(f"tau must be a scalar or a 1-D array, got shape {tau.shape}")
    tau = np.atleast_1d(tau)
    if order > degree:
        return np.zeros((tau.shape[0], degree + 1))
    basis = _basis_unchecked(degree - order, tau)
    if order == 0:
        return basis
    return basis @ _difference_operator(degree, order)


def bezier_points_derivative(control_points: np.ndarray) -> np.ndarray:
    """Control points n (p_{i+1} - p_i) of the derivative of eq. (1), along axis -2 of (..., n+1, d).

    The derivative of a degree-0 (constant) curve is returned as the degree-0 zero curve.
    """
    cp = _check_control_points(control_points)
    degree = cp.shape[-2] - 1
    if degree == 0:
        return np.zeros_like(cp)
    return degree * np.diff(cp, axis=-2)


def bezier_evaluate(control_points: np.ndarray, tau: np.ndarray, order: int = 0) -> np.ndarray:
    """Eq. (1) or its exact ``order``-th tau-derivative: points (..., n+1, d), tau (k,) -> (..., k, d)."""
    cp = _check_control_points(control_points)
    matrix = bezier_derivative_matrix(cp.shape[-2] - 1, tau, order)
    return matrix @ cp


def _check_control_points(control_points: np.ndarray) -> np.ndarray:
    cp = np.asarray(control_points)
    if not np.issubdtype(cp.dtype, np.number) or np.iscomplexobj(cp):
        raise TypeError(f"control_points must be a real numeric array, got dtype {cp.dtype}")
    cp = cp.astype(np.float64, copy=False)
    if cp.ndim < 2 or cp.shape[-2] < 1 or cp.shape[-1] < 1:
        raise ValueError(
            f"control_points must have shape (..., n+1, d) with n+1 >= 1 and d >= 1, got {cp.shape}"
        )
    if not np.isfinite(cp).all():
        raise ValueError("control_points must be finite")
    return cp
