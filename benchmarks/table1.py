"""Reproduction of the paper's Table I: planning time of heuristic perturbation (all N candidates)
against the SVM-reduced search (sections III-B, III-C), plus outcome agreement.

    python -m benchmarks.table1 --episodes 200 --out results/

Planners, all on the same held-out episodes in one process: ``HeuristicPerturbationPlanner`` with
``PrimitiveConfig(P, Q)`` = (4, 5), (5, 8), (6, 10), (8, 10), i.e. N = 21, 41, 61, 81 candidates
counting lane keeping, and the SVM planner (:func:`planners.selector.make_paper_planner`, N = 81
family, the predicted class of m searched, widened when nothing is feasible). Episode ``i`` is
variant ``ENV_IDS[i % 4]`` with seed ``EVAL_SEED_BASE + seed + i`` (>= 10 000: never a
training scenario of the selector, whose data seeds are < 10 000). Each episode is run by every
planner back to back, in an order rotated per episode, so machine load affects all alike.

Times (wall clock, ``time.perf_counter``), over the control steps where the planner replanned
(``last_info["replanned"]``):

* replan cycle: ``last_info["planning_time"]``, the whole ``predict`` call of a replanning step
  (behaviour layer, candidates, selector, VO, time scaling of the chosen candidate, tracking);
* candidate search: the candidate family + selector + velocity obstacle stage alone
  (``_evaluate_situation``, widenings included), the part the selector can shrink. The time
  scaling runs for the chosen candidate only, in both planners, so it is not reduced;
* search floor: heuristic-81's replan situations searched again with lane keeping only (no
  overtaking candidate), timed outside ``predict``: the cost every subset search still pays
  (assessment, family construction, VO set-up), i.e. the bound on what any selector can save.

Computation saved % = ``1 - t_svm / t_heuristic(N)`` per row (paper: 51.41, 55.67, 66.65,
71.81 with 0.0582 s for the SVM planner). Outcome agreement: closed-loop success / collision of
every planner on the same episodes, the fraction of episodes where the SVM planner and the N = 81
heuristic have the same outcome, and (from the selector's held-out data set, when present) the
fraction of test states where the SVM planner's search picks a candidate of the same class as
the exhaustive search.
"""

from __future__ import annotations

import argparse
import csv
import math
import multiprocessing as mp
import sys
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from benchmarks.svm_dataset import DEFAULT_DATA, ENV_IDS, SCORE_TOLERANCE

EVAL_SEED_BASE = 10_000  # = benchmarks.runner.EVAL_SEED_BASE
HEURISTIC_GRIDS = ((4, 5), (5, 8), (6, 10), (8, 10))
"""(P, Q) of the heuristic rows: N = P*Q + 1 = 21, 41, 61, 81."""
PAPER_SAVED = {21: 51.41, 41: 55.67, 61: 66.65, 81: 71.81}
PAPER_HEURISTIC_S = {21: 0.1198, 41: 0.131297, 61: 0.174513, 81: 0.206515}
PAPER_SVM_S = 0.0582


def _timed(cls: type) -> type:
    """Subclass of a planner class that records the time of its candidate-search stage per replan."""

    class Timed(cls):  # type: ignore[misc, valid-type]
        def _evaluate_situation(self, *args: Any, **kwargs: Any) -> Any:
            start = time.perf_counter()
            ev = super()._evaluate_situation(*args, **kwargs)
            self.last_info["search_time"] = time.perf_counter() - start
            self._search_args = (args, kwargs)
            return ev

        def floor_search_time(self) -> float:
            """Time of the last replan's search with lane keeping only (no overtaking candidate):
            what any subset selection still pays (candidates, assessment, VO set-up)."""
            from planners.policy import PaperPlanner

            args, kwargs = self._search_args
            selector, self.selector = self.selector, (lambda features, family: np.zeros(0, dtype=int))
            try:
                start = time.perf_counter()
                PaperPlanner._evaluate_situation(self, *args, **kwargs)
                return time.perf_counter() - start
            finally:
                self.selector = selector

    Timed.__name__ = f"Timed{cls.__name__}"
    return Timed


