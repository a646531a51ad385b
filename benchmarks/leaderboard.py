"""Leaderboard: aggregate per-episode rows per (policy, env) with 95 % confidence intervals,
render the Markdown table and the success-vs-comfort plot.

Intervals (``confidence`` = 0.95 by default):

* rates (success, collision, offroad, comfortable): Wilson score interval
  ``(p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)``;
* continuous metrics: mean with Student-t interval ``mean -+ t_{n-1} s / sqrt(n)`` over the
  episodes where the metric is defined (``time_to_complete_s`` over successful episodes only);
* ``min_ttc_s``: median with a percentile-bootstrap interval (it is inf for episodes where no
  vehicle ever closed in, which a mean cannot carry).

Trained policies (rows with a ``train_seed``): a row pools every training seed's episodes (each
seed's checkpoint ran the same evaluation seeds), so its ``n`` is training seeds x episodes. The
intervals treat those results as independent, i.e. they leave out the spread between training
runs; the report therefore also gives the per-seed breakdown and flags rows with fewer than
:data:`benchmarks.policies.MIN_TRAIN_SEEDS` training seeds.
"""

from __future__ import annotations

import math
import platform
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np
from scipy import stats

from benchmarks.policies import MIN_TRAIN_SEEDS, TRAIN_STEPS, train_command
from benchmarks.runner import COMFORT_BOUNDS, EVAL_SEED_BASE, TRAINING_SEED_LIMIT, image_format, write_atomic

RATE_METRICS = ("success", "collision", "offroad", "comfortable")
"""Boolean per-episode metrics, reported as rates with Wilson intervals."""
MEAN_METRICS = (
    "time_to_complete_s", "mean_speed_mps", "progress_m", "max_abs_lat_acc_mps2", "max_abs_jerk_mps3",
    "comfort_fraction", "planning_time_median_s", "planning_time_p99_s", "fallbacks", "return", "wall_time_s",
    "cpu_time_s",
)
"""Continuous per-episode metrics, reported as means with t intervals."""
MEDIAN_METRICS = ("min_ttc_s",)
"""Metrics reported as medians with bootstrap intervals."""

__all__ = [
    "Estimate",
    "aggregate",
    "bootstrap_interval",
    "markdown_report",
    "plot_success_vs_comfort",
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

    def format(self, scale: float = 1.0, digits: int = 2) -> str:
        """``value [low, high]`` (scaled), ``-`` when there is no data."""
        if self.n == 0 or math.isnan(self.value):
            return "-"

        def f(x: float) -> str:
            return "inf" if math.isinf(x) else ("nan" if math.isnan(x) else f"{x * scale:.{digits}f}")

        if math.isnan(self.low):
            return f(self.value)
        return f"{f(self.value)} [{f(self.low)}, {f(self.high)}]"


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
                       resamples: int = 2000, seed: int = 0) -> Estimate:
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


def _count(n: int) -> Estimate:
    return Estimate(float(n), math.nan, math.nan, n)


def train_seeds_of(rows: Iterable[dict[str, Any]]) -> list[int]:
    """The distinct training seeds of ``rows``, ascending ([] for a policy that is not trained)."""
    return sorted({int(r["train_seed"]) for r in rows if r.get("train_seed") is not None})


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
            k = sum(bool(r[metric]) for r in group)
            low, high = wilson_interval(k, n, confidence)
            entry[metric] = Estimate(k / n, low, high, n)
        for metric in MEAN_METRICS:
            entry[metric] = t_interval((r[metric] for r in group), confidence)
        for metric in MEDIAN_METRICS:
            entry[metric] = bootstrap_interval((r[metric] for r in group), np.median, confidence)
        out[key] = entry
    return out


# --------------------------------------------------------------------------- report

MAIN_COLUMNS = (
    ("success", "success", 1.0, 2),
    ("collision", "collision", 1.0, 2),
    ("offroad", "offroad", 1.0, 2),
    ("comfortable", "comfortable", 1.0, 2),
    ("time_to_complete_s", "time to complete [s]", 1.0, 1),
    ("mean_speed_mps", "mean speed [m/s]", 1.0, 1),
    ("planning_time_median_s", "plan time median [ms]", 1e3, 2),
    ("planning_time_p99_s", "plan time p99 [ms]", 1e3, 2),
)
DETAIL_COLUMNS = (
    ("progress_m", "progress [m]", 1.0, 1),
    ("min_ttc_s", "min TTC [s] (median)", 1.0, 2),
    ("max_abs_lat_acc_mps2", "max abs lat acc [m/s^2]", 1.0, 2),
    ("max_abs_jerk_mps3", "max abs jerk [m/s^3]", 1.0, 1),
    ("comfort_fraction", "comfortable steps", 1.0, 3),
    ("fallbacks", "fallbacks", 1.0, 2),
    ("return", "return", 1.0, 3),
    ("wall_time_s", "episode wall time [s]", 1.0, 2),
    ("cpu_time_s", "episode CPU time [s]", 1.0, 2),
)


