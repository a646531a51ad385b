"""Reproduction of the paper's Table I: planning time of heuristic perturbation (all N candidates)
against the SVM-reduced search (sections III-B, III-C), plus outcome agreement.

    python -m benchmarks.table1 --episodes 200 --timing-episodes 20 --workers 2 --out results/

Planners: ``HeuristicPerturbationPlanner`` with ``PrimitiveConfig(P, Q)`` = (4, 5), (5, 8),
(6, 10), (8, 10), i.e. N = 21, 41, 61, 81 candidates counting lane keeping, and the SVM planner
(:class:`planners.PaperPlanner`, N = 81 family, the predicted class of m searched,
widened when nothing is feasible). Episode ``i`` is variant ``ENV_IDS[i % 4]`` with seed
``SPLITS[split] + seed + i`` (:data:`benchmarks.runner.SPLITS`: the ``test`` split, 30 000+, by
default; ``--split tuning`` for 10 000+; never a training scenario of the selector, whose data
seeds are < 10 000). Each episode is run by every planner back to back in one process, in an
order rotated per episode, so machine load affects all alike.

Two searches (``PlannerConfig.time_scale_all``, see :mod:`planners.policy`):

* *paper search* (``time_scale_all=True``): every admissible candidate of the searched set is
  time-scaled (eqs. 8-15) before the best-ranked feasible one is chosen, as the paper's heuristic
  perturbation does ("the best possible scaling profile is computed ... for each of the candidate
  trajectory", III-C). This is the comparison of the paper's Table I; it runs on the first
  ``timing_episodes`` episodes (it is slow: that is the point of the table).
* *default search* (``time_scale_all=False``): admissible candidates are time-scaled in rank order
  up to the first feasible one: the same choice (tested) with far fewer SCP solves. Run on the
  same timing episodes for the times, and (heuristic-81 and SVM only) on all ``episodes`` for the
  closed-loop outcome comparison of the issue (200 held-out episodes).

Times (wall clock, ``time.perf_counter``), over the control steps where the planner replanned
(``last_info["replanned"]``):

* replan cycle: ``last_info["planning_time"]``, the whole ``predict`` call of a replanning step
  (behaviour layer, candidates, selector, VO, time scaling, tracking);
* candidate search: ``_evaluate_situation`` alone (candidate family + selector + VO + the time
  scaling of the admissible candidates, widenings included), the part the selector shrinks;
* search floor: heuristic-81's replan situations searched again with lane keeping only (no
  overtaking candidate), timed outside ``predict``: the cost every subset search still pays.

Computation saved % = ``1 - t_svm / t_heuristic(N)`` on the mean replan-cycle times of the same
timing episodes and the same search (paper: 51.41, 55.67, 66.65, 71.81 with 0.0582 s for the SVM
planner). Outcome agreement: closed-loop success / collision, the fraction of episodes where the
SVM planner and the N = 81 heuristic have the same outcome, the same for the two searches of each
planner, and (from the selector's held-out data set, when present) the fraction of test states
where the SVM planner's search picks a candidate of the same class as the exhaustive search.
"""

from __future__ import annotations

import argparse
import csv
import math
import multiprocessing as mp
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.runner import DEFAULT_SPLIT, SPLITS, check_split
from planners.selector_training import DEFAULT_DATA, ENV_IDS, SCORE_TOLERANCE

HEURISTIC_GRIDS = ((4, 5), (5, 8), (6, 10), (8, 10))
"""(P, Q) of the heuristic rows: N = P*Q + 1 = 21, 41, 61, 81."""
PAPER_SAVED = {21: 51.41, 41: 55.67, 61: 66.65, 81: 71.81}
PAPER_HEURISTIC_S = {21: 0.1198, 41: 0.131297, 61: 0.174513, 81: 0.206515}
PAPER_SVM_S = 0.0582


