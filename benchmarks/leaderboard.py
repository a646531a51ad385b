"""Leaderboard: aggregate per-episode rows per (policy, env) with 95 % confidence intervals,
rank the policies by nuPlan's closed-loop score, render the Markdown report and the figure.

Intervals (``confidence`` = 0.95 by default), each clipped to its metric's range
(:data:`METRIC_RANGES`):

* rates (the boolean metrics: success, collision, at-fault collision, comfortable, ...): Wilson
  score interval ``(p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)``;
* continuous metrics (score, its parts, times, speeds, comfort extremes, ...): mean with a
  percentile-bootstrap interval (:data:`BOOTSTRAP_RESAMPLES` resamples of the episodes from a
  fixed seed, so a report is reproducible), each mean over the episodes where the metric is
  defined (``time_to_complete_s`` over successful episodes only);
* ``min_ttc_s``: median with a percentile-bootstrap interval (it is inf for episodes where no
  vehicle ever closed in, which a mean cannot carry).

Trained policies (rows with a ``train_seed``): a row pools every training seed's episodes (each
seed's checkpoint ran the same evaluation seeds), so its ``n`` is training seeds x episodes. The
intervals treat those results as independent, i.e. they leave out the spread between training
runs; the report therefore also gives the per-seed breakdown and flags rows with fewer than
:data:`benchmarks.policies.MIN_TRAIN_SEEDS` training seeds.
"""

from __future__ import annotations

import functools
import math
import platform
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from benchmarks.metrics import BOOL_METRICS, COMFORT_BOUNDS, SCORE_WEIGHTS
from benchmarks.policies import MIN_TRAIN_SEEDS, TRAIN_STEPS, train_command, zero_shot_source
from benchmarks.results_io import KEY_FIELDS, ROW_FIELDS, TIMING_FIELDS, image_format, write_atomic
from benchmarks.runner import SPLITS, TRAINING_SEED_LIMIT, split_of_seed

RATE_METRICS = BOOL_METRICS
"""Boolean per-episode metrics, reported as rates with Wilson intervals."""
MEAN_METRICS = (
    "score", "progress_ratio", "speed_limit_compliance", "time_to_complete_s", "mean_speed_mps", "progress_m",
    "min_lon_acc_mps2", "max_lon_acc_mps2", "max_abs_lat_acc_mps2", "max_abs_yaw_acc_radps2",
    "max_abs_yaw_rate_radps", "max_abs_lon_jerk_mps3", "max_abs_jerk_mps3", "planning_time_median_s",
    "planning_time_p99_s", "fallbacks", "return", "wall_time_s", "cpu_time_s",
)
"""Continuous per-episode metrics, reported as means with percentile-bootstrap intervals."""
MEDIAN_METRICS = ("min_ttc_s",)
"""Metrics reported as medians with bootstrap intervals."""
UNIT_INTERVAL = (0.0, 1.0)
NON_NEGATIVE = (0.0, math.inf)
METRIC_RANGES: dict[str, tuple[float, float]] = {
    **{m: UNIT_INTERVAL for m in (*RATE_METRICS, "score", "progress_ratio", "speed_limit_compliance")},
    **{m: NON_NEGATIVE for m in (
        "time_to_complete_s", "mean_speed_mps", "progress_m", "min_ttc_s", "max_abs_lat_acc_mps2",
        "max_abs_yaw_acc_radps2", "max_abs_yaw_rate_radps", "max_abs_lon_jerk_mps3", "max_abs_jerk_mps3",
        "planning_time_median_s", "planning_time_p99_s", "fallbacks", "wall_time_s", "cpu_time_s")},
}
"""The range of each metric (others: the real line); every interval is clipped to it."""
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 0
"""Seed of the bootstrap's generator: the same rows give the same intervals."""

__all__ = [
    "Comparison",
    "Estimate",
    "aggregate",
    "compare_with_reference",
    "comparison_report",
    "bootstrap_interval",
    "markdown_report",
    "bootstrap_means",
    "mean_interval",
    "plot_scores",
    "t_interval",
    "wilson_interval",
    "write_report",
]