SEED_COLUMNS = tuple(c for c in (*MAIN_COLUMNS, *DETAIL_COLUMNS)
                     if c[0] in ("success", "collision", "offroad", "time_to_complete_s", "return"))
"""Columns of the per-training-seed breakdown."""
FEW_SEEDS_MARK = "(!)"
"""Marks the training-seed count of a row with fewer than MIN_TRAIN_SEEDS seeds."""


def _seeds_cell(e: dict[str, Estimate]) -> str:
    k = e["train_seeds"].n
    if k == 0:
        return "-"
    return f"{k} {FEW_SEEDS_MARK}" if k < MIN_TRAIN_SEEDS else str(k)


def _table(agg: dict[tuple, dict[str, Estimate]], columns: Sequence[tuple[str, str, float, int]],
           order: Sequence[tuple], key_names: Sequence[str] = ("policy", "env"), seeds_column: bool = True) -> list[str]:
    """A Markdown table: the key cells, ``episodes``, the training-seed count (``seeds_column``), ``columns``."""
    names = [*key_names, "episodes", *(["train seeds"] if seeds_column else []), *(c[1] for c in columns)]
    lines = ["| " + " | ".join(names) + " |", "|" + "---|" * len(names)]
    for key in order:
        e = agg[key]
        cells = [*(str(k) for k in key), str(e["episodes"].n), *([_seeds_cell(e)] if seeds_column else []),
                 *(e[m].format(scale, digits) for m, _, scale, digits in columns)]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _train_seed_section(rows: Sequence[dict[str, Any]], order: Sequence[tuple[str, str]], confidence: float) -> list[str]:
    """The per-training-seed breakdown of the trained rows and the rows with too few seeds ([] if none)."""
    trained = [key for key in order if train_seeds_of(r for r in rows if (r["policy"], r["env_id"]) == key)]
    if not trained:
        return []
    per_seed = aggregate([r for r in rows if (r["policy"], r["env_id"]) in set(trained)], confidence, by_train_seed=True)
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
    return lines + _table(per_seed, SEED_COLUMNS, seed_order, ("policy", "env", "train seed"), seeds_column=False) + [""]


def markdown_report(rows: Sequence[dict[str, Any]], command: str, skipped: dict[tuple[str, str], str] | None = None,
                    confidence: float = 0.95, version: str | None = None, date: str | None = None,
                    csv_name: str = "leaderboard.csv", plot_name: str | None = "leaderboard.png") -> str:
    """The leaderboard as Markdown: provenance, the main and the detail tables, skipped policies."""
    agg = aggregate(rows, confidence)
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    envs = list(dict.fromkeys(r["env_id"] for r in rows))
    order = [(p, e) for p in policies for e in envs if (p, e) in agg]
    if version is None:
        import overtake_env

        version = str(overtake_env.__version__)
    date = date or datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    seeds = sorted({int(r["seed"]) for r in rows})
    pct = round(100 * confidence)
    b = COMFORT_BOUNDS
    lines = [
        "# overtake-env leaderboard",
        "",
        f"Generated by `{command}` with overtake-env {version} (Python {platform.python_version()}) on {date}.",
        f"Per-episode rows: `{csv_name}`." + (f" Plot: `{plot_name}`." if plot_name else ""),
        "",
        f"Evaluation seeds {seeds[0]}..{seeds[-1]} ({len(seeds)} per env and training seed; evaluation seeds are "
        f">= {EVAL_SEED_BASE}, training uses seeds < {TRAINING_SEED_LIMIT})." if seeds else "No episodes.",
        f"Cells: estimate [{pct} % CI]. Rates: Wilson score interval. Continuous metrics: mean with a "
        "Student-t interval (time to complete over successful episodes only). Min TTC: median with a "
        "percentile-bootstrap interval (inf: no vehicle ever closed in).",
        f"Comfort (nuPlan bounds, every control step): longitudinal acceleration in [{b['lon_acc_min']}, "
        f"{b['lon_acc_max']}] m/s^2, |lateral acceleration| <= {b['lat_acc_abs']} m/s^2, |yaw rate| <= "
        f"{b['yaw_rate_abs']} rad/s, |longitudinal jerk| <= {b['lon_jerk_abs']} m/s^3; 'comfortable' = the "
        "whole episode within them. Planning time: wall time of predict() measured by the runner.",
        "Train seeds: how many training seeds (checkpoints) a trained policy's row pools, each run on the same "
        f"evaluation seeds (- for policies that are not trained; {FEW_SEEDS_MARK}: fewer than {MIN_TRAIN_SEEDS}); "
        "see 'Training seeds' for the per-seed results.",
        "",
        "## Results",
        "",
        *_table(agg, MAIN_COLUMNS, order),
        "",
        "## Details",
        "",
        *_table(agg, DETAIL_COLUMNS, order),
        "",
        *_train_seed_section(rows, order, confidence),
    ]
    if skipped:
        lines += ["## Skipped (not available here)", ""]
        by_policy: dict[str, list[tuple[str, str]]] = {}
        for (policy, env_id), reason in skipped.items():
            by_policy.setdefault(policy, []).append((env_id, reason))
        for policy, entries in by_policy.items():
            envs_text = ", ".join(f"`{e}`" for e, _ in entries)
            lines.append(f"- `{policy}` on {envs_text}: {entries[0][1]}"
                         + (" (likewise for the other envs)" if len(entries) > 1 else ""))
        lines.append("")
    return "\n".join(lines)


