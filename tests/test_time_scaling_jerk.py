"""Tests of the opt-in extensions of planners.time_scaling (issue 19): the jerk bound, the start
jerk (eq. 13 extended), the start-state projection, and that the defaults are today's solver.

Independent references: the jerk expression against triple finite differences of positions x(t),
y(t) with t(u) from scipy quadrature of exp(-Q) (no chain rule from the module), and against finite
differences of the executed a(t); time optimality against toppra (tests/test_time_scaling.py);
the default solver against a fixture written by the committed solver before the extension.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from numpy.polynomial import Polynomial
from scipy.integrate import cumulative_simpson
from test_time_scaling import LIMITS, derivs, feasible_cases, lane_change, mid_manoeuvre_path

from planners.bezier import bezier_derivative_matrix
from planners.time_scaling import (
    TimeScaler,
    TimeScalingConfig,
    TimeScalingLimits,
    path_jerk,
    speed_derivatives,
    speed_guess,
    speed_second_derivative,
    stitched_start,
)
from planners.trajectory import TimedTrajectory

JERK_MAX = 4.0  # [m/s^3] about nuPlan's longitudinal jerk bound (4.13)

# The jerk bound holds at the 50 solve-grid points to OSQP tolerance; between them the jerk,
# which involves Q'', overshoots more than eq. (14) does. Measured on a 10x finer grid over the 24
# feasible suite lane changes at 4 m/s^3: median 2.1 %, max 20.4 % (a smoothness_weight of 1e-3
# brings the max to 0.9 %, at +4 % median traversal time and one solve at max_iterations).
JERK_FINE_TOL = 0.25
FINE_GRID_TOL = 0.05  # eqs. (12), (14), (15) between grid points, as in tests/test_time_scaling.py
REFERENCE = Path(__file__).parent / "data" / "time_scaling_reference.npz"


@pytest.fixture(scope="module")
def scaler() -> TimeScaler:
    return TimeScaler(TimeScalingConfig(), LIMITS)


def limits_with(v_max: float, jerk_max: float | None) -> TimeScalingLimits:
    return TimeScalingLimits(v_max=v_max, ax_max=LIMITS.ax_max, ay_max=LIMITS.ay_max, alpha_max=LIMITS.alpha_max,
                             jerk_max=jerk_max)


def random_path(rng: np.random.Generator) -> tuple[Polynomial, Polynomial]:
    """A random regular planar quintic: x increasing (30-80 m), y a random lane-change-like wiggle."""
    length = rng.uniform(30.0, 80.0)
    px = Polynomial([0.0, length, *rng.uniform(-0.15, 0.15, 2) * length])
    py = Polynomial(rng.uniform(-4.0, 4.0, 6) * np.array([0.0, 1.0, 1.0, 1.0, 1.0, 1.0]))
    return px, py


# --------------------------------------------------------------------------------------------
# The jerk expression
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(6))
def test_path_jerk_matches_triple_finite_differences_of_positions(seed: int) -> None:
    rng = np.random.default_rng(seed)
    px, py = random_path(rng)
    q = Polynomial(rng.normal(0.0, 1.0, 5) * np.array([0.3, 0.8, 0.6, 0.4, 0.3]) + np.array([-1.5, 0, 0, 0, 0]))
    u = np.linspace(0.0, 1.0, 4001)  # finer: round-off of the triple difference dominates
    t = cumulative_simpson(np.exp(-q(u)), x=u, initial=0.0)  # t(u) = int du / udot, eq. (8)
    x, y = px(u), py(u)
    vx, vy = np.gradient(x, t, edge_order=2), np.gradient(y, t, edge_order=2)
    a_fd = np.gradient(np.hypot(vx, vy), t, edge_order=2)
    j_fd = np.gradient(a_fd, t, edge_order=2)
    _, dX, ddX, dddX = derivs(px, py, u)
    s, ds = speed_derivatives(dX, ddX)
    j = path_jerk(q(u), q.deriv(1)(u), q.deriv(2)(u), s, ds, speed_second_derivative(dX, ddX, dddX))
    inner = slice(20, -20)
    scale = np.abs(j[inner]).max()
    assert scale > 0.1
    np.testing.assert_allclose(j_fd[inner], j[inner], atol=2e-3 * scale + 1e-3)


def test_speed_second_derivative_matches_finite_differences() -> None:
    px, py = mid_manoeuvre_path()
    u, h = np.linspace(0.05, 0.95, 50), 1e-4
    _, dX, ddX, dddX = derivs(px, py, u)
    sp = lambda uu: np.hypot(px.deriv(1)(uu), py.deriv(1)(uu))  # noqa: E731
    np.testing.assert_allclose(speed_second_derivative(dX, ddX, dddX), (sp(u + h) - 2 * sp(u) + sp(u - h)) / h**2,
                               rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("jerk_max", [None, JERK_MAX])
def test_result_jerk_matches_the_executed_acceleration(scaler: TimeScaler, jerk_max: float | None) -> None:
    for case in feasible_cases()[:4]:
        px, py = lane_change(case["L"], case["d"], case["a"], case["b"])
        res = scaler.solve(derivs(px, py, scaler.u_grid), v0=case["v0"], a0=0.3, v_target=case["vt"],
                           limits=limits_with(case["vt"], jerk_max))
        assert res.feasible, res.reason
        u = np.linspace(0.0, 1.0, 4001)
        tr = res.trajectory(u, derivs(px, py, u))
        j_fd = np.gradient(tr.a, tr.t, edge_order=2)
        j = res.jerk(u, derivs(px, py, u))
        np.testing.assert_allclose(j_fd[5:-5], j[5:-5], atol=2e-3 * np.abs(j).max() + 1e-3)


# --------------------------------------------------------------------------------------------
# The jerk bound in the SCP
# --------------------------------------------------------------------------------------------


def test_jerk_bound_holds_on_a_10x_finer_grid_and_costs_time(scaler: TimeScaler) -> None:
    """24 feasible suite lane changes: the bound holds on the fine grid (within JERK_FINE_TOL), the
    other bounds still hold, and the plan is never faster than without the bound or than toppra's
    time-optimal one without it (same constraint set otherwise)."""
    cases = feasible_cases()
    assert len(cases) >= 20
    m = 10 * scaler.config.n_points
    u = np.linspace(0.0, 1.0, m)
    for case in cases:
        px, py = lane_change(case["L"], case["d"], case["a"], case["b"])
        path = derivs(px, py, scaler.u_grid)
        free = scaler.solve(path, v0=case["v0"], a0=0.0, v_target=case["vt"], limits=limits_with(case["vt"], None))
        res = scaler.solve(path, v0=case["v0"], a0=0.0, v_target=case["vt"],
                           limits=limits_with(case["vt"], JERK_MAX))
        assert res.feasible, (case, res.reason)
        assert res.residuals["jerk"] <= 1e-3 * JERK_MAX
        fine = derivs(px, py, u)
        assert np.abs(res.jerk(u, fine)).max() <= JERK_MAX * (1 + JERK_FINE_TOL)
        tr = res.trajectory(u, fine)
        assert np.abs(np.gradient(tr.a, tr.t)).max() <= JERK_MAX * (1 + JERK_FINE_TOL + 0.02)
        vx, vy = np.gradient(tr.x, tr.t, edge_order=2), np.gradient(tr.y, tr.t, edge_order=2)
        assert np.abs(np.gradient(vx, tr.t, edge_order=2)).max() <= LIMITS.ax_max * (1 + FINE_GRID_TOL)
        assert np.abs(np.gradient(vy, tr.t, edge_order=2)).max() <= LIMITS.ay_max * (1 + FINE_GRID_TOL)
        assert np.hypot(vx, vy).max() <= case["vt"] * (1 + 2e-3)
        assert res.traversal_time >= free.traversal_time * (1 - 1e-3)
        assert res.traversal_time >= case["T_ref"] * (1 - 0.01)


def test_acceleration_phase_ends_at_the_speed_cap_without_a_step() -> None:
    """Straight 100 m from 10 m/s (a0 = 1) to a 15 m/s cap: unbounded, the acceleration falls from
    ax_max to 0 at the cap at 8.3 m/s^3 (measured); with jerk_max = 2 its slope stays within the bound."""
    sc = TimeScaler(TimeScalingConfig(), LIMITS)
    px, py = Polynomial([0.0, 100.0]), Polynomial([0.0])
    u = np.linspace(0.0, 1.0, 2001)
    fine = derivs(px, py, u)
    jerks = {}
    for jerk_max in (None, 2.0):
        res = sc.solve(derivs(px, py, sc.u_grid), v0=10.0, a0=1.0, v_target=15.0, limits=limits_with(15.0, jerk_max))
        assert res.success, res.reason
        tr = res.trajectory(u, fine)
        assert tr.v.max() <= 15.0 * (1 + 2e-3) and tr.v[-1] >= 14.5
        assert tr.a.max() >= 0.95 * LIMITS.ax_max  # it does accelerate at the limit
        assert abs(tr.a[-1]) <= 0.1  # and ends the phase at the cap
        jerks[jerk_max] = np.abs(np.diff(tr.a) / np.diff(tr.t)).max()
    assert jerks[None] > 3 * 2.0
    assert jerks[2.0] <= 2.0 * (1 + JERK_FINE_TOL)


# --------------------------------------------------------------------------------------------
# Start jerk (eq. 13 extended) and the start-state projection
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("jerk_max", [None, JERK_MAX])
@pytest.mark.parametrize("shape, v0, a0, j0", [("lane_change", 12.0, 0.5, -1.5), ("lane_change", 14.0, -1.0, 2.0),
                                               ("mid_manoeuvre", 13.0, 1.0, 0.0), ("mid_manoeuvre", 11.0, 0.0, 3.0)])
def test_start_jerk_is_matched(scaler: TimeScaler, shape: str, v0: float, a0: float, j0: float,
                               jerk_max: float | None) -> None:
    px, py = lane_change(50.0, 3.5) if shape == "lane_change" else mid_manoeuvre_path()
    res = scaler.solve(derivs(px, py, scaler.u_grid), v0=v0, a0=a0, v_target=16.0, start_jerk=j0,
                       limits=limits_with(20.0, jerk_max))
    assert res.feasible, res.reason
    assert res.start_jerk == j0 and res.start_acceleration == a0
    u = np.linspace(0.0, 1.0, 4001)
    fine = derivs(px, py, u)
    assert res.jerk(u[:1], [d[:1] for d in fine])[0] == pytest.approx(j0, abs=1e-6)
    tr = res.trajectory(u, fine)
    assert tr.v[0] == pytest.approx(v0, rel=1e-9) and tr.a[0] == pytest.approx(a0, abs=1e-6)
    near = np.linspace(0.0, 2e-5, 3)  # the free jerk varies fast after u0: difference on a tiny step
    tr0 = res.trajectory(near, derivs(px, py, near))
    j_fd = (-3 * tr0.a[0] + 4 * tr0.a[1] - tr0.a[2]) / (tr0.t[2] - tr0.t[0])  # one-sided, 2nd order
    assert j_fd == pytest.approx(j0, abs=0.02)
    free = scaler.solve(derivs(px, py, scaler.u_grid), v0=v0, a0=a0, v_target=16.0, limits=limits_with(20.0, jerk_max))
    assert free.start_jerk is None


def test_start_jerk_beyond_the_bound_is_start_infeasible_unless_projected() -> None:
    px, py = lane_change(50.0, 3.5)
    for project in (False, True):
        sc = TimeScaler(TimeScalingConfig(project_start_state=project), LIMITS)
        res = sc.solve(derivs(px, py, sc.u_grid), v0=12.0, a0=0.0, v_target=16.0, start_jerk=-6.0,
                       limits=limits_with(20.0, JERK_MAX))
        if project:
            assert res.feasible and res.start_jerk == -JERK_MAX, res.reason
        else:
            assert res.status == "start_infeasible" and "jerk" in res.reason


def braking_candidate(scaler: TimeScaler) -> list[np.ndarray]:
    """The replan after a SLOW-DOWN brake at exactly -ax_max, mid-curve (heading 0.05 rad, curvature
    0.01 1/m): the centripetal term makes |xddot| > ax_max at u0, so eq. (14) fails at the start."""
    from planners import primitives
    from planners.trajectory import EgoState

    ego = EgoState(0.0, 0.0, 0.05, 12.0, acceleration=-3.0, curvature=0.01)
    family = primitives.candidate_family(ego, 0.0, 4.0, 30.0, primitives.PrimitiveConfig())
    return [a[0] for a in family.subset([1]).derivatives(scaler.u_grid, 3)]


def test_brake_at_the_limit_is_start_infeasible_by_default_and_solved_with_projection() -> None:
    plain = TimeScaler(TimeScalingConfig(), LIMITS)
    res = plain.solve(braking_candidate(plain), v0=12.0, a0=-3.0, v_target=15.0)
    assert res.status == "start_infeasible" and "ax" in res.reason
    sc = TimeScaler(TimeScalingConfig(project_start_state=True), LIMITS)
    path = braking_candidate(sc)
    res = sc.solve(path, v0=12.0, a0=-3.0, v_target=15.0)
    assert res.success, res.reason
    assert -3.0 < res.start_acceleration < -2.9  # the nearest a0 meeting eq. (14) at u0
    dX, ddX = path[1][:1], path[2][:1]
    s, ds = speed_derivatives(dX, ddX)
    q0, dq0 = res.q(np.zeros(1))[0], res.q(np.zeros(1), 1)[0]
    ax0 = math.exp(2 * q0) * (ddX[0, 0] + dX[0, 0] * dq0)  # eq. (14) at u0
    assert abs(ax0) <= LIMITS.ax_max * (1 + 1e-9)
    assert math.exp(2 * q0) * (s[0] * dq0 + ds[0]) == pytest.approx(res.start_acceleration, abs=1e-9)


def test_stitched_replan_joins_with_continuous_speed_acceleration_and_jerk(scaler: TimeScaler) -> None:
    """Plan A on a lane change; 0.9 s later plan B re-solves the rest of the path (re-parameterised
    to [0, 1]) from A's state there, with start_jerk = A's jerk: v, a and da/dt agree at the join."""
    px, py = lane_change(60.0, 3.6)
    limits = limits_with(18.0, JERK_MAX)
    plan_a = scaler.solve(derivs(px, py, scaler.u_grid), v0=11.0, a0=0.0, v_target=18.0, limits=limits)
    assert plan_a.success, plan_a.reason
    u_join = float(plan_a.u_at(0.9)[0])
    at_join = derivs(px, py, np.array([u_join]))
    tr_a = plan_a.trajectory(np.array([0.0, u_join]), derivs(px, py, np.array([0.0, u_join])))
    v_join, a_join = tr_a.v[-1], tr_a.a[-1]
    j_join = plan_a.jerk(np.array([u_join]), at_join)[0]
    span = 1.0 - u_join
    rest = lambda w: [d * span**o for o, d in enumerate(derivs(px, py, u_join + span * w))]  # noqa: E731
    plan_b = scaler.solve(rest(scaler.u_grid), v0=v_join, a0=a_join, v_target=18.0, limits=limits, start_jerk=j_join)
    # Here A rides eq. (14) (a = 3.03 m/s^2 along a heading) and B may stop "stalled" (trust region
    # collapsed on inexact QPs) with a feasible profile, which the planner executes like a success.
    assert plan_b.feasible and max(plan_b.residuals.values()) <= 1e-3 * JERK_MAX, plan_b.reason
    w = np.linspace(0.0, 1e-5, 3)
    tr_b = plan_b.trajectory(w, rest(w))
    assert tr_b.v[0] == pytest.approx(v_join, rel=1e-9) and tr_b.a[0] == pytest.approx(a_join, abs=1e-6)
    assert plan_b.jerk(w[:1], [d[:1] for d in rest(w)])[0] == pytest.approx(j_join, abs=1e-6)
    before = u_join - np.array([2e-5, 1e-5, 0.0])
    near_a = plan_a.trajectory(before, derivs(px, py, before))
    slope_a = (3 * near_a.a[2] - 4 * near_a.a[1] + near_a.a[0]) / (near_a.t[2] - near_a.t[0])
    slope_b = (-3 * tr_b.a[0] + 4 * tr_b.a[1] - tr_b.a[2]) / (tr_b.t[2] - tr_b.t[0])
    assert slope_b == pytest.approx(slope_a, abs=0.02)


def test_stitched_start_is_the_previous_plans_state_when_tracked_close(scaler: TimeScaler) -> None:
    from planners.trajectory import EgoState

    px, py = lane_change(60.0, 3.6)
    res = scaler.solve(derivs(px, py, scaler.u_grid), v0=11.0, a0=0.0, v_target=18.0,
                       limits=limits_with(18.0, JERK_MAX))
    u = np.linspace(0.0, 1.0, 120)  # the planner's trajectory_samples
    plan = res.trajectory(u, derivs(px, py, u))
    t = 0.9
    u_t = res.u_at(t)
    exact = res.trajectory(np.append(u_t, 1.0), derivs(px, py, np.append(u_t, 1.0)))
    measured = EgoState(exact.x[0] + 0.2, exact.y[0] - 0.1, 0.0, exact.v[0] + 0.3, acceleration=0.0)
    start, jerk = stitched_start(plan, t, measured, position_tolerance=0.5, speed_tolerance=0.5)
    assert start.x == pytest.approx(exact.x[0], abs=0.02) and start.y == pytest.approx(exact.y[0], abs=0.02)
    assert start.speed == pytest.approx(exact.v[0], abs=0.01)
    assert start.acceleration == pytest.approx(exact.a[0], abs=0.05)
    assert start.heading == pytest.approx(exact.heading[0], abs=1e-3)
    assert start.curvature == pytest.approx(exact.yaw_rate[0] / exact.v[0], abs=1e-4)
    assert jerk == pytest.approx(res.jerk(u_t, derivs(px, py, u_t))[0], abs=0.2)
    for far in (EgoState(exact.x[0] + 0.6, exact.y[0], 0.0, exact.v[0]), EgoState(exact.x[0], exact.y[0], 0.0, 9.0)):
        assert stitched_start(plan, t, far, 0.5, 0.5) == (far, None)
    assert stitched_start(plan, plan.t[-1] + 0.1, measured, 0.5, 0.5) == (measured, None)
    assert stitched_start(None, t, measured, 0.5, 0.5) == (measured, None)
    with pytest.raises(ValueError, match="speed_tolerance"):
        stitched_start(plan, t, measured, 0.5, -1.0)


def test_u_at_inverts_time_at(scaler: TimeScaler) -> None:
    """The stitching look-up: the path parameter of a plan time, inverse of t(u) (eq. 8)."""
    px, py = mid_manoeuvre_path()
    res = scaler.solve(derivs(px, py, scaler.u_grid), v0=12.0, a0=1.0, v_target=16.0)
    u = np.array([0.0, 0.01, 0.3, 0.77, 1.0])
    np.testing.assert_allclose(res.u_at(res.time_at(u)), u, atol=1e-10)
    np.testing.assert_array_equal(res.u_at([-1.0, res.traversal_time + 1.0]), [0.0, 1.0])


# --------------------------------------------------------------------------------------------
# Defaults: the committed solver's profiles, to a documented tolerance
# --------------------------------------------------------------------------------------------

# The fixture was written by the solver at bd2b403 (no QP warm start, 400 ADMM iterations per
# QP). The warm-started SCP (primal and dual warm start, 100 ADMM iterations per QP, an ADMM
# budget per solve) reaches the same profiles up to OSQP's tolerance, not bit for bit: measured
# on the converged fixture problems, traversal time within 3.3e-5 relative and Q(u) within
# 1.2e-3 (log speed, i.e. 0.12 % in speed). The tolerances below are those with a margin.
REFERENCE_T_RTOL = 1e-3
REFERENCE_Q_ATOL = 5e-3
# A problem the SCP does not solve (start-infeasible, infeasible) returns its start point, which is the
# same arithmetic as at bd2b403: equal up to the last bits of NumPy's CPU-dispatched SIMD math (AVX-512
# and AVX2 kernels differ there; 1.8e-15 measured on an AVX2 machine against the AVX-512 recording).
UNSOLVED_ATOL = 1e-12


def reference_problems():
    """The problems of tests/data/time_scaling_reference.npz: written by the committed solver at
    bd2b403 (before the extensions) on (path, L, d, a, b, v0, a0, v_target, terminal_acceleration_zero)."""
    ref = np.load(REFERENCE)
    for i, (kind, L, d, a, b, v0, a0, vt, tz) in enumerate(ref["problems"]):
        px, py = lane_change(L, d, a, b) if kind == 0.0 else mid_manoeuvre_path()
        yield i, ref, px, py, dict(v0=v0, a0=a0, v_target=vt), bool(tz)


@pytest.mark.parametrize("project", [False, True])
def test_defaults_reproduce_the_committed_solver(project: bool) -> None:
    """Same status and feasibility as the committed solver on every fixture problem; where it
    converged, the traversal time within REFERENCE_T_RTOL and Q(u) within REFERENCE_Q_ATOL (see
    above; a problem it does not solve matches to UNSOLVED_ATOL, the last bits of another CPU). ``project_start_state``
    changes only the start-infeasible problems."""
    scalers = {tz: TimeScaler(TimeScalingConfig(terminal_acceleration_zero=tz, project_start_state=project), LIMITS)
               for tz in (False, True)}
    changed = compared = 0
    for i, ref, px, py, kwargs, tz in reference_problems():
        sc = scalers[tz]
        res = sc.solve(derivs(px, py, sc.u_grid), **kwargs)
        if project and ref["status"][i] == "start_infeasible":
            changed += res.status != "start_infeasible"
            continue
        assert res.status == ref["status"][i], (i, res.status, res.reason)
        assert res.success == (ref["status"][i] == "converged")
        assert "jerk" not in res.residuals and res.start_jerk is None
        if res.status not in ("converged", "start_infeasible"):
            continue
        # Q itself, not its control points: the degree-31 Bernstein basis amplifies 1e-16 to 1e-12.
        u = np.linspace(0.0, 1.0, 101)
        atol = REFERENCE_Q_ATOL if res.success else UNSOLVED_ATOL
        np.testing.assert_allclose(res.q(u), bezier_derivative_matrix(res.degree, u) @ ref["control_points"][i],
                                   rtol=0, atol=atol)
        rel = REFERENCE_T_RTOL if res.success else UNSOLVED_ATOL
        assert res.traversal_time == pytest.approx(ref["traversal_time"][i], rel=rel)
        compared += res.success
    assert compared >= 5
    # Of the two start-infeasible problems, a0 = 3.5 > ax_max is projected (to 3.0); the other
    # violates eq. (15) at u0 (|alpha| = 2.47 from the path's theta'', independent of a0): kept.
    assert changed == (1 if project else 0)


# --------------------------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("value", [0.0, -1.0, float("nan"), float("inf"), "4", True])
def test_jerk_max_validation_names_field(value: object) -> None:
    with pytest.raises(ValueError, match="jerk_max"):
        TimeScalingLimits(jerk_max=value)


def test_start_jerk_and_projection_flag_validation(scaler: TimeScaler) -> None:
    px, py = lane_change(50.0, 3.5)
    for bad in (float("nan"), float("inf"), "1"):
        with pytest.raises(ValueError, match="start_jerk"):
            scaler.solve(derivs(px, py, scaler.u_grid), v0=12.0, a0=0.0, v_target=15.0, start_jerk=bad)
    with pytest.raises(ValueError, match="project_start_state"):
        TimeScalingConfig(project_start_state=1)


# --------------------------------------------------------------------------------------------
# Anytime bound and warm start
# --------------------------------------------------------------------------------------------


def test_admm_budget_caps_the_solve_and_returns_a_feasible_iterate() -> None:
    """A budget smaller than the first QPs need stops the SCP early (status ``capped``, counted
    in ``capped``) with a profile that still meets the bounds when a feasible iterate was reached;
    without the cap the same problem converges."""
    px, py = mid_manoeuvre_path()
    kwargs = dict(v0=12.0, a0=0.5, v_target=16.0, start_jerk=0.3)
    limits = limits_with(20.0, JERK_MAX)
    free = TimeScaler(TimeScalingConfig(project_start_state=True), limits)
    full = free.solve(derivs(px, py, free.u_grid), **kwargs)
    assert full.success and not full.capped
    capped_scaler = TimeScaler(TimeScalingConfig(project_start_state=True, admm_budget=150), limits)
    res = capped_scaler.solve(derivs(px, py, capped_scaler.u_grid), **kwargs)
    assert res.capped and not res.success and res.iterations < full.iterations
    assert res.status in ("capped", "infeasible")
    if res.feasible:
        assert res.status == "capped" and max(res.residuals.values()) <= 1e-3 * JERK_MAX
        # the anytime profile is slower than (or as fast as) the converged one, never faster by much
        assert res.traversal_time >= full.traversal_time * (1 - 1e-3)
    assert 0 < res.admm_iterations < full.admm_iterations
    # the same cap per call (what is left of a replan's budget) instead of per config
    per_call = free.solve(derivs(px, py, free.u_grid), **kwargs, admm_budget=150)
    assert per_call.status == res.status and per_call.iterations == res.iterations
    assert per_call.traversal_time == pytest.approx(res.traversal_time, rel=1e-9)
    with pytest.raises(ValueError, match="admm_budget"):
        TimeScalingConfig(admm_budget=0)
    with pytest.raises(ValueError, match="admm_budget"):
        free.solve(derivs(px, py, free.u_grid), **kwargs, admm_budget=0)


def test_warm_started_solves_do_not_depend_on_the_call_history() -> None:
    """Each solve's first QP starts cold: a jerk solve with a start jerk gives the same profile on
    a fresh scaler and after unrelated solves of every layout (plain, jerk, start jerk)."""
    px, py = lane_change(50.0, 3.5)
    qx, qy = lane_change(35.0, -3.8, 0.15, 0.25)
    limits = limits_with(20.0, JERK_MAX)
    sc = TimeScaler(TimeScalingConfig(project_start_state=True), limits)
    path, other = derivs(px, py, sc.u_grid), derivs(qx, qy, sc.u_grid)
    first = sc.solve(path, v0=12.0, a0=0.4, v_target=16.0, start_jerk=-0.5)
    sc.solve(other, v0=14.0, a0=0.5, v_target=16.0, start_jerk=0.8)
    sc.solve(other, v0=10.0, a0=0.0, v_target=18.0, limits=LIMITS)
    again = sc.solve(path, v0=12.0, a0=0.4, v_target=16.0, start_jerk=-0.5)
    fresh = TimeScaler(TimeScalingConfig(project_start_state=True), limits).solve(
        path, v0=12.0, a0=0.4, v_target=16.0, start_jerk=-0.5)
    u = np.linspace(0.0, 1.0, 101)
    for res in (again, fresh):
        assert res.status == first.status and res.iterations == first.iterations
        np.testing.assert_allclose(res.q(u), first.q(u), atol=1e-8)


def stitched_rest(scaler: TimeScaler, length: float, lateral: float, v0: float, v_target: float, t_join: float,
                  jerk_max: float | None) -> tuple[TimedTrajectory, list[np.ndarray], dict]:
    """Plan A on a lane change from v0, and the replan t_join later: the rest of A's path (re-parameterised
    to [0, 1]) from A's state there (start jerk with the jerk bound). Returns (A's output trajectory on 120
    samples, the replan's path, its solve arguments)."""
    px, py = lane_change(length, lateral)
    limits = limits_with(v_target, jerk_max)
    plan_a = scaler.solve(derivs(px, py, scaler.u_grid), v0=v0, a0=0.0, v_target=v_target, limits=limits)
    assert plan_a.success, plan_a.reason
    u_out = np.linspace(0.0, 1.0, 120)
    traj_a = plan_a.trajectory(u_out, derivs(px, py, u_out))
    u_join = float(plan_a.u_at(t_join)[0])
    join = plan_a.trajectory(np.array([0.0, u_join]), derivs(px, py, np.array([0.0, u_join])))
    span = 1.0 - u_join
    rest = [d * span**o for o, d in enumerate(derivs(px, py, u_join + span * scaler.u_grid))]
    kwargs = {"v0": join.v[-1], "a0": join.a[-1], "v_target": v_target, "limits": limits}
    if jerk_max is not None:
        kwargs["start_jerk"] = float(plan_a.jerk(np.array([u_join]), derivs(px, py, np.array([u_join])))[0])
    return traj_a, rest, kwargs