@dataclass(frozen=True)
class Estimate:
    """A point estimate with its confidence interval and the number of values it used."""

    value: float
    low: float
    high: float
    n: int

    def clipped(self, bounds: tuple[float, float]) -> Estimate:
        """This estimate with its value and interval clipped to ``bounds`` (NaN stays NaN)."""
        def clip(x: float) -> float:
            return x if math.isnan(x) else min(max(x, bounds[0]), bounds[1])

        return Estimate(clip(self.value), clip(self.low), clip(self.high), self.n)

    def format(self, scale: float = 1.0, digits: int = 2) -> str:
        """``value [low, high]`` (scaled), ``-`` when there is no data."""
        if self.n == 0 or math.isnan(self.value):
            return "-"

        def f(x: float) -> str:
            return "inf" if math.isinf(x) else ("nan" if math.isnan(x) else f"{x * scale:.{digits}f}")

        if math.isnan(self.low):
            return f(self.value)
        return f"{f(self.value)} [{f(self.low)}, {f(self.high)}]"


@functools.lru_cache(maxsize=16)
def _z(confidence: float) -> float:
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    return float(stats.norm.ppf(0.5 + confidence / 2.0))


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (Wilson 1927); (nan, nan) for n = 0."""
    if n < 0 or successes < 0 or successes > n:
        raise ValueError(f"need 0 <= successes <= n, got successes={successes}, n={n}")
    if n == 0:
        return math.nan, math.nan
    z = _z(confidence)
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    # At p = 0 (p = 1) the lower (upper) bound is exactly 0 (1); pin it against rounding.
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return low, high


def t_interval(values: Iterable[float], confidence: float = 0.95) -> Estimate:
    """Mean and Student-t interval of the finite values (NaN and inf dropped); no interval for n < 2."""
    x = np.asarray(list(values), dtype=float)
    x = x[np.isfinite(x)]
    n = int(x.size)
    if n == 0:
        return Estimate(math.nan, math.nan, math.nan, 0)
    mean = float(np.mean(x))
    if n < 2:
        return Estimate(mean, math.nan, math.nan, n)
    half = float(stats.t.ppf(0.5 + confidence / 2.0, n - 1) * np.std(x, ddof=1) / math.sqrt(n))
    return Estimate(mean, mean - half, mean + half, n)


def bootstrap_interval(values: Iterable[float], statistic: Any = np.median, confidence: float = 0.95,
                       resamples: int = BOOTSTRAP_RESAMPLES, seed: int = BOOTSTRAP_SEED) -> Estimate:
    """Percentile-bootstrap interval of ``statistic`` (NaN dropped, inf kept), seeded for reproducibility."""
    x = np.asarray(list(values), dtype=float)
    x = x[~np.isnan(x)]
    n = int(x.size)
    if n == 0:
        return Estimate(math.nan, math.nan, math.nan, 0)
    value = float(statistic(x))
    if n < 2:
        return Estimate(value, math.nan, math.nan, n)
    rng = np.random.default_rng(seed)
    samples = x[rng.integers(0, n, size=(resamples, n))]
    boot = np.asarray(statistic(samples, axis=1), dtype=float)
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(boot, [alpha, 1.0 - alpha], method="inverted_cdf")
    return Estimate(value, float(low), float(high), n)


def bootstrap_means(values: np.ndarray, confidence: float = 0.95, resamples: int = BOOTSTRAP_RESAMPLES,
                    seed: int = BOOTSTRAP_SEED) -> list[Estimate]:
    """Per column of ``values`` (episodes x metrics; NaN / inf: undefined in that episode): the mean of
    the finite values with a percentile-bootstrap interval. Every resample draws episodes with
    replacement (the same draws for all columns) and takes each column's mean over the drawn episodes
    where it is defined; no interval below 2 finite values."""
    x = np.asarray(values, dtype=float)
    x = x.reshape(len(x), -1) if x.size else x.reshape(0, max(x.shape[1:] or (1,)))
    finite = np.isfinite(x)
    n = len(x)
    defined = finite.sum(axis=0)
    with np.errstate(invalid="ignore"):
        point = np.where(finite, x, 0.0).sum(axis=0) / defined
    if n < 2 or not (defined >= 2).any():
        return [Estimate(float(v) if d else math.nan, math.nan, math.nan, int(d)) for v, d in zip(point, defined,
                                                                                                   strict=True)]
    draws = np.random.default_rng(seed).integers(0, n, size=(resamples, n), dtype=np.int32)
    draws += n * np.arange(resamples, dtype=np.int32)[:, None]
    counts = np.bincount(draws.ravel(), minlength=resamples * n).reshape(resamples, n).astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        boot = (counts @ np.where(finite, x, 0.0)) / (counts @ finite.astype(float))
    alpha = (1.0 - confidence) / 2.0
    out = []
    for j, d in enumerate(defined):
        if d < 2:
            out.append(Estimate(float(point[j]) if d else math.nan, math.nan, math.nan, int(d)))
            continue
        low, high = np.nanquantile(boot[:, j], [alpha, 1.0 - alpha], method="inverted_cdf")
        out.append(Estimate(float(point[j]), float(low), float(high), int(d)))
    return out


def mean_interval(values: Iterable[float], confidence: float = 0.95, resamples: int = BOOTSTRAP_RESAMPLES,
                  seed: int = BOOTSTRAP_SEED) -> Estimate:
    """Mean of the finite values (NaN and inf: undefined) with a percentile-bootstrap interval
    (:func:`bootstrap_means` of one column)."""
    return bootstrap_means(np.asarray(list(values), dtype=float)[:, None], confidence, resamples, seed)[0]


def _count(n: int) -> Estimate:
    return Estimate(float(n), math.nan, math.nan, n)


def train_seeds_of(rows: Iterable[dict[str, Any]]) -> list[int]:
    """The distinct training seeds of ``rows``, ascending ([] for a policy that is not trained)."""
    return sorted({int(r["train_seed"]) for r in rows if r.get("train_seed") is not None})


def _values(rows: Iterable[dict[str, Any]], metric: str) -> list[float]:
    """A metric's values over ``rows`` (NaN where a row lacks it: written by older code)."""
    return [math.nan if r.get(metric) is None else float(r[metric]) for r in rows]


