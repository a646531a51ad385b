"""Speed benchmarks of the planner components (one function per component, one table).

Run ``python -m benchmarks.planner_speed [--repeats N]``. Each ``bench_*`` function returns a list
of rows ``{"component", "case", "median_ms", "p99_ms", "cpu_median_ms", "cpu_p99_ms", "n"}``:
wall-clock (``time.perf_counter``) and process CPU time (``time.process_time``, less sensitive to
other processes on a shared machine) of one call; :func:`main` prints them as a table. Numbers
depend on the machine and its load: quote them with the command and the machine.
"""

from __future__ import annotations

import argparse
import time
from typing import Callable

import numpy as np

from planners.time_scaling import TimeScaler, TimeScalingConfig, TimeScalingLimits

__all__ = ["bench_time_scaling", "bench_velocity_obstacle", "bench_replan", "main"]

FAMILY_SIZES = {21: (4, 5), 41: (5, 8), 61: (6, 10), 81: (8, 10)}
"""Table I's N (lane keeping included) -> the (P, Q) perturbation grid."""


def _stats(component: str, case: str, fn: Callable[[], object], repeats: int) -> dict:
    """Median and 99th percentile [ms] (wall and CPU) of ``repeats`` timed calls of ``fn`` after a warm-up call."""
    fn()
    wall = np.empty(repeats)
    cpu = np.empty(repeats)
    for i in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall[i], cpu[i] = time.perf_counter() - t0, time.process_time() - c0
    return {"component": component, "case": case, "median_ms": 1e3 * float(np.median(wall)),
            "p99_ms": 1e3 * float(np.percentile(wall, 99)), "cpu_median_ms": 1e3 * float(np.median(cpu)),
            "cpu_p99_ms": 1e3 * float(np.percentile(cpu, 99)), "n": repeats}


def _quintic_lane_change(length: float, lateral: float, u: np.ndarray) -> list[np.ndarray]:
    """[X, X', X'', X'''] of the quintic Bezier S-curve (0,0),(L/5,0),(2L/5,0),(3L/5,d),(4L/5,d),(L,d)."""
    # x = L u, y = d (10 u^3 - 15 u^4 + 6 u^5): the Bezier above in the power basis.
    y = np.polynomial.Polynomial([0.0, 0.0, 0.0, 10.0 * lateral, -15.0 * lateral, 6.0 * lateral])
    xs = [length * u, np.full_like(u, length), np.zeros_like(u), np.zeros_like(u)]
    return [np.stack([xs[o], y.deriv(o)(u) if o else y(u)], axis=-1) for o in range(4)]


def bench_time_scaling(repeats: int = 200) -> list[dict]:
    """One SCP time-scaling solve (eqs. 8-15, l = 31, k = 50, OSQP) on representative lane changes."""
    limits = TimeScalingLimits(v_max=20.0, ax_max=3.0, ay_max=2.5, alpha_max=1.0)
    scaler = TimeScaler(TimeScalingConfig(degree=31), limits)
    rows = []
    path = _quintic_lane_change(50.0, 3.5, scaler.u_grid)
    res = scaler.solve(path, v0=12.0, a0=0.0, v_target=15.0)
    rows.append(_stats("time_scaling", f"lane change 50 m x 3.5 m, 12->15 m/s ({res.status}, {res.iterations} QPs)",
                       lambda: scaler.solve(path, v0=12.0, a0=0.0, v_target=15.0), repeats))
    try:  # the planner's own candidate shape, if the primitives module is present
        from planners.primitives import PrimitiveConfig, overtaking_candidates
        from planners.trajectory import EgoState
    except ImportError:
        return rows
    ego = EgoState(0.0, 0.0, 0.0, 13.0)
    one = overtaking_candidates(ego, 4.0, 0.0, 30.0, PrimitiveConfig(P=1, Q=1))
    cand = [d[0] for d in one.derivatives(scaler.u_grid)]
    res = scaler.solve(cand, v0=13.0, a0=0.0, v_target=15.0)
    rows.append(_stats("time_scaling", f"overtaking primitive ~{one.derivatives(np.array([1.0]))[0][0, 0, 0]:.0f} m, "
                       f"13->15 m/s ({res.status}, {res.iterations} QPs)",
                       lambda: scaler.solve(cand, v0=13.0, a0=0.0, v_target=15.0), repeats))
    return rows


