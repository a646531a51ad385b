"""Two versions of the paper planner side by side: replan cycle CPU time and episode outcomes.

Run ``python -m benchmarks.replan_ab --baseline REV [--envs a,b] [--episodes N] [--split test]
[--rounds R] [--json OUT]`` (``./run.sh bench replan_ab ...``). ``REV`` is any git revision of this
repository (checked out into a temporary worktree, removed afterwards) or, with ``--baseline-dir``,
another checkout. The *current* side is this checkout's working tree as it is.

Why processes and not one process: two versions of ``planners`` cannot be imported side by side.
So each round starts two worker processes at the same moment, one per version, each playing the
same episodes (the harness's evaluation seeds, :func:`benchmarks.runner.evaluation_seeds`) with
its version's ``PaperPlanner(env)`` (its own defaults and shipped SVM model, default search).
On the 2-core machine they then run on one core each in the same phase of the shared machine,
which a sequential A-then-B run does not guarantee (its phase drifts by tens of per cent within
minutes). Rounds alternate which one starts first. Per round and side it reports, as process CPU
time (``time.process_time``) of ``predict``: the replan cycle (the whole ``predict`` of each
replanning step, ``last_info["replanned"]``) median, p99 and mean, and every step's p99; then
the ratio current / baseline of each, per round, and their median over the rounds.

Outcomes: per episode the outcome (success / collision / time-out, off road), the step count and
a SHA-1 of the action sequence (float32 bytes). ``identical`` episodes drove the same actions bit
for bit (a behaviour-neutral change must keep every one); the rest are listed. Numbers depend on
the machine and its load: quote them with the command and the load printed.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["compare_outcomes", "main", "play_episodes", "round_ratios", "side_summary"]

REPO = Path(__file__).resolve().parents[1]
"""The checkout this module belongs to: the current side."""


# --------------------------------------------------------------------------- worker (either version)

def play_episodes(envs: Sequence[str], seeds: Sequence[int], max_steps: int | None = None) -> dict[str, Any]:
    """Play ``PaperPlanner(env)`` of the ``planners`` importable here on every (env, seed): per
    episode the outcome, steps, action digest, replan-cycle and per-step CPU times [s]."""
    import gymnasium as gym

    import overtake_env  # noqa: F401  (registers the ids)
    import planners
    from planners import PaperPlanner

    episodes = []
    for env_id in envs:
        env = gym.make(env_id)
        planner = PaperPlanner(env)
        for seed in seeds:
            obs, _ = env.reset(seed=int(seed))
            planner.reset()
            digest, cycles, steps = hashlib.sha1(), [], []
            info: dict[str, Any] = {}
            while max_steps is None or len(steps) < max_steps:
                c0 = time.process_time()
                action, _ = planner.predict(obs, deterministic=True)
                steps.append(time.process_time() - c0)
                if planner.last_info.get("replanned"):
                    cycles.append(steps[-1])
                digest.update(np.asarray(action, dtype=np.float32).tobytes())
                obs, _, terminated, truncated, info = env.step(action)
                if terminated or truncated:
                    break
            episodes.append({"env_id": env_id, "seed": int(seed), "outcome": _outcome(info), "steps": len(steps),
                             "actions_sha1": digest.hexdigest(), "cycle_s": cycles, "step_s": steps})
        env.close()
    return {"planners_file": str(Path(planners.__file__).resolve()), "episodes": episodes}


def _outcome(info: dict[str, Any]) -> str:
    if info.get("crashed"):
        return "collision"
    if info.get("is_success"):
        return "success"
    return "offroad" if info.get("offroad") else "timeout"


# --------------------------------------------------------------------------- statistics (pure)

def side_summary(result: dict[str, Any]) -> dict[str, float]:
    """Replan cycle median / p99 / mean and per-step p99 [ms] of one worker's result
    (:func:`benchmarks.planner_speed.summary`)."""
    from benchmarks.planner_speed import summary  # the driver's side only (a worker may be another version)

    cycles = summary([t for e in result["episodes"] for t in e["cycle_s"]])
    if cycles["n"] == 0:
        raise ValueError("no replanning step was timed (every episode empty?)")
    steps = summary([t for e in result["episodes"] for t in e["step_s"]])
    return {"replans": cycles["n"], "cycle_median_ms": cycles["median_ms"], "cycle_p99_ms": cycles["p99_ms"],
            "cycle_mean_ms": cycles["mean_ms"], "step_p99_ms": steps["p99_ms"]}


STATS = ("cycle_median_ms", "cycle_p99_ms", "cycle_mean_ms", "step_p99_ms")


def round_ratios(rounds: Sequence[dict[str, dict[str, float]]]) -> dict[str, dict[str, float]]:
    """Per statistic: the ratio current / baseline of every round and their median, min and max."""
    if not rounds:
        raise ValueError("need at least one round")
    out = {}
    for stat in STATS:
        r = [row["current"][stat] / row["baseline"][stat] for row in rounds]
        out[stat] = {"per_round": r, "median": float(np.median(r)), "min": float(min(r)), "max": float(max(r))}
    return out


def compare_outcomes(baseline: dict[str, Any], current: dict[str, Any]) -> dict[str, Any]:
    """Episode by episode (same env id and seed): equal outcomes, bit-identical action sequences
    and the list of episodes whose outcome differs."""
    key = lambda e: (e["env_id"], e["seed"])  # noqa: E731
    base = {key(e): e for e in baseline["episodes"]}
    cur = {key(e): e for e in current["episodes"]}
    if base.keys() != cur.keys():
        raise ValueError("the two sides played different episodes")
    differ = [{"env_id": k[0], "seed": k[1], "baseline": base[k]["outcome"], "current": cur[k]["outcome"]}
              for k in base if base[k]["outcome"] != cur[k]["outcome"]]
    identical = sum(base[k]["actions_sha1"] == cur[k]["actions_sha1"] for k in base)
    return {"episodes": len(base), "same_outcome": len(base) - len(differ), "identical": int(identical),
            "differ": differ}


# --------------------------------------------------------------------------- driver

@contextmanager
def baseline_checkout(rev: str | None, directory: Path | None) -> Iterator[Path]:
    """The baseline's checkout: ``directory`` as given, or a temporary git worktree of ``rev``."""
    if directory is not None:
        if not (directory / "planners" / "__init__.py").is_file():
            raise ValueError(f"--baseline-dir {directory} holds no planners/ package")
        yield directory.resolve()
        return
    probe = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}"],
                           capture_output=True, text=True)
    if probe.returncode != 0:
        raise ValueError(f"--baseline {rev!r} is not a commit of {REPO}")
    with tempfile.TemporaryDirectory(prefix="replan_ab_") as tmp:
        path = Path(tmp) / "baseline"
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", "--quiet", str(path),
                        probe.stdout.strip()], check=True)
        try:
            yield path
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(path)], check=False)