@pytest.mark.parametrize("length, lateral, v0, v_target, t_join, jerk_max", [
    (60.0, 3.6, 11.0, 18.0, 0.9, None), (40.0, 3.2, 10.0, 15.0, 0.3, None), (50.0, 3.5, 14.0, 16.0, 0.3, JERK_MAX)])
def test_speed_guess_of_the_previous_plan_reaches_the_cold_optimum_in_fewer_qps(
        scaler: TimeScaler, length: float, lateral: float, v0: float, v_target: float, t_join: float,
        jerk_max: float | None) -> None:
    """A replan stitched to plan A, started from A's speed over arc length (speed_guess): the same
    optimum as the cold (constant-v0) start, traversal time within 1e-3, in fewer QPs."""
    traj_a, rest, kwargs = stitched_rest(scaler, length, lateral, v0, v_target, t_join, jerk_max)
    guess = speed_guess(traj_a, t_join)  # A is sampled (linear interpolation)
    assert guess is not None and guess[0][0] == 0.0 and guess[1][0] == pytest.approx(kwargs["v0"], rel=1e-4)
    cold = scaler.solve(rest, **kwargs)
    warm = scaler.solve(rest, **kwargs, initial_speed=guess)
    assert cold.success and warm.success, (cold.reason, warm.reason)
    assert warm.warm_started and not cold.warm_started
    assert warm.traversal_time == pytest.approx(cold.traversal_time, rel=1e-3)
    assert warm.iterations < cold.iterations
    assert warm.start_acceleration == cold.start_acceleration  # eq. (13) is imposed exactly either way
    # a pure function of its inputs: the same call again (after other solves) gives the same profile
    scaler.solve(rest, **kwargs)
    again = scaler.solve(rest, **kwargs, initial_speed=guess)
    assert again.iterations == warm.iterations and again.traversal_time == pytest.approx(warm.traversal_time, rel=1e-9)