def aggregate(rows: Sequence[dict[str, Any]], confidence: float = 0.95,
              by_train_seed: bool = False) -> dict[tuple, dict[str, Estimate]]:
    """Per (policy, env_id) (and training seed, if ``by_train_seed``): every metric's
    :class:`Estimate` (rates, means, medians), plus the counts ``episodes`` and ``train_seeds``
    (distinct training seeds pooled; 0 for a policy that is not trained)."""
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for row in rows:
        key = (row["policy"], row["env_id"]) + ((row.get("train_seed"),) if by_train_seed else ())
        groups.setdefault(key, []).append(row)
    out: dict[tuple, dict[str, Estimate]] = {}
    for key, group in groups.items():
        n = len(group)
        entry: dict[str, Estimate] = {"episodes": _count(n), "train_seeds": _count(len(train_seeds_of(group)))}
        for metric in RATE_METRICS:
            flags = [bool(r[metric]) for r in group if r.get(metric) is not None]
            low, high = wilson_interval(sum(flags), len(flags), confidence)
            entry[metric] = Estimate(sum(flags) / len(flags) if flags else math.nan, low, high, len(flags))
        matrix = np.array([_values(group, metric) for metric in MEAN_METRICS]).T
        entry.update(zip(MEAN_METRICS, bootstrap_means(matrix, confidence), strict=True))
        for metric in MEDIAN_METRICS:
            entry[metric] = bootstrap_interval(_values(group, metric), np.median, confidence)
        out[key] = {m: e.clipped(METRIC_RANGES.get(m, (-math.inf, math.inf))) for m, e in entry.items()}
    return out


# --------------------------------------------------------------------------- report

SCORE_COLUMNS = (
    ("score", "score", 1.0, 3),
    ("at_fault_collision", "at-fault collision", 1.0, 2),
    ("offroad", "off road", 1.0, 2),
    ("making_progress", "making progress", 1.0, 2),
    ("progress_ratio", "progress ratio", 1.0, 3),
    ("ttc_within_bound", "TTC within bound", 1.0, 2),
    ("speed_limit_compliance", "speed-limit compliance", 1.0, 3),
    ("comfortable", "comfortable", 1.0, 2),
)
"""The score and its parts (gates, then the weighted metrics)."""
MAIN_COLUMNS = (
    *SCORE_COLUMNS,
    ("success", "success", 1.0, 2),
    ("collision", "collision", 1.0, 2),
    ("time_to_complete_s", "time to complete [s]", 1.0, 1),
    ("planning_time_median_s", "plan time median [ms]", 1e3, 2),
)
COMFORT_COLUMNS = (
    ("comfort_lon_acc", "lon acc ok", 1.0, 2),
    ("min_lon_acc_mps2", "min lon acc [m/s^2]", 1.0, 2),
    ("max_lon_acc_mps2", "max lon acc [m/s^2]", 1.0, 2),
    ("comfort_lat_acc", "lat acc ok", 1.0, 2),
    ("max_abs_lat_acc_mps2", "max abs lat acc [m/s^2]", 1.0, 2),
    ("comfort_yaw_acc", "yaw acc ok", 1.0, 2),
    ("max_abs_yaw_acc_radps2", "max abs yaw acc [rad/s^2]", 1.0, 2),
    ("comfort_yaw_rate", "yaw rate ok", 1.0, 2),
    ("max_abs_yaw_rate_radps", "max abs yaw rate [rad/s]", 1.0, 3),
    ("comfort_lon_jerk", "lon jerk ok", 1.0, 2),
    ("max_abs_lon_jerk_mps3", "max abs lon jerk [m/s^3]", 1.0, 2),
    ("comfort_jerk", "jerk ok", 1.0, 2),
    ("max_abs_jerk_mps3", "max abs jerk [m/s^3]", 1.0, 2),
)
"""nuPlan's six comfort metrics: the rate of episodes within each bound and the mean extreme."""
DETAIL_COLUMNS = (
    ("mean_speed_mps", "mean speed [m/s]", 1.0, 1),
    ("progress_m", "progress [m]", 1.0, 1),
    ("min_ttc_s", "min TTC [s] (median)", 1.0, 2),
    ("planning_time_p99_s", "plan time p99 [ms]", 1e3, 2),
    ("fallbacks", "fallbacks", 1.0, 2),
    ("return", "return", 1.0, 3),
    ("wall_time_s", "episode wall time [s]", 1.0, 2),
    ("cpu_time_s", "episode CPU time [s]", 1.0, 2),
)