def make_planners(env: Any, model_path: str | None = None) -> list[tuple[str, int, Any]]:
    """(name, N, planner) of every Table I row for ``env``."""
    from planners import HeuristicPerturbationPlanner
    from planners.policy import PlannerConfig
    from planners.primitives import PrimitiveConfig
    from planners.selector import SvmPaperPlanner

    rows = []
    for p, q in HEURISTIC_GRIDS:
        config = PlannerConfig(primitives=PrimitiveConfig(P=p, Q=q))
        rows.append((f"heuristic-{p * q + 1}", p * q + 1, _timed(HeuristicPerturbationPlanner)(env, config=config)))
    svm = _timed(SvmPaperPlanner)(env, model_path=model_path)
    rows.append(("svm", svm.config.primitives.n_family, svm))
    return rows


def run_episode(env: Any, planner: Any, seed: int, floor: bool = False) -> dict[str, Any]:
    """One closed-loop episode: outcome and the per-replan times of ``planner`` (and, with
    ``floor``, of a lane-keeping-only search of the same situations, timed outside ``predict``)."""
    obs, info = env.reset(seed=seed)
    planner.reset()
    cycle, search, floors = [], [], []
    while True:
        action, _ = planner.predict(obs)
        if planner.last_info.get("replanned"):
            cycle.append(planner.last_info["planning_time"])
            search.append(planner.last_info["search_time"])
            if floor:
                floors.append(planner.floor_search_time())
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    return {"success": bool(info["is_success"]), "collision": bool(info["crashed"]), "time_s": float(info["time"]),
            "cycle": cycle, "search": search, "floor": floors, "replans": int(planner.replans),
            "widenings": int(getattr(planner, "widenings", 0)), "fallbacks": int(planner.fallbacks)}


_ENVS: dict[str, Any] = {}


def _episode_job(args: tuple[int, int, str, str | None]) -> list[dict[str, Any]]:
    """All planners on episode i (rotated order), in this process."""
    import gymnasium as gym

    import overtake_env  # noqa: F401 (registers the ids)

    i, seed, env_id, model_path = args
    if env_id not in _ENVS:
        env = gym.make(env_id)
        _ENVS[env_id] = (env, make_planners(env, model_path))
    env, planners = _ENVS[env_id]
    order = [planners[(k + i) % len(planners)] for k in range(len(planners))]
    out = []
    for name, n, planner in order:
        out.append({"episode": i, "seed": seed, "env_id": env_id, "planner": name, "N": n,
                    **run_episode(env, planner, seed, floor=name == "heuristic-81")})
    return out


def run_table(episodes: int, seed: int = 0, workers: int = 1, model_path: str | None = None,
              progress: bool = True) -> list[dict[str, Any]]:
    """Per-(episode, planner) results of the Table I run."""
    jobs = [(i, EVAL_SEED_BASE + seed + i, ENV_IDS[i % len(ENV_IDS)], model_path) for i in range(episodes)]
    results: list[dict[str, Any]] = []
    start = time.perf_counter()
    pool = mp.get_context("spawn").Pool(workers) if workers > 1 else None
    try:
        it = pool.imap(_episode_job, jobs) if pool else map(_episode_job, jobs)
        for k, rows in enumerate(it):
            results.extend(rows)
            if progress and (k + 1) % 10 == 0:
                print(f"[table1] {k + 1}/{episodes} episodes, {time.perf_counter() - start:.0f} s", file=sys.stderr, flush=True)
    finally:
        if pool:
            pool.close()
            pool.join()
    return results


def class_agreement(data: Path, model_path: str | None = None) -> dict[str, float] | None:
    """Same-class agreement of the SVM search with the exhaustive one on the data set's test split (None if absent)."""
    from benchmarks.svm_dataset import evaluate_selector, read_dataset
    from planners.selector import SvmPrimitiveSelector

    if not Path(data).is_file():
        return None
    df = read_dataset(Path(data))
    selector = SvmPrimitiveSelector.load(model_path)
    test = df[df["split"] == "test"]
    metrics = evaluate_selector(selector, test)
    return {"rows": metrics["rows"], "scenarios": int(test["seed"].nunique()), "same_class": metrics["same_class_widened"],
            "equivalent": metrics["equivalence_widened"], "top1": metrics["top1"]}