PLOT_DPI = 120
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")


def plot_success_vs_comfort(rows: Sequence[dict[str, Any]], path: str | Path, confidence: float = 0.95) -> Path:
    """Scatter of success rate vs comfortable-episode rate per (policy, env), Wilson error bars;
    colour = policy, marker = env. Agg backend, fixed DPI."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    agg = aggregate(rows, confidence)
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    envs = list(dict.fromkeys(r["env_id"] for r in rows))
    colours = plt.get_cmap("tab10")
    fig, ax = plt.subplots(figsize=(7.0, 5.0), dpi=PLOT_DPI)
    for i, policy in enumerate(policies):
        for j, env_id in enumerate(envs):
            e = agg.get((policy, env_id))
            if e is None:
                continue
            x, y = e["comfortable"], e["success"]
            # max(., 0): the Wilson bounds can miss the estimate by rounding at p = 0 or 1.
            xerr = [[max(x.value - x.low, 0.0)], [max(x.high - x.value, 0.0)]]
            yerr = [[max(y.value - y.low, 0.0)], [max(y.high - y.value, 0.0)]]
            ax.errorbar(x.value, y.value, xerr=xerr, yerr=yerr,
                        fmt=MARKERS[j % len(MARKERS)], color=colours(i % 10), ms=7, capsize=2, alpha=0.85,
                        label=policy if j == 0 else None)
    for j, env_id in enumerate(envs):
        ax.plot([], [], MARKERS[j % len(MARKERS)], color="grey", label=env_id)
    ax.set_xlabel("comfortable episodes (nuPlan bounds)")
    ax.set_ylabel("success rate")
    ax.set_xlim(-0.05, 1.05)
    ax.set_ylim(-0.05, 1.05)
    ax.grid(True, alpha=0.3)
    ax.set_title(f"overtake-env leaderboard: success vs comfort ({round(100 * confidence)} % Wilson CI)")
    ax.legend(loc="center left", bbox_to_anchor=(1.02, 0.5), fontsize=8, frameon=False)
    fig.tight_layout()
    try:
        write_atomic(path, lambda fh: fig.savefig(fh, format=image_format(path), dpi=PLOT_DPI), binary=True)
    finally:
        plt.close(fig)
    return Path(path)


def write_report(rows: Sequence[dict[str, Any]], out_dir: str | Path, command: str,
                 skipped: dict[tuple[str, str], str] | None = None, confidence: float = 0.95,
                 stem: str = "leaderboard") -> dict[str, Path]:
    """Write ``<stem>.md`` and ``<stem>.png`` into ``out_dir`` (the CSV is the runner's), each
    atomically (:func:`benchmarks.runner.write_atomic`)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    png = plot_success_vs_comfort(rows, out / f"{stem}.png", confidence) if rows else None
    text = markdown_report(rows, command, skipped, confidence, csv_name=f"{stem}.csv",
                           plot_name=png.name if png else None)
    write_atomic(out / f"{stem}.md", lambda fh: fh.write(text))
    paths = {"md": out / f"{stem}.md"}
    if png:
        paths["png"] = png
    return paths