SEED_COLUMNS = tuple(c for c in (*MAIN_COLUMNS, *DETAIL_COLUMNS)
                     if c[0] in ("score", "at_fault_collision", "success", "collision", "time_to_complete_s", "return"))
"""Columns of the per-training-seed breakdown."""
FEW_SEEDS_MARK = "(!)"
"""Marks the training-seed count of a row with fewer than MIN_TRAIN_SEEDS seeds."""


def _seeds_cell(e: dict[str, Estimate]) -> str:
    k = e["train_seeds"].n
    if k == 0:
        return "-"
    return f"{k} {FEW_SEEDS_MARK}" if k < MIN_TRAIN_SEEDS else str(k)


def _table(agg: dict[tuple, dict[str, Estimate]], columns: Sequence[tuple[str, str, float, int]],
           order: Sequence[tuple], key_names: Sequence[str] = ("policy", "env"),
           seeds_column: bool = True) -> list[str]:
    """A Markdown table: the key cells, ``episodes``, the training-seed count (``seeds_column``), ``columns``."""
    names = [*key_names, "episodes", *(["train seeds"] if seeds_column else []), *(c[1] for c in columns)]
    lines = ["| " + " | ".join(names) + " |", "|" + "---|" * len(names)]
    for key in order:
        e = agg[key]
        cells = [*(str(k) for k in key), str(e["episodes"].n), *([_seeds_cell(e)] if seeds_column else []),
                 *(e[m].format(scale, digits) for m, _, scale, digits in columns)]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _train_seed_section(rows: Sequence[dict[str, Any]], order: Sequence[tuple[str, str]],
                        confidence: float) -> list[str]:
    """The per-training-seed breakdown of the trained rows and the rows with too few seeds ([] if none)."""
    trained = [key for key in order if train_seeds_of(r for r in rows if (r["policy"], r["env_id"]) == key)]
    if not trained:
        return []
    chosen = set(trained)
    per_seed = aggregate([r for r in rows if (r["policy"], r["env_id"]) in chosen], confidence, by_train_seed=True)
    seed_order = [k for key in trained for k in sorted((k for k in per_seed if k[:2] == key), key=lambda k: k[2])]
    lines = ["## Training seeds", "",
             "Trained policies: each row above pools the evaluation episodes of every training seed's checkpoint "
             f"(`episodes` = training seeds x evaluation seeds). Its interval treats them as independent, so it "
             f"leaves out the spread between training runs: read it with the per-seed rows below. "
             f"{FEW_SEEDS_MARK}: fewer than {MIN_TRAIN_SEEDS} training seeds.", ""]
    for policy, env_id in trained:
        present = sorted(k[2] for k in per_seed if k[:2] == (policy, env_id))
        if len(present) >= MIN_TRAIN_SEEDS:
            continue
        more = [k for k in range(MIN_TRAIN_SEEDS + len(present)) if k not in present][:MIN_TRAIN_SEEDS - len(present)]
        hint = (f"; train more with `{train_command(policy, env_id, more[0])}`"
                + (f" (likewise `--seed {', '.join(map(str, more[1:]))}`)" if len(more) > 1 else "")
                if policy in TRAIN_STEPS else "")
        lines.append(f"- {FEW_SEEDS_MARK} `{policy}` on `{env_id}`: {len(present)} training seed"
                     f"{'' if len(present) == 1 else 's'} ({', '.join(map(str, present))}), fewer than "
                     f"{MIN_TRAIN_SEEDS}{hint}")
    if lines[-1]:
        lines.append("")
    table = _table(per_seed, SEED_COLUMNS, seed_order, ("policy", "env", "train seed"), seeds_column=False)
    return [*lines, *table, ""]