def summarise(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per planner: times (ms), saved %, outcomes, agreement with the N = 81 heuristic."""
    by = {}
    for r in results:
        by.setdefault(r["planner"], []).append(r)
    svm = by["svm"]
    svm_cycle = float(np.mean(np.concatenate([r["cycle"] for r in svm])))
    svm_search = float(np.mean(np.concatenate([r["search"] for r in svm])))
    ref = {r["episode"]: r for r in by["heuristic-81"]}
    rows = []
    for name, rs in by.items():
        cycle = np.concatenate([r["cycle"] for r in rs])
        search = np.concatenate([r["search"] for r in rs])
        n = rs[0]["N"]
        same = np.mean([(r["success"], r["collision"]) == (ref[r["episode"]]["success"], ref[r["episode"]]["collision"]) for r in rs])
        row = {"planner": name, "N": n, "episodes": len(rs), "replans": int(len(cycle)),
               "cycle_mean_ms": 1e3 * float(np.mean(cycle)), "cycle_p99_ms": 1e3 * float(np.percentile(cycle, 99)),
               "search_mean_ms": 1e3 * float(np.mean(search)), "search_p99_ms": 1e3 * float(np.percentile(search, 99)),
               "success_rate": float(np.mean([r["success"] for r in rs])),
               "collision_rate": float(np.mean([r["collision"] for r in rs])),
               "same_outcome_as_h81": float(same),
               "widenings_per_replan": float(sum(r["widenings"] for r in rs) / max(len(cycle), 1)),
               "fallbacks_per_replan": float(sum(r["fallbacks"] for r in rs) / max(len(cycle), 1))}
        if rs[0]["floor"]:
            row["floor_search_mean_ms"] = 1e3 * float(np.mean(np.concatenate([r["floor"] for r in rs])))
        if name != "svm":
            row["saved_cycle_pct"] = 100.0 * (1.0 - svm_cycle / float(np.mean(cycle)))
            row["saved_search_pct"] = 100.0 * (1.0 - svm_search / float(np.mean(search)))
            row["paper_saved_pct"] = PAPER_SAVED.get(n, math.nan)
            row["paper_heuristic_s"] = PAPER_HEURISTIC_S.get(n, math.nan)
        rows.append(row)
    rows.sort(key=lambda r: (r["planner"] == "svm", r["N"]))
    return rows


def _version() -> str:
    import overtake_env

    return str(overtake_env.__version__)


def write_outputs(rows: list[dict[str, Any]], results: list[dict[str, Any]], agreement: dict | None, out: Path,
                  command: str, seconds: float, episodes: int) -> None:
    """results/table1.md, results/table1.csv and the per-episode results/svm/table1_episodes.csv."""
    out.mkdir(parents=True, exist_ok=True)
    keys = ["planner", "N", "episodes", "replans", "cycle_mean_ms", "cycle_p99_ms", "search_mean_ms", "search_p99_ms",
            "saved_cycle_pct", "saved_search_pct", "paper_saved_pct", "paper_heuristic_s", "success_rate",
            "collision_rate", "same_outcome_as_h81", "widenings_per_replan", "fallbacks_per_replan", "floor_search_mean_ms"]
    with open(out / "table1.csv", "w", newline="") as fh:
        fh.write(f"# {command} | overtake-env {_version()}\n")
        w = csv.DictWriter(fh, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{r[k]:.6g}" if isinstance(r.get(k), float) else r.get(k, "")) for k in keys})
    ep_path = out / "svm" / "table1_episodes.csv"
    ep_path.parent.mkdir(parents=True, exist_ok=True)
    ep_keys = ["episode", "seed", "env_id", "planner", "N", "success", "collision", "time_s", "replans", "widenings",
               "fallbacks", "cycle_mean_ms", "search_mean_ms"]
    with open(ep_path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=ep_keys, extrasaction="ignore")
        w.writeheader()
        for r in results:
            w.writerow({**r, "cycle_mean_ms": f"{1e3 * np.mean(r['cycle']):.4f}", "search_mean_ms": f"{1e3 * np.mean(r['search']):.4f}"})
    svm = next(r for r in rows if r["planner"] == "svm")

    def fmt(v: Any, spec: str) -> str:
        return "" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)

    lines = [
        "# Table I: SVM-reduced search vs heuristic perturbation",
        "",
        f"Command: `{command}` (overtake-env {_version()}, {seconds:.0f} s wall). {episodes} held-out episodes "
        f"(seeds {EVAL_SEED_BASE}+, variants cycled over {', '.join(ENV_IDS)}), every planner on every episode "
        "in one process.",
        "",
        "Times are wall-clock per replanning control step. *Cycle*: the whole `predict` call of a replanning step "
        "(behaviour layer, candidates, selector, velocity obstacle, time scaling of the chosen candidate, tracking). "
        "*Search*: the candidate family + selector + velocity obstacle stage alone (widenings included), the part "
        "the selector reduces. Saved % = 1 - t_svm / t_heuristic(N) on the mean times; the paper's column is its "
        "Table I (its times include per-candidate time scaling; ours time-scale only the chosen candidate, in "
        "both planners).",
        "",
        "| planner | N | replans | cycle mean [ms] | cycle p99 [ms] | search mean [ms] | search p99 [ms] | "
        "saved, cycle [%] | saved, search [%] | paper saved [%] | success | collision | same outcome as N=81 |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['planner']} | {r['N']} | {r['replans']} | {r['cycle_mean_ms']:.2f} | {r['cycle_p99_ms']:.2f} | "
            f"{r['search_mean_ms']:.3f} | {r['search_p99_ms']:.3f} | {fmt(r.get('saved_cycle_pct'), '.1f')} | "
            f"{fmt(r.get('saved_search_pct'), '.1f')} | {fmt(r.get('paper_saved_pct'), '.2f')} | "
            f"{r['success_rate']:.3f} | {r['collision_rate']:.3f} | {r['same_outcome_as_h81']:.3f} |")
    h81 = next(r for r in rows if r["planner"] == "heuristic-81")
    if "floor_search_mean_ms" in h81:
        floor = h81["floor_search_mean_ms"]
        lines += ["", f"Floor of the search stage: the same situations as heuristic-81's replans searched with lane keeping "
                  f"only (no overtaking candidate, timed outside `predict`) take {floor:.3f} ms, so no subset selection "
                  f"can save more than {100 * (1 - floor / h81['search_mean_ms']):.1f} % of the search stage or "
                  f"{100 * (h81['search_mean_ms'] - floor) / h81['cycle_mean_ms']:.1f} % of the cycle at N = 81."]
    lines += ["", f"SVM planner: {svm['widenings_per_replan']:.3f} widenings per replan; fallbacks per replan "
              f"{svm['fallbacks_per_replan']:.3f} (heuristic-81: "
              f"{next(r for r in rows if r['planner'] == 'heuristic-81')['fallbacks_per_replan']:.3f})."]
    if agreement is not None:
        lines += ["", f"Class agreement on the selector's held-out data set ({agreement['rows']} states of "
                  f"{agreement['scenarios']} test scenarios): the SVM planner's search (predicted class, widened when "
                  f"nothing is feasible) picks a candidate of the same class as the exhaustive search in "
                  f"{100 * agreement['same_class']:.1f} % of states, and one within {SCORE_TOLERANCE} of the optimal "
                  f"s_res (or, like it, none) in {100 * agreement['equivalent']:.1f} %; top-1 class accuracy "
                  f"{100 * agreement['top1']:.1f} %."]
    lines += ["", "Per-episode rows: `results/svm/table1_episodes.csv`.", ""]
    (out / "table1.md").write_text("\n".join(lines))


def main(argv: Sequence[str] | None = None) -> int:
    """CLI: ``python -m benchmarks.table1 --episodes 200 --out results/`` (``overtake-bench table1``)."""
    ap = argparse.ArgumentParser(prog="python -m benchmarks.table1", description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0, help="episode i uses env seed 10000 + seed + i")
    ap.add_argument("--workers", type=int, default=1, help="processes; each runs every planner on its episodes")
    ap.add_argument("--model", default=None, help="selector model (default: the shipped one)")
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA, help="selector data set for the class agreement")
    ap.add_argument("--out", type=Path, default=Path("results"))
    args = ap.parse_args(argv)
    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    command = "python -m benchmarks.table1 " + " ".join(sys.argv[1:] if argv is None else argv)
    start = time.perf_counter()
    results = run_table(args.episodes, args.seed, args.workers, args.model)
    rows = summarise(results)
    agreement = class_agreement(args.data, args.model)
    write_outputs(rows, results, agreement, args.out, command, time.perf_counter() - start, args.episodes)
    print((args.out / "table1.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
