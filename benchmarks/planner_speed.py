"""Closed-loop speed of the paper planner (issue 20), everything measured side by side in one process.

Run ``python -m benchmarks.planner_speed [--envs a,b] [--episodes N] [--split test] [--json OUT]``
(``./run.sh bench planner_speed ...``). On the same evaluation episodes (the harness's seeds,
:func:`benchmarks.runner.evaluation_seeds`) it reports, as process CPU time (``time.process_time``,
less sensitive to other processes than wall time) with the machine load (``os.getloadavg``):

1. the replan cycle of the ``paper`` policy (SVM selector, default search): the whole ``predict``
   of each replanning step, median and p99 per env and over all;
2. the per-control-step plan time (every ``predict``) of ``paper`` and of ``frenet`` on the same
   episodes, and their ratio;
3. the replan per stage (scene, behaviour, candidates, selection, screening, time scaling,
   verification, fallback, rules, tracking): exclusive CPU time of the stages' public functions,
   timed by wrappers this module installs on the ``planners`` module attributes for the duration
   of a second, instrumented pass of the same episodes (the planner is deterministic; the pass
   checks that it reproduces the clean pass's actions). Headline numbers come from the clean pass;
4. one time-scaling solve (:class:`planners.time_scaling.TimeScaler`) against toppra's
   time-optimal parameterisation on the planner's own paths and bounds, recorded during the
   instrumented pass: solve time median/p99 and the traversal time against toppra's.

``--profile OUT`` adds a third pass of the paper episodes under cProfile (only inside ``predict``),
writes the stats to OUT and prints the functions with the most self and cumulative time.
Numbers depend on the machine and its load: quote them with the command and the load printed.
"""

from __future__ import annotations

import argparse
import cProfile
import datetime
import functools
import importlib
import inspect
import json
import logging
import math
import os
import pstats
import subprocess
import sys
import time
from collections import defaultdict
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "STAGES",
    "StageClock",
    "TimeScalingProblem",
    "compare_with_toppra",
    "instrumented",
    "main",
    "run_benchmark",
    "summary",
]

PAPER, FRENET = "paper", "frenet"
"""The registered policies compared: the paper planner (SVM selector, default search) and the Frenet lattice."""

STAGES: tuple[tuple[str, str], ...] = (
    ("reset", "planners.policy:PaperPlanner.reset"),
    ("scene", "planners.scene:Scene.from_observation"),
    ("behaviour", "planners.behaviour:assess"),
    ("behaviour", "planners.behaviour:DecisionBroker.step"),
    ("candidates", "planners.primitives:candidate_family"),
    ("selection", "planners.selector:search_tiers"),
    ("screening", "planners.screening:candidate_scales"),
    ("time_scaling_sampling", "planners.timing:CandidateTiming.profile"),
    ("time_scaling", "planners.time_scaling:TimeScaler.solve"),
    ("time_scaling", "planners.time_scaling:TimeScaler.start_infeasibility"),
    ("time_scaling_qp", "osqp:OSQP.solve"),
    ("time_scaling_qp_update", "osqp:OSQP.update"),
    ("time_scaling_qp_setup", "osqp:OSQP.setup"),
    ("verification", "planners.verification:trajectory_collides"),
    ("fallback", "planners.policy:PaperPlanner._slow_down"),
    ("fallback", "planners.fallback:*"),
    ("rules", "planners.rules:*"),
    ("tracking", "planners.tracker:track"),
)
"""(stage, ``module:function``, ``module:Class.method`` or ``module:*`` for its ``__all__`` functions).
Time is exclusive: a nested timed call counts for its own stage only, so ``time_scaling`` is the
SCP's own work around its QPs and the start checks at u0 before a solve (``time_scaling_qp``:
OSQP's ADMM solves; ``time_scaling_qp_update``: new QP data, a KKT refactorisation when the
matrices change; ``time_scaling_qp_setup``: building
the solver, at an episode's reset) and ``time_scaling_sampling`` the rest of one candidate's timing
(path sampling, the timed trajectory) around its SCP solve and verification. What no wrapper
covers (decoding, the search's glue, the rest of ``predict``) is ``other``."""

STAGE_ORDER = ("reset", "scene", "behaviour", "candidates", "selection", "screening", "time_scaling",
               "time_scaling_qp", "time_scaling_qp_update", "time_scaling_qp_setup", "time_scaling_sampling",
               "verification", "fallback", "rules", "tracking", "instrumentation", "other")
"""Report order; ``reset`` is the episode start (step 0 replans after it); ``instrumentation`` is the
recorder's own work (copying each solve's inputs)."""

TOPPRA_FINE_GRID = 1000
"""Intervals of toppra's reference grid for the optimal traversal time (the solve grid is the SCP's k)."""


# --------------------------------------------------------------------------- statistics

def summary(seconds: Sequence[float]) -> dict[str, float]:
    """n, median, p99, max and mean [ms] of durations given in seconds (NaN when empty)."""
    x = 1e3 * np.asarray(seconds, dtype=float)
    if x.size == 0:
        return {"n": 0, "median_ms": math.nan, "p99_ms": math.nan, "max_ms": math.nan, "mean_ms": math.nan}
    return {"n": int(x.size), "median_ms": float(np.median(x)), "p99_ms": float(np.percentile(x, 99)),
            "max_ms": float(x.max()), "mean_ms": float(x.mean())}


def _ratio(a: float, b: float) -> float:
    return a / b if b > 0 else math.nan


# --------------------------------------------------------------------------- stage timing

class StageClock:
    """Exclusive process CPU time per stage of the wrapped functions, accumulated until :meth:`take`."""

    def __init__(self) -> None:
        self.totals: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self._children: list[float] = []  # CPU time of timed calls nested in each open timed call

    def wrap(self, stage: str, fn: Callable[..., Any], hook: Callable[..., None] | None = None) -> Callable[..., Any]:
        """``fn`` timed into ``stage``; ``hook(args, kwargs, result, cpu_seconds)`` runs after each
        call, its own time booked to ``instrumentation`` (not to ``stage`` or the enclosing one)."""

        @functools.wraps(fn)
        def timed(*args: Any, **kwargs: Any) -> Any:
            self._children.append(0.0)
            start = time.process_time()
            result = None
            try:
                result = fn(*args, **kwargs)
                return result
            finally:
                elapsed = time.process_time() - start
                self.totals[stage] += elapsed - self._children.pop()
                self.calls[stage] += 1
                if self._children:
                    self._children[-1] += elapsed
                if hook is not None:  # its cost is booked as "instrumentation", not to the enclosing stage
                    h0 = time.process_time()
                    hook(args, kwargs, result, elapsed)
                    spent = time.process_time() - h0
                    self.totals["instrumentation"] += spent
                    if self._children:
                        self._children[-1] += spent

        return timed

    def take(self) -> tuple[dict[str, float], dict[str, int]]:
        """The stage totals [s] and call counts since the last call, and reset them."""
        totals, calls = dict(self.totals), dict(self.calls)
        self.totals.clear()
        self.calls.clear()
        return totals, calls