def _scene(env_id: str = "overtake-v0", seed: int = 3):
    """A representative observation: the env's scenario for ``seed`` after one zero-action step."""
    import gymnasium as gym

    import overtake_env  # noqa: F401

    env = gym.make(env_id)
    obs, _ = env.reset(seed=seed)
    obs, *_ = env.step(np.zeros(2, dtype=np.float32))
    return env, obs


def bench_velocity_obstacle(repeats: int = 200) -> list[dict]:
    """The VO stage (eqs. 2-5) over the whole family: nominal timing, predictions, intervals, s_res."""
    from planners import HeuristicPerturbationPlanner, PlannerConfig
    from planners.primitives import PrimitiveConfig, candidate_family
    from planners.screening import candidate_scales

    env, obs = _scene()
    rows = []
    for n, (P, Q) in FAMILY_SIZES.items():
        cfg = PlannerConfig(primitives=PrimitiveConfig(P=P, Q=Q))
        planner = HeuristicPerturbationPlanner(env, config=cfg)
        d = planner.layout.decode(obs)
        ego = planner._ego_state(d)
        pos, vel = planner._traffic(d)
        family = candidate_family(ego, 4.0, 0.0, 40.0, cfg.primitives)
        rows.append(_stats("velocity_obstacle", f"N = {n} ({P}x{Q}+1), {len(pos)} vehicles, K = {cfg.vo_samples}",
                           lambda: candidate_scales(family, pos, vel, planner.semi_axes, cfg.desired_speed, cfg), repeats))
    return rows


def bench_replan(repeats: int = 200) -> list[dict]:
    """One whole planning cycle at a replan step: behaviour layer, candidates, VO, time scaling, tracking."""
    from planners import HeuristicPerturbationPlanner, PaperPlanner, PlannerConfig
    from planners.primitives import PrimitiveConfig

    env, obs = _scene()
    rows = []

    def cycle(planner):
        planner.reset()
        planner.predict(obs)

    for n, (P, Q) in FAMILY_SIZES.items():
        planner = HeuristicPerturbationPlanner(env, config=PlannerConfig(primitives=PrimitiveConfig(P=P, Q=Q)))
        rows.append(_stats("full_replan", f"heuristic N = {n}", lambda: cycle(planner), repeats))
    paper = PaperPlanner(env)
    rows.append(_stats("full_replan", "paper (SVM selector, N = 81)", lambda: cycle(paper), repeats))
    return rows


def _print_table(rows: list[dict]) -> None:
    header = ("component", "case", "median [ms]", "p99 [ms]", "cpu median [ms]", "cpu p99 [ms]", "n")
    body = [(r["component"], r["case"], f"{r['median_ms']:.2f}", f"{r['p99_ms']:.2f}", f"{r['cpu_median_ms']:.2f}",
             f"{r['cpu_p99_ms']:.2f}", str(r["n"])) for r in rows]
    widths = [max(len(h), *(len(b[i]) for b in body)) if body else len(h) for i, h in enumerate(header)]
    line = " | ".join(h.ljust(w) for h, w in zip(header, widths))
    print(line)
    print("-+-".join("-" * w for w in widths))
    for b in body:
        print(" | ".join(c.ljust(w) for c, w in zip(b, widths)))


def main(argv: list[str] | None = None) -> None:
    """Command line: time every component and print a table (median and p99 of one call)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=200, help="timed calls per case (default 200)")
    parser.add_argument("--only", choices=["time_scaling", "velocity_obstacle", "full_replan"], default=None,
                        help="run a single component")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    benches = {"time_scaling": bench_time_scaling, "velocity_obstacle": bench_velocity_obstacle,
               "full_replan": bench_replan}
    rows: list[dict] = []
    for name, bench in benches.items():
        if args.only in (None, name):
            rows.extend(bench(args.repeats))
    _print_table(rows)


if __name__ == "__main__":
    main()
