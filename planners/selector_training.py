"""Data set and training of the learned primitive selector (paper sections III-B, III-C).

Generate (M scenarios, default the paper's 680)::

    ./run.sh bench-cli svm-dataset --scenarios 680 --seed 0 --out results/svm/dataset.parquet

Train (grid search on the training split, report on the held-out split, ship the model)::

    ./run.sh bench-cli svm-train --data results/svm/dataset.parquet \
        --model planners/data/svm_selector.npz --report results/svm/report.md

Report only, no refit (the saved model beside the trivial baselines, a section of the report)::

    ./run.sh bench-cli svm-train --data results/svm/dataset.parquet \
        --model planners/data/svm_selector.npz --report results/svm/report.md --evaluate-only

(``python -m planners.selector_training [train]`` is the same; ``python -m benchmarks.svm_dataset``
still works.) The model is saved as plain arrays (``.npz``, :meth:`planners.selector.SvmPrimitiveSelector.save`).

Sampling. Scenario ``i`` (i = 0 .. M-1) is ``env.reset(seed=seed + i)`` of the variant
``ENV_IDS[i % 4]`` (overtake, slowdown, dense, two-way), so every (variant, seed) pair appears
once and all seeds stay below the harness's ``TRAINING_SEED_LIMIT`` (evaluation episodes use
seeds >= 10 000). The exhaustive heuristic planner (``HeuristicPerturbationPlanner``, all N
candidates through the VO) drives the episode; every ``stride``-th replan (replan 0 is the reset
state) whose decision depends on overtake feasibility (:func:`planners.search.overtake_wanted`: a
same-direction front vehicle detected, or a running pass not yet past the overtaken vehicle; in
the other replans the planner keeps its lane whatever the selector says and time-scales no
overtaking candidate) is one row: the observation the planner saw and its candidate evaluation
in the planner's own situation (home lane and running-overtake flag of the automaton, i.e.
exactly what the selector is asked at that replan, mid-manoeuvre states included). Up to ``max_states`` rows per
scenario. Labels: class of ``best_overtake`` (admissible by the VO rule, s_res closest to 1, ties
to the lowest index, and its time scaling (eqs. 8-15) feasible with a collision-free plan), or the
extra ``none`` label c when no overtaking candidate is feasible; the planner widens a predicted
``none`` from the runner-up class like any other prediction (see :mod:`planners.selector`).

Per-candidate columns: ``s<j>`` (s_res), ``ts<j>`` (time scaling: 1 feasible, 0 infeasible, -1
not run) and ``ok<j>`` (VO-admissible and not known time-infeasible). The rollout planner uses the
default search, which time-scales admissible candidates in rank order up to the first feasible
one (the same optimum as time-scaling all of them, tested in tests/test_policy.py); candidates
ranked after the optimum are therefore not time-scaled and count as feasible when labels for
another class width are recomputed (the report gives the measured infeasible fraction of the
time-scaled ones).

Split. Whole scenarios (by seed) go to the held-out test split: a seeded permutation of the M
scenario indices, ``test_fraction`` of them; no seed is in both splits, and the grid search's
cross-validation folds are grouped by scenario too.

Every row also has the N per-candidate s_res and feasibility columns, so labels for another class
width m are recomputed from the data (``train --m``) without re-simulating.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import multiprocessing as mp
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[1]
ENV_IDS = ("overtake-v0", "overtake-slowdown-v0", "overtake-dense-v0", "overtake-twoway-v0")
TRAINING_SEED_LIMIT = 10_000  # = benchmarks.runner.TRAINING_SEED_LIMIT (evaluation seeds are above)
DEFAULT_DATA = REPO_ROOT / "results" / "svm" / "dataset.parquet"
DEFAULT_REPORT = REPO_ROOT / "results" / "svm" / "report.md"
DEFAULT_CONFIGS = (("paper", 10), ("paper", 5), ("paper+lane", 10), ("lanes", 10), ("lanes", 5), ("lanes+a0", 10))
"""(feature set, m) fitted by ``train``; ("paper", 10) is the paper's baseline row."""
SCORE_TOLERANCE = 0.05
"""|s_res - s_res*| within which a searched candidate counts as equivalent to the exhaustive optimum."""


def _version() -> str:
    import overtake_env

    return str(overtake_env.__version__)


def planner_revision() -> str:
    """git commit of the working tree (``+dirty`` if planners/ or overtake_env/ differ from it): the
    labels depend on the planner's code, so the data set and model record which one made them."""
    import subprocess

    try:
        head = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], cwd=REPO_ROOT, capture_output=True,
                              text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "planners", "overtake_env"], cwd=REPO_ROOT,
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")


# --------------------------------------------------------------------------------------------
# Generation
# --------------------------------------------------------------------------------------------