def _targets(spec: str) -> list[tuple[Any, str, Any]]:
    """(owner, attribute, original) for ``spec``: a function of a module and every ``planners``
    module that imported it under the same name, a method on its class, or a module's functions."""
    module_name, _, attr = spec.partition(":")
    module = importlib.import_module(module_name)
    if attr == "*":
        names = [n for n in getattr(module, "__all__", []) if inspect.isfunction(getattr(module, n, None))]
        return [t for n in names for t in _targets(f"{module_name}:{n}")]
    if "." in attr:
        cls_name, meth = attr.split(".", 1)
        cls = getattr(module, cls_name)
        if meth not in cls.__dict__:
            raise AttributeError(f"{cls_name}.{meth}")
        return [(cls, meth, cls.__dict__[meth])]
    original = getattr(module, attr)
    owners = [m for name, m in list(sys.modules.items())
              if m is not None and (name == "planners" or name.startswith("planners."))
              and getattr(m, attr, None) is original]
    return [(m, attr, original) for m in owners]


def _wrapped(clock: StageClock, stage: str, original: Any, hook: Callable[..., None] | None) -> Any:
    """The timed replacement of ``original`` (a function or a classmethod/staticmethod descriptor)."""
    if isinstance(original, (classmethod, staticmethod)):
        return type(original)(clock.wrap(stage, original.__func__, hook))
    return clock.wrap(stage, original, hook)


@contextmanager
def instrumented(clock: StageClock, hooks: dict[str, Callable[..., None]] | None = None,
                 stages: Sequence[tuple[str, str]] = STAGES) -> Iterator[list[str]]:
    """Install the stage wrappers of ``stages`` (``hooks``: spec -> post-call hook) and remove them
    on exit; yields the specs that were not found (the planner's layout changed)."""
    hooks = hooks or {}
    installed: list[tuple[Any, str, Any]] = []
    missing: list[str] = []
    try:
        for stage, spec in stages:
            try:
                targets = _targets(spec)
            except (ImportError, AttributeError):
                missing.append(spec)
                continue
            for owner, attr, original in targets:
                if any(o is owner and a == attr for o, a, _ in installed):
                    continue  # already wrapped under an earlier spec
                setattr(owner, attr, _wrapped(clock, stage, original, hooks.get(spec)))
                installed.append((owner, attr, original))
        yield missing
    finally:
        for owner, attr, original in reversed(installed):
            setattr(owner, attr, original)


# --------------------------------------------------------------------------- time-scaling problems

@dataclass
class TimeScalingProblem:
    """One SCP solve of the planner in closed loop: its path, start state, target and limits, and outcome."""

    candidate: Any  # the planners.primitives.CandidateSet of the one candidate (None: not from CandidateTiming)
    path: list[np.ndarray]  # [X, X', X'', X'''] at the scaler's u grid
    v0: float
    a0: float
    v_target: float
    limits: Any  # planners.time_scaling.TimeScalingLimits
    config: Any  # planners.time_scaling.TimeScalingConfig
    cpu_s: float
    success: bool
    traversal_time: float
    status: str = ""
    iterations: int = 0
    start_jerk: float | None = None  # the start jerk of the stitched start (None: free)
    capped: bool = False  # stopped by the SCP's iteration cap or ADMM budget (TimeScalingResult.capped)
    initial_speed: Any = None  # the solve's initial speed guess (arc, speed), None: none given
    warm_started: bool = False  # the SCP started from that guess (TimeScalingResult.warm_started)

    @property
    def v_cap(self) -> float:
        """The speed bound of eq. (12) when v0 is below it (the SCP's ``min(v_target, v_max)``)."""
        return min(self.v_target, self.limits.v_max)


@dataclass
class _Recorder:
    """Collects the time-scaling problems of an instrumented pass."""

    problems: list[TimeScalingProblem] = field(default_factory=list)
    candidate: Any = None
    qp_iterations: list[int] = field(default_factory=list)  # OSQP's ADMM iterations of each QP
    qp_status: list[str] = field(default_factory=list)
    start_checks: list[bool] = field(default_factory=list)  # per start check before a solve: whether it stopped it

    def on_start_check(self, args: tuple, kwargs: dict, result: Any, cpu_s: float) -> None:
        self.start_checks.append(bool(result))
        if result:  # no solve follows: the candidate's timing ends here
            self.candidate = None

    def on_qp(self, args: tuple, kwargs: dict, result: Any, cpu_s: float) -> None:
        info = getattr(result, "info", None)
        self.qp_iterations.append(int(getattr(info, "iter", -1)))
        self.qp_status.append(str(getattr(info, "status", "unknown")))

    def on_profile_start(self, family: Any, j: int) -> None:
        self.candidate = family.subset([int(j)])

    def on_solve(self, args: tuple, kwargs: dict, result: Any, cpu_s: float) -> None:
        bound = _solve_signature().bind(*args, **kwargs).arguments
        scaler = bound["self"]
        limits = bound.get("limits") or scaler.limits
        self.problems.append(TimeScalingProblem(
            self.candidate, [np.array(a, dtype=float) for a in bound["path"]], float(bound["v0"]),
            float(bound["a0"]), float(bound["v_target"]), limits, scaler.config, cpu_s,
            bool(result is not None and result.success),
            math.nan if result is None else float(result.traversal_time),
            "" if result is None else str(result.status), 0 if result is None else int(result.iterations),
            None if bound.get("start_jerk") is None else float(bound["start_jerk"]),
            bool(getattr(result, "capped", False)),
            None if bound.get("initial_speed") is None
            else tuple(np.array(a, dtype=float) for a in bound["initial_speed"]),
            bool(getattr(result, "warm_started", False))))
        self.candidate = None


@functools.cache
def _solve_signature() -> inspect.Signature:
    from planners.time_scaling import TimeScaler

    return inspect.signature(TimeScaler.solve)


