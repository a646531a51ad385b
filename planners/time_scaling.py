"""Non-linear time scaling of a fixed path by sequential convex programming (section III-E, eqs. (6)-(15)).

Problem. A fixed planar path ``X(u) = (x(u), y(u))``, ``u in [0, 1]``, is re-timed by the
monotone time scaling ``udot = exp(Q(u))`` (eq. 8), ``Q`` a Bezier polynomial of degree ``l``
(default 31) with ``l + 1`` control points; ``uddot = udot^2 Q'(u)``. Along the path (eqs. 6, 9)
the speed is ``v = udot |X'(u)|`` and the Cartesian accelerations are ``xddot = x'' udot^2 + x'
uddot = exp(2Q) (x'' + x' Q')`` (same for ``y`` and for the heading ``theta``, eq. 15). Every
constraint is imposed at the ``k`` points :attr:`TimeScaler.u_grid` (the paper's
discretisation; Chebyshev-Lobatto points of [0, 1], see :class:`TimeScaler` for why):

- eq. (11) objective ``J = int (udot |X'| - v_target)^2 du`` (trapezoid rule on the grid), plus
  ``smoothness_weight * v_target^2 * int Q''(u)^2 du`` (default 1e-5, a small tie-breaker);
- eq. (12) ``udot |X'| <= v_cap``, ``v_cap = min(v_target, v_max)``, linear in ``Q``:
  ``Q(u_j) <= log(v_cap / |X'(u_j)|)``. If the ego is already faster (``v0 > v_cap``, e.g. after a
  velocity-obstacle scale ``s < 1``) the bound cannot hold at ``u0``; it is then relaxed to
  ``v <= v0`` and the objective brings the speed down to ``v_target`` as fast as eq. (14)
  allows (:attr:`TimeScalingResult.speed_bound` is the bound actually imposed);
- eq. (13) at ``u0``: ``v(u0) = v0`` and ``a(u0) = a0`` with ``a = dv/dt = exp(2Q) (|X'| Q' +
  |X'|')``, i.e. ``Q(0) = log(v0 / |X'(0)|)`` and ``Q'(0) = (a0 exp(-2 Q(0)) - |X'|'(0)) / |X'(0)|``,
  both exact (not to solver tolerance), so speed and longitudinal acceleration are continuous
  across replans. At ``u_f`` speed and acceleration are free; with
  ``terminal_acceleration_zero=True`` also ``a(u_f) = 0`` (``Q'(1) = -|X'|'(1) / |X'(1)|``);
- eq. (14) ``|exp(2Q)(x'' + x'Q')| <= ax_max``, ``|exp(2Q)(y'' + y'Q')| <= ay_max`` and eq. (15)
  ``|exp(2Q)(theta'' + theta'Q')| <= alpha_max``; the QP rows of eqs. (12), (14), (15) are
  tightened by ``constraint_margin`` (0.5%) so that OSQP round-off stays inside the true bounds.

SCP. Each iteration (one QP) keeps eqs. (12), (13) exact, replaces the exponential residual of
eq. (11) by its Gauss-Newton linearisation, and replaces eqs. (14)/(15) by their convex
restriction at the current ``Q_bar`` (convex-concave procedure): ``|p + q Q'| <= lim exp(-2Q)``
is linear in ``Q'`` and its right side is convex in ``Q``, so the tangent ``lim exp(-2 Q_bar)
(1 - 2 (Q - Q_bar))`` under-estimates it and every QP solution satisfies the true eqs. (14)/(15)
at the grid: iterates stay feasible once feasible. An infeasible start (e.g. the constant-speed
initial guess too fast for a curve) is handled by an elastic variable ``sigma in [0, 1]`` that
scales the current violation (``sigma = 1`` makes the current point feasible), penalised with
``penalty_weight``. Step control: a box trust region ``|Q(u_j) - Q_bar(u_j)| <= Delta`` on the
grid values of ``Q`` (log-speed units; not a box on the Bezier control points, whose basis has
condition ~1e9 at l = 31), optional Levenberg-Marquardt damping ``lam * mean_j (Q_j -
Q_bar_j)^2`` (``proximal_weight``, default 0, raised after rejected steps), and a backtracking
line search (t = 1, 1/2, 1/4) on the exact-penalty merit ``phi = J / v_target^2 + smoothness +
penalty_weight * max relative violation`` with the usual ratio test (accept at ratio >= 0.1;
``Delta`` x2 above 0.75 when the step reached the box, x1/4 below 0.25 or on rejection).
Stopping: converged when a QP solved to OSQP tolerance gives an accepted step with ``max_j
|dQ(u_j)| <= step_tolerance`` and ``|d phi| <= objective_tolerance * (phi + 1e-6)``, or predicts
no decrease; infeasible when the violation stops decreasing (two accepted steps with less than
5% decrease while above ``feasibility_tolerance``, or, without a feasible iterate so far, once the
violation shrinking at its last rate could not reach it within the QPs left, ``infeasibility_forecast``);
otherwise after ``max_iterations`` (default
15) QPs or once the solve's QPs have used ``admm_budget`` ADMM iterations in all (default 1000,
status ``capped``): an anytime bound that returns the last iterate, or the last feasible one if
the last is not (:attr:`TimeScalingResult.capped`). ``success`` means converged with a grid
violation of eqs. (12), (14), (15) of at most
``feasibility_tolerance`` (relative). A numerically infeasible problem never raises: it returns
``success=False`` with a ``status`` and a ``reason`` (the planner then falls back to SLOW-DOWN).
Initial guess: the constant-speed ``v0`` profile, least-squares fitted under eq. (13); or a speed
guess over arc length passed by the caller (``initial_speed`` of :meth:`TimeScaler.solve`, e.g. the
previous plan's, :func:`speed_guess`), fitted the same way and used where its eq. (11) objective is
lower and its merit is lower too or its violation at most 5 % (``_GUESS_VIOLATION``).

Extensions (opt-in; off by default, and then every solve is the paper's eqs. (8)-(15) as above,
bit for bit):

- Jerk bound (:attr:`TimeScalingLimits.jerk_max`), an extension of eqs. (11)-(15). Differentiating
  ``a = exp(2Q) (s Q' + s')`` (``s = |X'|``) once more along the path, ``d/dt = udot d/du``:
  ``j = da/dt = exp(3Q) (s Q'' + 2 s Q'^2 + 3 s' Q' + s'')`` with ``s'' = (|X''|^2 + X'.X''' -
  s'^2) / s`` (:func:`path_jerk`, :func:`speed_second_derivative`): the longitudinal jerk, the
  slope of the tangential acceleration (nuPlan's longitudinal jerk for a car on its path).
  ``|j| <= jerk_max`` is imposed at the grid points like eq. (14): the right side ``jerk_max
  exp(-3Q)`` by its tangent, the left side linearised in ``(Q', Q'')`` (``TimeScaler._jerk_rows``),
  with one second-order correction QP when the neglected ``2 s dQ'^2`` would push a full step over
  the bound (without it the SCP crept along active jerk rows: up to 25 QPs, now 3-9 on the
  suite's lane changes);
  eq. (12) becomes ``v <= max(v_cap, v0, v0 + max(a0, 0)^2 / (2 jerk_max))`` (with bounded jerk
  a positive a0 cannot vanish at once). An acceleration phase then ends at the speed cap with a
  bounded slope instead of a step.
- Start jerk (``start_jerk`` of :meth:`TimeScaler.solve`), an extension of eq. (13): ``j(u0) =
  j0`` fixes ``Q''(0) = (j0 exp(-3 Q(0)) - 2 s Q'(0)^2 - 3 s' Q'(0) - s'') / s`` (exact, like
  eq. 13), so that a plan started from the previous plan's state (:func:`stitched_start`) joins
  it with continuous jerk.
- Start-state projection (:attr:`TimeScalingConfig.project_start_state`): a start state that
  violates eq. (14)/(15) at ``u0`` (e.g. a brake at exactly ``-ax_max`` with a heading and a
  curvature, where the centripetal term adds to ``|xddot|``) is otherwise ``start_infeasible``;
  with the option ``a0`` is replaced by the nearest value meeting eqs. (14)/(15) at ``u0`` (they
  are affine in ``a0`` there) and ``start_jerk`` is clipped to ``+-jerk_max``. It changes only
  solves that would otherwise be ``start_infeasible``; :attr:`TimeScalingResult.start_acceleration`
  and :attr:`TimeScalingResult.start_jerk` report what was imposed.

QP. One OSQP instance per :class:`TimeScaler` and problem layout (the ``(l, k)`` shape; the
extensions add rows, see :class:`TimeScaler`). ``P`` and ``A`` are
``scipy.sparse.csc_matrix`` built once with a fixed sparsity pattern (explicit zeros kept);
an iteration at a new point writes only the changing entries of their data arrays and the
bounds and calls ``update()``; a QP at the same point (a shrunk trust region after a rejected
step, the jerk rows' second-order correction) changes vectors only, so OSQP keeps its KKT
factorisation. The QP is written in the step from the current point, so OSQP's relative
tolerance refers to O(step) values, and each QP is warm-started, primal and dual: with the part
of the last QP's step not yet taken (``(1 - t) x`` after a step accepted at line-search length
``t``, so zero after a full step; the whole last step at the same point) and its multipliers.
Most QPs here are not solved to tolerance within a few hundred ADMM iterations (their
conditioning comes from the degree-31 polynomial's derivatives); the warm start lets
consecutive truncated QPs continue where the last one stopped. Its variables are the
``l`` Legendre coefficients of ``Q'``, the ``2k`` lifted grid values ``Q(u_j)``, ``Q'(u_j)``
and ``sigma``.

Path input: the path derivatives ``[X, X', X'', X''']`` as a sequence of four ``(k, 2)`` arrays
(or one ``(4, k, 2)`` array) at :attr:`TimeScaler.u_grid`, e.g. ``[d[0] for d in
cands.subset([j]).derivatives(scaler.u_grid)]`` with :mod:`planners.primitives` (or over the normalised
arc length, ``arc_length_derivatives``: the same curve with a constant ``|X'|``, which a polynomial ``Q``
can follow across the candidates' joints).
:meth:`TimeScalingResult.trajectory` takes ``[X, X', X'']`` (or with ``X'''``) on any increasing
``u`` in [0, 1] and returns a :class:`~planners.trajectory.TimedTrajectory`.

Frame and units: the road frame of :mod:`overtake_env.features`; SI units (m, s, rad).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from fractions import Fraction
from functools import lru_cache

import numpy as np
import osqp
import scipy.sparse as sp
from numpy.polynomial import legendre

from planners.bezier import bezier_derivative_matrix
from planners.trajectory import EgoState, TimedTrajectory

__all__ = [
    "TimeScalingConfig",
    "TimeScalingLimits",
    "TimeScalingResult",
    "TimeScaler",
    "speed_derivatives",
    "speed_second_derivative",
    "heading_derivatives",
    "path_jerk",
    "speed_guess",
    "stitched_start",
    "traversal_time",
]

# Gauss-Legendre rule used for every time integral t(u) = int du / udot: exp(-Q) is smooth
# (Q a polynomial), so 8 nodes per panel on 64 panels are exact to ~1e-12 relative.
_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(8)
_T_PANELS = 64
_SOLVED = (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE,
           osqp.SolverStatus.OSQP_MAX_ITER_REACHED)


# --------------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------------


def _check_real(owner: str, name: str, value: object, lo: float, hi: float,
                lo_open: bool = True, hi_open: bool = False) -> float:
    rng = f"{'(' if lo_open else '['}{lo}, {hi}{')' if hi_open else ']'}"
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{owner}.{name} must be a real number in {rng}, got {value!r}")
    v = float(value)
    ok = math.isfinite(v) and (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)
    if not ok:
        raise ValueError(f"{owner}.{name} must be in {rng}, got {value!r}")
    return v


def _check_integer(owner: str, name: str, value: object, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not lo <= value <= hi:
        raise ValueError(f"{owner}.{name} must be an integer in [{lo}, {hi}], got {value!r}")
    return int(value)


@dataclass(frozen=True)
class TimeScalingLimits:
    """Bounds of eqs. (12), (14), (15): speed [m/s], x/y acceleration [m/s^2], heading acceleration [rad/s^2].

    Every field must be finite and in (0, 1000]. ``v_max`` is an absolute speed bound applied
    together with eq. (12)'s ``v_target``. ``jerk_max`` [m/s^3]: bound on the longitudinal jerk
    (extension of eqs. 11-15, see the module docstring), in (0, 1000] or None (default: no bound).
    """

    v_max: float = 20.0
    ax_max: float = 3.0
    ay_max: float = 2.5
    alpha_max: float = 1.0
    jerk_max: float | None = None

    def __post_init__(self) -> None:
        for name in ("v_max", "ax_max", "ay_max", "alpha_max"):
            object.__setattr__(self, name, _check_real("TimeScalingLimits", name, getattr(self, name), 0.0, 1000.0))
        if self.jerk_max is not None:
            object.__setattr__(self, "jerk_max",
                               _check_real("TimeScalingLimits", "jerk_max", self.jerk_max, 0.0, 1000.0))


@dataclass(frozen=True)
class TimeScalingConfig:
    """Shape and SCP settings of the time scaling (eqs. 8-15); ranges are checked on construction.

    - ``degree`` (l): degree of the Bezier ``Q(u)``, integer in [3, 60] (paper: 31).
    - ``n_points`` (k): grid points where eqs. (11)-(15) are discretised, integer in
      [degree + 1, 1000]. 50 keeps the eq. (14) overshoot between grid points below 4% (measured
      on a 10x finer grid over 24 lane changes; 14% at k = 32, 8% at k = 40).
    - ``max_iterations``: cap on SCP iterations (QP solves), integer in [1, 200].
    - ``step_tolerance``: convergence when ``max_j |dQ(u_j)|`` (log-speed, i.e. relative speed
      change) is at most this, in (0, 1].
    - ``objective_tolerance``: and the relative merit change is at most this, in (0, 1].
    - ``feasibility_tolerance``: max relative violation of eqs. (12), (14), (15) at the grid
      points for ``success``, in (0, 1].
    - ``trust_region_initial`` / ``trust_region_min`` / ``trust_region_max``: radius of the box
      on ``Q(u_j)`` (log-speed units), in (0, 10], min <= initial <= max.
    - ``penalty_weight``: exact-penalty weight on the relative constraint violation, in (0, 1e6].
    - ``smoothness_weight``: weight of ``int Q''^2`` relative to eq. (11) / v_target^2, in [0, 1].
    - ``constraint_margin``: QP bounds of eqs. (12), (14), (15) tightened by this fraction, in [0, 0.5).
    - ``terminal_acceleration_zero``: impose ``a(u_f) = 0`` (else the end state is free).
    - ``osqp_eps`` / ``osqp_eps_initial``: OSQP absolute tolerance (relative: 0.1 x it) of the
      final / first QPs (inexact SCP: tightened 10x at a time before convergence is claimed),
      in (0, 1e-2], ``osqp_eps <= osqp_eps_initial``.
    - ``osqp_max_iter``: ADMM iteration cap per QP, integer in [10, 100000] (a truncated QP still
      gives a step for the line search but cannot certify convergence). 100: with the primal and
      dual warm start the SCP reaches the same profiles as with 400 (traversal time within 1e-3
      on the converged problems of tests/data/time_scaling_reference.npz) at a quarter of the
      ADMM iterations (docs/speed.md).
    - ``admm_budget``: anytime bound, ADMM iterations of all QPs of one solve, integer in
      [1, 1e7]; the SCP stops before a QP once it is spent (status ``capped``) and returns the
      last feasible iterate. Deterministic (unlike a time limit), so a plan depends only on its
      inputs.
    - ``osqp_polish``: OSQP solution polishing (off by default: measured slower, no gain here).
    - ``osqp_rho``: fixed ADMM step size, in (0, 1e6]. Adaptive rho is off: each adaptation is a
      KKT refactorisation (~0.3 ms here), and OSQP would carry the adapted rho into the next
      solve, making results depend on the call history. Measured on the 30-path suite: fixed
      rho = 2-3 needs fewer ADMM iterations than adaptive rho from 0.1 (325-360 vs 460 per solve).
    - ``osqp_check_termination``: OSQP's termination-check interval (ADMM iterations), integer in
      [1, 100000]; OSQP's default 25. Measured on 263 recorded planner solves: 5 / 10 cost 13 % / 7 %
      more CPU, 34 / 50 / 100 within +-3 % (noise), the same feasible solves (docs/speed.md).
    - ``proximal_weight``: initial Levenberg-Marquardt damping, in [0, 1e6].
    - ``project_start_state``: a start state violating eq. (14)/(15) at ``u0`` (or a start jerk
      beyond the jerk bound) is projected onto them instead of ``start_infeasible`` (module docstring).
    - ``infeasibility_forecast``: stop a solve that has no feasible iterate yet as ``infeasible`` once
      the violation, shrinking at its last accepted step's rate (a step that left at least 70 % of it,
      ``_SLOW_RATE``) for every QP still allowed by ``max_iterations`` and ``admm_budget`` (counted at
      ``osqp_max_iter`` ADMM iterations a QP), would stay above ``feasibility_tolerance``
      (``TimeScaler._out_of_reach``); such solves otherwise end infeasible at the cap (docs/speed.md).
    """

    degree: int = 31
    n_points: int = 50
    max_iterations: int = 15
    step_tolerance: float = 1e-2
    objective_tolerance: float = 2e-2
    feasibility_tolerance: float = 1e-3
    trust_region_initial: float = 0.5
    trust_region_min: float = 1e-4
    trust_region_max: float = 2.0
    penalty_weight: float = 100.0
    smoothness_weight: float = 1e-5
    constraint_margin: float = 0.005
    terminal_acceleration_zero: bool = False
    osqp_eps: float = 1e-3
    osqp_eps_initial: float = 1e-3
    osqp_max_iter: int = 100
    osqp_polish: bool = False
    osqp_rho: float = 3.0
    osqp_check_termination: int = 25
    proximal_weight: float = 0.0
    project_start_state: bool = False
    admm_budget: int = 1000
    infeasibility_forecast: bool = True

    def __post_init__(self) -> None:
        name = "TimeScalingConfig"
        _check_integer(name, "degree", self.degree, 3, 60)
        _check_integer(name, "n_points", self.n_points, self.degree + 1, 1000)
        _check_integer(name, "max_iterations", self.max_iterations, 1, 200)
        _check_integer(name, "osqp_max_iter", self.osqp_max_iter, 10, 100000)
        _check_integer(name, "osqp_check_termination", self.osqp_check_termination, 1, 100000)
        _check_integer(name, "admm_budget", self.admm_budget, 1, 10**7)
        for field_name, lo, hi, lo_open, hi_open in (
            ("step_tolerance", 0.0, 1.0, True, False),
            ("objective_tolerance", 0.0, 1.0, True, False),
            ("feasibility_tolerance", 0.0, 1.0, True, False),
            ("trust_region_initial", 0.0, 10.0, True, False),
            ("trust_region_min", 0.0, 10.0, True, False),
            ("trust_region_max", 0.0, 10.0, True, False),
            ("penalty_weight", 0.0, 1e6, True, False),
            ("smoothness_weight", 0.0, 1.0, False, False),
            ("constraint_margin", 0.0, 0.5, False, True),
            ("osqp_eps", 0.0, 1e-2, True, False),
            ("osqp_eps_initial", 0.0, 1e-2, True, False),
            ("proximal_weight", 0.0, 1e6, False, False),
            ("osqp_rho", 0.0, 1e6, True, False),
        ):
            object.__setattr__(self, field_name,
                               _check_real(name, field_name, getattr(self, field_name), lo, hi, lo_open, hi_open))
        if not self.trust_region_min <= self.trust_region_initial <= self.trust_region_max:
            raise ValueError(
                f"{name}: need trust_region_min <= trust_region_initial <= trust_region_max, got "
                f"{self.trust_region_min}, {self.trust_region_initial}, {self.trust_region_max}")
        if self.osqp_eps > self.osqp_eps_initial:
            raise ValueError(
                f"{name}: need osqp_eps <= osqp_eps_initial, got {self.osqp_eps} > {self.osqp_eps_initial}")
        for flag in ("terminal_acceleration_zero", "osqp_polish", "project_start_state", "infeasibility_forecast"):
            if not isinstance(getattr(self, flag), bool):
                raise ValueError(f"{name}.{flag} must be a bool, got {getattr(self, flag)!r}")


# --------------------------------------------------------------------------------------------
# Path geometry (pure functions)
# --------------------------------------------------------------------------------------------


def speed_derivatives(dX: np.ndarray, ddX: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Parameter speed sqrt(v(u)) = |X'| of eq. (9) and its u-derivative (X'.X'')/|X'|; each (k,)."""
    s = np.hypot(dX[..., 0], dX[..., 1])
    return s, np.einsum("...d,...d->...", dX, ddX) / s


