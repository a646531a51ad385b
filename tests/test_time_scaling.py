"""Tests of planners.time_scaling (section III-E, eqs. 6-15).

Everything here is checked against quantities computed independently of the solver: the path
and its derivatives come from numpy power-basis polynomials (not planners.bezier), speeds and
accelerations are finite differences of the produced t(u) and x(t), y(t), heading(t), and the
time-optimal reference is toppra on the same constraint set.
"""

from __future__ import annotations

import functools
import logging
import math

import numpy as np
import pytest
from numpy.polynomial import Polynomial

from planners.time_scaling import (
    TimeScaler,
    TimeScalingConfig,
    TimeScalingLimits,
    heading_derivatives,
    speed_derivatives,
    traversal_time,
)
from planners.trajectory import TimedTrajectory

LIMITS = TimeScalingLimits(v_max=20.0, ax_max=3.0, ay_max=2.5, alpha_max=1.0)

# Tolerance of eqs. (12), (14), (15) between grid points (10x finer grid than the solve grid),
# relative to the bound. Measured worst case over the 24 feasible suite paths: 3.7% (eq. 14, x);
# at the grid points themselves the bounds hold to OSQP tolerance (rows tightened by 0.5%).
FINE_GRID_TOL = 0.05


# --------------------------------------------------------------------------------------------
# Independent path construction: quintic Bezier lane changes in the power basis
# --------------------------------------------------------------------------------------------


def quintic_polynomials(cp: list[tuple[float, float]]) -> tuple[Polynomial, Polynomial]:
    """The quintic Bezier curve of 6 control points as (x(u), y(u)) power-basis polynomials."""
    u, om = Polynomial([0.0, 1.0]), Polynomial([1.0, -1.0])
    basis = [math.comb(5, i) * u**i * om ** (5 - i) for i in range(6)]
    return (sum((bi * p[0] for bi, p in zip(basis, cp, strict=True)), Polynomial([0.0])),
            sum((bi * p[1] for bi, p in zip(basis, cp, strict=True)), Polynomial([0.0])))


def lane_change(length: float, lateral: float, a: float = 0.2, b: float = 0.2) -> tuple[Polynomial, Polynomial]:
    """C2 S-curve: quintic Bezier (0,0), (aL,0), (2aL,0), (L-2bL,d), (L-bL,d), (L,d) as polynomials in u."""
    return quintic_polynomials([(0.0, 0.0), (a * length, 0.0), (2 * a * length, 0.0),
                                (length - 2 * b * length, lateral), (length - b * length, lateral), (length, lateral)])


def derivs(px: Polynomial, py: Polynomial, u: np.ndarray) -> list[np.ndarray]:
    """[X, X', X'', X'''] at u, each (k, 2)."""
    return [np.stack([px.deriv(o)(u), py.deriv(o)(u)], axis=-1) for o in range(4)]


@functools.lru_cache(maxsize=1)
def make_suite(n: int = 30, seed: int = 7) -> tuple[dict, ...]:
    """Lane changes of 3-4 m over 30-80 m, v_target = v_max in 10-20 m/s, start speeds 50-100% of it.

    Each case carries ``T_ref``, toppra's time-optimal traversal time (None: no feasible
    parameterisation from that start speed, e.g. too fast for the curve).
    """
    rng = np.random.default_rng(seed)
    cases = []
    for _ in range(n):
        vt = rng.uniform(10.0, 20.0)
        case = dict(L=rng.uniform(30.0, 80.0), d=rng.uniform(3.0, 4.0) * rng.choice([-1.0, 1.0]),
                    vt=vt, v0=rng.uniform(0.5, 1.0) * vt, a=rng.uniform(0.1, 0.3), b=rng.uniform(0.1, 0.3))
        case["T_ref"] = toppra_time(*lane_change(case["L"], case["d"], case["a"], case["b"]), case["v0"], vt)
        cases.append(case)
    return tuple(cases)