def _profile_start_wrapper(recorder: _Recorder) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Decorator for ``CandidateTiming.profile`` that tells ``recorder`` the candidate being timed."""

    def decorate(fn: Callable[..., Any]) -> Callable[..., Any]:
        sig = inspect.signature(fn)

        @functools.wraps(fn)
        def profile(*args: Any, **kwargs: Any) -> Any:
            bound = sig.bind(*args, **kwargs).arguments
            recorder.on_profile_start(bound["family"], bound["j"])
            return fn(*args, **kwargs)

        return profile

    return decorate


@contextmanager
def _recording(recorder: _Recorder) -> Iterator[None]:
    """Tell ``recorder`` which candidate each SCP solve belongs to (an untimed outer wrapper)."""
    try:
        from planners.timing import CandidateTiming
    except ImportError:
        yield
        return
    original = CandidateTiming.__dict__["profile"]
    CandidateTiming.profile = _profile_start_wrapper(recorder)(original)
    try:
        yield
    finally:
        CandidateTiming.profile = original


# --------------------------------------------------------------------------- toppra reference

def _toppra_solver(problem: TimeScalingProblem, n_grid: int) -> Callable[[], float | None]:
    """A call that solves ``problem`` with toppra (eq. 12 as an exact speed bound, eqs. 14/15 as
    joint-acceleration bounds on (x, y, heading), same start speed, free end speed, as
    tests/test_time_scaling.py) on ``n_grid`` intervals and returns the traversal time (None: infeasible).
    The path's values are cached on the first call, so later calls time the solve alone."""
    import toppra as ta
    from toppra import constraint as tc

    from planners.time_scaling import heading_derivatives

    logging.getLogger("toppra").setLevel(logging.ERROR)
    candidate, lim = problem.candidate, problem.limits
    cache: dict[tuple[bytes, int], np.ndarray] = {}

    class CandidatePath(ta.interpolator.AbstractGeometricPath):
        dof = 3
        path_interval = np.array([0.0, 1.0])

        def __call__(self, u: Any, order: int = 0) -> np.ndarray:
            u = np.atleast_1d(np.asarray(u, dtype=float))
            key = (u.tobytes(), order)
            if key not in cache:
                X = [a[0] for a in candidate.derivatives(u, 3)]
                theta = heading_derivatives(X[1], X[2], X[3])
                cache[key] = np.column_stack([X[order][:, 0], X[order][:, 1], theta[order]])
            return cache[key]

    class SpeedBound(tc.LinearConstraint):
        def __init__(self, v_cap: float) -> None:
            super().__init__()
            self.v_cap, self.dof = v_cap, 3
            self.discretization_type = tc.DiscretizationType.Collocation

        def compute_constraint_params(self, path: Any, gridpoints: np.ndarray, *args: Any, **kwargs: Any) -> tuple:
            s2 = np.sum(path(gridpoints, 1)[:, :2] ** 2, axis=1)
            return None, None, None, None, None, None, np.column_stack([np.zeros_like(s2), self.v_cap**2 / s2])

    path = CandidatePath()
    speed = np.hypot(*path(np.array([0.0, 1.0]), 1)[:, :2].T)
    sd_end_max = problem.v_cap / speed[1]

    class FreeEnd(ta.algorithm.TOPPRA):
        def compute_controllable_sets(self, sdmin: float, sdmax: float) -> Any:
            return super().compute_controllable_sets(0.0, sd_end_max)

    bounds = np.array([[-a, a] for a in (lim.ax_max, lim.ay_max, lim.alpha_max)])
    acceleration = tc.JointAccelerationConstraint(bounds, tc.DiscretizationType.Interpolation)
    constraints = [SpeedBound(problem.v_cap), acceleration]
    grid = np.linspace(0.0, 1.0, n_grid + 1)

    def solve() -> float | None:
        inst = FreeEnd(constraints, path, gridpoints=grid, parametrizer="ParametrizeConstAccel")
        traj = inst.compute_trajectory(sd_start=problem.v0 / speed[0], sd_end=0.0)
        return None if traj is None else float(traj.duration)

    return solve


def _cpu(fn: Callable[[], Any]) -> tuple[Any, float]:
    start = time.process_time()
    out = fn()
    return out, time.process_time() - start


def _gap_pct(gaps: Sequence[float]) -> dict[str, float]:
    """Median, min and max [%] of relative traversal-time gaps, and how many had no reference (NaN)."""
    g = 100 * np.asarray(gaps, dtype=float)
    ok = g[np.isfinite(g)]
    stats = {k: float(f(ok)) if ok.size else math.nan for k, f in (("median", np.median), ("min", np.min),
                                                                  ("max", np.max))}
    return {**stats, "toppra_infeasible": int(g.size - ok.size)}


def load_baseline(path: Path) -> Any:
    """A time-scaling module loaded from ``path`` (e.g. ``git show REV:planners/time_scaling.py >
    FILE``), re-solving the recorded problems side by side with the current one."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("_baseline_time_scaling", path)
    if spec is None or spec.loader is None:
        raise ValueError(f"cannot load a module from {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def _baseline_scaler(module: Any, config: Any, limits: Any) -> Any:
    """``module``'s TimeScaler with ``limits`` and with the fields of ``config`` that differ from the
    current module's defaults (the planner's settings, e.g. ``project_start_state``); the rest keep
    the baseline's own defaults (its solver settings), fields its classes lack are left out."""
    import dataclasses

    from planners.time_scaling import TimeScalingConfig

    def convert(cls: Any, value: Any, default: Any = None) -> Any:
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in dataclasses.asdict(value).items()
                      if k in names and (default is None or v != getattr(default, k))})

    return module.TimeScaler(convert(module.TimeScalingConfig, config, TimeScalingConfig()),
                             convert(module.TimeScalingLimits, limits))


def _solve_kwargs(p: TimeScalingProblem, a0: float) -> dict[str, Any]:
    kwargs = {"v0": p.v0, "a0": a0, "v_target": p.v_target, "limits": p.limits}
    if p.start_jerk is not None:
        kwargs["start_jerk"] = p.start_jerk
    return kwargs


def _guess_kwargs(scaler: Any, p: TimeScalingProblem) -> dict[str, Any]:
    """The recorded initial speed guess for ``scaler`` if its ``solve`` takes one (an older solver may not)."""
    if p.initial_speed is None or "initial_speed" not in inspect.signature(scaler.solve).parameters:
        return {}
    return {"initial_speed": p.initial_speed}