def test_a_poor_speed_guess_is_ignored_and_a_malformed_one_raises(scaler: TimeScaler) -> None:
    """A guess far too fast for the curve (much worse merit than constant v0) leaves the solve as the
    cold one; malformed guesses raise ValueError; speed_guess outside the previous plan is None."""
    traj_a, rest, kwargs = stitched_rest(scaler, 50.0, 3.5, 14.0, 16.0, 0.3, JERK_MAX)
    cold = scaler.solve(rest, **kwargs)
    arc = np.array([0.0, 10.0, 60.0])
    fast = scaler.solve(rest, **kwargs, initial_speed=(arc, np.array([14.0, 40.0, 60.0])))
    assert not fast.warm_started
    assert fast.status == cold.status and fast.iterations == cold.iterations
    assert fast.traversal_time == pytest.approx(cold.traversal_time, rel=1e-7)  # OSQP round-off (~1e-9)
    for bad, match in [((arc, np.array([14.0, 0.0, 15.0])), "speed must be > 0"),
                       ((arc, np.array([14.0, np.nan, 15.0])), "finite"),
                       ((np.array([0.0, 10.0, 10.0]), np.full(3, 14.0)), "strictly increasing"),
                       ((np.array([-1.0, 10.0, 20.0]), np.full(3, 14.0)), "strictly increasing"),
                       ((arc, np.full(2, 14.0)), "equal length"),
                       ((np.zeros(1), np.full(1, 14.0)), "equal length"),
                       ("fast", "pair")]:
        with pytest.raises(ValueError, match=match):
            scaler.solve(rest, **kwargs, initial_speed=bad)
    assert speed_guess(traj_a, traj_a.t[-1] + 0.1) is None
    assert speed_guess(traj_a, traj_a.t[-1]) is None  # nothing left of the plan


