"""Tests of the velocity obstacle of section III-D, eqs. (2)-(5) (planners/velocity_obstacle.py).

The reference is an independent simulation of the straight-line relative motion
r(t) = r + (s v1 - v2) t: dense time sampling on [0, horizon] plus the analytic closest
approach, never the interval formulas under test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from planners.velocity_obstacle import (
    VelocityObstacleConfig,
    collision_interval,
    forbidden_intervals,
    inflated_radius,
    predict_constant_velocity,
    resultant_scale,
    scale_factors,
    select_candidate,
    vo_coefficients,
)

HORIZONS = (0.5, 1.0, 3.0, 10.0, math.inf)
N_STEPS = 2000


# --------------------------------------------------------------------------------------------
# Reference: simulated minimum distance
# --------------------------------------------------------------------------------------------


def min_distance(r: np.ndarray, V: np.ndarray, horizon: float) -> np.ndarray:
    """Minimum of |r + V t| over t in [0, horizon]: dense sampling and analytic closest approach.

    r, V broadcast to (..., 2). For horizon = inf the dense grid spans twice the closest-approach
    time (at least 1 s).
    """
    r, V = np.broadcast_arrays(np.asarray(r, float), np.asarray(V, float))
    q = np.sum(V * V, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_star = np.where(q > 0, -np.sum(r * V, axis=-1) / q, 0.0)
    t_star = np.clip(t_star, 0.0, horizon)
    analytic = np.linalg.norm(r + V * t_star[..., None], axis=-1)
    span = horizon if math.isfinite(horizon) else np.maximum(2.0 * t_star, 1.0)
    frac = np.linspace(0.0, 1.0, N_STEPS)
    dense = np.empty_like(analytic)
    flat_r, flat_V = r.reshape(-1, 2), V.reshape(-1, 2)
    flat_span = np.broadcast_to(span, analytic.shape).reshape(-1)
    out = dense.reshape(-1)
    step = max(1, 4_000_000 // N_STEPS)
    for i in range(0, len(out), step):  # chunks only bound memory
        t = flat_span[i : i + step, None] * frac[None, :]
        pts = flat_r[i : i + step, None, :] + flat_V[i : i + step, None, :] * t[..., None]
        out[i : i + step] = np.sqrt(np.min(np.sum(pts * pts, axis=-1), axis=1))
    return np.minimum(dense, analytic)


def check_against_simulation(r, v1, v2, R, horizon, s, lo=None, hi=None, rel=1e-6):
    """Every admitted s keeps distance >= R, every rejected s comes within R (relative tol)."""
    r, v1, v2 = (np.asarray(x, float) for x in (r, v1, v2))
    R = np.asarray(R, float)
    if lo is None:
        lo, hi = collision_interval(r, v1, v2, R, horizon)
    lo, hi = np.asarray(lo), np.asarray(hi)
    assert not np.isnan(lo).any() and not np.isnan(hi).any()
    s = np.asarray(s, float)  # (..., S)
    V = s[..., None] * v1[..., None, :] - v2[..., None, :]
    dist = min_distance(r[..., None, :], V, horizon)
    forbidden = (lo[..., None] < s) & (s < hi[..., None])
    tol = rel * np.maximum(R, 1.0)[..., None]
    Rb = np.broadcast_to(R[..., None], dist.shape)
    bad_admit = ~forbidden & (dist < Rb - tol)
    bad_reject = forbidden & (dist >= Rb + tol)
    assert not bad_admit.any(), f"admitted s collides: {np.argwhere(bad_admit)[:5]}"
    assert not bad_reject.any(), f"rejected s is safe: {np.argwhere(bad_reject)[:5]}"
    return lo, hi


def random_cases(rng: np.random.Generator, m: int) -> tuple[np.ndarray, ...]:
    """m random (r, v1, v2, R) with a share of the degenerate configurations mixed in."""
    R = rng.uniform(0.5, 8.0, m)
    ang = rng.uniform(0, 2 * np.pi, m)
    dist = R * rng.uniform(1.0, 8.0, m)
    r = dist[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    v1 = rng.normal(0, 8, (m, 2))
    v2 = rng.normal(0, 8, (m, 2))
    kind = rng.integers(0, 8, m)
    v1[kind == 1] = 0.0  # ego at rest
    v2[kind == 2] = 0.0  # static traffic
    par = kind == 3  # v2 parallel to v1: the line V(s) passes through the cone apex
    v2[par] = rng.uniform(-1.5, 1.5, (par.sum(), 1)) * v1[par]
    tan = kind == 4  # v1 exactly along a tangent of the cone (a = 0 up to rounding)
    theta = np.arcsin(R[tan] / dist[tan]) * rng.choice([-1, 1], tan.sum())
    back = -r[tan] / dist[tan, None]
    c, s_ = np.cos(theta), np.sin(theta)
    v1[tan] = rng.uniform(1, 10, (tan.sum(), 1)) * np.stack(
        [c * back[:, 0] - s_ * back[:, 1], s_ * back[:, 0] + c * back[:, 1]], axis=1
    )
    inside = kind == 5
    r[inside] *= rng.uniform(0.0, 0.99, (inside.sum(), 1)) / (dist[inside, None] / R[inside, None])
    recede = kind == 6  # ego moving away from the traffic vehicle
    v1[recede] = rng.uniform(0.5, 10, (recede.sum(), 1)) * r[recede] / dist[recede, None]
    return r, v1, v2, R


# --------------------------------------------------------------------------------------------
# Eq. (5)
# --------------------------------------------------------------------------------------------


def test_coefficients_match_paper_fraction_and_textbook_form():
    rng = np.random.default_rng(5)
    r, v1, v2 = rng.normal(0, 20, (500, 2)), rng.normal(0, 8, (500, 2)), rng.normal(0, 8, (500, 2))
    R = rng.uniform(0.5, 10, 500)
    a, b, c = vo_coefficients(r, v1, v2, R)
    g = np.sum(r * r, 1) - R**2
    rv1, rv2 = np.sum(r * v1, 1), np.sum(r * v2, 1)
    np.testing.assert_allclose(a, g * np.sum(v1 * v1, 1) - rv1**2, rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(b, -2 * g * np.sum(v1 * v2, 1) + 2 * rv1 * rv2, rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(c, g * np.sum(v2 * v2, 1) - rv2**2, rtol=1e-9, atol=1e-6)
    for s in (-1.0, 0.0, 0.3, 1.0, 2.7):
        V = s * v1 - v2
        # eq. (2)/(5) with the square restored: d^2 - R^2 = |r|^2 - R^2 - (r.V)^2 / |V|^2
        fraction = g - np.sum(r * V, 1) ** 2 / np.sum(V * V, 1)
        np.testing.assert_allclose((a * s * s + b * s + c) / np.sum(V * V, 1), fraction, rtol=1e-8, atol=1e-6)


def test_infinite_horizon_is_forward_half_of_eq5_cone():
    """horizon = inf: s forbidden <=> F(s) < 0 and r.V(s) < 0, and finite ends are roots of eq. (5)."""
    rng = np.random.default_rng(6)
    m = 3000
    r, v1, v2, R = random_cases(rng, m)
    outside = np.sum(r * r, 1) > R**2
    r, v1, v2, R = r[outside], v1[outside], v2[outside], R[outside]
    lo, hi = collision_interval(r, v1, v2, R, math.inf)
    a, b, c = vo_coefficients(r, v1, v2, R)
    s = np.linspace(-3, 4, 141)
    F = a[:, None] * s**2 + b[:, None] * s + c[:, None]
    p = np.sum(r * v1, 1)[:, None] * s - np.sum(r * v2, 1)[:, None]
    cone = (F < 0) & (p < 0)
    forbidden = (lo[:, None] < s) & (s < hi[:, None])
    scale = (np.sum(r * r, 1) * (np.sum(v1 * v1, 1) + np.sum(v2 * v2, 1)) + 1.0)[:, None]
    clear = np.abs(F) > 1e-9 * scale * (1 + s**2)
    assert np.array_equal(cone[clear], forbidden[clear])
    # The paper's roots alpha, beta of a s^2 + b s + c: every finite end point is one of them.
    for end in (lo, hi):
        fin = np.isfinite(end) & (np.abs(end) < 1e3)
        Fe = a[fin] * end[fin] ** 2 + b[fin] * end[fin] + c[fin]
        slope = np.abs(2 * a[fin] * end[fin] + b[fin]) + np.abs(a[fin]) + 1e-12
        assert np.all(np.abs(Fe) <= 1e-7 * scale[fin, 0] * (1 + end[fin] ** 2)), np.max(np.abs(Fe) / slope)


# --------------------------------------------------------------------------------------------
# Property test against simulation
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("horizon", HORIZONS)
def test_random_cases_against_simulation(horizon):
    rng = np.random.default_rng(int(1000 * (horizon if math.isfinite(horizon) else 99)))
    m = 500  # x 5 horizons x 37 values of s, each simulated at 2000 time steps
    r, v1, v2, R = random_cases(rng, m)
    lo, hi = collision_interval(r, v1, v2, R, horizon)
    grid = np.broadcast_to(np.linspace(-2.0, 4.0, 31), (m, 31))
    # Probe just inside and outside every finite end point. With horizon = inf an end point at
    # the cone apex (V(s) = 0, v1 parallel to v2) is ill-posed in floating point: the rounded
    # V is tiny but of arbitrary direction and reaches any distance eventually; skip that one.
    def probe_ok(e):
        fin = np.isfinite(e) & (np.abs(e) < 1e4)
        if math.isinf(horizon):
            ef = np.where(fin, e, 0.0)
            norm_V = np.linalg.norm(ef[:, None] * v1 - v2, axis=1)
            fin &= norm_V > 1e-9 * (np.abs(ef) * np.linalg.norm(v1, axis=1) + np.linalg.norm(v2, axis=1))
        return fin

    ends = []
    for e in (lo, hi):
        e = np.where(probe_ok(e), e, 1.0)[:, None]
        d = 1e-5 * np.maximum(1.0, np.abs(e))
        ends.append(np.concatenate([e - d, e, e + d], axis=1))
    s = np.concatenate([grid, *ends], axis=1)
    check_against_simulation(r, v1, v2, R, horizon, s, lo, hi)
    # end points are tight: the minimum distance there is exactly R
    for e in (lo, hi):
        fin = probe_ok(e)
        V = e[fin, None] * v1[fin] - v2[fin]
        d = min_distance(r[fin], V, horizon)
        np.testing.assert_allclose(d, R[fin], rtol=1e-6)
    # the mix really exercises both outcomes and unbounded intervals
    forbidden = (lo[:, None] < grid) & (grid < hi[:, None])
    assert 0.1 < forbidden.mean() < 0.9
    assert np.isinf(hi[lo < hi]).any() and np.isfinite(hi[lo < hi]).any()


def test_analytic_reference_agrees_with_dense_simulation():
    rng = np.random.default_rng(7)
    r, V = rng.normal(0, 20, (100, 2)), rng.normal(0, 10, (100, 2))
    T = 3.0
    t = np.linspace(0, T, 200_001)
    fine = np.array([np.min(np.linalg.norm(r[i] + V[i] * t[:, None], axis=1)) for i in range(100)])
    np.testing.assert_allclose(min_distance(r, V, T), fine, rtol=1e-7, atol=1e-7)


# Degenerate configurations, each (r, v1, v2, R, horizon, expected (lo, hi) or None)
INF = math.inf
DEGENERATE = {
    "head_on_cone": ((-10, 0), (1, 0), (0, 0), 1.0, INF, (0.0, INF)),
    "head_on_horizon": ((-10, 0), (1, 0), (0, 0), 1.0, 1.0, (9.0, INF)),
    # the end point |r + V T| = R lies on no root of eq. (5): segment end line misses the disc
    "crossing_segment": ((-10, 0), (0, 1), (-20, 0), 1.0, 1.0, (-math.sqrt(400 / 99), math.sqrt(400 / 99))),
    "ego_at_rest_collides": ((-10, 0), (0, 0), (-5, 0), 1.0, 3.0, (-INF, INF)),
    "ego_at_rest_too_late": ((-10, 0), (0, 0), (-1, 0), 1.0, 3.0, None),
    "ego_at_rest_miss": ((-10, 0), (0, 0), (0, 5), 1.0, INF, None),
    "both_at_rest": ((-10, 0), (0, 0), (0, 0), 1.0, INF, None),
    "static_traffic": ((-10, 3), (1, 0), (0, 0), 4.0, INF, (0.0, INF)),
    "static_traffic_miss": ((-10, 5), (1, 0), (0, 0), 4.0, INF, None),
    # V(s) = (s - 1) v1 passes through the cone apex at s = 1 (double root of eq. 5)
    "parallel_apex_cone": ((-10, 0), (1, 0), (1, 0), 1.0, INF, (1.0, INF)),
    "parallel_apex_horizon": ((-10, 0), (1, 0), (1, 0), 1.0, 2.0, (5.5, INF)),
    "parallel_outside_cone": ((-10, 5), (1, 0), (0.5, 0), 1.0, INF, None),
    # 3-4-5 triangle: v1 exactly on a cone tangent, a = b = c = 0: grazing only, admissible
    "a_zero_grazing": ((5, 0), (-4, 3), (0, 0), 3.0, INF, None),
    "a_zero_with_v2": ((5, 0), (-4, 3), (0, 1), 3.0, INF, (1 / 6, INF)),  # F = -96 s + 16
    "a_zero_with_v2_horizon": ((5, 0), (-4, 3), (0, 1), 3.0, 2.0, "simulation only"),
    "a_zero_with_v2_other": ((5, 0), (-4, 3), (0, -1), 3.0, INF, None),
    "inside": ((0.5, 0.2), (1, 0), (0, 0), 1.0, INF, (-INF, INF)),
    "inside_at_rest": ((0.5, 0.2), (0, 0), (0, 0), 1.0, 1.0, (-INF, INF)),
    "touching_moving_in": ((3, 4), (-1, 0), (0, 0), 5.0, 2.0, (0.0, INF)),
    "touching_tangent": ((0, 5), (1, 0), (0, 0), 5.0, 2.0, None),
    "receding": ((10, 0), (1, 0), (0, 0), 1.0, INF, (-INF, 0.0)),
    "receding_horizon": ((10, 0), (1, 0), (0, 0), 1.0, 2.0, (-INF, -4.5)),
    "zero_radius": ((-10, 0), (1, 0), (0, 0), 0.0, INF, None),
    # tangent at the horizon: |r + V T| = R for one s only
    "tangent_at_horizon": ((-10, 1), (1, 0), (0, 0), 1.0, 1.0, None),
}


@pytest.mark.parametrize("name", sorted(DEGENERATE))
def test_degenerate_cases(name):
    r, v1, v2, R, horizon, expected = DEGENERATE[name]
    r, v1, v2 = np.array(r, float), np.array(v1, float), np.array(v2, float)
    lo, hi = collision_interval(r, v1, v2, R, horizon)
    s = np.concatenate([np.linspace(-6, 12, 361), [0.0, 1.0, 5.5, 9.0, -4.5]])
    check_against_simulation(r, v1, v2, np.float64(R), horizon, s[None], lo[None], hi[None])
    if expected is None:
        assert lo >= hi
    elif expected != "simulation only":
        np.testing.assert_allclose([lo, hi], expected, rtol=1e-9, atol=1e-12)


def test_a_zero_case_is_exact():
    a, b, c = vo_coefficients(np.array([5.0, 0.0]), np.array([-4.0, 3.0]), np.array([0.0, 1.0]), 3.0)
    assert a == 0.0 and b != 0.0


def test_empty_and_everything_encoding():
    lo, hi = collision_interval(np.array([[-10.0, 5.0], [0.0, 0.5]]), np.array([[1.0, 0], [1, 0]]),
                                np.zeros((2, 2)), np.array([1.0, 1.0]), 3.0)
    assert (lo[0], hi[0]) == (math.inf, -math.inf)
    assert (lo[1], hi[1]) == (-math.inf, math.inf)


def test_finite_horizon_inside_infinite_cone():
    rng = np.random.default_rng(8)
    r, v1, v2, R = random_cases(rng, 4000)
    lo_inf, hi_inf = collision_interval(r, v1, v2, R, INF)
    prev_lo, prev_hi = None, None
    for T in (10.0, 3.0, 1.0, 0.5):  # shrinking horizon shrinks the forbidden set
        lo, hi = collision_interval(r, v1, v2, R, T)
        ne = lo < hi
        assert np.all(lo_inf[ne] <= lo[ne] + 1e-9) and np.all(hi[ne] <= hi_inf[ne] + 1e-9)
        if prev_lo is not None:
            assert np.all(prev_lo[ne] <= lo[ne] + 1e-9) and np.all(hi[ne] <= prev_hi[ne] + 1e-9)
        prev_lo, prev_hi = lo, hi


def test_collision_interval_validates():
    with pytest.raises(ValueError, match="horizon"):
        collision_interval([1, 0], [1, 0], [0, 0], 1.0, 0.0)
    with pytest.raises(ValueError, match="radius"):
        collision_interval([1, 0], [1, 0], [0, 0], -1.0)
    with pytest.raises(ValueError, match="r must"):
        collision_interval([1, 0, 0], [1, 0], [0, 0], 1.0)
    with pytest.raises(ValueError, match="v1 must be finite"):
        collision_interval([1, 0], [np.nan, 0], [0, 0], 1.0)


# --------------------------------------------------------------------------------------------
# Batches
# --------------------------------------------------------------------------------------------


def test_predict_constant_velocity():
    p = np.array([[0.0, 4.0], [10.0, 0.0]])
    v = np.array([[5.0, 0.0], [-6.0, 1.0]])
    t = np.array([0.0, 0.5, 2.0])
    out = predict_constant_velocity(p, v, t)
    assert out.shape == (2, 3, 2)
    np.testing.assert_allclose(out[1, 2], [10.0 - 12.0, 2.0])
    out2 = predict_constant_velocity(p, v, np.stack([t, 2 * t]))
    assert out2.shape == (2, 2, 3, 2)
    np.testing.assert_allclose(out2[1, 0, 2], [0.0 + 20.0, 4.0])
    with pytest.raises(ValueError, match="position and velocity"):
        predict_constant_velocity(p, v[:1], t)


@pytest.mark.parametrize("variant", ["shared", "per_candidate", "per_sample_velocity"])
def test_forbidden_intervals_matches_elementwise(variant):
    rng = np.random.default_rng(9)
    N, n, K = 5, 3, 7
    ego_p, ego_v = rng.normal(0, 15, (N, K, 2)), rng.normal(0, 8, (N, K, 2))
    tv = rng.normal(0, 8, (n, 2))
    radius = rng.uniform(1, 5, n)
    t = np.linspace(0, 3, K)
    if variant == "per_candidate":
        tp = predict_constant_velocity(rng.normal(0, 15, (n, 2)), tv, np.stack([t * (1 + 0.1 * i) for i in range(N)]))
    else:
        tp = predict_constant_velocity(rng.normal(0, 15, (n, 2)), tv, t)
    tv_in = np.repeat(tv[:, None], K, axis=1) if variant == "per_sample_velocity" else tv
    lo, hi = forbidden_intervals(ego_p, ego_v, tp, tv_in, radius, 2.0)
    assert lo.shape == hi.shape == (N, n, K)
    for i in range(N):
        for j in range(n):
            for k in range(K):
                p2 = tp[i, j, k] if tp.ndim == 4 else tp[j, k]
                e = collision_interval(ego_p[i, k] - p2, ego_v[i, k], tv[j], radius[j], 2.0)
                assert (lo[i, j, k], hi[i, j, k]) == (float(e[0]), float(e[1]))


def test_forbidden_intervals_scalar_radius_and_validation():
    p = np.zeros((2, 3, 2))
    tp = np.full((1, 3, 2), 20.0)
    lo, hi = forbidden_intervals(p, p + 1.0, tp, np.zeros((1, 2)), 2.0, math.inf)
    assert lo.shape == (2, 1, 3)
    with pytest.raises(ValueError, match="traffic_position"):
        forbidden_intervals(p, p, np.zeros((1, 4, 2)), np.zeros((1, 2)), 2.0, 3.0)
    with pytest.raises(ValueError, match="traffic_velocity"):
        forbidden_intervals(p, p, tp, np.zeros((2, 2)), 2.0, 3.0)
    with pytest.raises(ValueError, match="radius"):
        forbidden_intervals(p, p, tp, np.zeros((1, 2)), np.ones(3), 3.0)
    with pytest.raises(ValueError, match="ego_position"):
        forbidden_intervals(p[0], p[0], tp, np.zeros((1, 2)), 2.0, 3.0)


# --------------------------------------------------------------------------------------------
# Resultant scale factor and candidate selection
# --------------------------------------------------------------------------------------------


def brute_force_scale(lo, hi, grid):
    """Admissible grid point closest to 1 (ties -> larger), NaN if none; rows independent."""
    inside = (lo[:, :, None] < grid) & (grid < hi[:, :, None])
    ok = ~inside.any(axis=1)
    dist = np.where(ok, np.abs(grid - 1.0), np.inf)
    best = dist.min(axis=1, keepdims=True)
    s = np.where(ok & (dist == best), grid, -np.inf).max(axis=1)
    return np.where(np.isfinite(best[:, 0]), s, np.nan)


def random_intervals(rng, N, M, values):
    lo, hi = rng.choice(values, (N, M)), rng.choice(values, (N, M))
    lo, hi = np.minimum(lo, hi), np.maximum(lo, hi)
    u = rng.random((N, M))
    lo[u < 0.1] = -np.inf
    hi[(u > 0.1) & (u < 0.2)] = np.inf
    swap = u > 0.9  # a share of empty intervals in arbitrary lo >= hi encodings
    lo[swap], hi[swap] = hi[swap], lo[swap]
    lo[(u > 0.85) & (u < 0.9)], hi[(u > 0.85) & (u < 0.9)] = np.inf, -np.inf
    return lo, hi


def test_resultant_scale_exact_on_lattice():
    rng = np.random.default_rng(10)
    lattice = np.arange(-32, 129) / 64.0  # exact binary fractions in [-0.5, 2]
    outcomes = []
    for M in (1, 2, 5, 12, 40):
        lo, hi = random_intervals(rng, 400, M, lattice)
        for s_min, s_max in ((0.0, 1.5), (0.25, 0.75), (1.25, 2.0), (0.5, 0.5)):
            grid = lattice[(lattice >= s_min) & (lattice <= s_max)]
            expected = brute_force_scale(lo, hi, grid)
            got = resultant_scale(lo, hi, s_min, s_max)
            np.testing.assert_array_equal(got, expected)
            outcomes.append(expected)
    outcomes = np.concatenate(outcomes)
    assert 0.05 < np.isnan(outcomes).mean() < 0.95


def test_resultant_scale_random_reals_against_fine_grid():
    rng = np.random.default_rng(11)
    lo, hi = random_intervals(rng, 300, 8, rng.uniform(-0.3, 1.8, 5000))
    step = 1e-4
    grid = np.arange(0.0, 1.5 + step / 2, step)
    grid_best = brute_force_scale(lo, hi, grid)
    got = resultant_scale(lo, hi, 0.0, 1.5)
    # exactly admissible: inside [s_min, s_max] and in no open interval
    fin = np.isfinite(got)
    assert np.all((got[fin] >= 0) & (got[fin] <= 1.5))
    assert not ((lo[fin] < got[fin, None]) & (got[fin, None] < hi[fin])).any()
    # at least as close to 1 as any admissible grid point, and not closer than the grid allows
    gb = np.isfinite(grid_best)
    assert np.all(fin[gb])
    assert np.all(np.abs(got[gb] - 1) <= np.abs(grid_best[gb] - 1) + 1e-12)
    assert np.all(np.abs(got[gb] - 1) >= np.abs(grid_best[gb] - 1) - step)


def test_resultant_scale_simple_cases():
    inf = math.inf
    lo = np.array([[0.75], [-inf], [0.5], [inf], [0.5]])
    hi = np.array([[1.25], [inf], [1.0], [-inf], [0.5]])
    got = resultant_scale(lo, hi, 0.0, 1.5)
    np.testing.assert_array_equal(got, [1.25, np.nan, 1.0, 1.0, 1.0])  # tie -> larger s
    # touching open intervals leave their common end point admissible
    assert resultant_scale(np.array([[0.0, 1.0]]), np.array([[1.0, 2.0]]), 0.0, 1.5)[0] == 1.0
    # no intervals at all; 1 outside [s_min, s_max]
    assert resultant_scale(np.zeros((2, 0)), np.zeros((2, 0)), 0.0, 0.5).tolist() == [0.5, 0.5]
    # (N, n, K) input
    assert resultant_scale(np.full((3, 2, 4), 0.9), np.full((3, 2, 4), 1.1), 0.0, 1.0).tolist() == [0.9] * 3
    with pytest.raises(ValueError, match="s_min"):
        resultant_scale(lo, hi, 1.0, 0.5)
    with pytest.raises(ValueError, match="NaN"):
        resultant_scale(np.array([[np.nan]]), np.array([[1.0]]), 0.0, 1.0)


def test_select_candidate():
    assert select_candidate(np.array([0.5, 1.2, 0.85, np.nan])) == 2
    assert select_candidate(np.array([0.75, 1.25, 1.0, 1.0])) == 2
    assert select_candidate(np.array([1.25, 0.75])) == 0  # tie -> lowest index
    assert select_candidate(np.array([np.nan, np.nan])) is None
    assert select_candidate(np.array([])) is None


def test_scale_factors_end_to_end_slows_down_behind_vehicle():
    """Ego at 14 m/s, 20 m behind a 6 m/s car in its lane, samples over the first second: lane
    keeping needs s < 1, a passing-lane candidate keeps s = 1."""
    K = 30
    t = np.linspace(0, 1, K)
    keep = np.stack([14 * t, 0 * t], -1)
    passing = np.stack([14 * t, 0 * t + 4.0], -1)
    ego_p = np.stack([keep, passing])
    ego_v = np.broadcast_to([14.0, 0.0], ego_p.shape)
    tp = predict_constant_velocity(np.array([[20.0, 0.0]]), np.array([[6.0, 0.0]]), t)
    cfg = VelocityObstacleConfig(s_min=0.0, s_max=1.5, horizon=3.0)
    s_res = scale_factors(ego_p, ego_v, tp, np.array([[6.0, 0.0]]), inflated_radius(1.0, 1.0, 0.2, 2.0), cfg)
    # binding sample t = 1 s: gap 12 m must stay >= R = 2.4 m for 3 s: (14 s - 6) 3 <= 9.6
    assert s_res[0] == pytest.approx((9.6 / 3 + 6) / 14, rel=1e-12) and s_res[1] == 1.0
    assert select_candidate(s_res) == 1
    # the chosen slow-down scale is safe over the horizon from every sample (simulation)
    for k in range(K):
        V = s_res[0] * ego_v[0, k] - np.array([6.0, 0.0])
        assert min_distance(keep[k] - tp[0, k], V, 3.0) >= 2.4 - 1e-6


# --------------------------------------------------------------------------------------------
# Radius and configuration
# --------------------------------------------------------------------------------------------


def test_inflated_radius():
    assert inflated_radius(1.5, 2.0, 0.25, 2.0) == pytest.approx(4.0)
    np.testing.assert_allclose(inflated_radius(1.0, np.array([1.0, 2.0]), np.array([0.0, 0.5]), 3.0), [2.0, 4.5])
    with pytest.raises(ValueError, match="position_sigma"):
        inflated_radius(1.0, 1.0, -0.1)
    with pytest.raises(ValueError, match="k_sigma"):
        inflated_radius(1.0, 1.0, 0.1, -1.0)


def test_config_defaults_and_validation():
    cfg = VelocityObstacleConfig()
    assert (cfg.s_min, cfg.s_max, cfg.k_sigma) == (0.0, 1.5, 2.0) and cfg.horizon > 0
    assert VelocityObstacleConfig(horizon=math.inf).horizon == math.inf
    with pytest.raises(AttributeError):
        cfg.s_min = 0.5  # type: ignore[misc]
    for kwargs, field in (
        ({"s_min": -0.1}, "s_min"),
        ({"s_max": 0.0}, "s_max"),
        ({"s_min": 1.0, "s_max": 0.5}, "s_max"),
        ({"s_max": math.inf}, "s_max"),
        ({"horizon": 0.0}, "horizon"),
        ({"horizon": float("nan")}, "horizon"),
        ({"k_sigma": -1.0}, "k_sigma"),
    ):
        with pytest.raises(ValueError, match=field):
            VelocityObstacleConfig(**kwargs)
    with pytest.raises(TypeError, match="horizon"):
        VelocityObstacleConfig(horizon="3")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="s_max"):
        VelocityObstacleConfig(s_max=True)