def compare_baseline(problems: Sequence[TimeScalingProblem], baseline: Any, count: int = 100,
                     repeats: int = 3) -> dict[str, Any]:
    """The current SCP against ``baseline`` (:func:`load_baseline`) on up to ``count`` recorded
    problems that reached a QP (spread evenly), solved alternately ``repeats`` times each
    (per-problem median CPU): CPU median/p99/mean of both and their ratios, the traversal-time
    difference where both are feasible, the outcomes, and where both converged on a problem
    comparable with toppra (as :func:`compare_with_toppra`), both gaps to toppra's optimal time."""
    from collections import Counter

    from planners.time_scaling import TimeScaler

    solved = [p for p in problems if p.iterations > 0]
    out: dict[str, Any] = {"recorded": len(problems), "with_qps": len(solved)}
    if not solved:
        return {**out, "compared": 0}
    picked = [solved[i] for i in np.unique(np.linspace(0, len(solved) - 1, count).round().astype(int))]
    scalers: dict[tuple, tuple[Any, Any]] = {}
    cpu: dict[str, list[float]] = {"current": [], "baseline": []}
    times: dict[str, list[float]] = {"current": [], "baseline": []}
    feasible: dict[str, list[bool]] = {"current": [], "baseline": []}
    statuses: dict[str, Counter] = {"current": Counter(), "baseline": Counter()}
    gaps: dict[str, list[float]] = {"current": [], "baseline": []}
    for p in picked:
        key = (id(p.config), p.limits)
        if key not in scalers:
            scalers[key] = (TimeScaler(p.config, p.limits), _baseline_scaler(baseline, p.config, p.limits))
        current, base = scalers[key]
        runs: dict[str, list[float]] = {"current": [], "baseline": []}
        cur_solve = functools.partial(current.solve, p.path, **_solve_kwargs(p, p.a0), **_guess_kwargs(current, p))
        base_solve = functools.partial(base.solve, p.path, **{**_solve_kwargs(p, p.a0), "limits": base.limits},
                                       **_guess_kwargs(base, p))
        for _ in range(repeats):
            res, dt = _cpu(cur_solve)
            runs["current"].append(dt)
            bres, dt = _cpu(base_solve)
            runs["baseline"].append(dt)
        for name, r in (("current", res), ("baseline", bres)):
            cpu[name].append(float(np.median(runs[name])))
            times[name].append(float(r.traversal_time))
            feasible[name].append(bool(r.success or r.feasible))
            statuses[name][str(r.status)] += 1
        if p.candidate is not None and res.success and bres.success and p.v0 <= p.v_cap * (1 + 1e-9):
            t_ref = _toppra_solver(p, TOPPRA_FINE_GRID)()  # both time-optimal problems: gap to toppra
            if t_ref:
                gaps["current"].append(res.traversal_time / t_ref - 1.0)
                gaps["baseline"].append(bres.traversal_time / t_ref - 1.0)
    both = np.array(feasible["current"]) & np.array(feasible["baseline"])
    rel = np.array(times["current"])[both] / np.array(times["baseline"])[both] - 1.0
    cur, base_cpu = summary(cpu["current"]), summary(cpu["baseline"])
    return {**out, "compared": len(picked), "current_cpu": cur, "baseline_cpu": base_cpu,
            "median_ratio": _ratio(cur["median_ms"], base_cpu["median_ms"]),
            "p99_ratio": _ratio(cur["p99_ms"], base_cpu["p99_ms"]),
            "mean_ratio": _ratio(cur["mean_ms"], base_cpu["mean_ms"]),
            "feasible": {k: int(sum(v)) for k, v in feasible.items()},
            "status": {k: dict(v) for k, v in statuses.items()},
            "toppra_gap_pct": {k: _gap_pct(v) for k, v in gaps.items()}, "toppra_gap_n": len(gaps["current"]),
            "traversal_rel_diff": {"both_feasible": int(both.sum()),
                                   **({k: float(f(rel)) for k, f in (("median", np.median), ("min", np.min),
                                                                     ("max", np.max))} if rel.size else {})}}


def compare_with_toppra(problems: Sequence[TimeScalingProblem], count: int = 30, repeats: int = 3) -> dict[str, Any]:
    """SCP solve vs toppra on up to ``count`` comparable recorded problems (from a candidate's
    timing, solved successfully, v0 within the speed bound: the SCP's objective is then the
    time-optimal one), spread evenly over the pass. Each problem is re-solved by both,
    alternately, ``repeats`` times (per-problem median); toppra's solve runs on the SCP's k grid
    points, its optimal traversal time on :data:`TOPPRA_FINE_GRID` intervals. The SCP imposes
    a(0) = a0 (eq. 13), toppra cannot: the gap is also given for the SCP re-solved with a0 = 0."""
    from planners.time_scaling import TimeScaler

    comparable = [p for p in problems if p.candidate is not None and p.success and p.v0 <= p.v_cap * (1 + 1e-9)]
    out: dict[str, Any] = {"recorded": len(problems), "comparable": len(comparable)}
    if not comparable:
        return {**out, "compared": 0}
    picked = [comparable[i] for i in np.unique(np.linspace(0, len(comparable) - 1, count).round().astype(int))]
    scaler = TimeScaler(picked[0].config, picked[0].limits)
    scp_s, ta_s, scp_times = [], [], []
    gaps: dict[str, list[float]] = {"fine": [], "same_grid": [], "a0_zero": []}
    for p in picked:
        def scp(a0: float, p: TimeScalingProblem = p) -> Any:
            return scaler.solve(p.path, **_solve_kwargs(p, a0))

        coarse = _toppra_solver(p, p.config.n_points - 1)
        coarse()  # fills the path cache
        scp_runs, ta_runs = [], []
        for _ in range(repeats):
            res, dt = _cpu(functools.partial(scp, p.a0))
            scp_runs.append(dt)
            t_coarse, dt = _cpu(coarse)
            ta_runs.append(dt)
        t_ref = _toppra_solver(p, TOPPRA_FINE_GRID)()
        scp_s.append(float(np.median(scp_runs)))
        ta_s.append(float(np.median(ta_runs)))
        scp_times.append(res.traversal_time)
        gaps["fine"].append(res.traversal_time / t_ref - 1.0 if t_ref else math.nan)
        gaps["same_grid"].append(res.traversal_time / t_coarse - 1.0 if t_coarse else math.nan)
        zero = scp(0.0)
        gaps["a0_zero"].append(zero.traversal_time / t_ref - 1.0 if t_ref and zero.success else math.nan)
    scp_cpu, ta_cpu = summary(scp_s), summary(ta_s)
    return {
        **out,
        "compared": len(picked),
        "scp_solve_cpu": scp_cpu,
        "scp_in_loop_cpu": summary([p.cpu_s for p in picked]),
        "toppra_solve_cpu": ta_cpu,
        "solve_median_ratio": _ratio(scp_cpu["median_ms"], ta_cpu["median_ms"]),
        "solve_p99_ratio": _ratio(scp_cpu["p99_ms"], ta_cpu["p99_ms"]),
        "traversal_gap_pct": _gap_pct(gaps["fine"]),
        "traversal_gap_same_grid_pct": _gap_pct(gaps["same_grid"]),
        "traversal_gap_a0_zero_pct": _gap_pct(gaps["a0_zero"]),
        "scp_traversal_time_s_median": float(np.median(scp_times)),
        "start_acceleration_abs_median": float(np.median([abs(p.a0) for p in picked])),
    }


# --------------------------------------------------------------------------- episodes

def _play(env: Any, policy: Any, seed: int, max_steps: int | None,
          after_step: Callable[[], Any] | None = None) -> dict[str, list]:
    """One episode from ``reset(seed)``: per-step CPU and wall time of ``predict``, the replan flags,
    the actions and what ``after_step()`` returned after each ``predict``."""
    obs, _ = env.reset(seed=int(seed))
    cpu, wall, replanned, actions, after = [], [], [], [], []
    start_flag = True
    while max_steps is None or len(cpu) < max_steps:
        w0, c0 = time.perf_counter(), time.process_time()
        action, _ = policy.predict(obs, episode_start=np.array([start_flag]), deterministic=True)
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
        start_flag = False
        if after_step is not None:
            after.append(after_step())
        replanned.append(bool(getattr(policy, "last_info", {}).get("replanned", False)))
        actions.append(np.array(action, dtype=float))
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break
    return {"cpu": cpu, "wall": wall, "replanned": replanned, "actions": actions, "after": after}