def ranking(agg: dict[tuple, dict[str, Estimate]]) -> list[tuple[str, str]]:
    """(policy, env) keys ordered by env (first appearance), then by mean score, best first."""
    envs = list(dict.fromkeys(k[1] for k in agg))

    def score(key: tuple) -> float:
        value = agg[key]["score"].value
        return -math.inf if math.isnan(value) else value

    return [k for env in envs for k in sorted((k for k in agg if k[1] == env), key=lambda k: (-score(k), k[0]))]


def pooled_over_envs(rows: Sequence[dict[str, Any]], confidence: float = 0.95) -> dict[tuple, dict[str, Estimate]]:
    """:func:`aggregate` of every policy's episodes pooled over the envs it ran (env key ``"all envs"``)."""
    return aggregate([dict(r, env_id="all envs") for r in rows], confidence)


BY_ENV_METRICS = (("score", 3), ("success", 2), ("at_fault_collision", 2))
"""The cells of the policy x env summary: mean score / success rate / at-fault collision rate."""


def by_env_table(agg: dict[tuple, dict[str, Estimate]], policies: Sequence[str]) -> list[str]:
    """A compact Markdown summary, one row per policy (in ``policies`` order) and one column per env:
    ``score / success / at-fault`` point estimates (- where the policy did not run)."""
    envs = list(dict.fromkeys(k[1] for k in agg))
    lines = ["| policy | " + " | ".join(f"`{e}`" for e in envs) + " |", "|" + "---|" * (len(envs) + 1)]
    for policy in policies:
        cells = [" / ".join(f"{agg[(policy, e)][m].value:.{d}f}" for m, d in BY_ENV_METRICS)
                 if (policy, e) in agg else "-" for e in envs]
        lines.append(f"| {policy} | " + " | ".join(cells) + " |")
    return lines


def _seeds_text(rows: Sequence[dict[str, Any]]) -> str:
    """Which evaluation seeds (and split) the rows used, and the seed protocol."""
    seeds = sorted({int(r["seed"]) for r in rows})
    if not seeds:
        return "No episodes."
    splits = sorted({str(split_of_seed(s)) for s in seeds})
    ranges = ", ".join(f"{name} = {base}..{base + 9_999}" for name, base in SPLITS.items())
    return (f"Evaluation seeds {seeds[0]}..{seeds[-1]} ({len(seeds)} per env and training seed), split "
            f"{' + '.join(splits)}. Splits: {ranges}; rules and hyperparameters are tuned on the tuning split "
            f"only, results are reported on the test split; training uses seeds < {TRAINING_SEED_LIMIT}.")


def _method_lines(confidence: float) -> list[str]:
    """How the cells, the score and comfort are defined (the details are in docs/benchmark.md)."""
    pct = round(100 * confidence)
    weights = ", ".join(f"{k} {w:g}" for k, w in SCORE_WEIGHTS.items())
    bounds = ", ".join(f"{name} in ({lo}, {hi})" for name, (lo, hi) in COMFORT_BOUNDS.items())
    return [
        f"Cells: estimate [{pct} % CI], clipped to the metric's range. Rates: Wilson score interval. Continuous "
        "metrics: mean with a percentile-bootstrap interval (time to complete over successful episodes only). "
        "Min TTC: median with a percentile-bootstrap interval (inf: no vehicle ever closed in).",
        "Score (nuPlan's closed-loop score per episode, mean over episodes): no at-fault collision x on the road x "
        f"making progress (progress ratio >= 0.2), times the weighted mean of {weights}. Definitions and their "
        "nuPlan sources: docs/benchmark.md.",
        f"Comfort (nuPlan's ego_is_comfortable, Savitzky-Golay signals at the control period): {bounds}; "
        "'comfortable' = all six within. Planning time: wall time of predict() measured by the runner.",
        "Train seeds: how many training seeds (checkpoints) a trained policy's row pools, each run on the same "
        f"evaluation seeds (- for policies that are not trained; {FEW_SEEDS_MARK}: fewer than {MIN_TRAIN_SEEDS}); "
        "see 'Training seeds' for the per-seed results.",
    ]