def speed_second_derivative(dX: np.ndarray, ddX: np.ndarray, dddX: np.ndarray) -> np.ndarray:
    """Second u-derivative of the parameter speed s = |X'|: (|X''|^2 + X'.X''' - s'^2) / s; (k,)."""
    s, ds = speed_derivatives(dX, ddX)
    return (np.einsum("...d,...d->...", ddX, ddX) + np.einsum("...d,...d->...", dX, dddX) - ds * ds) / s


def path_jerk(q: np.ndarray, dq: np.ndarray, ddq: np.ndarray, s: np.ndarray, ds: np.ndarray,
              dds: np.ndarray) -> np.ndarray:
    """Longitudinal jerk da/dt = exp(3Q) (s Q'' + 2 s Q'^2 + 3 s' Q' + s'') [m/s^3] (extension of eqs. 8-9).

    ``q, dq, ddq``: Q and its u-derivatives; ``s, ds, dds``: |X'| and its u-derivatives
    (:func:`speed_derivatives`, :func:`speed_second_derivative`); all broadcast together.
    """
    return np.exp(3.0 * q) * (s * ddq + 2.0 * s * dq * dq + 3.0 * ds * dq + dds)


def _project_start_acceleration(a0: float, q0: float, s0: float, ds0: float, p0: np.ndarray, qd0: np.ndarray,
                                lim: np.ndarray, tolerance: float) -> float:
    """``a0`` if eqs. (14)/(15) hold at u0 within ``tolerance``, else the nearest a0 with |g_i(u0)| <= 1
    (g_i = alpha_i + beta_i a0 is affine in a0 there); ``a0`` unchanged if no a0 meets them."""
    g = math.exp(2.0 * q0) * (p0 + qd0 * ((a0 * math.exp(-2.0 * q0) - ds0) / s0)) / lim  # as the start check
    if np.abs(g).max() <= 1.0 + tolerance:
        return a0
    alpha = math.exp(2.0 * q0) * (p0 - qd0 * ds0 / s0) / lim
    beta = qd0 / (s0 * lim)
    lo, hi = -math.inf, math.inf
    for al, be in zip(alpha, beta, strict=True):
        if be == 0.0:
            if abs(al) > 1.0:
                return a0
            continue
        ends = sorted(((-1.0 - al) / be, (1.0 - al) / be))
        lo, hi = max(lo, ends[0]), min(hi, ends[1])
    return a0 if lo > hi else float(min(max(a0, lo), hi))