def _make(name: str, env_id: str) -> tuple[Any, Any]:
    """(env, policy) of a registered policy, the env built with the config the policy needs (as the harness does)."""
    import gymnasium as gym

    import overtake_env  # noqa: F401  (registers the ids)
    from benchmarks.policies import make_policy, policy_env_config

    config = policy_env_config(name, None)
    return gym.make(env_id, config=config), make_policy(name, env_id, config)


def _stage_rows(per_replan: list[dict[str, float]], replan_cpu: Sequence[float],
                calls: dict[str, int]) -> dict[str, dict[str, float]]:
    """Per stage: median/p99/mean [ms] over replans of its exclusive time per replan, its share of
    the replan's mean time and calls per replan; ``other`` is the replan minus every stage."""
    n = len(per_replan)
    rows = {}
    total = float(np.mean(replan_cpu)) if n else math.nan
    for stage in STAGE_ORDER:
        if stage == "other":
            values = [c - sum(s.values()) for c, s in zip(replan_cpu, per_replan, strict=True)]
        else:
            values = [s.get(stage, 0.0) for s in per_replan]
        row = summary(values)
        row["share"] = _ratio(row["mean_ms"], 1e3 * total) if n else math.nan
        row["calls_per_replan"] = calls.get(stage, 0) / n if n and stage != "other" else math.nan
        rows[stage] = row
    return rows


def parse_overrides(text: str) -> dict[str, Any]:
    """``"a=1,b=2.5,c=True,d=None"`` as a dict of Python literals (the fields of a config override)."""
    import ast

    out: dict[str, Any] = {}
    for item in filter(None, (t.strip() for t in text.split(","))):
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise ValueError(f"override {item!r} is not NAME=VALUE")
        out[name.strip()] = ast.literal_eval(value.strip())
    return out


def apply_overrides(policy: Any, overrides: dict[str, dict[str, Any]] | None) -> None:
    """Replace fields of the planner config's ``limits``, ``time_scaling`` and ``extensions``
    (``overrides``: section -> fields) and rebuild its episode state (the time scaler) with them."""
    import dataclasses

    if not overrides or not any(overrides.values()):
        return
    cfg = policy.config
    policy.config = dataclasses.replace(cfg, **{section: dataclasses.replace(getattr(cfg, section), **fields)
                                                for section, fields in overrides.items() if fields})
    policy.reset()


def _episode_pair(env_id: str, seeds: Sequence[int], max_steps: int | None, recorder: _Recorder,
                  profiler: cProfile.Profile | None,
                  overrides: dict[str, dict[str, Any]] | None = None) -> dict[str, Any]:
    """Both passes of the paper planner, Frenet and (optionally) the profiled pass on ``env_id``'s episodes."""
    env, paper = _make(PAPER, env_id)
    apply_overrides(paper, overrides)
    fenv, frenet = _make(FRENET, env_id)
    clock = StageClock()
    clean: dict[str, list] = defaultdict(list)
    stage_steps: list[dict[str, float]] = []
    stage_cpu: list[float] = []
    calls: dict[str, int] = defaultdict(int)
    frenet_cpu: list[float] = []
    reproduced, missing_specs = True, set()
    kept = 0
    for seed in seeds:
        ep = _play(env, paper, seed, max_steps)
        kept += int(paper.last_info.get("kept_plans", 0))
        for k in ("cpu", "wall", "replanned"):
            clean[k].extend(ep[k])
        hooks = {"planners.time_scaling:TimeScaler.solve": recorder.on_solve, "osqp:OSQP.solve": recorder.on_qp,
                 "planners.time_scaling:TimeScaler.start_infeasibility": recorder.on_start_check}
        with instrumented(clock, hooks) as missing, _recording(recorder):
            clock.take()
            inst = _play(env, paper, seed, max_steps, after_step=clock.take)
        missing_specs.update(missing)
        reproduced &= len(inst["actions"]) == len(ep["actions"]) and all(
            np.array_equal(a, b) for a, b in zip(inst["actions"], ep["actions"], strict=True))
        for (totals, n_calls), c, r in zip(inst["after"], inst["cpu"], inst["replanned"], strict=True):
            if r:
                stage_steps.append(totals)
                stage_cpu.append(c)
                for k, v in n_calls.items():
                    calls[k] += v
        frenet_cpu.extend(_play(fenv, frenet, seed, max_steps)["cpu"])
        if profiler is not None:
            _play(env, _Profiled(paper, profiler), seed, max_steps)
    env.close()
    fenv.close()
    replan = [c for c, r in zip(clean["cpu"], clean["replanned"], strict=True) if r]
    return {"replan_cpu": replan, "kept_plans": kept, "step_cpu": clean["cpu"], "step_wall": clean["wall"],
            "frenet_cpu": frenet_cpu,
            "stage_steps": stage_steps, "stage_cpu": stage_cpu, "calls": dict(calls),
            "instrumented_reproduced_actions": bool(reproduced), "missing_stage_functions": sorted(missing_specs)}


class _Profiled:
    """A policy whose ``predict`` runs under ``profiler`` (the rest of the episode is not profiled)."""

    def __init__(self, policy: Any, profiler: cProfile.Profile) -> None:
        self.policy, self.profiler = policy, profiler

    @property
    def last_info(self) -> dict:
        return self.policy.last_info

    def predict(self, *args: Any, **kwargs: Any) -> Any:
        self.profiler.enable()
        try:
            return self.policy.predict(*args, **kwargs)
        finally:
            self.profiler.disable()


def _profile_rows(profiler: cProfile.Profile, top: int) -> dict[str, list[dict[str, Any]]]:
    """The ``top`` functions by self time (any file) and by cumulative time (planners/ only), with shares."""
    stats = pstats.Stats(profiler)
    total = sum(v[2] for v in stats.stats.values()) or math.nan  # type: ignore[attr-defined]
    rows = []
    for (filename, line, name), (_, ncalls, tottime, cumtime, _) in stats.stats.items():  # type: ignore[attr-defined]
        where = filename if filename.startswith("~") else f"{_short_path(filename)}:{line}"
        rows.append({"function": name, "where": where, "calls": ncalls, "self_s": tottime, "cum_s": cumtime,
                     "self_share": tottime / total, "cum_share": cumtime / total,
                     "planners": f"{os.sep}planners{os.sep}" in filename})
    by_self = sorted(rows, key=lambda r: -r["self_s"])[:top]
    by_cum = sorted((r for r in rows if r["planners"]), key=lambda r: -r["cum_s"])[:top]
    return {"total_s": total, "by_self": by_self, "by_cumulative_planners": by_cum}