def _timed(cls: type) -> type:
    """Subclass of a planner class that records the time of its candidate-search stage per replan."""

    class Timed(cls):  # type: ignore[misc, valid-type]
        def _search(self, ctx: Any, pass_lane: Any) -> Any:
            start = time.perf_counter()
            ev = super()._search(ctx, pass_lane)
            self.last_info["search_time"] = time.perf_counter() - start
            self._search_args = (ctx, pass_lane)
            return ev

        def floor_search_time(self) -> float:
            """Time of the last replan's search with lane keeping only (no overtaking candidate):
            what any subset selection still pays (candidates, assessment, VO set-up)."""
            from dataclasses import replace

            from planners.search import evaluate_situation

            ctx, pass_lane = self._search_args
            floor = replace(ctx, selector=lambda features, family: np.zeros(0, dtype=int))
            start = time.perf_counter()
            evaluate_situation(floor, pass_lane)
            return time.perf_counter() - start

    Timed.__name__ = f"Timed{cls.__name__}"
    return Timed


SEARCHES = ("paper", "default")
"""Table I's two searches: ``paper`` time-scales every admissible candidate, ``default`` stops at
the first feasible one (``PlannerConfig.time_scale_all`` True / False)."""
OUTCOME_PLANNERS = ("heuristic-81", "svm")
"""Planners of the closed-loop outcome comparison on every episode (default search)."""


def make_planners(env: Any, model_path: str | None = None) -> list[tuple[str, int, str, Any]]:
    """(name, N, search, planner) of every Table I row for ``env``: each planner in both searches."""
    from planners import HeuristicPerturbationPlanner, PaperPlanner
    from planners.config import PlannerConfig
    from planners.primitives import PrimitiveConfig
    from planners.selector import SvmPrimitiveSelector

    selector = SvmPrimitiveSelector.load(model_path)
    rows = []
    for search in SEARCHES:
        every = search == "paper"
        for p, q in HEURISTIC_GRIDS:
            config = PlannerConfig(primitives=PrimitiveConfig(P=p, Q=q), time_scale_all=every)
            planner = _timed(HeuristicPerturbationPlanner)(env, config=config)
            rows.append((f"heuristic-{p * q + 1}", p * q + 1, search, planner))
        svm = _timed(PaperPlanner)(env, config=PlannerConfig(time_scale_all=every), selector=selector)
        rows.append(("svm", svm.config.primitives.n_family, search, svm))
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
            "time_scalings": int(planner.time_scalings),
            "widenings": int(getattr(planner, "widenings", 0)), "fallbacks": int(planner.fallbacks)}


_ENVS: dict[str, Any] = {}


def _episode_job(args: tuple[int, int, str, str | None, bool]) -> list[dict[str, Any]]:
    """The planners of episode i (rotated order), in this process: all rows on a timing episode,
    the outcome planners' default search otherwise."""
    import gymnasium as gym

    import overtake_env  # noqa: F401 (registers the ids)

    i, seed, env_id, model_path, timing = args
    if env_id not in _ENVS:
        env = gym.make(env_id)
        _ENVS[env_id] = (env, make_planners(env, model_path))
    env, planners = _ENVS[env_id]
    if not timing:
        planners = [p for p in planners if p[2] == "default" and p[0] in OUTCOME_PLANNERS]
    order = [planners[(k + i) % len(planners)] for k in range(len(planners))]
    out = []
    for name, n, search, planner in order:
        out.append({"episode": i, "seed": seed, "env_id": env_id, "planner": name, "N": n, "search_mode": search,
                    "timing": timing, **run_episode(env, planner, seed, floor=timing and name == "heuristic-81")})
    return out


def run_table(episodes: int, timing_episodes: int, seed: int = 0, workers: int = 1, model_path: str | None = None,
              progress: bool = True, split: str = DEFAULT_SPLIT) -> list[dict[str, Any]]:
    """Per-(episode, planner, search) results of the Table I run on the evaluation seeds of ``split``;
    the first ``timing_episodes`` are timing episodes."""
    base = SPLITS[check_split(split)]
    jobs = [(i, base + seed + i, ENV_IDS[i % len(ENV_IDS)], model_path, i < timing_episodes)
            for i in range(episodes)]
    results: list[dict[str, Any]] = []
    start = time.perf_counter()
    pool = mp.get_context("spawn").Pool(workers) if workers > 1 else None
    try:
        it = pool.imap(_episode_job, jobs) if pool else map(_episode_job, jobs)
        for k, rows in enumerate(it):
            results.extend(rows)
            if progress and (k + 1) % 10 == 0:
                print(f"[table1] {k + 1}/{episodes} episodes, {time.perf_counter() - start:.0f} s", file=sys.stderr,
                      flush=True)
    finally:
        if pool:
            pool.close()
            pool.join()
    return results