def feasible_cases() -> list[dict]:
    return [c for c in make_suite() if c["T_ref"] is not None]


@pytest.fixture(scope="module")
def scaler() -> TimeScaler:
    return TimeScaler(TimeScalingConfig(), LIMITS)


def solve_case(scaler: TimeScaler, case: dict, a0: float = 0.0):
    px, py = lane_change(case["L"], case["d"], case["a"], case["b"])
    limits = TimeScalingLimits(v_max=case["vt"], ax_max=LIMITS.ax_max, ay_max=LIMITS.ay_max, alpha_max=LIMITS.alpha_max)
    res = scaler.solve(derivs(px, py, scaler.u_grid), v0=case["v0"], a0=a0, v_target=case["vt"], limits=limits)
    return px, py, res


# --------------------------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(degree=2), "degree"),
        (dict(degree=31.0), "degree"),
        (dict(n_points=31), "n_points"),  # must be >= degree + 1
        (dict(max_iterations=0), "max_iterations"),
        (dict(step_tolerance=0.0), "step_tolerance"),
        (dict(objective_tolerance=float("nan")), "objective_tolerance"),
        (dict(trust_region_initial=-1.0), "trust_region_initial"),
        (dict(trust_region_min=1.0, trust_region_initial=0.5), "trust_region"),
        (dict(penalty_weight=0.0), "penalty_weight"),
        (dict(constraint_margin=0.5), "constraint_margin"),
        (dict(osqp_eps=0.0), "osqp_eps"),
        (dict(osqp_eps=1e-3, osqp_eps_initial=1e-4), "osqp_eps"),
        (dict(terminal_acceleration_zero=1), "terminal_acceleration_zero"),
        (dict(osqp_check_termination=0), "osqp_check_termination"),
        (dict(infeasibility_forecast=1), "infeasibility_forecast"),
    ],
)
def test_config_validation_names_field(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        TimeScalingConfig(**kwargs)


@pytest.mark.parametrize("field", ["v_max", "ax_max", "ay_max", "alpha_max"])
@pytest.mark.parametrize("value", [-1.0, 0.0, float("nan"), float("inf"), "3"])
def test_limits_validation_names_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        TimeScalingLimits(**{field: value})


def test_bad_inputs_raise_value_error(scaler: TimeScaler) -> None:
    px, py = lane_change(50.0, 3.5)
    good = derivs(px, py, scaler.u_grid)
    ok = dict(v0=12.0, a0=0.0, v_target=15.0)
    scaler.solve(good, **ok)  # sanity: the good call works
    bad_nan = [d.copy() for d in good]
    bad_nan[2][5, 1] = np.nan
    bad_inf = [d.copy() for d in good]
    bad_inf[1][0, 0] = np.inf
    stalled = [d.copy() for d in good]
    stalled[1][7] = 0.0  # X' = 0: not a regular path
    for path, match in [
        (bad_nan, "finite"),
        (bad_inf, "finite"),
        (stalled, "nonzero"),
        (good[:3], "shape"),
        ([d[:-1] for d in good], "shape"),
        ([d[:, :1] for d in good], "shape"),
        ("path", "path"),
    ]:
        with pytest.raises(ValueError, match=match):
            scaler.solve(path, **ok)
    for key, value in [("v_target", 0.0), ("v_target", -3.0), ("v_target", np.nan), ("v0", 0.0), ("v0", -1.0),
                       ("a0", np.inf), ("v0", None)]:
        with pytest.raises(ValueError, match=key):
            scaler.solve(good, **{**ok, key: value})
    with pytest.raises(TypeError, match="limits"):
        scaler.solve(good, **ok, limits={"v_max": 10.0})
    res = scaler.solve(good, **ok)
    fine = np.linspace(0.0, 1.0, 20)
    with pytest.raises(ValueError, match="increasing"):
        res.trajectory(fine[::-1], derivs(px, py, fine[::-1]))
    with pytest.raises(ValueError, match="shape"):
        res.trajectory(fine, derivs(px, py, scaler.u_grid))


# --------------------------------------------------------------------------------------------
# Pure helpers against finite differences / closed forms
# --------------------------------------------------------------------------------------------


def test_geometry_helpers_match_finite_differences() -> None:
    px, py = lane_change(40.0, -3.7, 0.15, 0.27)
    u = np.linspace(0.02, 0.98, 400)
    h = 1e-5
    _, dX, ddX, dddX = derivs(px, py, u)
    theta, dtheta, ddtheta = heading_derivatives(dX, ddX, dddX)
    s, ds = speed_derivatives(dX, ddX)
    th = lambda uu: np.arctan2(py.deriv(1)(uu), px.deriv(1)(uu))  # noqa: E731
    sp = lambda uu: np.hypot(px.deriv(1)(uu), py.deriv(1)(uu))  # noqa: E731
    np.testing.assert_allclose(theta, th(u), atol=1e-14)
    np.testing.assert_allclose(dtheta, (th(u + h) - th(u - h)) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(ddtheta, (th(u + h) - 2 * th(u) + th(u - h)) / h**2, atol=2e-4 * np.abs(ddtheta).max())
    np.testing.assert_allclose(s, sp(u), rtol=1e-14)
    np.testing.assert_allclose(ds, (sp(u + h) - sp(u - h)) / (2 * h), rtol=1e-6, atol=1e-8)


def test_traversal_time_closed_forms() -> None:
    # Q constant: T = exp(-c). Q linear a + b u (control points a + b i/l): T = e^-a (1 - e^-b)/b.
    degree = 31
    assert traversal_time(np.full(degree + 1, 0.7)) == pytest.approx(math.exp(-0.7), rel=1e-13)
    a, b = -1.3, 2.1
    c = a + b * np.arange(degree + 1) / degree
    assert traversal_time(c) == pytest.approx(math.exp(-a) * (1 - math.exp(-b)) / b, rel=1e-12)
    u = np.array([0.1, 0.5, 1.0])
    np.testing.assert_allclose(traversal_time(c, u), math.exp(-a) * (1 - np.exp(-b * u)) / b, rtol=1e-12)


# --------------------------------------------------------------------------------------------
# Solutions: eq. (13), bounds on a fine grid, continuity, independent evaluation
# --------------------------------------------------------------------------------------------


def mid_manoeuvre_path() -> tuple[Polynomial, Polynomial]:
    """A replan in the middle of a lane change: start on a curve (y'' != 0) with a non-uniform
    parameter speed (|X'|' != 0 at u = 0), so every term of eq. (13) matters."""
    return quintic_polynomials([(0.0, 0.0), (6.0, 0.15), (16.0, 0.6), (30.0, 2.0), (40.0, 2.4), (52.0, 2.4)])


@pytest.mark.parametrize("shape", ["lane_change", "mid_manoeuvre"])
@pytest.mark.parametrize("v0, a0, vt", [(12.0, 0.0, 18.0), (15.0, 1.0, 18.0), (15.0, -1.0, 18.0),
                                        (12.0, 2.9, 18.0), (15.0, 0.0, 10.0)])
def test_start_state_is_continuous_eq13(scaler: TimeScaler, v0: float, a0: float, vt: float, shape: str) -> None:
    px, py = lane_change(50.0, 3.5) if shape == "lane_change" else mid_manoeuvre_path()
    if shape == "mid_manoeuvre":
        _, dX, ddX, _ = derivs(px, py, np.zeros(1))
        assert abs(speed_derivatives(dX, ddX)[1][0]) > 1.0 and abs(ddX[0, 1]) > 1.0
    res = scaler.solve(derivs(px, py, scaler.u_grid), v0=v0, a0=a0, v_target=vt)
    assert res.success, res.reason
    u = np.linspace(0.0, 1.0, 500)
    tr = res.trajectory(u, derivs(px, py, u))
    assert isinstance(tr, TimedTrajectory)
    assert tr.t[0] == 0.0
    assert tr.v[0] == pytest.approx(v0, rel=1e-9)
    assert tr.a[0] == pytest.approx(a0, abs=1e-6)
    # And by finite differences of the produced timing, independent of the solver's formulas.
    v_fd = np.hypot(*np.gradient(np.stack([tr.x, tr.y]), tr.t, axis=1, edge_order=2))
    assert v_fd[0] == pytest.approx(v0, rel=2e-3)
    if vt < v0:  # eq. (12) relaxed to v <= v0 when already faster; the speed comes down to v_target
        assert res.speed_bound == v0
        assert tr.v[-1] == pytest.approx(vt, rel=0.02)


def test_terminal_zero_acceleration_option() -> None:
    sc = TimeScaler(TimeScalingConfig(terminal_acceleration_zero=True), LIMITS)
    px, py = lane_change(50.0, 3.5)
    res = sc.solve(derivs(px, py, sc.u_grid), v0=10.0, a0=0.5, v_target=18.0)
    assert res.success, res.reason
    u = np.linspace(0.0, 1.0, 300)
    tr = res.trajectory(u, derivs(px, py, u))
    assert tr.a[0] == pytest.approx(0.5, abs=1e-6)
    assert tr.a[-1] == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("index", range(0, 20, 3))
def test_bounds_hold_on_10x_finer_grid_and_profiles_are_continuous(scaler: TimeScaler, index: int) -> None:
    case = feasible_cases()[index]
    px, py, res = solve_case(scaler, case)
    assert res.success, res.reason
    # On the solve grid: residuals small (margin + OSQP tolerance).
    assert max(res.residuals.values()) <= 1e-3 * max(LIMITS.ax_max, case["vt"])
    m = 10 * scaler.config.n_points
    u = np.linspace(0.0, 1.0, m)
    X, dX, ddX, dddX = derivs(px, py, u)
    tr = res.trajectory(u, [X, dX, ddX, dddX])
    # Independent evaluation: timing from t(u) only, then eqs. (6), (9), (14), (15) by finite
    # differences of the produced trajectory (x(t), y(t), heading(t)).
    t = tr.t
    vx = np.gradient(tr.x, t, edge_order=2)
    vy = np.gradient(tr.y, t, edge_order=2)
    ax = np.gradient(vx, t, edge_order=2)
    ay = np.gradient(vy, t, edge_order=2)
    alpha = np.gradient(np.gradient(tr.heading, t, edge_order=2), t, edge_order=2)
    v_fd = np.hypot(vx, vy)
    assert v_fd.max() <= case["vt"] * (1 + 2e-3)  # eq. (12), FD error ~1e-4
    assert np.abs(ax).max() <= LIMITS.ax_max * (1 + FINE_GRID_TOL)
    assert np.abs(ay).max() <= LIMITS.ay_max * (1 + FINE_GRID_TOL)
    assert np.abs(alpha).max() <= LIMITS.alpha_max * (1 + FINE_GRID_TOL)
    # Trajectory fields agree with the finite differences.
    np.testing.assert_allclose(tr.v, v_fd, atol=5e-3)
    np.testing.assert_allclose(tr.a, np.gradient(tr.v, t, edge_order=2), atol=0.05)
    np.testing.assert_allclose(tr.yaw_rate, np.gradient(tr.heading, t, edge_order=2), atol=1e-4)
    # Continuity of v, a, yaw rate: neighbour jumps bounded by the physics, and they halve when
    # the sampling doubles (a jump or spike would not shrink).
    dt = np.diff(t).max()
    assert np.abs(np.diff(tr.v)).max() <= math.hypot(LIMITS.ax_max, LIMITS.ay_max) * (1 + FINE_GRID_TOL) * dt
    u2 = np.linspace(0.0, 1.0, 2 * m - 1)
    tr2 = res.trajectory(u2, derivs(px, py, u2))
    for name in ("v", "a", "yaw_rate"):
        j1 = np.abs(np.diff(getattr(tr, name))).max()
        j2 = np.abs(np.diff(getattr(tr2, name))).max()
        assert j2 <= 0.6 * j1 + 1e-12, name
    # Eq. (11) objective against a direct fine-grid evaluation with the FD speeds.
    j_direct = np.trapezoid((v_fd - case["vt"]) ** 2, u)
    assert res.objective == pytest.approx(j_direct, rel=0.02, abs=1e-3)
    # Traversal time: quadrature of the module vs a plain trapezoid of du / udot.
    assert res.traversal_time == pytest.approx(t[-1], rel=1e-9)
    assert res.traversal_time == pytest.approx(np.trapezoid(np.hypot(dX[:, 0], dX[:, 1]) / tr.v, u), rel=1e-5)


def test_infeasible_problems_do_not_raise(scaler: TimeScaler) -> None:
    px, py = lane_change(50.0, 3.5)
    path = derivs(px, py, scaler.u_grid)
    # Too fast into the curve: toppra finds no parameterisation from 20 m/s (checked below).
    res = scaler.solve(path, v0=20.0, a0=0.0, v_target=18.0)
    assert not res.success and res.status == "infeasible" and "violation" in res.reason
    assert not res.feasible
    # The start state itself violates eq. (14).
    res = scaler.solve(path, v0=12.0, a0=3.5, v_target=18.0)
    assert not res.success and res.status == "start_infeasible" and "ax" in res.reason
    assert toppra_time(px, py, 20.0, 20.0) is None
    assert toppra_time(px, py, 19.0, 20.0) is not None


def test_infeasibility_forecast_stops_infeasible_solves_earlier_and_keeps_feasible_ones(scaler: TimeScaler) -> None:
    """``infeasibility_forecast`` (default on) ends a solve that cannot reach feasibility at its rate of
    decrease before the caps, with the same status; feasible problems (the toppra suite, from rest and at
    the speed where toppra still finds one) are solved as without it."""
    off = TimeScaler(TimeScalingConfig(infeasibility_forecast=False), LIMITS)
    px, py = lane_change(50.0, 3.5)
    path = derivs(px, py, scaler.u_grid)
    early, late = (sc.solve(path, v0=20.0, a0=0.0, v_target=18.0) for sc in (scaler, off))
    assert early.status == late.status == "infeasible" and not early.feasible
    assert "cannot reach the feasibility tolerance" in early.reason
    assert early.iterations < late.iterations and early.admm_iterations < late.admm_iterations
    for case in [*feasible_cases(), {"L": 50.0, "d": 3.5, "a": 0.2, "b": 0.2, "v0": 19.0, "vt": 20.0}]:
        (_, _, on_res), (_, _, off_res) = solve_case(scaler, case), solve_case(off, case)
        assert on_res.status == off_res.status and on_res.iterations == off_res.iterations
        assert on_res.traversal_time == pytest.approx(off_res.traversal_time, rel=1e-7)


def test_scaler_is_reusable_and_history_independent(scaler: TimeScaler) -> None:
    px, py = lane_change(50.0, 3.5)
    qx, qy = lane_change(35.0, -3.8, 0.15, 0.25)
    first = scaler.solve(derivs(px, py, scaler.u_grid), v0=10.0, a0=0.0, v_target=18.0)
    scaler.solve(derivs(qx, qy, scaler.u_grid), v0=14.0, a0=0.5, v_target=16.0)
    again = scaler.solve(derivs(px, py, scaler.u_grid), v0=10.0, a0=0.0, v_target=18.0)
    fresh = TimeScaler(TimeScalingConfig(), LIMITS).solve(derivs(px, py, scaler.u_grid), v0=10.0, a0=0.0,
                                                          v_target=18.0)
    u = np.linspace(0.0, 1.0, 101)
    for other in (again, fresh):
        assert other.iterations == first.iterations
        assert other.traversal_time == pytest.approx(first.traversal_time, rel=1e-9)
        np.testing.assert_allclose(other.q(u), first.q(u), atol=1e-9)


def test_primitive_candidate_path() -> None:
    primitives = pytest.importorskip("planners.primitives")
    from planners.trajectory import EgoState

    sc = TimeScaler(TimeScalingConfig(), LIMITS)
    ego = EgoState(0.0, 0.0, 0.0, 13.0, acceleration=0.4)
    cands = primitives.overtaking_candidates(ego, 4.0, 0.0, 30.0, primitives.PrimitiveConfig(P=1, Q=2))
    one = cands.subset([1])
    res = sc.solve([d[0] for d in one.derivatives(sc.u_grid)], v0=13.0, a0=0.4, v_target=15.0)
    assert res.success, res.reason
    u = np.linspace(0.0, 1.0, 400)
    tr = res.trajectory(u, [d[0] for d in one.derivatives(u, max_order=2)])
    assert tr.v[0] == pytest.approx(13.0, rel=1e-9) and tr.a[0] == pytest.approx(0.4, abs=1e-6)
    assert tr.v.max() <= 15.0 * (1 + 1e-3)


# --------------------------------------------------------------------------------------------
# Reference: toppra's time-optimal parameterisation on the same constraint set
# --------------------------------------------------------------------------------------------

ta = pytest.importorskip("toppra")
from toppra import constraint as ta_constraint  # noqa: E402
from toppra.constraint import DiscretizationType  # noqa: E402

logging.getLogger("toppra").setLevel(logging.ERROR)


class ExactPath(ta.interpolator.AbstractGeometricPath):
    """The polynomial lane change with joints (x, y, theta), exact derivatives up to order 2."""

    def __init__(self, px: Polynomial, py: Polynomial) -> None:
        self.px, self.py = px, py

    @property
    def dof(self) -> int:
        return 3

    @property
    def path_interval(self) -> np.ndarray:
        return np.array([0.0, 1.0])

    def __call__(self, u, order: int = 0) -> np.ndarray:
        u = np.atleast_1d(np.asarray(u, dtype=float))
        X = derivs(self.px, self.py, u)
        theta = heading_derivatives(X[1], X[2], X[3])
        return np.column_stack([X[order][:, 0], X[order][:, 1], theta[order]])


class SpeedBound(ta_constraint.LinearConstraint):
    """Eq. (12) exactly: |X'(s)| sdot <= v_cap, i.e. sdot^2 <= v_cap^2 / |X'(s)|^2."""

    def __init__(self, v_cap: float) -> None:
        super().__init__()
        self.v_cap, self.dof = v_cap, 3
        self.discretization_type = DiscretizationType.Collocation

    def compute_constraint_params(self, path, gridpoints, *args, **kwargs):
        s2 = np.sum(path(gridpoints, 1)[:, :2] ** 2, axis=1)
        return None, None, None, None, None, None, np.column_stack([np.zeros_like(s2), self.v_cap**2 / s2])


class FreeEndTOPPRA(ta.algorithm.TOPPRA):
    """TOPPRA with a free end speed (toppra fixes sd_end; the time scaling leaves it free)."""

    sd_end_max = 1e3

    def compute_controllable_sets(self, sdmin, sdmax):
        return super().compute_controllable_sets(0.0, self.sd_end_max)


def toppra_time(px: Polynomial, py: Polynomial, v0: float, v_cap: float, n_grid: int = 1000) -> float | None:
    """Time-optimal traversal time under eqs. (12), (14), (15) from speed v0 (None: infeasible)."""
    path = ExactPath(px, py)
    lim = [LIMITS.ax_max, LIMITS.ay_max, LIMITS.alpha_max]
    acc = ta_constraint.JointAccelerationConstraint(np.array([[-a, a] for a in lim]), DiscretizationType.Interpolation)
    inst = FreeEndTOPPRA([SpeedBound(v_cap), acc], path, gridpoints=np.linspace(0.0, 1.0, n_grid + 1),
                         parametrizer="ParametrizeConstAccel")
    s = lambda uu: float(np.hypot(px.deriv(1)(uu), py.deriv(1)(uu)))  # noqa: E731
    inst.sd_end_max = v_cap / s(1.0)
    traj = inst.compute_trajectory(sd_start=v0 / s(0.0), sd_end=0.0)
    return None if traj is None else float(traj.duration)


def test_traversal_time_within_5_percent_of_toppra(scaler: TimeScaler) -> None:
    """Same constraints in both: eq. (12) as an exact speed bound (custom toppra constraint),
    eqs. (14)/(15) as joint-acceleration bounds on (x, y, theta), same start speed, free end.
    Differences: the SCP also imposes a(0) = a0 = 0 (toppra cannot), enforces the bounds at 50
    grid points with a 0.5% margin (toppra: 1001), and restricts udot to exp(degree-31
    polynomial). Measured on this suite (24 feasible of 30): gap 0.41-1.86%, median 0.85% (the
    solver before the QP warm start of issue 20) and 0.41-1.86%, median 0.84% (with it). Issue 20
    asks for a solve within 2 % of toppra's optimal time: checked at the median."""
    gaps = []
    for case in make_suite():
        _, _, res = solve_case(scaler, case)
        t_ref = case["T_ref"]
        if t_ref is None:  # infeasible start for the reference: the SCP must not claim success
            assert not res.success, case
            continue
        assert res.success, (case, res.reason)
        gaps.append(res.traversal_time / t_ref - 1.0)
    gaps = np.array(gaps)
    assert gaps.size >= 20
    assert gaps.max() <= 0.05, gaps
    assert np.median(gaps) <= 0.02, gaps
    # toppra is time-optimal on a finer grid: the SCP cannot be noticeably faster.
    assert gaps.min() >= -0.01, gaps


def test_overflowing_rows_fail_cleanly_without_an_osqp_error(capfd):
    """From near standstill while braking hard, exp(2Q) of the eq. (14) rows overflows; the
    solve must report failure itself instead of handing OSQP an upper bound of -inf."""
    from planners.time_scaling import _valid_qp_data

    ok = np.zeros(3)
    assert _valid_qp_data(ok, ok, ok, np.array([-np.inf, 0.0]), np.array([1.0, np.inf]))
    assert not _valid_qp_data(ok, ok, ok, np.array([-np.inf, 0.0]), np.array([-np.inf, 1.0]))
    assert not _valid_qp_data(ok, ok, ok, np.array([np.inf, 0.0]), np.array([np.inf, 1.0]))
    assert not _valid_qp_data(ok, ok, ok, np.array([0.0, 0.0]), np.array([-3e30, 1.0]))  # OSQP: -inf
    scaler = TimeScaler(TimeScalingConfig(), TimeScalingLimits(v_max=20.0, ax_max=3.0, ay_max=2.5, alpha_max=1.0))
    u = scaler.u_grid
    y = np.polynomial.Polynomial([0.0, 0.0, 0.0, 40.0, -60.0, 24.0])  # 4 m lane change over 200 m
    path = [np.stack([[200.0 * u, np.full_like(u, 200.0), 0 * u, 0 * u][o], y.deriv(o)(u) if o else y(u)], axis=-1)
            for o in range(4)]
    result = scaler.solve(path, v0=0.1, a0=-2.07, v_target=17.1)
    assert not result.success
    assert "ERROR" not in capfd.readouterr().err