def _zero_shot_lines(order: Sequence[tuple[str, str]]) -> list[str]:
    """The trained rows evaluated zero-shot, with the env their checkpoints were trained on ([] if none)."""
    entries = [(policy, env_id, zero_shot_source(policy, env_id)) for policy, env_id in order if policy in TRAIN_STEPS]
    entries = [e for e in entries if e[2] is not None]
    if not entries:
        return []
    return ["## Zero-shot rows", "",
            "These trained policies have no checkpoints of their own on the env: they run, unchanged, the "
            "checkpoints of the constant-traffic env of the same layout.", "",
            *(f"- `{policy}` on `{env_id}`: checkpoints trained on `{source}`" for policy, env_id, source in entries),
            ""]


def _skipped_lines(skipped: dict[tuple[str, str], str] | None) -> list[str]:
    if not skipped:
        return []
    lines = ["## Skipped (not available here)", ""]
    by_policy: dict[str, list[tuple[str, str]]] = {}
    for (policy, env_id), reason in skipped.items():
        by_policy.setdefault(policy, []).append((env_id, reason))
    for policy, entries in by_policy.items():
        envs_text = ", ".join(f"`{e}`" for e, _ in entries)
        lines.append(f"- `{policy}` on {envs_text}: {entries[0][1]}"
                     + (" (likewise for the other envs)" if len(entries) > 1 else ""))
    return [*lines, ""]


def markdown_report(rows: Sequence[dict[str, Any]], command: str, skipped: dict[tuple[str, str], str] | None = None,
                    confidence: float = 0.95, version: str | None = None, date: str | None = None,
                    csv_name: str = "leaderboard.csv", plot_name: str | None = "leaderboard.png",
                    computed: int | None = None, cached: int | None = None,
                    agg: dict[tuple, dict[str, Estimate]] | None = None) -> str:
    """The leaderboard as Markdown: provenance, the ranking by score, the score parts, comfort and
    detail tables, the per-training-seed breakdown, skipped policies (``agg``: :func:`aggregate`
    of ``rows``, computed when not given)."""
    agg = aggregate(rows, confidence) if agg is None else agg
    order = ranking(agg)
    pooled = pooled_over_envs(rows, confidence)
    pooled_order = ranking(pooled)  # policies by their mean score over every env they ran (same seeds per env)
    if version is None:
        import overtake_env

        version = str(overtake_env.__version__)
    date = date or datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    machine = sorted({str(r.get("platform")) for r in rows if r.get("platform")})
    where = f", {' / '.join(machine)}" if machine else ""
    provenance = (f"Generated by `{command}` with overtake-env {version} (Python {platform.python_version()}{where}) "
                  f"on {date}.")
    if computed is not None and cached is not None:
        provenance += f" Rows: {computed} computed, {cached} from the cache."
    return "\n".join([
        "# overtake-env leaderboard",
        "",
        provenance,
        f"Per-episode rows: `{csv_name}`." + (f" Figure: `{plot_name}`." if plot_name else ""),
        "",
        _seeds_text(rows),
        *_method_lines(confidence),
        "",
        "## Ranking (all envs pooled)",
        "",
        *_table(pooled, SCORE_COLUMNS, pooled_order),
        "",
        "## Score / success / at-fault collision by env",
        "",
        *by_env_table(agg, [policy for policy, _ in pooled_order]),
        "",
        "## Results per env (ranked by score)",
        "",
        *_table(agg, MAIN_COLUMNS, order),
        "",
        "## Comfort (nuPlan's six metrics)",
        "",
        *_table(agg, COMFORT_COLUMNS, order),
        "",
        "## Details",
        "",
        *_table(agg, DETAIL_COLUMNS, order),
        "",
        *_train_seed_section(rows, order, confidence),
        *_zero_shot_lines(order),
        *_skipped_lines(skipped),
    ])


PLOT_DPI = 120
FACET_COLUMNS = 3


