"""Learning curves of the SB3 agents from their training Monitor logs.

Run::

    python -m benchmarks.learning_curves [--logs results/models/logs] [--out results/models/learning_curves.png]
    python -m benchmarks.learning_curves --table   # the checkpoints' evaluation table (docs/rl.md)
    python -m benchmarks.learning_curves --plateau # has each curve flattened? (docs/rl.md)

Reads ``<logs>/<algo>-<env_id>-seed<k>/*.monitor.csv`` (written by :mod:`benchmarks.train`),
orders each run's episodes by their end time across the training envs, and plots the rolling
mean (``--window`` episodes) of the episode reward and of the success rate against training env
steps: one column per env id, one colour per algorithm; with several seeds the line is the mean
over seeds (on a common step grid) and the band their min..max. These are *training* curves
(stochastic policies, exploration noise, training seeds); the deterministic evaluation on the
held-out seeds is in each checkpoint's metadata json.

Plateau check (``--plateau``, :func:`plateau_table`): per algo x env, the training success rate
and episode reward of the episodes ending in the last :data:`PLATEAU_FRACTION` of the budget
against the same-length stretch before it, averaged over seeds; the curve counts as flattened
when the success rate changed by at most :data:`PLATEAU_TOLERANCE` and the reward by at most
:data:`PLATEAU_REWARD_TOLERANCE` (a success rate stuck at 0 while the reward still climbs is not flat).
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from benchmarks.results_io import image_format, write_atomic

REPO_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_LOGS = REPO_ROOT / "results" / "models" / "logs"
DEFAULT_OUT = REPO_ROOT / "results" / "models" / "learning_curves.png"
RUN_PATTERN = re.compile(r"(?P<algo>[a-z0-9]+)-(?P<env_id>.+)-seed(?P<seed>\d+)")
COLORS = {"ppo": "tab:blue", "sac": "tab:orange", "dqn": "tab:green"}
PLATEAU_FRACTION = 0.2
"""Share of the training budget compared with the stretch before it by the plateau check."""
PLATEAU_TOLERANCE = 0.05
"""Largest change of the training success rate (seed mean) between the two stretches that still
counts as flattened."""
PLATEAU_REWARD_TOLERANCE = 0.1
"""Largest change of the mean episode reward (seed mean; a success earns ~2, a crash -2) that
still counts as flattened."""

__all__ = ["PLATEAU_FRACTION", "PLATEAU_REWARD_TOLERANCE", "PLATEAU_TOLERANCE", "RunCurve", "evaluation_table",
           "load_run", "load_runs", "plateau_change", "plateau_table", "plot_learning_curves", "rolling_mean", "main"]


@dataclass(frozen=True)
class RunCurve:
    """One training run's episodes in end-time order: cumulative env steps at each episode end,
    episode reward and success flag."""

    algo: str
    env_id: str
    seed: int
    steps: np.ndarray  # (episodes,) cumulative env steps over all training envs
    reward: np.ndarray  # (episodes,)
    success: np.ndarray  # (episodes,) float 0/1


def rolling_mean(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over the last ``window`` values (fewer at the start), via a cumulative sum."""
    if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 1:
        raise ValueError(f"window must be an integer >= 1, got {window!r}")
    v = np.asarray(values, dtype=np.float64)
    c = np.concatenate([[0.0], np.cumsum(v)])
    idx = np.arange(1, len(v) + 1)
    lo = np.maximum(idx - window, 0)
    return (c[idx] - c[lo]) / (idx - lo)


def load_run(run_dir: Path) -> RunCurve:
    """Read every ``*.monitor.csv`` of one run folder (``ValueError`` if the name or files are wrong)."""
    import pandas as pd

    run_dir = Path(run_dir)
    match = RUN_PATTERN.fullmatch(run_dir.name)
    if match is None:
        raise ValueError(f"run folder {run_dir} is not named <algo>-<env_id>-seed<k>")
    files = sorted(run_dir.glob("*.monitor.csv"))
    if not files:
        raise ValueError(f"no *.monitor.csv in {run_dir}")
    frames = [pd.read_csv(f, skiprows=1) for f in files]  # line 1 is Monitor's JSON header
    df = pd.concat(frames, ignore_index=True).sort_values("t", kind="stable")
    if "is_success" not in df:
        raise ValueError(f"{run_dir}: the Monitor logs have no is_success column (log with info_keywords)")
    success = df["is_success"].astype(str).str.lower().isin(["true", "1", "1.0"]).to_numpy(dtype=np.float64)
    return RunCurve(match["algo"], match["env_id"], int(match["seed"]),
                    np.cumsum(df["l"].to_numpy(dtype=np.int64)), df["r"].to_numpy(dtype=np.float64), success)