@pytest.mark.parametrize("project", [False, True])
def test_start_infeasibility_at_u0_alone_agrees_with_the_solve(project: bool) -> None:
    """The u0-only check is the solve's own start check: on random paths and start states (braking
    and accelerating beyond the bounds, start jerks beyond jerk_max, with and without the jerk bound
    and the projection) it names a reason exactly when the solve stops ``start_infeasible``, the same one."""
    rng = np.random.default_rng(11)
    sc = TimeScaler(TimeScalingConfig(project_start_state=project), LIMITS)
    stopped = 0
    for _ in range(60):
        px, py = random_path(rng)
        path = derivs(px, py, sc.u_grid)
        v0, a0 = rng.uniform(3.0, 20.0), rng.uniform(-4.0, 4.0)
        j0 = None if rng.random() < 0.3 else rng.uniform(-8.0, 8.0)
        limits = limits_with(20.0, None if rng.random() < 0.3 else JERK_MAX)
        reason = sc.start_infeasibility([a[:1] for a in path], v0=v0, a0=a0, start_jerk=j0, limits=limits)
        res = sc.solve(path, v0=v0, a0=a0, v_target=15.0, start_jerk=j0, limits=limits)
        assert (res.status == "start_infeasible") == bool(reason), (res.status, reason)
        if reason:
            assert reason == res.reason
            stopped += 1
    if not project:  # the projection makes almost every start state feasible
        assert 5 <= stopped <= 55  # both kinds of start states were drawn


def test_start_infeasibility_rejects_bad_input(scaler: TimeScaler) -> None:
    px, py = lane_change(50.0, 3.5)
    start = [a[:1] for a in derivs(px, py, scaler.u_grid)]
    with pytest.raises(ValueError, match="start must have shape"):
        scaler.start_infeasibility([a[:2] for a in derivs(px, py, scaler.u_grid)], v0=10.0, a0=0.0)
    with pytest.raises(ValueError, match="v0"):
        scaler.start_infeasibility(start, v0=0.0, a0=0.0)
    with pytest.raises(TypeError, match="limits"):
        scaler.start_infeasibility(start, v0=10.0, a0=0.0, limits={"ax_max": 1.0})
    assert scaler.start_infeasibility(start, v0=10.0, a0=0.0) == ""