def plot_scores(rows: Sequence[dict[str, Any]], path: str | Path, confidence: float = 0.95,
                agg: dict[tuple, dict[str, Estimate]] | None = None) -> Path:
    """One panel per env: every policy's mean score as a bar with its bootstrap interval and value,
    in the same order (best mean score first) and colour in every panel, so no policy hides behind
    another. Agg backend, fixed DPI."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    agg = aggregate(rows, confidence) if agg is None else agg
    envs = list(dict.fromkeys(r["env_id"] for r in rows))

    def mean_score(policy: str) -> float:  # best first: the mean of its per-env mean scores
        values = [agg[(policy, e)]["score"].value for e in envs if (policy, e) in agg]
        finite = [v for v in values if not math.isnan(v)]
        return float(np.mean(finite)) if finite else -math.inf

    policies = sorted(dict.fromkeys(r["policy"] for r in rows), key=lambda p: (-mean_score(p), p))
    ncols = min(FACET_COLUMNS, len(envs))
    nrows = math.ceil(len(envs) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.2 * ncols, 0.35 * len(policies) * nrows + 1.2 * nrows),
                             dpi=PLOT_DPI, sharex=True, squeeze=False)
    colours = plt.get_cmap("tab10")
    y = np.arange(len(policies))
    for ax, env_id in zip(axes.flat, envs, strict=False):
        for i, policy in enumerate(policies):
            e = agg.get((policy, env_id), {}).get("score")
            if e is None or math.isnan(e.value):
                ax.text(0.02, i, "n/a", va="center", fontsize=7, color="grey")
                continue
            err = None if math.isnan(e.low) else [[max(e.value - e.low, 0.0)], [max(e.high - e.value, 0.0)]]
            ax.barh(i, e.value, xerr=err, color=colours(i % 10), capsize=2, height=0.7, alpha=0.85)
            ax.plot(e.value, i, "o", color=colours(i % 10), ms=4, mec="black", mew=0.5)  # visible at score 0 too
            ax.text(min(e.value, 1.0) + 0.02 if e.value < 0.8 else e.value - 0.02, i - 0.32, f"{e.value:.2f}",
                    va="center", ha="left" if e.value < 0.8 else "right", fontsize=6)
        ax.set_yticks(y, policies, fontsize=8)
        ax.invert_yaxis()
        ax.set_xlim(-0.02, 1.0)
        ax.set_title(env_id, fontsize=9)
        ax.grid(True, axis="x", alpha=0.3)
    for ax in list(axes.flat)[len(envs):]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("score (nuPlan closed-loop form)", fontsize=8)
    fig.suptitle(f"overtake-env leaderboard: mean score per episode ({round(100 * confidence)} % bootstrap CI)",
                 fontsize=10)
    fig.tight_layout()
    try:
        write_atomic(path, lambda fh: fig.savefig(fh, format=image_format(path), dpi=PLOT_DPI), binary=True)
    finally:
        plt.close(fig)
    return Path(path)


def write_report(rows: Sequence[dict[str, Any]], out_dir: str | Path, command: str,
                 skipped: dict[tuple[str, str], str] | None = None, confidence: float = 0.95,
                 stem: str = "leaderboard", computed: int | None = None, cached: int | None = None) -> dict[str, Path]:
    """Write ``<stem>.md`` and ``<stem>.png`` into ``out_dir`` (the CSV is the runner's), each
    atomically (:func:`benchmarks.results_io.write_atomic`)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    agg = aggregate(rows, confidence)
    png = plot_scores(rows, out / f"{stem}.png", confidence, agg) if rows else None
    text = markdown_report(rows, command, skipped, confidence, csv_name=f"{stem}.csv",
                           plot_name=png.name if png else None, computed=computed, cached=cached, agg=agg)
    write_atomic(out / f"{stem}.md", lambda fh: fh.write(text))
    paths = {"md": out / f"{stem}.md"}
    if png:
        paths["png"] = png
    return paths


# --------------------------------------------------------------------------- reference comparison

NOT_COMPARED = (*TIMING_FIELDS, "version", "code_hash", "platform")
"""Columns a reproduction may change: wall-clock times and the provenance of the code and machine."""
FLOAT_RTOL = 1e-9
"""Relative tolerance of a float column (the episodes are deterministic; this absorbs last-bit
differences of another CPU's floating point)."""


def _same_value(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or a == b or math.isclose(a, b, rel_tol=FLOAT_RTOL, abs_tol=1e-12)
    return a == b


@dataclass
class Comparison:
    """A run's rows against the reference: how many rows were compared, the run's rows that the
    reference lacks, the rows whose compared columns differ (key -> [(column, reference, run)]),
    the columns the reference lacks, and how many compared rows came from other code."""

    compared: int
    missing: list[tuple] = field(default_factory=list)
    differing: dict[tuple, list[tuple[str, Any, Any]]] = field(default_factory=dict)
    missing_columns: list[str] = field(default_factory=list)
    other_code: int = 0

    @property
    def reproduced(self) -> bool:
        """Every row of the run is in the reference and equal in every compared column."""
        return self.compared > 0 and not (self.missing or self.differing or self.missing_columns)


def compare_with_reference(rows: Sequence[dict[str, Any]], reference: Sequence[dict[str, Any]]) -> Comparison:
    """Compare every row of a run with the reference row of the same key (:data:`KEY_FIELDS`) in
    every column but :data:`NOT_COMPARED`; reference rows the run did not compute are ignored."""
    table = {tuple(r[k] for k in KEY_FIELDS): r for r in reference}
    columns = [c for c in ROW_FIELDS if c not in NOT_COMPARED and c not in KEY_FIELDS]
    absent = sorted({c for r in reference for c in columns if r.get(c) is None} if reference else set(columns))
    result = Comparison(compared=0, missing_columns=[c for c in columns if c in absent])
    for row in rows:
        key = tuple(row[k] for k in KEY_FIELDS)
        ref = table.get(key)
        if ref is None:
            result.missing.append(key)
            continue
        result.compared += 1
        result.other_code += ref.get("code_hash") != row.get("code_hash")
        diffs = [(c, ref.get(c), row.get(c)) for c in columns
                 if c not in absent and not _same_value(ref.get(c), row.get(c))]
        if diffs:
            result.differing[key] = diffs
    return result


OUTCOME_FIELDS = ("outcome", "success", "collision", "at_fault_collision", "offroad")
"""The per-episode outcome columns (what a reproduction on another CPU is expected to keep)."""


def _platform_lines(result: Comparison, rows: Sequence[dict[str, Any]],
                    reference: Sequence[dict[str, Any]]) -> list[str]:
    """Where the differing rows ran, when that is not where the reference ran (the ``platform``
    column), and how many of them still have the reference's outcome."""
    table = {tuple(r[k] for k in KEY_FIELDS): r for r in reference}
    ours = {tuple(r[k] for k in KEY_FIELDS): r for r in rows}
    theirs = {table[key].get("platform") or "an unrecorded platform" for key in result.differing}
    here = {ours[key].get("platform") or "an unrecorded platform" for key in result.differing}
    if theirs == here and "an unrecorded platform" not in theirs:
        return []
    same = sum(all(_same_value(table[key].get(c), ours[key].get(c)) for c in OUTCOME_FIELDS)
               for key in result.differing)
    return [f"the differing rows ran on {', '.join(sorted(here))}, their reference rows on "
            f"{', '.join(sorted(theirs))}: NumPy dispatches its SIMD math by CPU, so a closed-loop episode can "
            f"differ in its last bits and then diverge on another CPU; {same} of the {len(result.differing)} "
            f"differing rows keep the reference's outcome ({', '.join(OUTCOME_FIELDS)})"]


def _seed_span(rows: Iterable[dict[str, Any]]) -> str:
    seeds = sorted({int(r["seed"]) for r in rows})
    if not seeds:
        return "no seeds"
    splits = sorted({str(split_of_seed(s)) for s in seeds})
    return f"seeds {seeds[0]}..{seeds[-1]} (split {' + '.join(splits)})"


def _key_text(key: tuple) -> str:
    policy, env_id, seed, train_seed, _ = key
    return f"{policy} on {env_id}, seed {seed}" + ("" if train_seed is None else f", training seed {train_seed}")


def comparison_report(result: Comparison, rows: Sequence[dict[str, Any]], reference: Sequence[dict[str, Any]],
                      reference_name: str, limit: int = 20) -> list[str]:
    """Human-readable lines: whether the reference reproduced and, if not, which rows differ and why."""
    update = "./run.sh leaderboard --update-reference"
    if not reference:
        return [f"reference {reference_name} is missing or empty: nothing to compare (write it with `{update}`)"]
    lines = []
    if result.missing_columns:
        lines.append(f"reference {reference_name} is stale: it lacks the columns {', '.join(result.missing_columns)} "
                     f"(written by older code); regenerate it with `{update}`")
    if result.missing:
        lines.append(f"{len(result.missing)} of {len(rows)} rows of this run are not in the reference (this run: "
                     f"{_seed_span(rows)}; reference: {_seed_span(reference)}); e.g. {_key_text(result.missing[0])}")
    for key, diffs in list(result.differing.items())[:limit]:
        cells = "; ".join(f"{c} {a!r} -> {b!r}" for c, a, b in diffs[:4]) + (" ..." if len(diffs) > 4 else "")
        lines.append(f"DIFF {_key_text(key)}: {cells}")
    if len(result.differing) > limit:
        lines.append(f"... and {len(result.differing) - limit} more differing rows")
    if result.differing:
        lines.extend(_platform_lines(result, rows, reference))
    if result.reproduced:
        note = f" ({result.other_code} of them computed by other code)" if result.other_code else ""
        lines.append(f"reference reproduced: all {result.compared} rows equal {reference_name} in every non-timing "
                     f"column{note}")
    else:
        lines.append(f"reference NOT reproduced: {len(result.differing)} of {result.compared} compared rows differ, "
                     f"{len(result.missing)} rows not in {reference_name}")
    return lines