def load_runs(logs: Path) -> list[RunCurve]:
    """Every run folder under ``logs`` with at least one finished episode, sorted by env, algo, seed."""
    logs = Path(logs)
    if not logs.is_dir():
        raise ValueError(f"log folder {logs} does not exist (train with `python -m benchmarks.train` first)")
    runs = [load_run(d) for d in sorted(logs.iterdir())
            if d.is_dir() and RUN_PATTERN.fullmatch(d.name) and any(d.glob("*.monitor.csv"))]
    # A run that has just started has Monitor files without a finished episode: nothing to plot yet.
    return sorted((r for r in runs if len(r.steps)), key=lambda r: (r.env_id, r.algo, r.seed))


def _seed_band(runs: Sequence[RunCurve], attr: str, window: int, points: int = 200) -> tuple[np.ndarray, ...]:
    """Mean, min and max over seeds of the rolling ``attr`` on a common step grid (up to the shortest run)."""
    end = min(int(r.steps[-1]) for r in runs)
    start = max(int(r.steps[0]) for r in runs)
    grid = np.linspace(start, end, points) if end > start else np.array([float(end)])
    curves = np.stack([np.interp(grid, r.steps, rolling_mean(getattr(r, attr), window)) for r in runs])
    return grid, curves.mean(axis=0), curves.min(axis=0), curves.max(axis=0)