def _short_path(filename: str) -> str:
    """``filename`` relative to this repository or to site-packages when it lies in one of them."""
    root = str(Path(__file__).resolve().parents[1]) + os.sep
    if filename.startswith(root):
        return filename[len(root):]
    marker = f"{os.sep}site-packages{os.sep}"
    return filename.split(marker, 1)[1] if marker in filename else filename


def _git_commit() -> str:
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True,
                              cwd=Path(__file__).resolve().parent).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "planners"], capture_output=True, text=True,
                               check=True, cwd=Path(__file__).resolve().parent).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + (" (planners/ modified)" if dirty else "")


def run_benchmark(env_ids: Sequence[str], episodes: int, seed: int = 0, split: str | None = None,
                  max_steps: int | None = None, toppra_paths: int = 30, repeats: int = 3,
                  profile_top: int | None = None, profile_out: Path | None = None,
                  overrides: dict[str, dict[str, Any]] | None = None, baseline: Path | None = None,
                  baseline_paths: int = 100) -> dict[str, Any]:
    """Everything of the module docstring on ``episodes`` evaluation seeds of each env; a JSON-ready dict."""
    from benchmarks.runner import DEFAULT_SPLIT, evaluation_seeds

    split = DEFAULT_SPLIT if split is None else split
    seeds = evaluation_seeds(episodes, seed, split)
    load_start = os.getloadavg()
    started = datetime.datetime.now(datetime.timezone.utc)
    recorder = _Recorder()
    profiler = cProfile.Profile() if profile_top is not None else None
    per_env = {env_id: _episode_pair(env_id, seeds, max_steps, recorder, profiler, overrides) for env_id in env_ids}
    toppra = compare_with_toppra(recorder.problems, toppra_paths, repeats)
    base = None if baseline is None else compare_baseline(recorder.problems, load_baseline(baseline),
                                                          baseline_paths, repeats)
    pooled = {k: [x for r in per_env.values() for x in r[k]] for k in
              ("replan_cpu", "step_cpu", "frenet_cpu", "stage_steps", "stage_cpu")}
    calls: dict[str, int] = defaultdict(int)
    for r in per_env.values():
        for k, v in r["calls"].items():
            calls[k] += v
    envs = {}
    for env_id, r in per_env.items():
        paper, frenet = summary(r["step_cpu"]), summary(r["frenet_cpu"])
        envs[env_id] = {"replan_cpu": summary(r["replan_cpu"]), "step_cpu": paper, "step_wall": summary(r["step_wall"]),
                        "frenet_step_cpu": frenet, "step_p99_ratio": _ratio(paper["p99_ms"], frenet["p99_ms"]),
                        "step_median_ratio": _ratio(paper["median_ms"], frenet["median_ms"]),
                        "kept_plans": r["kept_plans"],
                        "instrumented_reproduced_actions": r["instrumented_reproduced_actions"]}
    paper_all, frenet_all = summary(pooled["step_cpu"]), summary(pooled["frenet_cpu"])
    result = {
        "meta": {
            "command": " ".join(["python -m benchmarks.planner_speed", *sys.argv[1:]]) if sys.argv else "",
            "started_utc": started.isoformat(timespec="seconds"),
            "finished_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "cpus": os.cpu_count(), "load_avg_start": list(load_start), "load_avg_end": list(os.getloadavg()),
            "commit": _git_commit(), "envs": list(env_ids), "split": split, "seeds": seeds, "max_steps": max_steps,
            "clock": "time.process_time (process CPU time)", "overrides": overrides or {},
            "missing_stage_functions": sorted({m for r in per_env.values() for m in r["missing_stage_functions"]}),
        },
        "envs": envs,
        "all": {"replan_cpu": summary(pooled["replan_cpu"]), "step_cpu": paper_all, "frenet_step_cpu": frenet_all,
                "step_p99_ratio": _ratio(paper_all["p99_ms"], frenet_all["p99_ms"]),
                "step_median_ratio": _ratio(paper_all["median_ms"], frenet_all["median_ms"]),
                "worst_env_step_p99_ratio": max((e["step_p99_ratio"] for e in envs.values()), default=math.nan),
                "kept_plans": sum(r["kept_plans"] for r in per_env.values())},
        "stages": _stage_rows(pooled["stage_steps"], pooled["stage_cpu"], calls),
        "stages_replan_cpu": summary(pooled["stage_cpu"]),
        "time_scaling_in_loop": _in_loop_solves(recorder),
        "toppra": toppra,
    }
    if base is not None:
        result["baseline"] = {"file": str(baseline), **base}
    if profiler is not None:
        if profile_out is not None:
            profiler.dump_stats(str(profile_out))
        result["profile"] = _profile_rows(profiler, profile_top)
    return result


def _median(values: Sequence[float]) -> float:
    """Median of ``values``, NaN when there are none."""
    return float(np.median(values)) if len(values) else math.nan


def _in_loop_solves(recorder: _Recorder) -> dict[str, Any]:
    """CPU time of the planner's SCP solves as they ran in the instrumented pass, overall and by
    status (``start_infeasible`` solves stop before any QP), the QPs per solve and OSQP's ADMM
    iterations per QP with its statuses; and the planner's start checks at u0
    (``TimeScaler.start_infeasibility``), which stop a start-infeasible candidate before its solve."""
    problems = recorder.problems
    admm = np.array(recorder.qp_iterations, dtype=float)
    statuses = sorted({p.status for p in problems})
    qps = [p.iterations for p in problems if p.iterations > 0]
    return {**summary([p.cpu_s for p in problems]), "succeeded": sum(p.success for p in problems),
            "capped": sum(p.capped for p in problems),
            "with_start_jerk": sum(p.start_jerk is not None for p in problems),
            "with_guess": sum(p.initial_speed is not None for p in problems),
            "warm_started": sum(p.warm_started for p in problems),
            "qps_per_solve_median_warm": _median([p.iterations for p in problems if p.warm_started and p.iterations]),
            "qps_per_solve_median_cold": _median([p.iterations for p in problems
                                                  if not p.warm_started and p.iterations]),
            "by_status": {s: summary([p.cpu_s for p in problems if p.status == s]) for s in statuses},
            "qps_per_solve_median": _median(qps),
            "qps_per_solve_max": max(qps, default=0),
            "admm_iterations": {"qps": int(admm.size),
                                **{k: float(f(admm)) if admm.size else math.nan for k, f in
                                   (("median", np.median), ("p90", lambda a: np.percentile(a, 90)), ("max", np.max))}},
            "qp_status": {s: recorder.qp_status.count(s) for s in sorted(set(recorder.qp_status))},
            "start_checks": len(recorder.start_checks), "start_stopped": sum(recorder.start_checks)}


# --------------------------------------------------------------------------- report