def scenario_table(scenarios: int, seed: int) -> list[tuple[int, int, str]]:
    """(scenario index, env seed, env id) of the M scenarios; seeds must stay below TRAINING_SEED_LIMIT."""
    if isinstance(scenarios, bool) or not isinstance(scenarios, int) or scenarios < 1:
        raise ValueError(f"scenarios must be an integer >= 1, got {scenarios!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    if seed + scenarios > TRAINING_SEED_LIMIT:
        raise ValueError(f"seed + scenarios = {seed + scenarios} exceeds {TRAINING_SEED_LIMIT}: "
                         "those seeds are reserved for evaluation episodes")
    return [(i, seed + i, ENV_IDS[i % len(ENV_IDS)]) for i in range(scenarios)]


def split_scenarios(n: int, seed: int, test_fraction: float) -> np.ndarray:
    """Boolean mask (n,) of the held-out test scenarios: a seeded permutation, round(n * fraction) of them."""
    if not 0.0 < test_fraction < 1.0:
        raise ValueError(f"test_fraction must be in (0, 1), got {test_fraction}")
    n_test = max(1, int(round(n * test_fraction)))
    order = np.random.default_rng([seed, 68_0]).permutation(n)
    test = np.zeros(n, dtype=bool)
    test[order[:n_test]] = True
    return test


def _recording_planner(env: Any) -> Any:
    """The exhaustive planner whose rollouts label the data set (its ``last_search`` is each replan's search)."""
    from planners import HeuristicPerturbationPlanner

    return HeuristicPerturbationPlanner(env)


def _recorded(planner: Any) -> tuple:
    """(evaluation, home lane, running overtake, a0, decision depends on feasibility) of the last replan."""
    from planners.search import overtake_wanted

    ctx, ev = planner.last_search
    return ev, ctx.home_lane, ctx.running_overtake, ctx.last_acceleration, overtake_wanted(ctx, ev.front)


def _row(planner: Any, obs: np.ndarray, scenario: int, seed: int, env_id: str, step: int, replan: int) -> dict:
    from planners.primitives import OVERTAKE
    from planners.selector import family_context, overtake_feasible

    ev, home_lane, running, a0, _ = _recorded(planner)
    d = planner.layout.decode(obs)
    v_front = float(d.velocity[d.present][ev.front]) if ev.front is not None else float("nan")
    s_over = ev.s_res[1:]
    if not np.all(ev.family.kind[1:] == OVERTAKE):
        raise RuntimeError("candidate family layout changed: expected lane keeping at 0, then P*Q overtaking")
    time_status = ev.time_feasible[1:]  # 1 / 0 time scaling feasible or not, -1 not time-scaled
    ok = overtake_feasible(s_over, ev.nominal_speed, v_front, planner.config, running) & (time_status != 0)
    dist = np.where(ok & ~np.isnan(s_over), np.abs(s_over - 1.0), np.inf)
    best = int(np.argmin(dist)) if np.isfinite(dist).any() else -1
    if best != (-1 if ev.best_overtake is None else ev.best_overtake - 1):
        raise RuntimeError(f"feasibility rule disagrees with the planner (scenario {scenario}, step {step}): "
                           f"{best} vs {ev.best_overtake}; planners.selector.overtake_feasible needs updating")
    row = {"scenario": scenario, "seed": seed, "env_id": env_id, "step": step, "replan": replan,
           "state": str(planner.broker.state), "running_overtake": bool(running), "home_lane": int(home_lane),
           "pass_lane": int(getattr(ev, "pass_lane", -1)),
           "ego_lateral": d.ego_lateral, "ego_heading": d.ego_heading,
           "nominal_speed": float(ev.nominal_speed), "front_speed": v_front, "s_lk": float(ev.s_res[0]),
           "a0": a0,  # the ego acceleration the time scaling started from (eq. 13), last commanded
           "best": best}
    feats = planner.layout.paper_features(obs).astype(float)
    row.update({f"f{k}": float(v) for k, v in enumerate(feats)})
    row.update({f"ctx{k}": float(v) for k, v in enumerate(family_context(ev.family))})
    row.update({f"s{j}": float(v) for j, v in enumerate(s_over)})
    row.update({f"ok{j}": bool(v) for j, v in enumerate(ok)})
    row.update({f"ts{j}": int(v) for j, v in enumerate(time_status)})
    return row


_WORKER: dict[str, Any] = {}


def rollout_rows(scenario: int, seed: int, env_id: str, stride: int, max_states: int) -> tuple[list[dict], dict]:
    """Rows of one scenario: every ``stride``-th replan of the heuristic planner's episode (III-B data)."""
    import gymnasium as gym

    import overtake_env  # noqa: F401 (registers the ids)

    if env_id not in _WORKER:
        env = gym.make(env_id)
        _WORKER[env_id] = (env, _recording_planner(env))
    env, planner = _WORKER[env_id]
    obs, info = env.reset(seed=seed)
    planner.reset()
    rows: list[dict] = []
    step = replan = 0
    while True:
        action, _ = planner.predict(obs)
        if planner.last_info["replanned"]:
            if replan % stride == 0 and len(rows) < max_states and _recorded(planner)[-1]:
                rows.append(_row(planner, obs, scenario, seed, env_id, step, replan))
            replan += 1
        obs, _, terminated, truncated, info = env.step(action)
        step += 1
        if terminated or truncated:
            break
    episode = {"scenario": scenario, "seed": seed, "env_id": env_id, "success": bool(info["is_success"]),
               "crashed": bool(info["crashed"]), "steps": step}
    return rows, episode


def _rollout_star(args: tuple) -> tuple[list[dict], dict]:
    return rollout_rows(*args)


def generate_dataset(scenarios: int = 680, seed: int = 0, stride: int = 3, max_states: int = 40,
                     test_fraction: float = 0.2, m: int = 10, workers: int = 1, progress: bool = True
                     ) -> tuple[Any, list[dict]]:
    """The labelled data set (pandas DataFrame, one row per sampled replan) and per-episode outcomes;
    deterministic for a seed."""
    import pandas as pd

    from planners.config import PlannerConfig
    from planners.selector import ClassLayout, optimal_labels

    if isinstance(stride, bool) or not isinstance(stride, int) or stride < 1:
        raise ValueError(f"stride must be an integer >= 1, got {stride!r}")
    if isinstance(max_states, bool) or not isinstance(max_states, int) or max_states < 1:
        raise ValueError(f"max_states must be an integer >= 1, got {max_states!r}")
    table = scenario_table(scenarios, seed)
    test = split_scenarios(scenarios, seed, test_fraction)
    jobs = [(i, s, e, stride, max_states) for i, s, e in table]
    rows: list[dict] = []
    episodes: list[dict] = []
    start = time.perf_counter()
    pool = mp.get_context("spawn").Pool(workers) if workers > 1 else None
    try:
        results = pool.imap(_rollout_star, jobs, chunksize=4) if pool else map(_rollout_star, jobs)
        for k, (r, ep) in enumerate(results):  # ordered: same rows for any worker count
            rows.extend(r)
            episodes.append(ep)
            if progress and (k + 1) % 20 == 0:
                print(
                    f"[selector_training] {k + 1}/{scenarios} scenarios, {len(rows)} rows, "
                    f"{time.perf_counter() - start:.0f} s",
                    file=sys.stderr,
                    flush=True,
                )
    finally:
        if pool:
            pool.close()
            pool.join()
    df = pd.DataFrame(rows)
    primitives = PlannerConfig().primitives
    layout = ClassLayout.for_primitives(primitives, m)
    s = df[[f"s{j}" for j in range(layout.n_overtaking)]].to_numpy()
    ok = df[[f"ok{j}" for j in range(layout.n_overtaking)]].to_numpy()
    df["label"] = optimal_labels(s, ok, layout)
    df["split"] = np.where(test[df["scenario"].to_numpy()], "test", "train")
    n_obs = sum(c.startswith("f") and c[1:].isdigit() for c in df.columns)
    for key, value in {**layout.to_dict(), "n": (n_obs - 1) // 4, "version": _version()}.items():
        df[key] = value
    return df, episodes


def data_hash(df: Any) -> str:
    """sha256 (16 hex) of the content that training uses (features, per-candidate columns, seeds),
    file-format independent."""
    cols = [c for c in df.columns if c[0] in "fcso" and c[1:].isdigit() or c.startswith("ctx")] + ["seed", "split"]
    h = hashlib.sha256()
    for c in sorted(cols):
        h.update(c.encode())
        h.update(np.ascontiguousarray(df[c].to_numpy().astype(str if c == "split" else float)).tobytes())
    return h.hexdigest()[:16]


def write_dataset(df: Any, out: Path) -> None:
    """Parquet (``.parquet``) or CSV (otherwise)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix == ".parquet":
        df.to_parquet(out, index=False)
    else:
        df.to_csv(out, index=False)


def read_dataset(path: Path) -> Any:
    """Inverse of :func:`write_dataset`."""
    import pandas as pd

    path = Path(path)
    return pd.read_parquet(path) if path.suffix == ".parquet" else pd.read_csv(path)


def main_generate(argv: Sequence[str] | None = None) -> int:
    """CLI: generate the data set (``overtake-bench svm-dataset``)."""
    ap = argparse.ArgumentParser(prog="python -m planners.selector_training", description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", type=int, default=680, help="M scenarios (paper: 680)")
    ap.add_argument("--seed", type=int, default=0, help="first env seed; scenario i uses seed + i")
    ap.add_argument("--stride", type=int, default=3, help="record every stride-th replan of the rollout")
    ap.add_argument("--max-states", type=int, default=40, help="at most this many rows per scenario")
    ap.add_argument("--test-fraction", type=float, default=0.2)
    ap.add_argument("--m", type=int, default=10, help="class width for the stored label column")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=DEFAULT_DATA)
    args = ap.parse_args(argv)
    start = time.perf_counter()
    revision = planner_revision()
    df, episodes = generate_dataset(
        args.scenarios, args.seed, args.stride, args.max_states, args.test_fraction, args.m, args.workers
    )
    write_dataset(df, args.out)
    meta = {
        "command": "python -m planners.selector_training " + " ".join(sys.argv[1:] if argv is None else argv),
        "scenarios": args.scenarios,
        "seed": args.seed,
        "stride": args.stride,
        "max_states": args.max_states,
        "test_fraction": args.test_fraction,
        "rows": len(df),
        "data_hash": data_hash(df),
        "version": _version(),
        "planner_revision": revision,
        "seconds": round(time.perf_counter() - start, 1),
        "heuristic_success_rate": float(np.mean([e["success"] for e in episodes])),
        "label_counts": {str(k): int(v) for k, v in df["label"].value_counts().sort_index().items()},
    }
    args.out.with_suffix(".json").write_text(json.dumps(meta, indent=2) + "\n")
    print(json.dumps(meta, indent=2))
    return 0


# --------------------------------------------------------------------------------------------
# Training and evaluation
# --------------------------------------------------------------------------------------------


def design(df: Any, feature_set: str, n: int) -> np.ndarray:
    """Classifier inputs of every row for ``feature_set`` (same function as the planner's selector)."""
    from planners.selector import selector_features

    paper = df[[f"f{k}" for k in range(4 * n + 1)]].to_numpy(dtype=float)
    ctx = df[[f"ctx{k}" for k in range(3)]].to_numpy(dtype=float)
    a0 = df["a0"].to_numpy(dtype=float) if "a0" in df else None
    return selector_features(paper, ctx, feature_set, _max_distance(), a0)


def candidate_table(df: Any, layout: Any) -> tuple[np.ndarray, np.ndarray]:
    """Per-candidate s_res (M, N) and feasibility (M, N)."""
    s = df[[f"s{j}" for j in range(layout.n_overtaking)]].to_numpy(dtype=float)
    ok = df[[f"ok{j}" for j in range(layout.n_overtaking)]].to_numpy(dtype=bool)
    return s, ok


def searched_outcome(s: np.ndarray, ok: np.ndarray, tiers: list[np.ndarray]) -> tuple[int, int]:
    """(chosen overtaking index or -1, widening level used) of the widening search over ``tiers`` (III-C)."""
    from planners.selector import _best_index

    for level, family_idx in enumerate(tiers):
        j = family_idx - 1
        best = int(_best_index(s[j][None], ok[j][None])[0])
        if best >= 0:
            return int(j[best]), level
    return -1, len(tiers) - 1


def class_equivalence(s: np.ndarray, ok: np.ndarray, y: np.ndarray, opt: np.ndarray, layout: Any) -> np.ndarray:
    """(M, c): whether searching class k alone finds a feasible candidate within ``SCORE_TOLERANCE``
    of the exhaustive optimum ``opt`` (every class is, for a row labelled ``none``: any subset then
    gives the same lane-keeping outcome)."""
    from planners.selector import _best_index

    eq = np.zeros((len(s), layout.c), dtype=bool)
    for k in range(layout.c):
        j = layout.members(k)
        best = _best_index(s[:, j], ok[:, j])
        value = np.take_along_axis(s[:, j], np.maximum(best, 0)[:, None], 1)[:, 0]
        with np.errstate(invalid="ignore"):
            eq[:, k] = (best >= 0) & (np.abs(value - opt) <= SCORE_TOLERANCE)
    eq[y == layout.none_label] = True
    return eq


def balanced_accuracy(y: np.ndarray, pred: np.ndarray) -> float:
    """Mean over the true labels present of the fraction predicted right (sklearn's ``balanced_accuracy_score``)."""
    labels = np.unique(y)
    return float(np.mean([np.mean(pred[y == label] == label) for label in labels])) if len(labels) else float("nan")


def baseline_scores(
    y: np.ndarray, pred: np.ndarray, nontrivial: np.ndarray, majority: int, none_label: int
) -> dict[str, float]:
    """The model's top-1 beside the trivial predictors (issue 18): the training split's majority class
    and always lane keeping (``none``), on all rows, balanced over labels and on the non-trivial rows
    (those where not every class is equivalent, :func:`class_equivalence`)."""

    def top1(p: np.ndarray, rows: np.ndarray) -> float:
        return float(np.mean(p[rows] == y[rows])) if rows.any() else float("nan")

    every = np.ones(len(y), dtype=bool)
    out = {
        "majority_label": int(majority),
        "nontrivial_rows": float(np.mean(nontrivial)) if len(y) else float("nan"),
        "balanced_top1": balanced_accuracy(y, pred),
    }
    for name, p in (
        ("model", pred),
        ("majority", np.full(len(y), majority)),
        ("lane_keeping", np.full(len(y), none_label)),
    ):
        prefix = "" if name == "model" else f"{name}_"
        if name != "model":
            out[f"{prefix}top1"] = top1(p, every)
            out[f"{prefix}balanced_top1"] = balanced_accuracy(y, p)
        out[f"{prefix}nontrivial_top1"] = top1(p, nontrivial)
    return out


def majority_label(train: Any, layout: Any) -> int:
    """The most frequent exhaustive label of the training rows (the majority-class baseline's prediction)."""
    from planners.selector import optimal_labels

    return int(np.bincount(optimal_labels(*candidate_table(train, layout), layout)).argmax())


def split_rows(df: Any) -> tuple[Any, Any]:
    """(training rows, held-out test rows) of a data set; ``RuntimeError`` if a scenario seed is in both."""
    train, test = df[df["split"] == "train"], df[df["split"] == "test"]
    if set(train["seed"]) & set(test["seed"]):
        raise RuntimeError("train and test splits share scenario seeds")
    return train, test


def evaluate_selector(selector: Any, df: Any, majority: int | None = None) -> dict[str, float]:
    """Test metrics: top-1, top-3, equivalence of the predicted class and of the widened search, widening
    cost (III-B/C), and the trivial baselines (:func:`baseline_scores`; ``majority``: the training
    split's most frequent label, by default that of ``df`` itself)."""
    from planners.selector import _best_index, optimal_labels

    layout = selector.layout
    x = design(df, selector.feature_set, int(df["n"].iloc[0]))
    s, ok = candidate_table(df, layout)
    y = optimal_labels(s, ok, layout)
    ranking = selector.model.ranking(x)
    pred = ranking[:, 0]
    opt = np.where(
        y == layout.none_label, np.nan, np.take_along_axis(s, np.maximum(df["best"].to_numpy(), 0)[:, None], 1)[:, 0]
    )
    in_class = np.zeros(len(df), dtype=bool)
    widened = np.zeros(len(df), dtype=bool)
    same_class = np.zeros(len(df), dtype=bool)
    searched = np.zeros(len(df))
    levels = np.zeros(len(df), dtype=int)
    for r in range(len(df)):  # per-scenario bookkeeping of the search (not the maths)
        tiers = selector.tiers_for(ranking[r])
        first = tiers[0] - 1
        b0 = int(_best_index(s[r, first][None], ok[r, first][None])[0])
        in_class[r] = (y[r] == layout.none_label) or (b0 >= 0 and abs(s[r, first[b0]] - opt[r]) <= SCORE_TOLERANCE)
        chosen, level = searched_outcome(s[r], ok[r], tiers)
        levels[r] = level
        searched[r] = len(tiers[level])
        widened[r] = (y[r] == layout.none_label and chosen < 0) or (
            chosen >= 0 and y[r] != layout.none_label and abs(s[r, chosen] - opt[r]) <= SCORE_TOLERANCE
        )
        same_class[r] = layout.class_of(chosen) == y[r]
    feasible = y != layout.none_label
    nontrivial = ~class_equivalence(s, ok, y, opt, layout).all(axis=1)
    if majority is None:
        majority = int(np.bincount(y).argmax()) if len(y) else layout.none_label
    return {
        **baseline_scores(y, pred, nontrivial, majority, layout.none_label),
        "rows": int(len(df)),
        "top1": float(np.mean(pred == y)),
        "top3": float(np.mean(np.any(ranking[:, :3] == y[:, None], axis=1))),
        "equivalence_class": float(np.mean(in_class)),
        "equivalence_class_feasible": float(np.mean(in_class[feasible])) if feasible.any() else float("nan"),
        "equivalence_widened": float(np.mean(widened)),
        "same_class_widened": float(np.mean(same_class)),
        "false_none": float(np.mean((pred == layout.none_label) & feasible)),
        "widened_rows": float(np.mean(levels > 0)),
        "mean_searched": float(np.mean(searched)),
        "feasible_rows": float(np.mean(feasible)),
    }


def fit_selector(
    df_train: Any, layout: Any, feature_set: str, n: int, grid: dict | None = None, folds: int = 5, n_jobs: int = 2
) -> tuple[Any, dict]:
    """GridSearchCV (grouped by scenario) of Pipeline(StandardScaler, SVC-RBF) on the training rows (III-B)."""
    from sklearn.model_selection import GridSearchCV, GroupKFold
    from sklearn.pipeline import Pipeline
    from sklearn.preprocessing import StandardScaler
    from sklearn.svm import SVC

    from planners.selector import RbfSvm, SvmPrimitiveSelector, optimal_labels

    x = design(df_train, feature_set, n)
    s, ok = candidate_table(df_train, layout)
    y = optimal_labels(s, ok, layout)
    grid = grid or {"svc__C": [0.3, 1.0, 3.0, 10.0, 30.0, 100.0], "svc__gamma": ["scale", 0.01, 0.02, 0.05, 0.15]}
    pipe = Pipeline([("scaler", StandardScaler()), ("svc", SVC(kernel="rbf"))])
    search = GridSearchCV(pipe, grid, cv=GroupKFold(n_splits=folds), n_jobs=n_jobs, scoring="accuracy")
    search.fit(x, y, groups=df_train["seed"].to_numpy())
    model = RbfSvm.from_sklearn(search.best_estimator_)
    info = {
        "best_params": {k: (v if isinstance(v, str) else float(v)) for k, v in search.best_params_.items()},
        "cv_accuracy": float(search.best_score_),
        "support_vectors": int(model.support_vectors.shape[0]),
    }
    return SvmPrimitiveSelector(model, layout, feature_set), info | {"pipeline": search.best_estimator_}


def _prediction_time(selector: Any, x: np.ndarray, repeats: int = 2000) -> float:
    """Median seconds of one selector classification (single feature vector, the planner's call)."""
    rows = x[np.arange(repeats) % len(x)]
    times = np.empty(repeats)
    for k in range(repeats):
        t = time.perf_counter()
        selector.model.ranking(rows[k][None])
        times[k] = time.perf_counter() - t
    return float(np.median(times))


def train_selector(
    data: Path = DEFAULT_DATA,
    model_out: Path | None = None,
    report: Path | None = DEFAULT_REPORT,
    configs: Sequence[tuple[str, int]] = DEFAULT_CONFIGS,
    ship: tuple[str, int] | None = None,
    n_jobs: int = 2,
    command: str = "",
) -> dict:
    """Fit each (feature set, m) config on the training split, evaluate on the test split, ship one (III-B).

    The shipped config is ``ship`` or, by default, the highest cross-validated accuracy on the
    training split (the test split is never used to choose).
    """
    import sklearn

    from planners.config import PlannerConfig
    from planners.selector import ClassLayout

    df = read_dataset(Path(data))
    n = int(df["n"].iloc[0])
    train, test = split_rows(df)
    primitives = PlannerConfig().primitives
    results = []
    for feature_set, m in configs:
        layout = ClassLayout.for_primitives(primitives, m)
        t0 = time.perf_counter()
        selector, info = fit_selector(train, layout, feature_set, n, n_jobs=n_jobs)
        fit_s = time.perf_counter() - t0
        majority = majority_label(train, layout)
        metrics = evaluate_selector(selector, test, majority)
        train_metrics = evaluate_selector(selector, train, majority)
        x_test = design(test, feature_set, n)
        sk_pred = info.pop("pipeline").predict(x_test)
        agree = float(np.mean(sk_pred == selector.model.predict(x_test)))
        results.append(
            {
                "feature_set": feature_set,
                "m": m,
                "c": layout.c,
                **info,
                "fit_seconds": round(fit_s, 1),
                "test": metrics,
                "train_top1": train_metrics["top1"],
                "numpy_sklearn_agreement": agree,
                "predict_seconds": _prediction_time(selector, x_test),
                "selector": selector,
            }
        )
        print(
            f"[selector_training] {feature_set} m={m}: cv {info['cv_accuracy']:.3f} test top1 {metrics['top1']:.3f} "
            f"eq {metrics['equivalence_class']:.3f} ({fit_s:.0f} s)",
            file=sys.stderr,
            flush=True,
        )
    chosen = next((r for r in results if (r["feature_set"], r["m"]) == tuple(ship)), None) if ship else None
    if chosen is None:
        chosen = max(results, key=lambda r: r["cv_accuracy"])
    extras = _shipped_extras(chosen, train, test, n)
    data_meta = Path(data).with_suffix(".json")
    revision = (
        json.loads(data_meta.read_text()).get("planner_revision", "unknown") if data_meta.is_file() else "unknown"
    )
    out = {
        "data": str(data),
        "data_hash": data_hash(df),
        "train_rows": int(len(train)),
        "test_rows": int(len(test)),
        "time_scaling": time_scaling_counts(df),
        "train_scenarios": int(train["seed"].nunique()),
        "test_scenarios": int(test["seed"].nunique()),
        "sklearn_version": sklearn.__version__,
        "version": _version(),
        "command": command,
        "planner_revision": revision,
        "results": [{k: v for k, v in r.items() if k != "selector"} for r in results],
        "shipped": {"feature_set": chosen["feature_set"], "m": chosen["m"]},
        **extras,
    }
    if model_out is not None:
        meta = {
            "n": n,
            "max_distance": _max_distance(),
            **_primitive_meta(primitives),
            "sklearn_version": sklearn.__version__,
            "data_hash": out["data_hash"],
            "train_rows": out["train_rows"],
            "test_rows": out["test_rows"],
            "train_scenarios": out["train_scenarios"],
            "test_scenarios": out["test_scenarios"],
            "best_params": chosen["best_params"],
            "cv_accuracy": chosen["cv_accuracy"],
            "test_scores": chosen["test"],
            "version": _version(),
            "planner_revision": revision,
            "command": command,
        }
        chosen["selector"].save(model_out, meta)
    if report is not None:
        _write_report(Path(report), out)
    return out


def time_scaling_counts(df: Any) -> dict[str, int]:
    """How many candidates the data set's rows time-scaled (eqs. 8-15) and how many of those were infeasible."""
    cols = [c for c in df.columns if c.startswith("ts") and c[2:].isdigit()]
    if not cols:
        return {"time_scaled": 0, "infeasible": 0}
    ts = df[cols].to_numpy()
    return {"time_scaled": int((ts >= 0).sum()), "infeasible": int((ts == 0).sum())}


def _shipped_extras(chosen: dict, train: Any, test: Any, n: int) -> dict:
    """Label counts, per-variant test scores and a learning curve (25 / 50 / 100 % of the training
    scenarios, the chosen C and gamma) of the shipped config."""
    from sklearn.pipeline import Pipeline
    from sklearn.preprocessing import StandardScaler
    from sklearn.svm import SVC

    from planners.selector import RbfSvm, SvmPrimitiveSelector, optimal_labels

    selector = chosen["selector"]
    layout = selector.layout
    counts = {}
    for name, part in (("train", train), ("test", test)):
        s, ok = candidate_table(part, layout)
        labels, k = np.unique(optimal_labels(s, ok, layout), return_counts=True)
        counts[name] = {("none" if int(a) == layout.none_label else str(int(a))): int(b)
                        for a, b in zip(labels, k, strict=True)}
    per_env = {env: evaluate_selector(selector, test[test["env_id"] == env]) for env in sorted(test["env_id"].unique())}
    seeds = np.random.default_rng(0).permutation(np.sort(train["seed"].unique()))
    params = {k.removeprefix("svc__"): v for k, v in chosen["best_params"].items()}
    curve = []
    for fraction in (0.25, 0.5, 1.0):
        part = train[train["seed"].isin(seeds[: max(1, int(round(fraction * len(seeds))))])]
        s, ok = candidate_table(part, layout)
        pipe = Pipeline([("scaler", StandardScaler()), ("svc", SVC(kernel="rbf", **params))])
        pipe.fit(design(part, selector.feature_set, n), optimal_labels(s, ok, layout))
        fitted = SvmPrimitiveSelector(RbfSvm.from_sklearn(pipe), layout, selector.feature_set)
        curve.append(
            {
                "fraction": fraction,
                "scenarios": int(part["seed"].nunique()),
                "rows": int(len(part)),
                "test": evaluate_selector(fitted, test),
            }
        )
    return {"label_counts": counts, "per_env": per_env, "learning_curve": curve}


def _max_distance() -> float:
    from overtake_env.env import OvertakeEnv

    return float(OvertakeEnv.default_config()["observation"]["max_distance"])


def _primitive_meta(primitives: Any) -> dict:
    return {
        "lateral_span": float(primitives.lateral_span),
        "lane_change_length_range": [float(v) for v in primitives.lane_change_length_range],
    }


def _write_report(path: Path, out: dict) -> None:
    lines = [
        "# Learned primitive selector (paper III-B/C): training report",
        "",
        f"Command: `{out['command']}`  ",
        f"Data: `{out['data']}` (hash {out['data_hash']}), {out['train_rows']} train rows from "
        f"{out['train_scenarios']} scenarios, {out['test_rows']} test rows from {out['test_scenarios']} held-out "
        f"scenarios (split by seed). overtake-env {out['version']}, scikit-learn {out['sklearn_version']}; "
        f"labels made by the planner at revision {out['planner_revision']}. Time scaling in the labels: "
        f"{out['time_scaling']['time_scaled']} admissible candidates time-scaled, "
        f"{out['time_scaling']['infeasible']} of them infeasible (those are excluded from the optimum).",
        "",
        "Metrics on the held-out test rows. top-1 / top-3: predicted label (c overtaking classes + `none`) "
        "equals / ranks within the first 3 the exhaustive label. eq(class): the predicted class alone "
        f"(no widening) holds a feasible candidate within {SCORE_TOLERANCE} of the exhaustive optimum s_res, "
        "or the truth is `none` (then every subset gives the same lane-keeping outcome); eq(class|feasible): "
        "the same over rows where an overtake is feasible. eq(widened): the same after the planner's "
        "widening (class -> neighbours -> all; after a `none` prediction the same from the runner-up class). "
        "false none: "
        "`none` predicted while an overtake was feasible (a missed overtake this replan). "
        "widened: rows that needed at least one widening; searched: mean overtaking candidates "
        "searched (N = 80 for the heuristic).",
        "",
        "Feature sets (`planners.selector`): `paper` = the paper's 4n+1 vector (x_i, y_i, d_i, V_0, V_i; slots "
        "sorted by distance); `paper+lane` = that plus the ego's offset from the home lane, the passing side and "
        "the course, read from the candidate family; `lanes` = the same information re-sorted by lane: nearest "
        "vehicle ahead/behind in the home lane and in the passing lane (+ second ahead there), gap and speed "
        "relative to the ego, V_0 and the context (14 values); `lanes+a0` = `lanes` plus the ego's last commanded "
        "acceleration, where the time scaling starts (eq. 13). Classes: m adjacent candidates (m = Q = 10: one "
        "lateral offset of the pass leg with all 10 lane-change lengths, c = 8; m = 5: c = 16) + `none`.",
        "",
        "| features | m | c | C | gamma | SVs | cv acc | train top-1 | test top-1 | top-3 | eq(class) | "
        "eq(class\\|feasible) | eq(widened) | false none | widened | searched | predict [us] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in out["results"]:
        t = r["test"]
        lines.append(
            f"| {r['feature_set']} | {r['m']} | {r['c']} | {r['best_params']['svc__C']:g} | "
            f"{r['best_params']['svc__gamma']} | {r['support_vectors']} | {r['cv_accuracy']:.3f} | "
            f"{r['train_top1']:.3f} | {t['top1']:.3f} | {t['top3']:.3f} | "
            f"{t['equivalence_class']:.3f} | {t['equivalence_class_feasible']:.3f} | {t['equivalence_widened']:.3f} | "
            f"{t['false_none']:.3f} | {t['widened_rows']:.3f} | {t['mean_searched']:.1f} | "
            f"{1e6 * r['predict_seconds']:.0f} |"
        )
    lines += [
        "",
        "Beside the trivial predictors (test rows): the training split's majority label and always lane "
        "keeping (`none`); balanced = mean over the true labels of the fraction predicted right; non-trivial = "
        "the rows where not every class holds a candidate equivalent to the optimum (a `none` row is trivial: "
        "every subset gives the same lane keeping).",
        "",
        "| features | m | non-trivial rows | top-1 | balanced | top-1 non-trivial | majority label | majority top-1 | "
        "balanced | non-trivial | lane keeping top-1 | balanced | non-trivial |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in out["results"]:
        t = r["test"]
        lines.append(
            f"| {r['feature_set']} | {r['m']} | {t['nontrivial_rows']:.3f} | {t['top1']:.3f} | "
            f"{t['balanced_top1']:.3f} | "
            f"{t['nontrivial_top1']:.3f} | {t['majority_label']} | {t['majority_top1']:.3f} | "
            f"{t['majority_balanced_top1']:.3f} | {t['majority_nontrivial_top1']:.3f} | {t['lane_keeping_top1']:.3f} | "
            f"{t['lane_keeping_balanced_top1']:.3f} | {t['lane_keeping_nontrivial_top1']:.3f} |"
        )
    lines += [
        "",
        f"Shipped: features `{out['shipped']['feature_set']}`, m = {out['shipped']['m']} "
        "(highest cross-validated accuracy on the training split; the test split was not used to choose). "
        "The paper-feature rows are the paper's baseline (paper: 72.5 % top-1 with libSVM on 680 scenarios).",
        "",
        f"Labels (train): {out['label_counts']['train']}; (test): {out['label_counts']['test']}.",
        "",
        "Shipped model per variant (test rows):",
        "",
        "| env | rows | top-1 | eq(class) | eq(widened) | widened | searched |",
        "|---|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {env} | {t['rows']} | {t['top1']:.3f} | {t['equivalence_class']:.3f} | {t['equivalence_widened']:.3f} | "
        f"{t['widened_rows']:.3f} | {t['mean_searched']:.1f} |"
        for env, t in out["per_env"].items()
    ]
    lines += [
        "",
        "Learning curve of the shipped config (same C, gamma; a random subset of the training scenarios):",
        "",
        "| training scenarios | rows | test top-1 | eq(class) | eq(widened) |",
        "|---|---|---|---|---|",
    ]
    lines += [
        f"| {c['scenarios']} | {c['rows']} | {c['test']['top1']:.3f} | {c['test']['equivalence_class']:.3f} | "
        f"{c['test']['equivalence_widened']:.3f} |"
        for c in out["learning_curve"]
    ]
    lines += [
        "",
        "numpy inference vs sklearn `predict` agreement on the test rows: "
        + ", ".join(f"{r['feature_set']}/m={r['m']}: {r['numpy_sklearn_agreement']:.4f}" for r in out["results"]),
        "",
    ]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines))


BASELINES_HEADING = "## Shipped model beside the trivial baselines"
"""Heading of the report section that ``svm-train --evaluate-only`` writes (and replaces when it is there)."""


def evaluate_shipped(data: Path = DEFAULT_DATA, model: Path | None = None) -> dict:
    """The saved model's metrics (:func:`evaluate_selector`, with the trivial baselines) on the data set's
    held-out test rows and its training rows, majority label from the training split; nothing is refitted.
    ``ValueError`` if the model was trained on another data set (its metadata's data hash differs)."""
    from planners.config import PlannerConfig
    from planners.selector import DEFAULT_MODEL_PATH, SvmPrimitiveSelector

    model = Path(DEFAULT_MODEL_PATH if model is None else model)
    df = read_dataset(Path(data))
    digest = data_hash(df)
    selector = SvmPrimitiveSelector.load(model, primitives=PlannerConfig().primitives,
                                         observed_vehicles=int(df["n"].iloc[0]), max_distance=_max_distance())
    trained_on = selector.metadata.get("data_hash")
    if trained_on is not None and trained_on != digest:
        raise ValueError(f"model {model} was trained on data hash {trained_on}, {data} has {digest}: "
                         "its test split would not be held out")
    train, test = split_rows(df)
    majority = majority_label(train, selector.layout)
    return {
        "data": str(data),
        "data_hash": digest,
        "model": str(model),
        "feature_set": selector.feature_set,
        "m": selector.layout.m,
        "none_label": selector.layout.none_label,
        "recorded_test_top1": selector.metadata.get("test_scores", {}).get("top1"),
        "test": evaluate_selector(selector, test, majority),
        "train": evaluate_selector(selector, train, majority),
    }


def baselines_section(result: dict, command: str) -> str:
    """Markdown section (:data:`BASELINES_HEADING`): the model's top-1 beside the majority-class and
    always-lane-keeping predictors on the test and training rows (:func:`evaluate_shipped`)."""
    recorded = result["recorded_test_top1"]
    check = "" if recorded is None else (
        f" The model's test top-1 equals the {recorded:.3f} recorded in its metadata at training."
        if abs(recorded - result["test"]["top1"]) < 1e-12 else
        f" WARNING: the model's test top-1 differs from the {recorded:.4f} recorded in its metadata at training.")
    label = {result["none_label"]: "`none`"}
    lines = [
        BASELINES_HEADING,
        "",
        f"Command: `{command}` (no refit: the saved model `{result['model']}`, features `{result['feature_set']}`, "
        f"m = {result['m']}, evaluated with `evaluate_selector` on `{result['data']}`, hash {result['data_hash']}).  ",
        "top-1: the predicted label equals the exhaustive one; balanced: the mean over the true labels of the "
        "fraction predicted right; non-trivial: the rows where not every class holds a candidate equivalent to "
        "the optimum (a `none` row is trivial). Majority class: the training split's most frequent label, "
        "predicted for every row; lane keeping: `none` predicted for every row." + check,
        "",
        "| rows | predictor | top-1 | balanced | top-1 non-trivial |",
        "|---|---|---|---|---|",
    ]
    for split in ("test", "train"):
        t = result[split]
        rows = f"{split} ({t['rows']}, {round(t['nontrivial_rows'] * t['rows'])} non-trivial)"
        majority = label.get(t["majority_label"], f"class {t['majority_label']}")
        for name, prefix in (("model", ""), (f"majority ({majority})", "majority_"), ("lane keeping", "lane_keeping_")):
            top1 = t["top1"] if not prefix else t[f"{prefix}top1"]
            lines.append(f"| {rows} | {name} | {top1:.3f} | {t[f'{prefix}balanced_top1']:.3f} | "
                         f"{t[f'{prefix}nontrivial_top1']:.3f} |")
    return "\n".join(lines) + "\n"


def replace_section(text: str, section: str) -> str:
    """``text`` with the markdown section that starts with ``section``'s heading line (up to the next
    ``## `` heading) replaced by ``section``, or with ``section`` appended when there is none."""
    heading = section.splitlines()[0]
    lines = text.splitlines()
    if heading not in lines:
        return text.rstrip("\n") + "\n\n" + section
    start = lines.index(heading)
    end = next((k for k in range(start + 1, len(lines)) if lines[k].startswith("## ")), len(lines))
    before = "\n".join(lines[:start]).rstrip("\n")
    after = "\n".join(lines[end:])
    return (before + "\n\n" if before else "") + section + ("\n" + after + "\n" if after else "")


def write_baselines_report(data: Path, model: Path | None, report: Path, command: str) -> dict:
    """Evaluate the saved model without refitting (:func:`evaluate_shipped`) and write its baselines
    section into ``report``, keeping the rest of the report; returns the evaluation."""
    result = evaluate_shipped(data, model)
    report = Path(report)
    text = report.read_text() if report.is_file() else ""
    report.parent.mkdir(parents=True, exist_ok=True)
    report.write_text(replace_section(text, baselines_section(result, command)))
    return result


def main_train(argv: Sequence[str] | None = None) -> int:
    """CLI: train, evaluate and ship the selector (``overtake-bench svm-train``)."""
    ap = argparse.ArgumentParser(prog="python -m planners.selector_training train")
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA)
    ap.add_argument(
        "--model",
        type=Path,
        default=None,
        help="write the shipped model here (.npz, e.g. planners/data/svm_selector.npz)",
    )
    ap.add_argument("--report", type=Path, default=DEFAULT_REPORT)
    ap.add_argument(
        "--configs",
        default=",".join(f"{f}:{m}" for f, m in DEFAULT_CONFIGS),
        help="comma-separated feature_set:m to fit",
    )
    ap.add_argument("--ship", default=None, help="feature_set:m to ship (default: best cross-validated accuracy)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument(
        "--evaluate-only",
        action="store_true",
        help="refit nothing: evaluate the saved --model (default the shipped one) against the trivial baselines "
        "and write that section into --report, keeping the rest of it",
    )
    args = ap.parse_args(argv)
    command = "python -m planners.selector_training train " + " ".join(sys.argv[2:] if argv is None else argv)
    if args.evaluate_only:
        if args.ship is not None or args.configs != ap.get_default("configs"):
            ap.error("--evaluate-only refits nothing: --configs and --ship do not apply")
        result = write_baselines_report(args.data, args.model, args.report, command)
        print(json.dumps(result, indent=2))
        return 0
    configs = [(c.split(":")[0], int(c.split(":")[1])) for c in args.configs.split(",")]
    ship = None if args.ship is None else (args.ship.split(":")[0], int(args.ship.split(":")[1]))
    out = train_selector(args.data, args.model, args.report, configs, ship, args.jobs, command)
    print(json.dumps(out, indent=2, default=str))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m planners.selector_training [generate options]`` or ``... train [train options]``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "train":
        return main_train(argv[1:])
    if argv and argv[0] == "generate":
        argv = argv[1:]
    return main_generate(argv)


if __name__ == "__main__":
    raise SystemExit(main())