def plot_learning_curves(runs: Sequence[RunCurve], out: Path, window: int = 100, dpi: int = 120) -> Path:
    """Plot reward and success rate vs steps (rows) per env id (columns) into ``out`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import EngFormatter

    if not runs:
        raise ValueError("no runs to plot")
    env_ids = sorted({r.env_id for r in runs})
    fig, axes = plt.subplots(2, len(env_ids), figsize=(max(7.0, 5.0 * len(env_ids)), 6.0), squeeze=False, sharex="col")
    for col, env_id in enumerate(env_ids):
        groups: dict[str, list[RunCurve]] = {}
        for r in runs:
            if r.env_id == env_id:
                groups.setdefault(r.algo, []).append(r)
        for algo, group in sorted(groups.items()):
            color = COLORS.get(algo)
            seeds = ",".join(str(r.seed) for r in group)
            for row, (attr, label) in enumerate((("reward", "episode reward"), ("success", "success rate"))):
                ax = axes[row, col]
                grid, mean, lo, hi = _seed_band(group, attr, window)
                ax.plot(grid, mean, color=color, label=f"{algo.upper()} (seed {seeds})")
                if len(group) > 1:
                    ax.fill_between(grid, lo, hi, color=color, alpha=0.2, linewidth=0)
                ax.set_ylabel(f"{label} (rolling {window} ep.)")
                ax.grid(True, alpha=0.3)
        axes[0, col].set_title(env_id)
        axes[1, col].set_xlabel("training env steps")
        axes[1, col].xaxis.set_major_formatter(EngFormatter())  # 100k, not 100000 (labels collide)
        axes[1, col].set_ylim(-0.02, 1.02)
        axes[0, col].legend(loc="lower right", fontsize="small")
    fig.suptitle("SB3 training curves (Monitor logs; stochastic training policy)")
    fig.tight_layout()
    try:
        write_atomic(out, lambda fh: fig.savefig(fh, format=image_format(out), dpi=dpi), binary=True)
    finally:
        plt.close(fig)
    return Path(out)


def plateau_change(steps: np.ndarray, values: np.ndarray, fraction: float = PLATEAU_FRACTION) -> tuple[float, float]:
    """(mean of ``values`` over the episodes ending in the last ``fraction`` of the steps, mean over
    the ``fraction`` before that); NaN where a stretch has no episode."""
    if not 0.0 < fraction <= 0.5:
        raise ValueError(f"fraction must be in (0, 0.5], got {fraction!r}")
    steps = np.asarray(steps, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    if steps.shape != values.shape or steps.ndim != 1 or not len(steps):
        raise ValueError("steps and values must be equal-length non-empty 1-D arrays")
    end = float(steps[-1])
    edges = (end * (1.0 - 2.0 * fraction), end * (1.0 - fraction), end)
    previous = values[(steps > edges[0]) & (steps <= edges[1])]
    last = values[(steps > edges[1]) & (steps <= edges[2])]
    mean = lambda v: float(v.mean()) if len(v) else float("nan")  # noqa: E731
    return mean(last), mean(previous)


def plateau_table(runs: Sequence[RunCurve], fraction: float = PLATEAU_FRACTION,
                  tolerance: float = PLATEAU_TOLERANCE, reward_tolerance: float = PLATEAU_REWARD_TOLERANCE) -> str:
    """Markdown table per algo x env: seeds, budget, training success rate in the last ``fraction``
    of the budget and in the stretch before (seed means), its change, the change of the mean
    episode reward, and whether both are within ``tolerance`` / ``reward_tolerance`` (flattened:
    the seed-mean curve, the one plotted and pooled in the leaderboard row); then the success
    change of each seed and how many seeds pass the same test on their own (noisier: a seed's
    stretch holds tens to thousands of episodes)."""
    groups: dict[tuple[str, str], list[RunCurve]] = {}
    for r in runs:
        groups.setdefault((r.algo, r.env_id), []).append(r)
    pct = round(100 * fraction)
    lines = [f"| algo | env | seeds | steps | success, last {pct} % | success, {pct} % before | change | "
             "reward change | flattened | success change per seed | seeds flat |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for (algo, env_id), group in sorted(groups.items()):
        success = np.array([plateau_change(r.steps, r.success, fraction) for r in group])  # (seeds, 2)
        reward = np.array([plateau_change(r.steps, r.reward, fraction) for r in group])
        seed_change, seed_reward_change = success[:, 0] - success[:, 1], reward[:, 0] - reward[:, 1]
        seeds_flat = int(np.sum((np.abs(seed_change) <= tolerance) & (np.abs(seed_reward_change) <= reward_tolerance)))
        (last, previous), (reward_last, reward_previous) = success.mean(axis=0), reward.mean(axis=0)
        change, reward_change = last - previous, reward_last - reward_previous
        if abs(change) > tolerance:
            flat = "no (success rising)" if change > 0 else "no (success falling)"
        elif abs(reward_change) > reward_tolerance:
            flat = "no (reward rising)" if reward_change > 0 else "no (reward falling)"
        else:
            flat = "yes"
        budget = "/".join(sorted({f"{int(r.steps[-1]) // 1000}k" for r in group}))
        lines.append(f"| {algo} | {env_id} | {','.join(str(r.seed) for r in group)} | {budget} | {last:.2f} | "
                     f"{previous:.2f} | {change:+.2f} | {reward_change:+.2f} | {flat} | "
                     f"{' '.join(f'{c:+.2f}' for c in seed_change)} | {seeds_flat}/{len(group)} |")
    return "\n".join(lines)


def evaluation_table(models: Path) -> str:
    """Markdown table of every checkpoint's metadata (``<algo>-<env_id>-seed<k>.json``): steps,
    wall time and the deterministic held-out evaluation written by :mod:`benchmarks.train`."""
    import json

    rows = []
    for meta_path in sorted(Path(models).glob("*.json")):
        if not RUN_PATTERN.fullmatch(meta_path.stem):
            continue
        meta = json.loads(meta_path.read_text())
        ev = meta.get("eval", {})
        rows.append((meta["algo"], meta["env_id"], int(meta["seed"]), int(meta["steps"]),
                     float(meta["wall_time_s"]) / 60.0, float(ev.get("success_rate", float("nan"))),
                     float(ev.get("collision_rate", float("nan")))))
    lines = ["| algo | env | seed | steps | wall [min] | success | collision |", "|---|---|---|---|---|---|---|"]
    lines += [f"| {a} | {e} | {k} | {n} | {w:.1f} | {sr:.2f} | {cr:.2f} |" for a, e, k, n, w, sr, cr in sorted(rows)]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point (see the module docstring)."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks.learning_curves", description=__doc__.split("\n")[0])
    parser.add_argument("--logs", type=Path, default=DEFAULT_LOGS,
                        help="Monitor log folder (default results/models/logs)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT,
                        help="PNG path (default results/models/learning_curves.png)")
    parser.add_argument("--window", type=int, default=100, help="rolling window in episodes (default 100)")
    parser.add_argument("--dpi", type=int, default=120, help="figure DPI (default 120)")
    parser.add_argument("--table", action="store_true",
                        help="print the evaluation table of the checkpoints' metadata (docs/rl.md) and exit")
    parser.add_argument("--plateau", action="store_true",
                        help=f"print the plateau check (training success and reward, last {PLATEAU_FRACTION:.0%}% of "
                             f"the budget vs the {PLATEAU_FRACTION:.0%}% before, tolerances {PLATEAU_TOLERANCE} and "
                             f"{PLATEAU_REWARD_TOLERANCE}) and exit")
    args = parser.parse_args(argv)
    if args.table:
        print(evaluation_table(args.logs.parent))
        return 0
    if args.plateau:
        print(plateau_table(load_runs(args.logs)))
        return 0
    runs = load_runs(args.logs)
    path = plot_learning_curves(runs, args.out, args.window, args.dpi)
    for r in runs:
        tail = slice(-args.window, None)
        print(f"{r.algo}-{r.env_id}-seed{r.seed}: {len(r.reward)} episodes, {int(r.steps[-1])} steps; last "
              f"{min(args.window, len(r.reward))} episodes: reward {r.reward[tail].mean():+.3f} "
              f"success {r.success[tail].mean():.2f}")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