def _fmt(x: float, digits: int = 2) -> str:
    return "nan" if not math.isfinite(x) else f"{x:.{digits}f}"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(header)]
    lines = [" | ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)),
             "-+-".join("-" * w for w in widths)]
    lines += [" | ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    return "\n".join(lines)


def format_report(result: dict[str, Any]) -> str:
    """The human-readable report of :func:`run_benchmark`'s result."""
    m = result["meta"]
    out = [f"planner_speed {m['started_utc']} commit {m['commit']}: {len(m['envs'])} env(s) x {len(m['seeds'])} "
           f"episode(s), split {m['split']} seeds {m['seeds'][0]}..{m['seeds'][-1]}"
           + (f", at most {m['max_steps']} steps" if m["max_steps"] else ""),
           *([f"planner config overrides: {m['overrides']}"] if m.get("overrides") else []),
           f"machine: {m['cpus']} CPUs, load average (1/5/15 min) "
           f"{' '.join(_fmt(x) for x in m['load_avg_start'])} at start, "
           f"{' '.join(_fmt(x) for x in m['load_avg_end'])} at end; times are process CPU ms", ""]
    rows = []
    for env_id, e in [*result["envs"].items(), ("all", result["all"])]:
        rp, st, fr = e["replan_cpu"], e["step_cpu"], e["frenet_step_cpu"]
        rows.append([env_id, str(rp["n"]), _fmt(rp["median_ms"]), _fmt(rp["p99_ms"]), _fmt(rp["max_ms"]),
                     str(st["n"]), _fmt(st["median_ms"]), _fmt(st["p99_ms"]), _fmt(fr["median_ms"]),
                     _fmt(fr["p99_ms"]), _fmt(e["step_median_ratio"], 1), _fmt(e["step_p99_ratio"], 1)])
    out += ["Replan cycle (whole predict of a replanning step, paper = SVM selector, default search) and "
            "per-control-step plan time, paper vs frenet on the same episodes:",
            _table(["env", "replans", "replan med", "replan p99", "replan max", "steps", "paper step med",
                    "paper step p99", "frenet step med", "frenet step p99", "med ratio", "p99 ratio"], rows), ""]
    stage_rows = [[s, _fmt(r["median_ms"], 3), _fmt(r["p99_ms"], 3), _fmt(r["mean_ms"], 3), _fmt(100 * r["share"], 1),
                   _fmt(r["calls_per_replan"], 1)] for s, r in result["stages"].items()]
    sr = result["stages_replan_cpu"]
    out += [f"Replan per stage (exclusive CPU ms per replan; instrumented pass, its replan median "
            f"{_fmt(sr['median_ms'])} ms, p99 {_fmt(sr['p99_ms'])} ms; share = of the mean replan):",
            _table(["stage", "median", "p99", "mean", "share %", "calls/replan"], stage_rows), ""]
    if m["missing_stage_functions"]:
        out += [f"not found (not timed): {', '.join(m['missing_stage_functions'])}", ""]
    loop = result["time_scaling_in_loop"]
    by_status = ", ".join(f"{s} {r['n']} (median {_fmt(r['median_ms'])}, p99 {_fmt(r['p99_ms'])})"
                          for s, r in loop["by_status"].items())
    out.append(f"Plans kept instead of solved (extensions.plan_reuse): {result['all']['kept_plans']} in "
               f"{result['all']['replan_cpu']['n']} replans")
    out.append(f"SCP solves in closed loop: {loop['n']}, CPU median {_fmt(loop['median_ms'])} ms, p99 "
               f"{_fmt(loop['p99_ms'])} ms; by status [ms]: {by_status}; QPs per solve median "
               f"{_fmt(loop['qps_per_solve_median'], 0)}, max {loop['qps_per_solve_max']}; stopped by a cap "
               f"(TimeScalingResult.capped): {loop['capped']}; with a start jerk: {loop['with_start_jerk']}; with an "
               f"initial speed guess: {loop.get('with_guess', 0)}, warm started from it: {loop.get('warm_started', 0)} "
               f"(QPs per solve median warm {_fmt(loop.get('qps_per_solve_median_warm', math.nan), 0)}, others "
               f"{_fmt(loop.get('qps_per_solve_median_cold', math.nan), 0)}); start checks at u0 before them "
               f"(TimeScaler.start_infeasibility): {loop.get('start_checks', 0)}, of which stopped before any "
               f"path sampling or solve (start_infeasible): {loop.get('start_stopped', 0)}")
    admm = loop["admm_iterations"]
    out.append(f"OSQP: {admm['qps']} QPs, ADMM iterations per QP median {_fmt(admm['median'], 0)}, p90 "
               f"{_fmt(admm['p90'], 0)}, max {_fmt(admm['max'], 0)}; statuses {loop['qp_status']}")
    out.append(_toppra_lines(result["toppra"]))
    if "baseline" in result:
        out.append(_baseline_lines(result["baseline"]))
    if "profile" in result:
        out += ["", _profile_lines(result["profile"])]
    a, t = result["all"], result["toppra"]
    reproduced = all(e["instrumented_reproduced_actions"] for e in result["envs"].values())
    out += ["", "Issue 20 targets (this run): replan median <= 2 ms: "
            f"{_fmt(a['replan_cpu']['median_ms'])}; p99 <= 8 ms: {_fmt(a['replan_cpu']['p99_ms'])}; "
            f"per-step p99 <= 3x frenet on every id: worst {_fmt(a['worst_env_step_p99_ratio'], 1)}x; "
            f"solve median <= 1.5x toppra: {_fmt(t.get('solve_median_ratio', math.nan))}x",
            f"instrumented pass reproduced the clean pass's actions: {reproduced}"]
    return "\n".join(out)


def _toppra_lines(t: dict[str, Any]) -> str:
    head = (f"Time scaling vs toppra: {t['recorded']} solves recorded, {t['comparable']} comparable (converged, "
            f"v0 <= speed bound), {t['compared']} compared")
    if not t["compared"]:
        return head
    g, z = t["traversal_gap_pct"], t["traversal_gap_a0_zero_pct"]
    warn = "" if t["compared"] >= 20 else " (fewer than 20: run more episodes)"
    return (f"{head}{warn}\n  solve CPU median/p99: SCP {_fmt(t['scp_solve_cpu']['median_ms'])}/"
            f"{_fmt(t['scp_solve_cpu']['p99_ms'])} ms, toppra (k grid points) "
            f"{_fmt(t['toppra_solve_cpu']['median_ms'])}/"
            f"{_fmt(t['toppra_solve_cpu']['p99_ms'])} ms -> ratio {_fmt(t['solve_median_ratio'])}x (median), "
            f"{_fmt(t['solve_p99_ratio'])}x (p99); the same problems' solves in the loop: median "
            f"{_fmt(t['scp_in_loop_cpu']['median_ms'])} ms\n"
            f"  traversal time SCP vs toppra ({TOPPRA_FINE_GRID} intervals): "
            f"median {_fmt(g['median'])} %, range {_fmt(g['min'])}..{_fmt(g['max'])} % "
            f"({g['toppra_infeasible']} infeasible for toppra); vs toppra on the k grid "
            f"{_fmt(t['traversal_gap_same_grid_pct']['median'])} %; median |a0| "
            f"{_fmt(t['start_acceleration_abs_median'])} m/s^2 (the SCP imposes a(0) = a0, toppra cannot): "
            f"SCP with a0 = 0 median {_fmt(z['median'])} %, range {_fmt(z['min'])}..{_fmt(z['max'])} %")


def _baseline_lines(b: dict[str, Any]) -> str:
    head = f"SCP vs baseline {b['file']}: {b['compared']} of {b['with_qps']} recorded solves with QPs"
    if not b["compared"]:
        return head
    c, o, d = b["current_cpu"], b["baseline_cpu"], b["traversal_rel_diff"]
    gc, gb = b["toppra_gap_pct"]["current"], b["toppra_gap_pct"]["baseline"]
    return (f"{head}, solved alternately\n  CPU median/p99/mean: current {_fmt(c['median_ms'])}/{_fmt(c['p99_ms'])}/"
            f"{_fmt(c['mean_ms'])} ms, baseline {_fmt(o['median_ms'])}/{_fmt(o['p99_ms'])}/{_fmt(o['mean_ms'])} ms "
            f"-> ratio {_fmt(b['median_ratio'])}x (median), {_fmt(b['p99_ratio'])}x (p99), "
            f"{_fmt(b['mean_ratio'])}x (mean)\n  feasible: current {b['feasible']['current']}, baseline "
            f"{b['feasible']['baseline']}; traversal time current / baseline - 1 where both are feasible "
            f"({d['both_feasible']}): median {_fmt(d.get('median', math.nan), 5)}, range "
            f"{_fmt(d.get('min', math.nan), 4)}..{_fmt(d.get('max', math.nan), 4)}\n"
            f"  status: current {b['status']['current']}, baseline {b['status']['baseline']}\n"
            f"  traversal time vs toppra ({TOPPRA_FINE_GRID} intervals) where both converged on a comparable "
            f"problem ({b['toppra_gap_n']}): current median {_fmt(gc['median'])} %, range {_fmt(gc['min'])}.."
            f"{_fmt(gc['max'])} %; baseline median {_fmt(gb['median'])} %, range {_fmt(gb['min'])}.."
            f"{_fmt(gb['max'])} %")


def _profile_lines(p: dict[str, Any]) -> str:
    def rows(key: str) -> list[list[str]]:
        return [[r["function"], r["where"], str(r["calls"]), _fmt(1e3 * r["self_s"], 1), _fmt(100 * r["self_share"], 1),
                 _fmt(1e3 * r["cum_s"], 1), _fmt(100 * r["cum_share"], 1)] for r in p[key]]

    header = ["function", "where", "calls", "self ms", "self %", "cum ms", "cum %"]
    return (f"cProfile of the paper planner's predict (total {_fmt(1e3 * p['total_s'], 0)} ms profiled):\n"
            f"by self time:\n{_table(header, rows('by_self'))}\n"
            f"planners/ functions by cumulative time:\n{_table(header, rows('by_cumulative_planners'))}")


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, np.generic):
        return _jsonable(x.item())
    return x