def class_agreement(data: Path, model_path: str | None = None) -> dict[str, float] | None:
    """Same-class agreement of the SVM search with the exhaustive one on the data set's test split (None if absent)."""
    from planners.selector import SvmPrimitiveSelector
    from planners.selector_training import evaluate_selector, read_dataset

    if not Path(data).is_file():
        return None
    df = read_dataset(Path(data))
    selector = SvmPrimitiveSelector.load(model_path)
    test = df[df["split"] == "test"]
    metrics = evaluate_selector(selector, test)
    return {"rows": metrics["rows"], "scenarios": int(test["seed"].nunique()),
            "same_class": metrics["same_class_widened"],
            "equivalent": metrics["equivalence_widened"], "top1": metrics["top1"]}


def _ms(values: np.ndarray, percentile: float | None = None) -> float:
    """Mean (or ``percentile``) of times [s] in ms; NaN for none."""
    if not values.size:
        return math.nan
    return 1e3 * float(np.mean(values) if percentile is None else np.percentile(values, percentile))


def _times(rs: list[dict[str, Any]], key: str) -> np.ndarray:
    """The per-replan times ``key`` of the episodes ``rs``, concatenated."""
    return np.concatenate([r[key] for r in rs]) if rs else np.zeros(0)


def _outcome(r: dict[str, Any]) -> tuple[bool, bool]:
    return bool(r["success"]), bool(r["collision"])