def _path_rows(arr: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``|X'|`` and its u-derivative (each (k,)) and the (3, k) rows ``p = (x'', y'', theta'')``, ``qd = (x', y',
    theta')`` of eqs. (14)/(15), of a checked path ``arr`` = [X, X', X'', X'''] (each (k, 2))."""
    dX, ddX, dddX = arr[1], arr[2], arr[3]
    s, ds = speed_derivatives(dX, ddX)
    _, dth, ddth = heading_derivatives(dX, ddX, dddX)
    return s, ds, np.stack([ddX[:, 0], ddX[:, 1], ddth]), np.stack([dX[:, 0], dX[:, 1], dth])


def _check_start(limits: TimeScalingLimits, v0: object, a0: object,
                 start_jerk: object) -> tuple[float, float, float | None]:
    """The start state of :meth:`TimeScaler.solve` checked: v0 > 0, a0, the start jerk or None; and its limits."""
    if not isinstance(limits, TimeScalingLimits):
        raise TypeError(f"limits must be a TimeScalingLimits, got {type(limits).__name__}")
    return (_check_scalar("v0", v0, positive=True), _check_scalar("a0", a0),
            None if start_jerk is None else _check_scalar("start_jerk", start_jerk))


def _start_state(s0: float, ds0: float, p0: np.ndarray, qd0: np.ndarray, v0: float, a0: float, j0: float | None,
                 limits: TimeScalingLimits, config: TimeScalingConfig) -> tuple[float, float, float, float | None, str]:
    """Eq. (13) at u0 and the start checks: ``(Q(0), a0, Q'(0), j0, reason)`` with ``a0`` and ``j0`` as imposed
    (projected with ``project_start_state``) and ``reason`` the violation of eqs. (14)/(15) or of the jerk
    bound at u0 that makes a solve ``start_infeasible`` ("" if none). ``s0, ds0``: ``|X'|`` and its
    derivative at u0; ``p0, qd0``: (3,) ``(x'', y'', theta'')`` and ``(x', y', theta')`` there."""
    lim = np.array([limits.ax_max, limits.ay_max, limits.alpha_max])
    tol = config.feasibility_tolerance
    q0 = math.log(v0 / s0)
    if config.project_start_state:
        a0 = _project_start_acceleration(a0, q0, s0, ds0, p0, qd0, lim, tol)
    dq0 = (a0 * math.exp(-2.0 * q0) - ds0) / s0
    jmax = limits.jerk_max
    if jmax is not None and j0 is not None and config.project_start_state:
        j0 = float(min(max(j0, -jmax), jmax))
    start_g = math.exp(2.0 * q0) * (p0 + qd0 * dq0) / lim
    reason = ""
    if np.abs(start_g).max() > 1.0 + tol:
        names = ("ax", "ay", "alpha")
        worst = int(np.argmax(np.abs(start_g)))
        reason = (f"start state (v0={v0:.3f} m/s, a0={a0:.3f} m/s^2) violates eq. (14)/(15) at u0: "
                  f"|{names[worst]}| = {abs(start_g[worst]) * lim[worst]:.3f} > {lim[worst]:.3f}")
    elif jmax is not None and j0 is not None and abs(j0) > jmax * (1.0 + tol):
        reason = f"start jerk {j0:.3f} m/s^3 exceeds jerk_max {jmax:.3f} m/s^3 at u0"
    return q0, a0, dq0, j0, reason


def heading_derivatives(dX: np.ndarray, ddX: np.ndarray, dddX: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """theta = atan2(y', x') (eq. 10) and its u-derivatives theta', theta'' used by eq. (15); each (k,)."""
    s2 = dX[..., 0] ** 2 + dX[..., 1] ** 2
    cross = dX[..., 0] * ddX[..., 1] - dX[..., 1] * ddX[..., 0]
    cross_d = dX[..., 0] * dddX[..., 1] - dX[..., 1] * dddX[..., 0]  # x'y''' - y'x''' (x''y'' terms cancel)
    dot = np.einsum("...d,...d->...", dX, ddX)
    dtheta = cross / s2
    ddtheta = cross_d / s2 - 2.0 * cross * dot / s2**2
    return np.arctan2(dX[..., 1], dX[..., 0]), dtheta, ddtheta


def _gl_nodes(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    half = 0.5 * (b - a)
    nodes = 0.5 * (a + b)[:, None] + half[:, None] * _GL_NODES[None, :]
    return np.clip(nodes, 0.0, 1.0), half[:, None] * _GL_WEIGHTS[None, :]


def traversal_time(control_points: np.ndarray, u: np.ndarray | None = None) -> np.ndarray | float:
    """t(u) = int_0^u exp(-Q(w)) dw of eq. (8) (Gauss-Legendre per interval); T = t(1) if ``u`` is None."""
    c = np.asarray(control_points, dtype=np.float64)
    degree = c.shape[0] - 1
    if u is None:
        edges = np.linspace(0.0, 1.0, _T_PANELS + 1)
        nodes, weights = _gl_nodes(edges[:-1], edges[1:])
        q = bezier_derivative_matrix(degree, nodes.ravel()) @ c
        return float(np.sum(weights.ravel() * np.exp(-q)))
    u = np.asarray(u, dtype=np.float64)
    edges = np.concatenate(([0.0], u))
    nodes, weights = _gl_nodes(edges[:-1], edges[1:])
    q = (bezier_derivative_matrix(degree, nodes.ravel()) @ c).reshape(nodes.shape)
    return np.cumsum(np.sum(weights * np.exp(-q), axis=1))


def _check_path(path: Sequence[np.ndarray] | np.ndarray, k: int, name: str = "path",
                n_arrays: tuple[int, ...] = (4,)) -> np.ndarray:
    try:
        arr = np.asarray(path, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a sequence of (k, 2) arrays [X, X', X'', X'''] with k = {k}") from None
    if arr.ndim != 3 or arr.shape[0] not in n_arrays or arr.shape[1:] != (k, 2):
        raise ValueError(
            f"{name} must have shape ({' or '.join(map(str, n_arrays))}, {k}, 2) = [X, X', X'', ...] "
            f"each (k, 2); got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite (found NaN or inf)")
    if (np.hypot(arr[1, :, 0], arr[1, :, 1]) <= 1e-9).any():
        raise ValueError(f"{name}: X'(u) must be nonzero at every sample (regular path)")
    return arr


def _check_scalar(name: str, value: object, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or (positive and v <= 0.0):
        raise ValueError(f"{name} must be finite{' and > 0' if positive else ''}, got {value!r}")
    return v


def _check_speed_guess(guess: object) -> tuple[np.ndarray, np.ndarray]:
    """``initial_speed`` of :meth:`TimeScaler.solve` as two float arrays, or ValueError naming what is wrong."""
    try:
        arc, v = (np.asarray(a, dtype=np.float64) for a in guess)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise ValueError("initial_speed must be a pair (arc [m], speed [m/s]) of 1-D arrays") from None
    if arc.ndim != 1 or v.shape != arc.shape or arc.shape[0] < 2:
        raise ValueError(f"initial_speed: arc and speed must be 1-D arrays of equal length >= 2, got shapes "
                         f"{arc.shape} and {v.shape}")
    if not (np.isfinite(arc).all() and np.isfinite(v).all()):
        raise ValueError("initial_speed must be finite (found NaN or inf)")
    if arc[0] < 0.0 or (np.diff(arc) <= 0.0).any():
        raise ValueError("initial_speed: arc must be strictly increasing from >= 0")
    if (v <= 0.0).any():
        raise ValueError("initial_speed: every speed must be > 0 (udot = exp(Q) > 0)")
    return arc, v


# --------------------------------------------------------------------------------------------
# Result
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TimeScalingResult:
    """Outcome of one SCP solve of eqs. (8)-(15).

    ``status``: ``converged``; ``max_iterations`` (cap reached on a feasible profile); ``capped``
    (:attr:`TimeScalingConfig.admm_budget` spent, on a feasible profile);
    ``stalled`` (trust region collapsed without a QP solved to tolerance); ``qp_failed``;
    ``infeasible`` (the profile violates eqs. (12)/(14)/(15) by more than the feasibility
    tolerance: the path cannot be driven from ``(v0, a0)`` within the limits); ``start_infeasible``
    (``(v0, a0)`` themselves violate eq. (14)/(15) at ``u0``; no QP is solved). ``success`` is
    True only for ``converged``; ``reason`` explains any other status. ``feasible`` tells whether
    the returned profile meets the grid bounds. ``iterations`` counts QPs. ``residuals`` are the
    max violations (>= 0, physical units) on the solve grid: ``eq12_speed`` [m/s] (against
    ``speed_bound``), ``eq14_ax``, ``eq14_ay`` [m/s^2], ``eq15_alpha`` [rad/s^2]. ``objective``
    is eq. (11) on the solve grid [(m/s)^2, integrated over u]. ``traversal_time``
    is ``T = int_0^1 du / udot`` [s] (Gauss-Legendre, 512 nodes; exact to ~1e-12).

    ``control_points`` are the ``l + 1`` Bezier control points of ``Q``. The Bernstein basis of
    degree 31 is badly conditioned: ``Q`` components of size ~1e-5 in the highest degrees
    (ADMM round-off) give control points of magnitude up to ~1e4 while ``Q`` itself is smooth;
    evaluate ``Q`` with :meth:`q` (error ~1e-12), not by reading the control polygon.

    ``start_acceleration`` / ``start_jerk``: the ``a0`` of eq. (13) and the start jerk of its
    extension actually imposed (they differ from the arguments only with
    :attr:`TimeScalingConfig.project_start_state`; ``start_jerk`` None = free). With the jerk
    bound, ``residuals`` also has ``jerk`` [m/s^3].

    ``capped``: the SCP was stopped by a cap, ``max_iterations`` QPs or the ADMM budget of
    :attr:`TimeScalingConfig.admm_budget` (anytime bound: the profile is the last feasible
    iterate when there is one; ``status`` is then ``max_iterations`` / ``capped`` if it is
    feasible, else ``infeasible``). ``admm_iterations``: OSQP's ADMM iterations of all its QPs.
    ``warm_started``: the SCP started from the call's ``initial_speed`` guess (else from constant ``v0``).
    """

    success: bool
    status: str
    reason: str
    iterations: int
    control_points: np.ndarray
    traversal_time: float
    objective: float
    residuals: dict[str, float]
    feasible: bool
    v_target: float
    speed_bound: float
    limits: TimeScalingLimits
    u_grid: np.ndarray = field(repr=False)
    start_acceleration: float | None = None
    start_jerk: float | None = None
    capped: bool = False
    admm_iterations: int = 0
    warm_started: bool = False

    @property
    def degree(self) -> int:
        """Degree l of Q(u)."""
        return self.control_points.shape[0] - 1

    def q(self, u: np.ndarray, order: int = 0) -> np.ndarray:
        """Q(u) of eq. (8) or its ``order``-th u-derivative at ``u`` in [0, 1]."""
        u = np.atleast_1d(np.asarray(u, dtype=np.float64))
        return bezier_derivative_matrix(self.degree, u, order) @ self.control_points

    def udot(self, u: np.ndarray) -> np.ndarray:
        """Time-scaling function udot = exp(Q(u)), eq. (8)."""
        return np.exp(self.q(u))

    def time_at(self, u: np.ndarray) -> np.ndarray:
        """t(u) = int_0^u du / udot, eq. (8); ``u`` increasing in [0, 1]."""
        return traversal_time(self.control_points, np.atleast_1d(np.asarray(u, dtype=np.float64)))

    def u_at(self, t: float | np.ndarray) -> np.ndarray:
        """Path parameter u at plan time(s) ``t`` [s] (clipped to [0, T]): the inverse of :meth:`time_at`
        (Newton on dt/du = exp(-Q), to 1e-12 s), e.g. where a stitched replan starts on this plan."""
        t = np.clip(np.atleast_1d(np.asarray(t, dtype=np.float64)), 0.0, self.traversal_time)
        u = t / self.traversal_time
        for _ in range(50):
            err = traversal_time(self.control_points, u) - t  # exact for any order of u (signed panels)
            if np.abs(err).max() <= 1e-12:
                break
            u = np.clip(u - err * np.exp(self.q(u)), 0.0, 1.0)
        return u

    def jerk(self, u: np.ndarray, path: Sequence[np.ndarray] | np.ndarray) -> np.ndarray:
        """Longitudinal jerk da/dt [m/s^3] at ``u`` (:func:`path_jerk`); ``path`` = [X, X', X'', X'''] at ``u``."""
        u = np.atleast_1d(np.asarray(u, dtype=np.float64))
        arr = _check_path(path, u.shape[0], "path")
        dX, ddX, dddX = arr[1], arr[2], arr[3]
        s, ds = speed_derivatives(dX, ddX)
        return path_jerk(self.q(u), self.q(u, 1), self.q(u, 2), s, ds, speed_second_derivative(dX, ddX, dddX))

    def trajectory(self, u: np.ndarray, path: Sequence[np.ndarray] | np.ndarray) -> TimedTrajectory:
        """Sample the time-scaled path (eqs. 6, 8, 9) as a TimedTrajectory at increasing ``u`` (m,).

        ``path`` is ``[X, X', X'']`` or ``[X, X', X'', X''']`` each (m, 2) at ``u``. ``t`` is
        measured from ``u = 0``; ``v = udot |X'|``, ``a = dv/dt = udot^2 |X'|' + |X'| uddot``,
        ``yaw_rate = theta'(u) udot``, ``heading = atan2(y', x')`` (unwrapped).
        """
        u = np.asarray(u, dtype=np.float64)
        if u.ndim != 1 or u.shape[0] < 2:
            raise ValueError(f"u must be a 1-D array with at least 2 samples, got shape {u.shape}")
        if not np.isfinite(u).all() or u[0] < 0.0 or u[-1] > 1.0 or (np.diff(u) <= 0.0).any():
            raise ValueError("u must be finite, strictly increasing and in [0, 1]")
        arr = _check_path(path, u.shape[0], "path", n_arrays=(3, 4))
        with np.errstate(over="ignore", invalid="ignore"):  # a non-finite profile fails TimedTrajectory's checks
            return self._trajectory(u, arr)

    def _trajectory(self, u: np.ndarray, arr: np.ndarray) -> TimedTrajectory:
        X, dX, ddX = arr[0], arr[1], arr[2]
        q = self.q(u)
        dq = self.q(u, 1)
        udot = np.exp(q)
        s, ds = speed_derivatives(dX, ddX)
        theta = np.unwrap(np.arctan2(dX[:, 1], dX[:, 0]))
        cross = dX[:, 0] * ddX[:, 1] - dX[:, 1] * ddX[:, 0]
        return TimedTrajectory(
            t=self.time_at(u),
            x=X[:, 0].copy(),
            y=X[:, 1].copy(),
            heading=theta,
            v=udot * s,
            a=udot**2 * (ds + s * dq),
            yaw_rate=cross / s**2 * udot,
        )


# --------------------------------------------------------------------------------------------
# Consistent replanning (trajectory stitching)
# --------------------------------------------------------------------------------------------


def stitched_start(previous: TimedTrajectory | None, t: float, measured: EgoState, position_tolerance: float,
                   speed_tolerance: float) -> tuple[EgoState, float | None]:
    """Start state of a replan (eq. 13 and its start-jerk extension) and its start jerk [m/s^3].

    The previous plan's state at its time ``t`` (pose, speed and acceleration interpolated as
    :meth:`TimedTrajectory.at`, curvature = yaw rate / speed, jerk = slope of its acceleration on
    the sample interval holding ``t``) when the measured state is within ``position_tolerance`` [m]
    and ``speed_tolerance`` [m/s] of it (what Apollo and Autoware call trajectory stitching);
    otherwise, or without a previous plan or past its end, ``measured`` with a free start jerk (None).
    """
    for name, value in (("position_tolerance", position_tolerance), ("speed_tolerance", speed_tolerance)):
        _check_scalar(name, value)
        if value < 0.0:
            raise ValueError(f"{name} must be >= 0, got {value!r}")
    t = _check_scalar("t", t)
    if previous is None or not previous.t[0] <= t <= previous.t[-1]:
        return measured, None
    state = {name: float(value) for name, value in previous.at(t).items()}
    if (math.hypot(state["x"] - measured.x, state["y"] - measured.y) > position_tolerance
            or abs(state["v"] - measured.speed) > speed_tolerance):
        return measured, None
    i = int(np.clip(np.searchsorted(previous.t, t, side="right") - 1, 0, len(previous.t) - 2))
    jerk = float((previous.a[i + 1] - previous.a[i]) / (previous.t[i + 1] - previous.t[i]))
    curvature = state["yaw_rate"] / state["v"] if state["v"] > 1e-6 else measured.curvature
    return EgoState(state["x"], state["y"], state["heading"], state["v"], state["a"], curvature), jerk


def speed_guess(previous: TimedTrajectory, t: float) -> tuple[np.ndarray, np.ndarray] | None:
    """The speed of ``previous`` over its arc length from its time ``t`` on, ``(arc [m] from 0, speed [m/s])``:
    the ``initial_speed`` of :meth:`TimeScaler.solve` for a replan stitched to ``previous`` at ``t``
    (:func:`stitched_start`); None when ``t`` is outside ``previous`` or less than two samples are left
    or a speed there is not positive (no guess: the cold start)."""
    t = _check_scalar("t", t)
    if not previous.t[0] <= t < previous.t[-1]:
        return None
    i = int(np.searchsorted(previous.t, t, side="right"))
    state = previous.at(t)
    x = np.concatenate(([float(state["x"])], previous.x[i:]))
    y = np.concatenate(([float(state["y"])], previous.y[i:]))
    v = np.concatenate(([float(state["v"])], previous.v[i:]))
    arc = np.concatenate(([0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))))
    keep = np.concatenate(([True], np.diff(arc) > 1e-9))  # a standstill adds no arc length
    arc, v = arc[keep], v[keep]
    if arc.size < 2 or not (v > 0.0).all() or not np.isfinite(v).all():
        return None
    return arc, v


# --------------------------------------------------------------------------------------------
# Solver
# --------------------------------------------------------------------------------------------


_GUESS_VIOLATION = 0.05
"""An initial speed guess is used only if its eq. (11) objective is below the constant-speed guess's (a
guess that brakes where the target is fast, e.g. a previous fallback plan, led the SCP to capped or local
solutions up to 26 % slower than the cold start's), and if its exact-penalty merit is lower too or it
violates eqs. (12)/(14)/(15) (and the jerk bound) by at most this (relative): the fit of a profile that
rides a bound overshoots it slightly, which the first QP's elastic step removes."""

_SLOW_RATE = 0.7
"""``infeasibility_forecast`` acts only after an accepted step that left at least this fraction of the
violation: a faster decrease can still end in one jump to feasibility (an elastic QP whose
linearisation admits a feasible point), as it did in recorded planner solves that a forecast from
rates 0.3-0.6 would have stopped; from 0.7 none was lost on 1058 recorded solves (docs/speed.md)."""

_OSQP_INFTY = 1e30
"""OSQP reads bounds at or beyond this magnitude as infinite."""


def _valid_qp_data(q: np.ndarray, Px: np.ndarray, Ax: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    """OSQP's own data check: finite costs and matrix values, no NaN bound, ``lo <= hi``, no lower
    bound at +inf and no upper bound at -inf, where OSQP counts |bound| >= 1e30 as infinite (an
    overflowing exp(2Q) row, e.g. from near standstill)."""
    finite = np.isfinite(q).all() and np.isfinite(Px).all() and np.isfinite(Ax).all()
    bounds = not (np.isnan(lo).any() or np.isnan(hi).any()) and (lo <= hi).all()
    return bool(finite and bounds and not ((lo >= _OSQP_INFTY).any() or (hi <= -_OSQP_INFTY).any()))


def _csc_pattern(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Row indices, column pointers and flat dense indices of a boolean pattern in CSC order."""
    cols, rows = np.nonzero(mask.T)  # C-order over (col, row): CSC order
    indptr = np.concatenate(([0], np.cumsum(mask.sum(axis=0)))).astype(np.int64)
    return rows.astype(np.int64), indptr, rows * mask.shape[1] + cols


@lru_cache(maxsize=16)
def _legendre_to_bernstein(degree: int) -> np.ndarray:
    """T (d+1, d+1): Bernstein control points T @ w of sum_j w_j sqrt(2j+1) P_j(2u - 1), degree d."""
    # Exact rational arithmetic: the entries reach C(d, d/2) sqrt(2d+1) (~1e9 at d = 30), so a
    # floating-point power-basis detour would lose most digits.
    n = degree
    T = np.zeros((n + 1, n + 1))
    for j in range(n + 1):
        power = [(-1) ** (j + i) * math.comb(j, i) * math.comb(j + i, i) for i in range(j + 1)]
        for k in range(n + 1):
            b = sum(Fraction(power[i] * math.comb(k, i), math.comb(n, i)) for i in range(min(j, k) + 1))
            T[k, j] = float(b) * math.sqrt(2 * j + 1)
    T.flags.writeable = False
    return T


def _legendre_matrices(degree: int, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(int_0^u phi, phi, phi') at ``u``, each (m, degree+1), phi_j = sqrt(2j+1) P_j(2u - 1) orthonormal on [0, 1]."""
    n = degree + 1
    x = 2.0 * u - 1.0
    coeffs = np.diag(np.sqrt(2.0 * np.arange(n) + 1.0))  # column j = Legendre coefficients of phi_j
    value = legendre.legval(x, coeffs).T
    deriv = 2.0 * legendre.legval(x, legendre.legder(coeffs, axis=0)).T if n > 1 else np.zeros_like(value)
    integral = 0.5 * legendre.legval(x, legendre.legint(coeffs, lbnd=-1.0, axis=0)).T  # du = dx / 2
    return integral, value, deriv


class _QP:
    """One OSQP problem of a :class:`TimeScaler` (its rows and columns, see :meth:`TimeScaler._build_qp`)."""

    def __init__(self, jerk: bool, start_jerk: bool) -> None:
        self.jerk, self.start_jerk = jerk, start_jerk


class _Linearisation:
    """The SCP's model at one point ``w``: Q, the normalised eq. (14)/(15) values and their row
    scales, the Gauss-Newton residual weights, and with the jerk bound its rows (:meth:`TimeScaler._jerk_rows`)."""

    __slots__ = ("w", "Q", "d1", "scale", "qd_scale", "g", "bbar", "gn", "ex_speed", "elastic", "h", "cd", "c2",
                 "jhi")

    def __init__(self, scaler: TimeScaler, w: np.ndarray, geo: dict) -> None:
        self.w = w
        self.Q = geo["q0"] + scaler._V0 @ w
        self.d1 = scaler._V1 @ w
        self.scale = np.exp(2.0 * self.Q) * geo["inv_lim"][:, None]  # 1 / L_bar, (3, k)
        self.qd_scale = self.scale * geo["qd"]  # row coefficients of dQ', (3, k)
        self.g = self.scale * geo["p"] + self.qd_scale * self.d1  # current normalised values, (3, k)
        self.bbar = geo["s_over_vt"] * np.exp(self.Q)
        self.h = self.cd = self.c2 = self.jhi = None


class _Step:
    """One QP step: the solution ``x``, ``dw`` with eq. (13) exact, dQ and dQ' at the grid and the
    linearised changes of the eq. (14)/(15) values ``g`` and of the normalised jerk ``h``."""

    __slots__ = ("x", "dw", "dQ", "d1", "g", "h")

    def __init__(self, x: np.ndarray, dw: np.ndarray, dQ: np.ndarray, d1: np.ndarray) -> None:
        self.x, self.dw, self.dQ, self.d1 = x, dw, dQ, d1
        self.g = self.h = None


class _SCPState:
    """Mutable state of one SCP solve (:meth:`TimeScaler._scp`): the iterate, its merit, the trust
    region, damping and OSQP tolerance, the warm start of the next QP and the outcome so far."""

    def __init__(self, w: np.ndarray, phi: float, viol: float, cfg: TimeScalingConfig, nx: int, m: int,
                 log_cap: np.ndarray) -> None:
        self.w, self.phi, self.viol = w, phi, viol
        self.best_w = w if viol <= cfg.feasibility_tolerance else None  # last feasible iterate
        self.delta = cfg.trust_region_initial
        self.lam = cfg.proximal_weight
        self.lam_written = math.nan  # the damping in OSQP's P (NaN: write it)
        self.eps = cfg.osqp_eps_initial
        self.warm_x, self.warm_y, self.y = np.zeros(nx), np.zeros(m), np.zeros(m)
        self.stuck, self.it, self.admm = 0, 0, 0
        self.soc: np.ndarray | None = None  # second-order correction of the upper jerk rows
        self.lin: _Linearisation | None = None
        self.status, self.reason = "max_iterations", f"no convergence within {cfg.max_iterations} SCP iterations"
        self.converged = False
        self.ba = 1.0 - cfg.constraint_margin  # grid bound of the QP rows of eqs. (14)/(15)
        # Excess of the current point over a QP bound up to `relax` is QP round-off (see _write_qp).
        self.relax = cfg.constraint_margin + 0.5 * cfg.feasibility_tolerance
        self.log_cap = log_cap
        self.log_cap_qp = log_cap + math.log1p(-cfg.constraint_margin)  # same margin on eq. (12)


class TimeScaler:
    """Reusable SCP solver of eqs. (8)-(15) for one shape (degree l, k grid points); call :meth:`solve` per replan.

    QP variables. ``Q(u) = Q(0) + int_0^u Q'``, ``Q(0)`` fixed by eq. (13), and ``Q'`` (degree
    ``l - 1``) is expanded in the orthonormal shifted Legendre basis with coefficients ``w``; the
    result's :attr:`TimeScalingResult.control_points` are the Bezier control points of ``Q``
    computed from ``w`` (``c_0 = Q(0)``, ``c_{i+1} = c_i + d_i / l`` with ``d`` the Bezier points
    of ``Q'``). Why: eqs. (14)/(15) constrain ``Q'``, and both the Bernstein basis (condition
    ~1e9 at l = 31) and the derivative of a Legendre expansion of ``Q`` (norm ~l^2) are badly
    conditioned; with them OSQP needed 500-4000 ADMM iterations per QP. The grid is the
    Chebyshev-Lobatto points of [0, 1], where a degree-31 polynomial is well determined by its
    values (condition 7 at k = 50 against ~1e3 on a uniform grid), so bounds imposed at the grid
    nearly hold in between (measured on a 10x finer grid: eq. (14) exceeded by at most 3.7%); both
    ends are grid points, where eq. (13) acts.

    State: the OSQP instances and their data arrays are reused by every :meth:`solve` (one scaler
    per thread; not thread-safe): one per problem layout, built on first use (the paper's
    eqs. (8)-(15); with the jerk bound; with the start jerk). Each solve's first QP starts from
    zero primal and dual warm starts and OSQP's rho is fixed, so a result depends only on the
    call's inputs (a reused and a fresh scaler agree to ~1e-9), not on earlier calls.
    """

    def __init__(self, config: TimeScalingConfig | None = None, limits: TimeScalingLimits | None = None) -> None:
        config = TimeScalingConfig() if config is None else config
        limits = TimeScalingLimits() if limits is None else limits
        if not isinstance(config, TimeScalingConfig):
            raise TypeError(f"config must be a TimeScalingConfig, got {type(config).__name__}")
        if not isinstance(limits, TimeScalingLimits):
            raise TypeError(f"limits must be a TimeScalingLimits, got {type(limits).__name__}")
        self.config = config
        self.limits = limits
        degree, k = config.degree, config.n_points
        nw = degree  # coefficients of Q' (degree l - 1)
        self._nw, self._k = nw, k
        u = 0.5 * (1.0 - np.cos(np.pi * np.arange(k) / (k - 1)))
        u[0], u[-1] = 0.0, 1.0
        u.flags.writeable = False
        self._u = u
        self._Td = _legendre_to_bernstein(degree - 1)
        # Q(u_j) = Q(0) + V0 w, Q'(u_j) = V1 w, Q''(u_j) = V2 w.
        self._V0, self._V1, self._V2 = _legendre_matrices(degree - 1, u)
        du = np.diff(u)
        wq = np.zeros(k)
        wq[:-1] += 0.5 * du
        wq[1:] += 0.5 * du
        self._wq = wq  # trapezoid weights of eq. (11) on the grid
        gl_x, gl_w = legendre.leggauss(nw)
        _, _, phi1 = _legendre_matrices(degree - 1, 0.5 * (gl_x + 1.0))
        # smoothness_weight * int_0^1 Q''(u)^2 du, exact by the Gauss rule.
        self._S = config.smoothness_weight * (phi1.T @ (0.5 * gl_w[:, None] * phi1))
        edges = np.linspace(0.0, 1.0, _T_PANELS + 1)
        nodes, weights = _gl_nodes(edges[:-1], edges[1:])
        self._VT = _legendre_matrices(degree - 1, nodes.ravel())[0]
        self._wT = weights.ravel()
        # OSQP's absolute dual tolerance is compared with the cost gradient, so the cost (eq. 11
        # normalised by v_target^2, grid weights ~1/k) is multiplied by k to get O(1) entries.
        self._fs = float(k)
        self._budget = config.admm_budget  # ADMM budget of the current solve (see solve)
        self._qps: dict[tuple[bool, bool], _QP] = {}
        self._qp(limits.jerk_max is not None, False)  # the layout of the scaler's own limits, built now

    def _qp(self, jerk: bool, start_jerk: bool) -> _QP:
        """The OSQP problem with (``jerk``) or without the jerk rows and the start-jerk row, built on first use."""
        key = (jerk, start_jerk)
        if key not in self._qps:
            self._qps[key] = self._build_qp(jerk, start_jerk)
        return self._qps[key]

    def _build_qp(self, jerk: bool, start_jerk: bool) -> _QP:  # noqa: C901 (one sparse layout, row block by block)
        """Matrices, index maps and the OSQP instance of one problem layout (see the comments)."""
        config, nw, k = self.config, self._nw, self._k
        qp = _QP(jerk, start_jerk)
        # eq. (13) rows on w: Q'(0), optionally Q'(1), and with the start jerk (extension of
        # eq. 13) Q''(0); Q(0) is a constant of the expansion.
        n_eq = 2 if config.terminal_acceleration_zero else 1
        E = np.stack([self._V1[0], self._V1[-1]])[:n_eq]
        if start_jerk:
            E = np.concatenate([E, self._V2[:1]])
            n_eq += 1
        qp.n_eq, qp.E = n_eq, E
        qp.E_pinv = np.linalg.pinv(E)
        # Initial guess: least-squares fit of a target log(udot) under the eq. (13) equalities;
        # the KKT matrix depends only on the shape, so it is inverted once.
        H = 2.0 * (self._V0.T @ (self._wq[:, None] * self._V0) + self._S)
        kkt = np.block([[H, E.T], [E, np.zeros((n_eq, n_eq))]])
        kinv = np.linalg.inv(kkt)
        qp.fit_y = kinv[:nw, :nw] @ (2.0 * self._V0.T * self._wq)  # w = fit_y @ (y - Q(0)) + fit_e @ e
        qp.fit_e = kinv[:nw, nw:]

        # QP over x = [w (l), Qg (k), Dg (k), sigma] (+ D2g (k) with the jerk bound): Qg = Q(u_j),
        # Dg = Q'(u_j) and D2g = Q''(u_j) are lifted variables tied to w by equality rows, so each
        # bound row has 2-4 nonzeros instead of l. Rows: n_eq eq. (13) | k Qg - V0 w = Q(0) | k Dg
        # - V1 w = 0 | k eq. (12) merged with the trust region (both bound Q(u_j)) | 3k upper and
        # 3k lower sides of eqs. (14)/(15) (x, y, theta) | 1 sigma | with the jerk bound: k D2g -
        # V2 w = 0 | k upper and k lower sides of the jerk bound.
        iq, idq, isg = nw, nw + k, nw + 2 * k
        i2 = isg + 1
        qp.iq, qp.isg = iq, isg
        nx = nw + 2 * k + 1 + (k if jerk else 0)
        r0 = n_eq
        rows_lift_q = slice(r0, r0 + k)
        rows_lift_d = slice(r0 + k, r0 + 2 * k)
        qp.rows_speed = slice(r0 + 2 * k, r0 + 3 * k)
        qp.rows_up = slice(r0 + 3 * k, r0 + 6 * k)
        qp.rows_lo = slice(r0 + 6 * k, r0 + 9 * k)
        row_sigma = r0 + 9 * k
        rows_lift_2 = slice(row_sigma + 1, row_sigma + 1 + k)
        qp.rows_jup = slice(row_sigma + 1 + k, row_sigma + 1 + 2 * k)
        qp.rows_jlo = slice(row_sigma + 1 + 2 * k, row_sigma + 1 + 3 * k)
        m = row_sigma + 1 + (3 * k if jerk else 0)
        A = np.zeros((m, nx))
        mask = np.zeros((m, nx), dtype=bool)
        eye = np.eye(k)
        A[0, idq] = 1.0  # Q'(0)
        if config.terminal_acceleration_zero:
            A[1, idq + k - 1] = 1.0  # Q'(1)
        A[rows_lift_q, iq : iq + k] = eye
        A[rows_lift_q, :nw] = -self._V0
        A[rows_lift_d, idq : idq + k] = eye
        A[rows_lift_d, :nw] = -self._V1
        if start_jerk:
            A[n_eq - 1, :nw] = self._V2[0]  # Q''(0)
            mask[n_eq - 1, :nw] = True
        mask[A != 0.0] = True
        mask[rows_lift_q, :nw] = True
        mask[rows_lift_d, :nw] = True
        A[qp.rows_speed, iq : iq + k] = eye
        mask[qp.rows_speed, iq : iq + k] = eye.astype(bool)
        mask[qp.rows_speed, isg] = True
        blk = np.tile(eye, (3, 1))  # row (constraint i, grid point j) -> grid point j
        for rows in (qp.rows_up, qp.rows_lo):
            mask[rows, iq : iq + k] = blk.astype(bool)
            mask[rows, idq : idq + k] = blk.astype(bool)
            mask[rows, isg] = True
            A[rows, iq : iq + k] = 2.0 * blk
        A[row_sigma, isg] = 1.0
        mask[row_sigma, isg] = True
        if jerk:
            A[rows_lift_2, i2 : i2 + k] = eye
            A[rows_lift_2, :nw] = -self._V2
            mask[rows_lift_2, i2 : i2 + k] = eye.astype(bool)
            mask[rows_lift_2, :nw] = True
            for rows in (qp.rows_jup, qp.rows_jlo):
                for col in (iq, idq, i2):
                    mask[rows, col : col + k] = eye.astype(bool)
                mask[rows, isg] = True
                A[rows, iq : iq + k] = 3.0 * eye  # tangent of exp(-3Q) (see _scp)
        a_rows, a_ptr, a_flat = _csc_pattern(mask)
        pmask = np.zeros((nx, nx), dtype=bool)
        pmask[:nw, :nw] = np.triu(np.ones((nw, nw), dtype=bool))
        pmask[iq : iq + k, iq : iq + k] = eye.astype(bool)
        pmask[isg, isg] = True
        p_rows, p_ptr, p_flat = _csc_pattern(pmask)
        P = np.zeros((nx, nx))
        P[isg, isg] = 1e-8  # keeps the sigma column strictly convex
        P[:nw, :nw] = 2.0 * self._fs * self._S
        P[iq : iq + k, iq : iq + k] = np.diag(2.0 * self._fs * self._wq)
        qp.m, qp.nx = m, nx
        qp.lo = np.zeros(m)
        qp.hi = np.zeros(m)
        qp.lo[row_sigma], qp.hi[row_sigma] = 0.0, 1.0
        bound_rows = (qp.rows_up, qp.rows_lo, qp.rows_jup, qp.rows_jlo) if jerk else (qp.rows_up, qp.rows_lo)
        for rows in bound_rows:
            qp.lo[rows], qp.hi[rows] = -np.inf, 1.0
        qp.lo[qp.rows_speed], qp.hi[qp.rows_speed] = -1.0, 1.0
        # Positions in the CSC data arrays of the entries that change between QPs, so that an
        # iteration writes only those (the sparsity pattern never changes).
        a_pos = np.full(m * nx, -1, dtype=np.int64)
        a_pos[a_flat] = np.arange(a_flat.size)
        p_pos = np.full(nx * nx, -1, dtype=np.int64)
        p_pos[p_flat] = np.arange(p_flat.size)

        def entries(rows: slice, col: np.ndarray | int) -> np.ndarray:
            return a_pos[np.arange(rows.start, rows.stop) * nx + col]

        col_d = idq + np.tile(np.arange(k), 3)
        qp.ia_up, qp.ia_lo = entries(qp.rows_up, col_d), entries(qp.rows_lo, col_d)
        qp.ia_sig_up, qp.ia_sig_lo = entries(qp.rows_up, isg), entries(qp.rows_lo, isg)
        qp.ia_sig_sp = entries(qp.rows_speed, isg)
        if jerk:
            grid = np.arange(k)
            qp.ia_jd = (entries(qp.rows_jup, idq + grid), entries(qp.rows_jlo, idq + grid))
            qp.ia_j2 = (entries(qp.rows_jup, i2 + grid), entries(qp.rows_jlo, i2 + grid))
            qp.ia_sig_j = (entries(qp.rows_jup, isg), entries(qp.rows_jlo, isg))
        qp.ip_diag_q = p_pos[np.arange(iq, iq + k) * (nx + 1)]
        qp.q_vec = np.zeros(nx)
        qp.Ax = A.ravel()[a_flat].copy()
        qp.Px = P.ravel()[p_flat].copy()
        P_csc = sp.csc_matrix((qp.Px.copy(), p_rows, p_ptr), shape=(nx, nx))
        A_csc = sp.csc_matrix((qp.Ax.copy(), a_rows, a_ptr), shape=(m, nx))
        qp.solver = osqp.OSQP()
        qp.solver.setup(P_csc, np.zeros(nx), A_csc, qp.lo.copy(), qp.hi.copy(),
                        eps_abs=config.osqp_eps, eps_rel=config.osqp_eps, max_iter=config.osqp_max_iter,
                        polishing=config.osqp_polish, warm_starting=True, verbose=False, rho=config.osqp_rho,
                        adaptive_rho=False, check_termination=config.osqp_check_termination)
        return qp

    @property
    def u_grid(self) -> np.ndarray:
        """The k path parameters u_j (Chebyshev-Lobatto points of [0, 1]) where eqs. (11)-(15) are discretised."""
        return self._u

    # ---- pieces of the merit function ------------------------------------------------------

    def _constraint_values(self, w: np.ndarray, geo: dict) -> tuple[np.ndarray, np.ndarray]:
        """Normalised eq. (14)/(15) values g (3, k) (|g| <= 1 is feasible) and Q (k,) at the grid."""
        Q = geo["q0"] + self._V0 @ w
        g = np.exp(2.0 * Q) * geo["inv_lim"][:, None] * (geo["p"] + geo["qd"] * (self._V1 @ w))
        return g, Q

    def _jerk_values(self, w: np.ndarray, geo: dict) -> np.ndarray:
        """Normalised jerk j / jerk_max (k,) at the grid (:func:`path_jerk`; |h| <= 1 is feasible)."""
        Q = geo["q0"] + self._V0 @ w
        return geo["inv_jmax"] * path_jerk(Q, self._V1 @ w, self._V2 @ w, geo["s"], geo["ds"], geo["dds"])

    def _merit(self, w: np.ndarray, geo: dict) -> tuple[float, float]:
        """Exact-penalty merit phi and the max relative violation of eqs. (12), (14), (15) (and the jerk bound)."""
        g, Q = self._constraint_values(w, geo)
        r = geo["s_over_vt"] * np.exp(Q) - 1.0
        obj = float(self._wq @ (r * r)) + float(w @ self._S @ w)
        viol = max(float(np.abs(g).max()) - 1.0, float((Q - geo["log_cap"]).max()), 0.0)
        if "inv_jmax" in geo:
            viol = max(viol, float(np.abs(self._jerk_values(w, geo)).max()) - 1.0)
        return obj + self.config.penalty_weight * viol, viol

    # ---- main entry -------------------------------------------------------------------------

    def solve(self, path: Sequence[np.ndarray] | np.ndarray, *, v0: float, a0: float, v_target: float,
              limits: TimeScalingLimits | None = None, start_jerk: float | None = None,
              admm_budget: int | None = None,
              initial_speed: tuple[np.ndarray, np.ndarray] | None = None) -> TimeScalingResult:
        """Time-scale ``path`` ([X, X', X'', X'''] at :attr:`u_grid`) by SCP on eqs. (8)-(15).

        ``v0`` [m/s] > 0 and ``a0`` [m/s^2] are the ego's current speed and longitudinal
        acceleration (eq. 13), ``v_target`` > 0 the speed of eqs. (11)-(12), e.g. ``s *
        v_current``. ``limits`` overrides the scaler's limits for this call (``jerk_max`` adds the
        jerk bound). ``start_jerk`` [m/s^3] (extension of eq. 13, default None = free) also fixes
        the slope of the acceleration at ``u0``, so that consecutive plans join with continuous jerk.
        ``admm_budget`` (default None: :attr:`TimeScalingConfig.admm_budget`) caps this solve's ADMM
        iterations, e.g. what is left of a replan's budget (:attr:`TimeScalingResult.admm_iterations`
        tells what a solve used).

        ``initial_speed`` (default None: the constant-``v0`` guess) is an optional initial guess of
        the SCP, ``(arc, speed)``: speeds [m/s] over arc length [m] from the path's start, e.g. the
        previous plan's from where this one starts (:func:`speed_guess`). It is fitted under eq. (13)
        like the constant-speed guess (the fit is exact at u0, so ``speed[0]`` need not equal
        ``v0``; before ``arc[0]`` the first and beyond ``arc[-1]`` the last speed holds) and used
        only where its eq. (11) objective is below the constant-speed guess's and its exact-penalty
        merit is below it too or its violation at most 5 % (``_GUESS_VIOLATION``), else ignored (so a
        poor guess costs its fit and two merit evaluations); :attr:`TimeScalingResult.warm_started`
        tells which. It changes where the SCP
        starts, not the problem: a good guess reaches the same optimum (to the SCP's tolerances) in
        fewer QPs. Malformed guesses raise ``ValueError`` (not two 1-D arrays of equal length >= 2,
        non-finite values, ``arc`` not strictly increasing from >= 0, a speed <= 0).
        """
        limits = self.limits if limits is None else limits
        v0, a0, j0 = _check_start(limits, v0, a0, start_jerk)
        v_target = _check_scalar("v_target", v_target, positive=True)
        self._budget = (self.config.admm_budget if admm_budget is None
                        else _check_integer("solve", "admm_budget", admm_budget, 1, 10**7))
        arr = _check_path(path, self._k)
        guess = None if initial_speed is None else _check_speed_guess(initial_speed)
        # Extreme inputs (e.g. a0 >> 0 at v0 ~ 0 needs Q'(0) ~ a0 |X'| / v0^2) can overflow exp(Q);
        # such profiles are rejected by the merit (non-finite) instead of raising or warning.
        with np.errstate(over="ignore", invalid="ignore"):
            return self._solve_checked(arr, v0, a0, v_target, limits, j0, guess)

    def start_infeasibility(self, start: Sequence[np.ndarray] | np.ndarray, *, v0: float, a0: float,
                            limits: TimeScalingLimits | None = None, start_jerk: float | None = None) -> str:
        """Why no plan on a path can start from ``(v0, a0, start_jerk)``: the reason :meth:`solve` returns with
        status ``start_infeasible`` (eq. (14)/(15) or the jerk bound violated at u0 by eq. (13)'s start
        conditions, after the projection of ``project_start_state``), or "" if the start state is feasible.

        ``start``: the path's derivatives ``[X, X', X'', X''']`` at u0 only, each (1, 2) (or one (4, 1, 2)
        array), e.g. ``path_derivatives(..., scaler.u_grid[:1], 3)``. The test needs no other point of the
        path, so a caller can skip sampling the rest (and the solve) for a start state that cannot begin it;
        its values are :meth:`solve`'s at the first grid point. Inputs are validated as in :meth:`solve`.
        """
        limits = self.limits if limits is None else limits
        v0, a0, j0 = _check_start(limits, v0, a0, start_jerk)
        s, ds, p, qd = _path_rows(_check_path(start, 1, "start"))
        with np.errstate(over="ignore", invalid="ignore"):
            return _start_state(s[0], ds[0], p[:, 0], qd[:, 0], v0, a0, j0, limits, self.config)[4]

    def _solve_checked(self, arr: np.ndarray, v0: float, a0: float, v_target: float,  # noqa: C901
                       limits: TimeScalingLimits, j0: float | None = None,
                       guess: tuple[np.ndarray, np.ndarray] | None = None) -> TimeScalingResult:
        """Body of :meth:`solve` after input validation (start conditions, start-state checks)."""
        cfg = self.config
        dX, ddX, dddX = arr[1], arr[2], arr[3]
        s, ds, p, qd = _path_rows(arr)
        jmax = limits.jerk_max
        v_cap = min(v_target, limits.v_max)
        speed_bound = max(v_cap, v0)  # see module docstring: eq. (12) cannot hold at u0 if v0 > v_cap
        if jmax is not None:  # with bounded jerk the speed still rises by a0^2 / (2 jerk_max) while a0 > 0 fades
            speed_bound = max(speed_bound, v0 + max(a0, 0.0) ** 2 / (2.0 * jmax))
        lim = np.array([limits.ax_max, limits.ay_max, limits.alpha_max])
        geo = {
            "p": p,
            "qd": qd,
            "inv_lim": 1.0 / lim,
            "s_over_vt": s / v_target,
            "log_cap": np.log(speed_bound / s),
        }
        # eq. (13): Q(0) and Q'(0) from (v0, a0) (a0 and j0 as imposed); optional Q'(1) for a(u_f) = 0.
        q0, a0, dq0, j0, start_reason = _start_state(s[0], ds[0], geo["p"][:, 0], geo["qd"][:, 0], v0, a0, j0,
                                                     limits, cfg)
        dqf = -ds[-1] / s[-1]
        bc = np.array([dq0, dqf])[: 2 if cfg.terminal_acceleration_zero else 1]
        geo["q0"] = q0
        geo["a0"] = a0
        if jmax is not None or j0 is not None:
            geo["s"], geo["ds"] = s, ds
            geo["dds"] = speed_second_derivative(dX, ddX, dddX)
        if jmax is not None:
            geo["inv_jmax"] = 1.0 / jmax
        if j0 is not None:
            # extension of eq. (13): jerk(u0) = j0 fixes Q''(0) (path_jerk solved for Q'').
            dq20 = (j0 * math.exp(-3.0 * q0) - 2.0 * s[0] * dq0**2 - 3.0 * ds[0] * dq0 - geo["dds"][0]) / s[0]
            bc = np.append(bc, dq20)
        geo["j0"] = j0
        qp = self._qp(jmax is not None, j0 is not None)
        # Constant-speed v0 profile, the least-squares best fit under eq. (13) (exact at u0).
        w = qp.fit_y @ (math.log(v0) - np.log(s) - q0) + qp.fit_e @ bc

        if start_reason:
            return self._result(qp, w, geo, lim, v_target, speed_bound, limits, 0, "start_infeasible", start_reason,
                                converged=False)

        if guess is None:
            return self._scp(qp, w, bc, geo, lim, v_target, speed_bound, limits)
        w_guess = self._fit_guess(qp, guess, s, q0, bc, speed_bound * (1.0 - cfg.constraint_margin))
        phi_guess, viol_guess = self._merit(w_guess, geo)
        phi_cold, viol_cold = self._merit(w, geo)
        mu = self.config.penalty_weight
        closer = phi_guess - mu * viol_guess < phi_cold - mu * viol_cold  # eq. (11) objective (+ smoothness)
        if not (math.isfinite(phi_guess) and closer and (phi_guess < phi_cold or viol_guess <= _GUESS_VIOLATION)):
            return self._scp(qp, w, bc, geo, lim, v_target, speed_bound, limits)
        return replace(self._scp(qp, w_guess, bc, geo, lim, v_target, speed_bound, limits), warm_started=True)

    def _fit_guess(self, qp: _QP, guess: tuple[np.ndarray, np.ndarray], s: np.ndarray, q0: float,
                   bc: np.ndarray, v_bound: float) -> np.ndarray:
        """Coefficients w of the speed guess ``(arc, speed)`` fitted under eq. (13) like the constant-speed guess:
        log udot = log(min(speed(arc(u_j)), v_bound)) - log|X'(u_j)| (eq. 12's bound with the QP's margin: a guess
        riding the bound would otherwise overshoot it by its fit error), the arc length by the trapezoid rule."""
        arc_grid = np.concatenate(([0.0], np.cumsum(0.5 * (s[1:] + s[:-1]) * np.diff(self._u))))
        v = np.minimum(np.interp(arc_grid, guess[0], guess[1]), v_bound)
        return qp.fit_y @ (np.log(v) - np.log(s) - q0) + qp.fit_e @ bc

    def _scp(self, qp: _QP, w: np.ndarray, bc: np.ndarray, geo: dict, lim: np.ndarray, v_target: float,
             speed_bound: float, limits: TimeScalingLimits) -> TimeScalingResult:
        """SCP loop from the eq.-(13)-consistent initial coefficients ``w`` (see class docstring):
        one QP per iteration (:meth:`_write_qp`, :meth:`_solve_qp`), a line search on the exact
        merit (:meth:`_line_search`) and the trust-region update (:meth:`_iterate`)."""
        cfg = self.config
        phi, viol = self._merit(w, geo)
        if not math.isfinite(phi):
            return self._result(qp, w, geo, lim, v_target, speed_bound, limits, 0, "infeasible",
                                "the eq. (13) start state cannot be fitted by exp(Q(u)) without overflow", False)
        st = _SCPState(w, phi, viol, cfg, qp.nx, qp.m, geo["log_cap"])
        qp.solver.update_settings(eps_abs=st.eps, eps_rel=0.1 * st.eps)
        for it in range(1, cfg.max_iterations + 1):
            if st.admm >= self._budget:
                st.status, st.reason = "capped", f"ADMM budget of {self._budget} iterations spent"
                break
            st.it = it
            lin = self._write_qp(qp, st, geo)
            if lin is None:
                st.status, st.reason = "qp_failed", "non-finite QP data or a lower bound above its upper bound"
                break
            x, qp_exact = self._solve_qp(qp, st)
            if x is None:
                if st.delta < cfg.trust_region_min:
                    st.status, st.reason = "qp_failed", "OSQP failed and the trust region collapsed"
                    break
                continue
            step = self._step(qp, st, lin, x)
            if step is None:  # second-order correction QP of the jerk rows: solve again from the same point
                continue
            if self._iterate(qp, st, geo, lin, step, qp_exact):
                break
        w = st.w
        if not st.converged and st.viol > cfg.feasibility_tolerance and st.best_w is not None:
            w = st.best_w  # anytime: the last feasible iterate (lowest merit among the feasible ones)
        return self._result(qp, w, geo, lim, v_target, speed_bound, limits, st.it, st.status, st.reason,
                            st.converged, capped=not st.converged and st.status in ("capped", "max_iterations"),
                            admm=st.admm)

    def _tighten(self, qp: _QP, st: _SCPState) -> bool:
        """Inexact SCP: early QPs are solved loosely; tighten OSQP before claiming convergence."""
        if st.eps <= self.config.osqp_eps:
            return False
        st.eps = max(st.eps * 0.1, self.config.osqp_eps)
        qp.solver.update_settings(eps_abs=st.eps, eps_rel=0.1 * st.eps)
        return True

    def _write_qp(self, qp: _QP, st: _SCPState, geo: dict) -> _Linearisation | None:
        """QP data of the iteration at ``st.w`` (None: data OSQP would reject).

        The QP is written in the step (dw, dQg, dDg, sigma) from the current point, so row values
        are O(step) and OSQP's relative tolerance stays meaningful. Convex restriction of eqs.
        (14)/(15) (convex-concave procedure): with L = lim exp(-2Q) the exact constraint is |p + q
        Q'| <= L, linear in Q' with a convex right side in Q; its tangent at Q_bar under-estimates
        it, so every QP point with sigma = 0 satisfies the true eqs. (14)/(15) at the grid. Rows
        divided by L_bar: +-(g_bar + q/L_bar dQ') + 2 dQ <= ba. Excess of the current point over a
        QP bound up to ``relax`` is QP round-off: the bound is moved to the current point. Beyond
        it the elastic sigma takes it at a cost (a sigma column with a cost but no entries would
        only spoil OSQP's scaling). The matrices are written only when they changed (a new point
        or a new damping): a trust-region or second-order-correction QP changes vectors only,
        and OSQP then keeps its factorisation.
        """
        cfg, k, nw = self.config, self._k, self._nw
        w, lo, hi, Ax, Px, q_vec = st.w, qp.lo, qp.hi, qp.Ax, qp.Px, qp.q_vec
        ba, relax, log_cap_qp = st.ba, st.relax, st.log_cap_qp
        lin = st.lin
        new_point = lin is None or lin.w is not w
        if new_point:
            lin = _Linearisation(self, w, geo)
            st.lin = lin
            coef = lin.qd_scale.ravel()
            Ax[qp.ia_up] = coef
            Ax[qp.ia_lo] = -coef
            g = lin.g.ravel()
            ex_up = np.maximum(g - ba, 0.0)
            ex_lo = np.maximum(-g - ba, 0.0)
            ex_speed = np.maximum(lin.Q - log_cap_qp, 0.0)
            hi[qp.rows_up] = ba - g + np.minimum(ex_up, relax)
            hi[qp.rows_lo] = ba + g + np.minimum(ex_lo, relax)
            ex_up, ex_lo, ex_speed = (np.maximum(e - relax, 0.0) for e in (ex_up, ex_lo, ex_speed))
            Ax[qp.ia_sig_up] = -ex_up  # at sigma = 1 the current point satisfies every row
            Ax[qp.ia_sig_lo] = -ex_lo
            Ax[qp.ia_sig_sp] = -ex_speed
            lin.ex_speed = ex_speed
            lin.elastic = bool(ex_up.any() or ex_lo.any() or ex_speed.any())
            if qp.jerk:
                lin.elastic = self._jerk_rows(qp, lin, geo, ba, relax) or lin.elastic
            q_vec[qp.isg] = self._fs * cfg.penalty_weight if lin.elastic else 0.0
            # Gauss-Newton of eq. (11): r = bbar (1 + dQ) - 1.
            bbar = lin.bbar
            fs_wq = self._fs * self._wq
            lin.gn = 2.0 * fs_wq * bbar * bbar
            q_vec[qp.iq : qp.iq + k] = 2.0 * fs_wq * bbar * (bbar - 1.0)
            q_vec[:nw] = 2.0 * self._fs * (self._S @ w)
        if qp.jerk:
            soc = 0.0 if st.soc is None else st.soc
            hi[qp.rows_jup] = lin.jhi - soc
        # eq. (12) and the trust region, both on dQ(u_j).
        lo[qp.rows_speed] = -st.delta - lin.ex_speed  # keeps lo <= hi and sigma = 1, dQ = 0 feasible
        hi[qp.rows_speed] = np.maximum(np.minimum(st.delta, log_cap_qp - lin.Q),
                                       np.minimum(0.0, relax + log_cap_qp - lin.Q))
        # Proximal (Levenberg-Marquardt) term lam * mean_j dQ_j^2: damps the step, conditions the QP.
        matrices = new_point or st.lam != st.lam_written
        if matrices:
            Px[qp.ip_diag_q] = lin.gn + 2.0 * st.lam
            st.lam_written = st.lam
        if not _valid_qp_data(q_vec, Px, Ax, lo, hi):  # OSQP would reject it (and print an error)
            return None
        if matrices:
            qp.solver.update(q=q_vec, l=lo, u=hi, Px=Px, Ax=Ax)
        else:
            qp.solver.update(q=q_vec, l=lo, u=hi)
        return lin

    def _solve_qp(self, qp: _QP, st: _SCPState) -> tuple[np.ndarray | None, bool]:
        """One warm-started OSQP solve: the step (None after a failure, with the trust region
        shrunk) and whether it was solved to tolerance. Primal warm start: what the last QP's step
        still has to go from the current point; dual: the last QP's multipliers."""
        qp.solver.warm_start(x=st.warm_x, y=st.warm_y)
        res = qp.solver.solve(raise_error=False)
        st.admm += res.info.iter
        x = res.x
        if res.info.status_val not in _SOLVED or x is None or not np.isfinite(x).all():
            st.delta *= 0.25
            self._tighten(qp, st)
            st.warm_x[:] = 0.0
            return None, False
        st.y = res.y
        # Only a QP solved to tolerance can certify stationarity; a truncated ADMM run
        # (max_iter) still gives a usable step for the line search below.
        return x, res.info.status_val == osqp.SolverStatus.OSQP_SOLVED

    def _step(self, qp: _QP, st: _SCPState, lin: _Linearisation, x: np.ndarray) -> _Step | None:
        """The QP's step with eq. (13) made exact, its linearised effects; None when the second-order
        correction of the jerk rows asks for one more QP from the same point."""
        nw = self._nw
        dw = x[:nw] + qp.E_pinv @ (-(qp.E @ x[:nw]))  # keep eq. (13) exact, not to OSQP tolerance
        step = _Step(x, dw, self._V0 @ dw, self._V1 @ dw)
        step.g = lin.qd_scale * step.d1
        if qp.jerk:
            step.h = lin.cd * step.d1 + lin.c2 * (self._V2 @ dw)
            # Second-order correction (the Maratos effect of the upper jerk rows): their
            # linearisation misses 2 s dQ'^2 / R_bar; if that would push the full step over a
            # bound, solve the QP once more from the same point with those rows lowered by it.
            quad = 2.0 * lin.c2 * step.d1**2
            if st.soc is None and (lin.h + step.h + 3.0 * step.dQ + quad > st.ba + st.relax).any():
                st.soc = quad
                st.warm_x[:] = x
                st.warm_y[:] = st.y
                return None
            st.soc = None
        return step

    def _line_search(self, st: _SCPState, geo: dict, lin: _Linearisation, step: _Step
                     ) -> tuple[bool, float, float, float, float, float]:
        """Backtracking along the QP step on the exact-penalty merit; the convex model's prediction
        uses the violation of the convex restriction (an upper bound). Returns (accepted, t,
        predicted decrease, ratio, merit, violation) of the last trial."""
        phi, mu = st.phi, self.config.penalty_weight
        wq, S, bbar, Q = self._wq, self._S, lin.bbar, lin.Q
        predicted = ratio = 0.0
        phi_t, viol_t = phi, st.viol
        t = 1.0
        for t in (1.0, 0.5, 0.25):
            r_lin = bbar * (1.0 + t * step.dQ) - 1.0
            w_t = st.w + t * step.dw
            viol_lin = max(float((np.abs(lin.g + t * step.g) + 2.0 * t * step.dQ).max()) - 1.0,
                           float((Q + t * step.dQ - st.log_cap).max()), 0.0)
            if step.h is not None:
                viol_lin = max(viol_lin, float((np.abs(lin.h + t * step.h) + 3.0 * t * step.dQ).max()) - 1.0)
            predicted = phi - (float(wq @ (r_lin * r_lin)) + float(w_t @ S @ w_t) + mu * viol_lin)
            if predicted <= 1e-9 + 1e-6 * phi:
                return False, t, predicted, ratio, phi_t, viol_t
            phi_t, viol_t = self._merit(w_t, geo)
            ratio = (phi - phi_t) / predicted
            if ratio >= 0.1:
                return True, t, predicted, ratio, phi_t, viol_t
        return False, t, predicted, ratio, phi_t, viol_t

    def _iterate(self, qp: _QP, st: _SCPState, geo: dict, lin: _Linearisation, step: _Step,
                 qp_exact: bool) -> bool:
        """Line search, trust-region update and stopping tests of one SCP iteration; True to stop."""
        cfg = self.config
        accepted, t, predicted, ratio, phi_t, viol_t = self._line_search(st, geo, lin, step)
        size = float(np.abs(step.dQ).max())
        if not accepted:
            if qp_exact and t == 1.0 and predicted <= 1e-9 + 1e-6 * st.phi and not self._tighten(qp, st):
                st.converged = True  # the accurate QP predicts no decrease: stationary point
                return True
            st.delta *= 0.25
            st.lam = max(st.lam * 4.0, 1e-3)
            self._tighten(qp, st)
            if st.delta < cfg.trust_region_min:
                st.status = "stalled"
                st.reason = "trust region collapsed without a certified stationary point (inexact QPs)"
                return True
            st.warm_x[:] = step.x  # the same point again: the last step is the guess
            st.warm_y[:] = st.y
            return False
        dphi = st.phi - phi_t
        # Infeasibility detection: the elastic phase has stopped reducing the violation.
        st.stuck = st.stuck + 1 if viol_t > cfg.feasibility_tolerance and viol_t > 0.95 * st.viol else 0
        viol_before = st.viol
        st.w, st.phi, st.viol = st.w + t * step.dw, phi_t, viol_t
        if viol_t <= cfg.feasibility_tolerance:
            st.best_w = st.w
        if st.stuck >= 2:
            st.status, st.reason = "infeasible", "the violation of eqs. (12)/(14)/(15) stopped decreasing"
            return True
        if st.best_w is None and self._out_of_reach(st, viol_before, viol_t):
            st.status, st.reason = "infeasible", ("at its last rate of decrease the violation of eqs. (12)/(14)/(15) "
                                                  "cannot reach the feasibility tolerance within the QPs left")
            return True
        # Warm start of the next QP (from the new point): the rest of this step, and its duals.
        np.multiply(step.x, 1.0 - t, out=st.warm_x)
        st.warm_y[:] = st.y
        if t < 1.0 or ratio < 0.25:
            st.delta = max(0.25 * st.delta, t * size)
            st.lam = max(st.lam * 4.0, 1e-3)
        elif ratio > 0.75:
            st.lam *= 0.3
            if size >= 0.99 * st.delta:
                st.delta = min(2.0 * st.delta, cfg.trust_region_max)
        if qp_exact and t * size <= cfg.step_tolerance and abs(dphi) <= cfg.objective_tolerance * (st.phi + 1e-6):
            if not self._tighten(qp, st):
                st.converged = True
                return True
        return False

    def _out_of_reach(self, st: _SCPState, viol_before: float, viol: float) -> bool:
        """Early infeasibility test of a solve without a feasible iterate (``infeasibility_forecast``):
        the violation after the accepted step, shrinking at that step's rate ``viol / viol_before`` for
        every QP still allowed (``max_iterations`` and the ADMM budget at ``osqp_max_iter`` per QP),
        would stay above ``feasibility_tolerance``. Such a solve ends infeasible at the cap anyway
        unless its convergence speeds up (measured on recorded planner problems: none did, see
        docs/speed.md); it saves the QPs up to the cap."""
        cfg = self.config
        if not cfg.infeasibility_forecast or viol <= cfg.feasibility_tolerance or not viol_before > 0.0:
            return False
        rate = viol / viol_before
        if rate < _SLOW_RATE:
            return False
        left = min(cfg.max_iterations - st.it, -(-(self._budget - st.admm) // cfg.osqp_max_iter))
        return viol * rate ** max(left, 0) > cfg.feasibility_tolerance

    def _jerk_rows(self, qp: _QP, lin: _Linearisation, geo: dict, ba: float, relax: float) -> bool:
        """Write the jerk rows of the QP at the point of ``lin`` (its normalised jerk h (k,), the row
        coefficients cd, c2 (k,) of dQ', dQ'' and the upper rows' bound jhi); whether the elastic
        sigma is needed.

        Jerk bound (extension of eqs. 11-15): ``|s Q'' + 2 s Q'^2 + 3 s' Q' + s''| <= jerk_max
        exp(-3Q)`` (:func:`path_jerk`). As for eq. (14), the right side is replaced by its tangent
        ``R_bar (1 - 3 (Q - Q_bar))``, ``R_bar = jerk_max exp(-3 Q_bar)`` (an under-estimate), and
        the left side by its linearisation in ``(Q', Q'')``; rows divided by ``R_bar``:
        ``+-(h_bar + cd dQ' + c2 dQ'') + 3 dQ <= ba`` with ``cd = (4 s Q_bar' + 3 s') / R_bar``,
        ``c2 = s / R_bar``. The left side is convex in ``Q'`` (``2 s Q'^2``, ``s > 0``), so its
        linearisation under-estimates it: the lower side is a convex restriction (every QP point
        satisfies it), the upper side is exceeded by at most ``2 s dQ'^2 / R_bar``, which the line
        search on the exact merit rejects (and the second-order correction of :meth:`_step` lowers).
        """
        dQ1, dQ2 = lin.d1, self._V2 @ lin.w
        s, ds = geo["s"], geo["ds"]
        sj = np.exp(3.0 * lin.Q) * geo["inv_jmax"]  # 1 / R_bar
        h = sj * (s * dQ2 + 2.0 * s * dQ1 * dQ1 + 3.0 * ds * dQ1 + geo["dds"])
        cd = sj * (4.0 * s * dQ1 + 3.0 * ds)
        c2 = sj * s
        qp.Ax[qp.ia_jd[0]], qp.Ax[qp.ia_jd[1]] = cd, -cd
        qp.Ax[qp.ia_j2[0]], qp.Ax[qp.ia_j2[1]] = c2, -c2
        ex_up = np.maximum(h - ba, 0.0)
        ex_lo = np.maximum(-h - ba, 0.0)
        lin.jhi = ba - h + np.minimum(ex_up, relax)
        qp.hi[qp.rows_jlo] = ba + h + np.minimum(ex_lo, relax)
        ex_up, ex_lo = np.maximum(ex_up - relax, 0.0), np.maximum(ex_lo - relax, 0.0)
        qp.Ax[qp.ia_sig_j[0]], qp.Ax[qp.ia_sig_j[1]] = -ex_up, -ex_lo
        lin.h, lin.cd, lin.c2 = h, cd, c2
        return bool(ex_up.any() or ex_lo.any())

    def _control_points(self, w: np.ndarray, q0: float) -> np.ndarray:
        """Bezier control points of Q (degree l) from Q(0) and the Legendre coefficients of Q'."""
        d = self._Td @ w  # Bezier points of Q' (degree l - 1)
        return q0 + np.concatenate(([0.0], np.cumsum(d) / self.config.degree))

    def _result(self, qp: _QP, w: np.ndarray, geo: dict, lim: np.ndarray, v_target: float, speed_bound: float,
                limits: TimeScalingLimits, iterations: int, status: str, reason: str,
                converged: bool, capped: bool = False, admm: int = 0) -> TimeScalingResult:
        g, Q = self._constraint_values(w, geo)
        v = geo["s_over_vt"] * v_target * np.exp(Q)
        excess = np.max(np.abs(g), axis=1) * lim - lim
        residuals = {
            "eq12_speed": max(float((v - speed_bound).max()), 0.0),
            "eq14_ax": max(float(excess[0]), 0.0),
            "eq14_ay": max(float(excess[1]), 0.0),
            "eq15_alpha": max(float(excess[2]), 0.0),
        }
        rel = max(float(np.abs(g).max()) - 1.0, float((v / speed_bound).max()) - 1.0, 0.0)
        if qp.jerk:
            h = np.abs(self._jerk_values(w, geo)).max()
            residuals["jerk"] = max(float(h - 1.0) * limits.jerk_max, 0.0)
            rel = max(rel, float(h) - 1.0)
        feasible = rel <= self.config.feasibility_tolerance
        if converged and feasible:
            status, reason = "converged", ""
        elif not feasible and status != "start_infeasible":
            cause = "at a stationary point" if converged else f"({status}: {reason})"
            reason = (f"SCP stopped {cause} with a max relative violation of "
                      f"eqs. (12)/(14)/(15){' and the jerk bound' if qp.jerk else ''} of {rel:.3g} > "
                      f"feasibility_tolerance {self.config.feasibility_tolerance}: the path cannot be driven "
                      f"from (v0, a0) within the limits")
            status = "infeasible"
        r = v - v_target
        c = self._control_points(w, geo["q0"])
        c.flags.writeable = False
        return TimeScalingResult(
            success=bool(converged and feasible),
            status=status,
            reason=reason,
            iterations=iterations,
            control_points=c,
            traversal_time=float(self._wT @ np.exp(-(geo["q0"] + self._VT @ w))),
            objective=float(self._wq @ (r * r)),
            residuals=residuals,
            feasible=bool(feasible),
            v_target=v_target,
            speed_bound=speed_bound,
            limits=limits,
            u_grid=self._u,
            start_acceleration=geo["a0"],
            start_jerk=geo["j0"],
            capped=capped,
            admm_iterations=admm,
        )