def main(argv: list[str] | None = None) -> None:
    """Command line: run the benchmark, print the report, optionally write JSON."""
    import overtake_env
    from benchmarks.runner import DEFAULT_SPLIT, SPLITS

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", default=",".join(overtake_env.ENV_IDS),
                        help="comma-separated env ids (default: every registered id, the leaderboard's suite)")
    parser.add_argument("--episodes", type=int, default=2, help="evaluation episodes per env (default 2)")
    parser.add_argument("--seed", type=int, default=0, help="offset of the evaluation seeds within the split")
    parser.add_argument("--split", choices=sorted(SPLITS), default=DEFAULT_SPLIT,
                        help=f"evaluation seed split (default {DEFAULT_SPLIT})")
    parser.add_argument("--max-steps", type=int, default=None, help="cut every episode after this many steps")
    parser.add_argument("--toppra-paths", type=int, default=30,
                        help="recorded time-scaling problems compared with toppra (default 30; issue 20 asks >= 20)")
    parser.add_argument("--repeats", type=int, default=3, help="timed solves per compared problem (default 3)")
    parser.add_argument("--profile", type=Path, default=None, metavar="OUT",
                        help="also profile the paper planner's predict with cProfile (an extra pass) into OUT")
    parser.add_argument("--profile-top", type=int, default=25, help="functions listed from the profile (default 25)")
    parser.add_argument("--json", type=Path, default=None, metavar="OUT", help="also write the result as JSON")
    parser.add_argument("--limits", default="", metavar="F=V,...",
                        help="override fields of the planner's TimeScalingLimits, e.g. ax_max=2.4,jerk_max=3.5")
    parser.add_argument("--time-scaling", default="", metavar="F=V,...",
                        help="override fields of the planner's TimeScalingConfig, e.g. project_start_state=True")
    parser.add_argument("--extensions", default="", metavar="F=V,...",
                        help="override fields of the planner's ExtensionConfig, e.g. plan_reuse=True")
    parser.add_argument("--baseline", type=Path, default=None, metavar="FILE",
                        help="a time_scaling.py to compare with on the recorded problems, side by side "
                             "(e.g. from `git show REV:planners/time_scaling.py`)")
    parser.add_argument("--baseline-paths", type=int, default=100,
                        help="recorded problems re-solved against --baseline (default 100)")
    args = parser.parse_args(argv)
    envs = [e for e in args.envs.split(",") if e]
    unknown = [e for e in envs if e not in overtake_env.ENV_IDS]
    if unknown or not envs:
        parser.error(f"--envs: unknown id(s) {unknown}; known: {', '.join(overtake_env.ENV_IDS)}")
    for name in ("episodes", "toppra_paths", "repeats", "profile_top"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1")
    if args.max_steps is not None and args.max_steps < 1:
        parser.error("--max-steps must be >= 1")
    try:
        overrides = {"limits": parse_overrides(args.limits), "time_scaling": parse_overrides(args.time_scaling),
                     "extensions": parse_overrides(args.extensions)}
    except (ValueError, SyntaxError) as exc:
        parser.error(f"--limits/--time-scaling/--extensions: {exc}")
    try:
        result = run_benchmark(envs, args.episodes, args.seed, args.split, args.max_steps, args.toppra_paths,
                               args.repeats, args.profile_top if args.profile else None, args.profile,
                               overrides, args.baseline, args.baseline_paths)
    except ValueError as exc:  # e.g. seed + episodes beyond the split
        parser.error(str(exc))
    print(format_report(result))
    if args.json is not None:
        args.json.write_text(json.dumps(_jsonable(result), indent=1) + "\n")


if __name__ == "__main__":
    main()