def summarise(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (planner, search): times on the timing episodes (ms), saved % against the SVM
    planner of the same search, outcomes on every episode the row ran, agreement figures."""
    by: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in results:
        by.setdefault((r["planner"], r["search_mode"]), []).append(r)
    outcome = {(r["planner"], r["search_mode"], r["episode"]): _outcome(r) for r in results}
    rows = []
    for (name, search), rs in by.items():
        timed = [r for r in rs if r["timing"]]
        cycle, search_t = _times(timed, "cycle"), _times(timed, "search")
        svm_timed = [r for r in by.get(("svm", search), []) if r["timing"]]
        ref = [(r["episode"], _outcome(r)) for r in rs if ("heuristic-81", search, r["episode"]) in outcome]
        other = "default" if search == "paper" else "paper"
        both = [(_outcome(r), outcome[(name, other, r["episode"])]) for r in rs
                if (name, other, r["episode"]) in outcome]
        replans = int(sum(r["replans"] for r in timed))
        row = {"planner": name, "N": rs[0]["N"], "search_mode": search, "episodes": len(rs),
               "timing_episodes": len(timed),
               "replans": int(len(cycle)),
               "cycle_mean_ms": _ms(cycle), "cycle_p99_ms": _ms(cycle, 99),
               "search_mean_ms": _ms(search_t), "search_p99_ms": _ms(search_t, 99),
               "time_scalings_per_replan": float(sum(r["time_scalings"] for r in timed) / max(replans, 1)),
               "success_rate": float(np.mean([r["success"] for r in rs])),
               "collision_rate": float(np.mean([r["collision"] for r in rs])),
               "same_outcome_as_h81": float(np.mean([o == outcome[("heuristic-81", search, e)] for e, o in ref])),
               "same_outcome_other_search": float(np.mean([x == y for x, y in both])) if both else math.nan,
               "widenings_per_replan": float(sum(r["widenings"] for r in rs) / max(sum(r["replans"] for r in rs), 1)),
               "fallbacks_per_replan": float(sum(r["fallbacks"] for r in rs) / max(sum(r["replans"] for r in rs), 1))}
        if any(r["floor"] for r in timed):
            row["floor_search_mean_ms"] = _ms(_times(timed, "floor"))
        if name != "svm" and timed and svm_timed:
            row["saved_cycle_pct"] = 100.0 * (1.0 - _ms(_times(svm_timed, "cycle")) / row["cycle_mean_ms"])
            row["saved_search_pct"] = 100.0 * (1.0 - _ms(_times(svm_timed, "search")) / row["search_mean_ms"])
            row["paper_saved_pct"] = PAPER_SAVED.get(row["N"], math.nan)
            row["paper_heuristic_s"] = PAPER_HEURISTIC_S.get(row["N"], math.nan)
        rows.append(row)
    rows.sort(key=lambda r: (SEARCHES.index(r["search_mode"]), r["planner"] == "svm", r["N"]))
    return rows


def _version() -> str:
    import overtake_env

    return str(overtake_env.__version__)


def _fmt(v: Any, spec: str) -> str:
    return "" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def _time_table(rows: list[dict[str, Any]], search: str) -> list[str]:
    lines = ["| planner | N | replans | cycle mean [ms] | cycle p99 [ms] | search mean [ms] | SCP solves / replan | "
             "saved, cycle [%] | saved, search [%] | paper saved [%] | paper heuristic [s] |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in (r for r in rows if r["search_mode"] == search):
        lines.append(
            f"| {r['planner']} | {r['N']} | {r['replans']} | {_fmt(r['cycle_mean_ms'], '.2f')} | "
            f"{_fmt(r['cycle_p99_ms'], '.2f')} | {_fmt(r['search_mean_ms'], '.2f')} | "
            f"{r['time_scalings_per_replan']:.2f} | "
            f"{_fmt(r.get('saved_cycle_pct'), '.1f')} | {_fmt(r.get('saved_search_pct'), '.1f')} | "
            f"{_fmt(r.get('paper_saved_pct'), '.2f')} | {_fmt(r.get('paper_heuristic_s'), '.4f')} |")
    return lines


def write_outputs(rows: list[dict[str, Any]], results: list[dict[str, Any]], agreement: dict | None, out: Path,
                  command: str, seconds: float, episodes: int, timing_episodes: int) -> None:
    """results/table1.md, results/table1.csv and the per-episode results/svm/table1_episodes.csv."""
    out.mkdir(parents=True, exist_ok=True)
    keys = ["planner", "N", "search_mode", "episodes", "timing_episodes", "replans", "cycle_mean_ms", "cycle_p99_ms",
            "search_mean_ms", "search_p99_ms", "time_scalings_per_replan", "saved_cycle_pct", "saved_search_pct",
            "paper_saved_pct", "paper_heuristic_s", "success_rate", "collision_rate", "same_outcome_as_h81",
            "same_outcome_other_search", "widenings_per_replan", "fallbacks_per_replan", "floor_search_mean_ms"]
    with open(out / "table1.csv", "w", newline="") as fh:
        fh.write(f"# {command} | overtake-env {_version()}\n")
        w = csv.DictWriter(fh, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{r[k]:.6g}" if isinstance(r.get(k), float) else r.get(k, "")) for k in keys})
    ep_path = out / "svm" / "table1_episodes.csv"
    ep_path.parent.mkdir(parents=True, exist_ok=True)
    ep_keys = ["episode", "seed", "env_id", "planner", "N", "search_mode", "timing", "success", "collision", "time_s",
               "replans", "time_scalings", "widenings", "fallbacks", "cycle_mean_ms", "search_mean_ms"]
    with open(ep_path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=ep_keys, extrasaction="ignore")
        w.writeheader()
        for r in results:
            w.writerow({**r, "cycle_mean_ms": f"{1e3 * np.mean(r['cycle']):.4f}",
                        "search_mean_ms": f"{1e3 * np.mean(r['search']):.4f}"})
    row = {(r["planner"], r["search_mode"]): r for r in rows}
    h81, svm = row[("heuristic-81", "default")], row[("svm", "default")]
    lines = [
        "# Table I: SVM-reduced search vs heuristic perturbation",
        "",
        f"Command: `{command}` (overtake-env {_version()}, {seconds:.0f} s wall). Held-out episodes: seeds "
        f"{min(r['seed'] for r in results)}..{max(r['seed'] for r in results)} (the test split unless the command "
        f"says --split tuning), variants cycled over {', '.join(ENV_IDS)}; every planner runs every episode of its "
        f"set in one process (rotated order). Times: the first {timing_episodes} episodes; outcomes: all "
        f"{episodes} for heuristic-81 and SVM.",
        "",
        "Times are wall-clock per replanning control step. *Cycle*: the whole `predict` call of a replanning step "
        "(behaviour layer, candidates, selector, velocity obstacle, time scaling, tracking). *Search*: candidates + "
        "selector + velocity obstacle + time scaling of the admissible candidates (widenings included), the part the "
        "selector reduces. Saved % = 1 - t_svm / t_heuristic(N) on the mean cycle (search) times of the same search; "
        "the paper's columns are its Table I (SVM planner 0.0582 s).",
        "",
        "## Paper search: every admissible candidate time-scaled (as the paper's heuristic perturbation)",
        "",
        *_time_table(rows, "paper"),
        "",
        "## Default search: time-scaled in rank order up to the first feasible candidate (same choice)",
        "",
        *_time_table(rows, "default"),
        "",
        f"## Closed-loop outcome ({h81['episodes']} held-out episodes, default search)",
        "",
        "| planner | episodes | success | collision | same outcome as heuristic-81 | widenings / replan "
        "| fallbacks / replan |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in (h81, svm):
        lines.append(f"| {r['planner']} | {r['episodes']} | {r['success_rate']:.3f} | {r['collision_rate']:.3f} | "
                     f"{r['same_outcome_as_h81']:.3f} | {r['widenings_per_replan']:.3f} | "
                     f"{r['fallbacks_per_replan']:.3f} |")
    gap = 100.0 * (svm["success_rate"] - h81["success_rate"])
    same_other = [r["same_outcome_other_search"] for r in rows if not math.isnan(r["same_outcome_other_search"])]
    lines += ["", f"SVM minus heuristic-81 success: {gap:+.1f} points. Each planner's two searches gave the same "
              f"outcome on {100 * min(same_other):.1f} % of the timing episodes at least (the choice is the same "
              "by construction; the solver's round-off differs)."]
    hp = row.get(("heuristic-81", "paper"))
    if hp is not None and "floor_search_mean_ms" in hp:
        floor = hp["floor_search_mean_ms"]
        lines += ["", f"Floor of the search stage (paper search): heuristic-81's replan situations searched with lane "
                  f"keeping only (no overtaking candidate, timed outside `predict`) take {floor:.3f} ms, so no subset "
                  f"selection can save more than {100 * (1 - floor / hp['search_mean_ms']):.1f} % of the search stage."]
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
    ap.add_argument("--episodes", type=int, default=200, help="closed-loop outcome episodes (heuristic-81 and SVM)")
    ap.add_argument("--timing-episodes", type=int, default=20,
                    help="the first K episodes also run every planner in both searches, for the times")
    ap.add_argument("--seed", type=int, default=0, help="episode i uses env seed BASE + seed + i (BASE: the split's)")
    ap.add_argument("--split", choices=sorted(SPLITS), default=DEFAULT_SPLIT,
                    help=f"evaluation seeds: tuning = {SPLITS['tuning']}+, test = {SPLITS['test']}+ "
                         f"(default: {DEFAULT_SPLIT})")
    ap.add_argument("--workers", type=int, default=1, help="processes; each runs every planner on its episodes")
    ap.add_argument("--model", default=None, help="selector model (default: the shipped one)")
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA, help="selector data set for the class agreement")
    ap.add_argument("--out", type=Path, default=Path("results"))
    args = ap.parse_args(argv)
    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    if not 1 <= args.timing_episodes <= args.episodes:
        raise ValueError(f"--timing-episodes must be in [1, --episodes = {args.episodes}], got {args.timing_episodes}")
    command = "python -m benchmarks.table1 " + " ".join(sys.argv[1:] if argv is None else argv)
    start = time.perf_counter()
    results = run_table(args.episodes, args.timing_episodes, args.seed, args.workers, args.model, split=args.split)
    rows = summarise(results)
    agreement = class_agreement(args.data, args.model)
    write_outputs(rows, results, agreement, args.out, command, time.perf_counter() - start, args.episodes,
                  args.timing_episodes)
    print((args.out / "table1.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