def _start_worker(checkout: Path, envs: Sequence[str], seeds: Sequence[int], max_steps: int | None,
                  out: Path) -> subprocess.Popen:
    """This file run as a script with only ``checkout`` on the path ahead of site-packages."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--envs", ",".join(envs),
           "--seeds", ",".join(map(str, seeds)), "--out", str(out)]
    if max_steps is not None:
        cmd += ["--max-steps", str(max_steps)]
    env = {**os.environ, "PYTHONPATH": str(checkout)}
    return subprocess.Popen(cmd, env=env, cwd=str(checkout))


def _run_pair(sides: dict[str, Path], order: Sequence[str], envs: Sequence[str], seeds: Sequence[int],
              max_steps: int | None, tmp: Path, k: int) -> dict[str, dict[str, Any]]:
    procs, outs = {}, {}
    for name in order:
        outs[name] = tmp / f"{name}_{k}.json"
        procs[name] = _start_worker(sides[name], envs, seeds, max_steps, outs[name])
    results = {}
    for name, proc in procs.items():
        if proc.wait() != 0:
            raise RuntimeError(f"the {name} worker (checkout {sides[name]}) failed with exit status {proc.returncode}")
        results[name] = json.loads(outs[name].read_text())
        if not Path(results[name]["planners_file"]).is_relative_to(sides[name]):
            raise RuntimeError(f"the {name} worker imported {results[name]['planners_file']}, not the one in "
                               f"{sides[name]} (an installed copy shadows PYTHONPATH?)")
    return results


def run(baseline: Path, envs: Sequence[str], seeds: Sequence[int], rounds: int,
        max_steps: int | None = None) -> dict[str, Any]:
    """``rounds`` side-by-side rounds of the baseline checkout against this one."""
    sides = {"baseline": baseline, "current": REPO}
    load = [os.getloadavg()]
    per_round, outcomes = [], None
    with tempfile.TemporaryDirectory(prefix="replan_ab_out_") as tmp:
        for k in range(rounds):
            order = ("baseline", "current") if k % 2 == 0 else ("current", "baseline")
            results = _run_pair(sides, order, envs, seeds, max_steps, Path(tmp), k)
            per_round.append({name: side_summary(results[name]) for name in sides})
            outcomes = outcomes or compare_outcomes(results["baseline"], results["current"])
            load.append(os.getloadavg())
    return {"baseline": str(baseline), "envs": list(envs), "seeds": list(seeds), "rounds": per_round,
            "ratios": round_ratios(per_round), "outcomes": outcomes, "load": load}


def format_report(result: dict[str, Any]) -> str:
    """The rounds, the ratios and the outcome comparison as text."""
    lines = [f"baseline {result['baseline']} vs current {REPO}; {len(result['envs'])} env(s) x "
             f"{len(result['seeds'])} seed(s) {result['seeds'][0]}..{result['seeds'][-1]}; process CPU ms; "
             f"load average (1/5/15 min) at start and after each round: "
             + " | ".join(" ".join(f"{x:.2f}" for x in row) for row in result["load"]),
             "round | side     | replans | cycle median | cycle p99 | cycle mean | step p99",
             "------+----------+---------+--------------+-----------+------------+---------"]
    for k, row in enumerate(result["rounds"]):
        for side in ("baseline", "current"):
            s = row[side]
            lines.append(f"{k:<5} | {side:<8} | {s['replans']:<7} | {s['cycle_median_ms']:<12.2f} | "
                         f"{s['cycle_p99_ms']:<9.2f} | {s['cycle_mean_ms']:<10.2f} | {s['step_p99_ms']:.2f}")
    lines.append("ratio current / baseline: median over rounds [min, max]")
    for stat, r in result["ratios"].items():
        lines.append(f"  {stat}: {r['median']:.3f} [{r['min']:.3f}, {r['max']:.3f}]")
    o = result["outcomes"]
    lines.append(f"outcomes: {o['same_outcome']} of {o['episodes']} episodes the same, {o['identical']} with "
                 f"bit-identical actions")
    lines += [f"  {d['env_id']} seed {d['seed']}: {d['baseline']} -> {d['current']}" for d in o["differ"]]
    return "\n".join(lines)


def _csv(text: str) -> list[str]:
    return [t for t in text.split(",") if t]


def main(argv: list[str] | None = None) -> None:
    """Command line (and, with ``--worker``, one side's worker)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", default=None, metavar="REV", help="git revision of the baseline planner")
    parser.add_argument("--baseline-dir", type=Path, default=None, metavar="DIR",
                        help="a checkout of the baseline instead of --baseline")
    parser.add_argument("--envs", default="", help="comma-separated env ids (default: every registered id)")
    parser.add_argument("--episodes", type=int, default=5, help="evaluation episodes per env (default 5)")
    parser.add_argument("--seed", type=int, default=0, help="offset of the evaluation seeds within the split")
    parser.add_argument("--split", default=None, help="evaluation seed split (default: the harness's)")
    parser.add_argument("--rounds", type=int, default=3, help="side-by-side rounds (default 3)")
    parser.add_argument("--max-steps", type=int, default=None, help="cut every episode after this many steps")
    parser.add_argument("--json", type=Path, default=None, metavar="OUT", help="also write the result as JSON")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--seeds", default="", help=argparse.SUPPRESS)
    parser.add_argument("--out", type=Path, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.max_steps is not None and args.max_steps < 1:
        parser.error("--max-steps must be >= 1")
    if args.worker:
        result = play_episodes(_csv(args.envs), [int(s) for s in _csv(args.seeds)], args.max_steps)
        args.out.write_text(json.dumps(result))
        return
    import overtake_env
    from benchmarks.runner import DEFAULT_SPLIT, evaluation_seeds

    if (args.baseline is None) == (args.baseline_dir is None):
        parser.error("give exactly one of --baseline REV and --baseline-dir DIR")
    envs = _csv(args.envs) or list(overtake_env.ENV_IDS)
    unknown = [e for e in envs if e not in overtake_env.ENV_IDS]
    if unknown:
        parser.error(f"--envs: unknown id(s) {unknown}; known: {', '.join(overtake_env.ENV_IDS)}")
    if args.rounds < 1:
        parser.error("--rounds must be >= 1")
    try:
        seeds = evaluation_seeds(args.episodes, args.seed, args.split or DEFAULT_SPLIT)
        with baseline_checkout(args.baseline, args.baseline_dir) as baseline:
            result = run(baseline, envs, seeds, args.rounds, args.max_steps)
    except ValueError as exc:
        parser.error(str(exc))
    print(format_report(result))
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=1) + "\n")
    if any(not math.isfinite(r["median"]) for r in result["ratios"].values()):
        sys.exit(1)


if __name__ == "__main__":
    if "--worker" in sys.argv and sys.path and Path(sys.path[0]).resolve() == Path(__file__).resolve().parent:
        sys.path.pop(0)  # run by path: this directory's modules (runner, metrics, ...) must not shadow anything
    main()
