"""``overtake-bench``: the benchmark harness's command line (also ``python -m benchmarks.cli``).

Subcommands::

    overtake-bench list
        registered policies, their kind, action config and whether they can run here
    overtake-bench leaderboard [--policies a,b] [--envs x,y] [--episodes N] [--seed S]
                               [--split {tuning,test}] [--train-seeds 0,1,2] [--workers W]
                               [--backend {local,ray}] [--out DIR] [--fresh]
                               [--reference results/leaderboard.csv] [--update-reference]
                               [--env-config JSON] [--planner-config JSON]
        every available policy x every env id x N evaluation seeds of the split (an RL policy: x
        every training seed's checkpoint present, pooled into one row) -> OUT/leaderboard.csv
        (per episode, the resumable cache), OUT/leaderboard.md (score ranking, mean and 95 % CI
        per metric, per-training-seed breakdown), OUT/leaderboard.png (score per env). OUT is a
        new runs/leaderboard/<UTC timestamp>/ (untracked) unless --out names one (resumed). Then
        every row is compared with the committed reference (non-timing columns); the exit status
        is 0 iff it reproduced. --update-reference (default suite only) also writes the
        reference's folder (results/): the only way the command writes there. --planner-config
        replaces PlannerConfig defaults of the planner policies only (an ablation or a tuning run
        beside the unchanged baselines; its rows get their own config_hash).
    overtake-bench ci [--policies a,b] [--thresholds benchmarks/ci_thresholds.json]
                      [--min-success X] [--max-collision Y] [--episodes N] [--envs x,y]
        a small fixed suite; exit status 1 if a policy's success rate is below its minimum or its
        collision rate above its maximum (command-line thresholds override the JSON file)

Configuration errors (an unknown policy or env id, an --env-config the env refuses) are usage
errors: exit status 2 with one line naming the key and the allowed values, before any episode runs.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shlex
import signal
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, NoReturn

DEFAULT_EPISODES = 40
"""Episodes per (policy, env) of the default leaderboard suite: 9 policies (RL: x 3 checkpoints) x 6 env
ids x 40 = 3600 episodes, sized to run in <= 15 min on 2 cores with a margin (50 took 14:44 here;
docs/benchmark.md, "Suite size"); ``--episodes 100`` runs 2.5 times the seeds and the time."""
DEFAULT_THRESHOLDS = Path(__file__).with_name("ci_thresholds.json")
REPO_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_REFERENCE = REPO_ROOT / "results" / "leaderboard.csv"
"""The committed reference results of the default suite."""
RUNS_DIR = Path("runs") / "leaderboard"
"""Where a leaderboard run goes without --out: runs/leaderboard/<UTC timestamp>/ (gitignored)."""


def _csv_list(text: str) -> list[str]:
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise argparse.ArgumentTypeError("expected a comma-separated list of names")
    return items


def _int_at_least(low: int) -> Callable[[str], int]:
    """An argparse ``type``: an integer >= ``low``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {value}")
        return value

    return parse


_positive_int = _int_at_least(1)
_non_negative_int = _int_at_least(0)


def _seed_list(text: str) -> list[int]:
    """An argparse ``type``: a comma-separated list of integers >= 0 (training seeds)."""
    return sorted({_non_negative_int(item) for item in _csv_list(text)})


def _rate(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a rate in [0, 1], got {text!r}") from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"expected a rate in [0, 1], got {value}")
    return value


def _json_object(option: str) -> Callable[[str], dict]:
    """An argparse type: the JSON object given to ``option``."""
    def parse(text: str) -> dict:
        try:
            value = json.loads(text)
        except json.JSONDecodeError as exc:
            raise argparse.ArgumentTypeError(f"{option} must be a JSON object: {exc}") from None
        if not isinstance(value, dict):
            raise argparse.ArgumentTypeError(f"{option} must be a JSON object")
        return value

    return parse


_env_config = _json_object("--env-config")
_planner_config = _json_object("--planner-config")


def _one_line(text: Any) -> str:
    return " ".join(str(text).split())


def _usage_error(parser: argparse.ArgumentParser, message: Any) -> NoReturn:
    """A configuration error: one line ``PROG: error: MESSAGE`` on stderr and exit status 2."""
    print(f"{parser.prog}: error: {_one_line(message)}", file=sys.stderr)
    raise SystemExit(2)


def _check_env_config(parser: argparse.ArgumentParser, policies: Sequence[str], envs: Sequence[str],
                      env_config: dict | None) -> None:
    """Build every env with ``env_config`` plus each policy's action config, as the workers will, so
    overtake_env's own validation rejects a bad key here (a usage error) instead of in a worker."""
    if env_config is None:
        return
    import gymnasium as gym

    import overtake_env  # noqa: F401  (registers the ids)
    from benchmarks.policies import policy_env_config

    seen: set[str] = set()
    for policy in policies:
        try:
            config = policy_env_config(policy, env_config)
        except (ValueError, TypeError) as exc:
            _usage_error(parser, f"--env-config: {exc}")
        for env_id in envs:
            text = f"{env_id} {json.dumps(config, sort_keys=True, default=str)}"
            if text in seen:
                continue
            seen.add(text)
            try:
                gym.make(env_id, config=config).close()
            except (ValueError, TypeError) as exc:
                _usage_error(parser, f"--env-config on {env_id}: {exc}")


def _check_planner_config(parser: argparse.ArgumentParser, policies: Sequence[str], planner_config: dict) -> None:
    """A usage error unless ``planner_config`` is a valid PlannerConfig override and a planner policy runs."""
    from benchmarks.policies import check_planner_config, takes_planner_config

    if not any(takes_planner_config(p) for p in policies):
        _usage_error(parser, f"--planner-config applies to the planner policies (paper, paper-only, heuristic); "
                             f"none of {', '.join(policies)} is one")
    try:
        check_planner_config(planner_config)
    except (TypeError, ValueError) as exc:
        _usage_error(parser, f"--planner-config: {exc}")


def _check_seeds(parser: argparse.ArgumentParser, episodes: int, seed: int) -> None:
    """A suite must stay inside its split: ``--seed + --episodes`` at most the split's size."""
    from benchmarks.runner import SPLIT_SIZE

    if seed + episodes > SPLIT_SIZE:
        _usage_error(parser, f"--seed + --episodes must be <= {SPLIT_SIZE} (the seeds of one split), "
                             f"got {seed} + {episodes}")


def _check_names(parser: argparse.ArgumentParser, policies: Sequence[str], envs: Sequence[str]) -> None:
    import overtake_env
    from benchmarks.policies import list_policies

    known = list_policies()
    for p in policies:
        if p not in known:
            _usage_error(parser, f"unknown policy {p!r}; registered: {', '.join(known)}")
    for e in envs:
        if e not in overtake_env.ENV_IDS:
            _usage_error(parser, f"unknown env id {e!r}; expected one of {', '.join(overtake_env.ENV_IDS)}")


def _add_suite_arguments(p: argparse.ArgumentParser, episodes: int | None, seed: int | None,
                         split: str | None) -> None:
    p.add_argument("--policies", type=_csv_list, default=None,
                   help="comma-separated policy names (default: every registered one that can run here)")
    p.add_argument("--envs", type=_csv_list, default=None, help="comma-separated env ids (default: all)")
    p.add_argument("--episodes", type=_positive_int, default=episodes,
                   help=f"episodes per (policy, env) (default: {episodes})")
    p.add_argument("--seed", type=_non_negative_int, default=seed,
                   help="offset of the evaluation seeds: episodes use seeds BASE + SEED + i, BASE = 10000 (tuning) "
                        f"or 30000 (test) (default: {seed})")
    p.add_argument("--split", choices=("tuning", "test"), default=split,
                   help="evaluation seeds: 'tuning' (tune rules and hyperparameters here) or 'test' (report "
                        f"results here) (default: {split or 'the thresholds file, else test'})")
    p.add_argument("--train-seeds", type=_seed_list, default=None,
                   help="comma-separated training seeds of the RL checkpoints to evaluate, each on the same "
                        "episodes and pooled into one row (default: every seed present)")
    p.add_argument("--workers", type=_positive_int, default=os.cpu_count() or 1,
                   help="parallel worker processes (default: all cores)")
    p.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="local multiprocessing pool or Ray core tasks (default: local); ray joins the "
                        "cluster named by $RAY_ADDRESS, else starts a local Ray with --workers CPUs")
    p.add_argument("--env-config", type=_env_config, default=None, help="JSON env config applied to every env")
    p.add_argument("--fresh", action="store_true",
                   help="recompute episodes even if the CSV has them (cached rows of changed code, model files "
                        "or package versions are recomputed anyway)")
    p.add_argument("--no-progress", action="store_true", help="no tqdm progress bar")


def build_parser() -> argparse.ArgumentParser:
    """The argparse parser of ``overtake-bench``."""
    parser = argparse.ArgumentParser(prog="overtake-bench", description="The overtake-env benchmark harness.",
                                     epilog=__doc__.split("\n\n", 1)[1],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True,
                                metavar="{list,leaderboard,ci," + ",".join(DELEGATED) + "}")
    for name, (_, _, help_text) in DELEGATED.items():  # listed in --help; parsed by their own module
        sub.add_parser(name, help=help_text, add_help=False)
    sub.add_parser("list", help="list registered policies and whether they can run here")
    lb = sub.add_parser("leaderboard", help="run the leaderboard suite, write csv, md and png, check the reference")
    _add_suite_arguments(lb, DEFAULT_EPISODES, 0, "test")
    lb.add_argument("--out", type=Path, default=None,
                    help=f"output folder, resumed if it has a leaderboard.csv (default: a new {RUNS_DIR}/<UTC time>/)")
    lb.add_argument("--reference", type=Path, default=DEFAULT_REFERENCE,
                    help="reference per-episode CSV to compare with (default: the committed results/leaderboard.csv)")
    lb.add_argument("--update-reference", action="store_true",
                    help="also write csv, md and png into the reference's folder (the default suite only)")
    lb.add_argument("--planner-config", type=_planner_config, default=None,
                    help="JSON PlannerConfig fields replacing the defaults of the planner policies (paper, "
                         "paper-only, heuristic), e.g. '{\"vo\": {\"k_sigma\": 2.5}}'; the other policies run "
                         "as they are (an ablation beside them in one run)"),
    ci = sub.add_parser("ci", help="small fixed suite; non-zero exit if thresholds are violated")
    _add_suite_arguments(ci, None, None, None)
    ci.add_argument("--thresholds", type=Path, default=DEFAULT_THRESHOLDS,
                    help=f"JSON thresholds file (default: {DEFAULT_THRESHOLDS.name} beside this module)")
    ci.add_argument("--min-success", type=_rate, default=None, help="minimum success rate for every policy")
    ci.add_argument("--max-collision", type=_rate, default=None, help="maximum collision rate for every policy")
    ci.add_argument("--out", type=Path, default=None, help="also write ci.csv and ci.md to this folder")
    return parser


# --------------------------------------------------------------------------- subcommands

def _cmd_list() -> int:
    import overtake_env
    from benchmarks.policies import get_policy_spec, list_policies, policy_availability, policy_train_seeds

    env0 = next(iter(overtake_env.ENV_IDS))
    print(f"{'policy':<16} {'kind':<9} {'action':<38} status / description")
    for name in list_policies():
        spec = get_policy_spec(name)
        action = (spec.action_config or {"action": {"type": "continuous", "normalized": False}})["action"]
        reason = policy_availability(name, env0)
        seeds = policy_train_seeds(name, env0)
        status = "ok" if reason is None else f"UNAVAILABLE ({reason})"
        if reason is None and seeds is not None:
            status += f" (training seeds {', '.join(map(str, seeds))} on {env0})"
        print(f"{name:<16} {spec.kind:<9} {json.dumps(action):<38} {status}; {spec.description}")
    return 0


def _non_default_suite(args: argparse.Namespace) -> list[str]:
    """The options of a leaderboard command that change the default suite."""
    changed = [name for name, value in (("--policies", args.policies), ("--envs", args.envs),
                                        ("--train-seeds", args.train_seeds), ("--env-config", args.env_config),
                                        ("--planner-config", args.planner_config))
               if value is not None]
    if args.episodes != DEFAULT_EPISODES:
        changed.append("--episodes")
    if args.seed != 0:
        changed.append("--seed")
    if args.split != "test":
        changed.append("--split")
    return changed


def _run_dir() -> Path:
    """A new run folder runs/leaderboard/<UTC timestamp>/ (a suffix if two runs start in one second)."""
    from datetime import datetime, timezone

    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    for k in range(1000):
        out = RUNS_DIR / (stamp if k == 0 else f"{stamp}-{k}")
        try:
            out.mkdir(parents=True)
            return out
        except FileExistsError:
            continue
    raise RuntimeError(f"could not create a run folder under {RUNS_DIR}")


def _check_reference(result: Any, reference: Path) -> bool:
    """Print how the run compares with the reference CSV; True iff it reproduced."""
    from benchmarks.leaderboard import compare_with_reference, comparison_report
    from benchmarks.results_io import read_rows

    try:
        ref_rows = read_rows(reference)
    except ValueError as exc:
        print(f"[overtake-bench] cannot read the reference: {exc}")
        return False
    comparison = compare_with_reference(result.rows, ref_rows)
    for line in comparison_report(comparison, result.rows, ref_rows, str(reference)):
        print(f"[overtake-bench] {line}")
    return comparison.reproduced


def _cmd_leaderboard(args: argparse.Namespace, argv: Sequence[str], parser: argparse.ArgumentParser) -> int:
    import overtake_env
    from benchmarks.leaderboard import write_report
    from benchmarks.policies import list_policies
    from benchmarks.results_io import write_rows_atomic
    from benchmarks.runner import run_suite

    envs = args.envs or list(overtake_env.ENV_IDS)
    policies = args.policies or list_policies()
    if args.update_reference and _non_default_suite(args):
        _usage_error(parser, f"--update-reference writes the committed reference, which is the default suite; "
                     f"drop {', '.join(_non_default_suite(args))}")
    _check_seeds(parser, args.episodes, args.seed)
    _check_env_config(parser, policies, envs, args.env_config)
    if args.planner_config is not None:
        _check_planner_config(parser, policies, args.planner_config)
    out: Path = args.out if args.out is not None else _run_dir()
    csv_path = out / "leaderboard.csv"
    print(f"[overtake-bench] leaderboard run -> {out}/", file=sys.stderr)
    result = run_suite(policies, envs, args.episodes, args.seed, args.env_config, csv_path, args.backend,
                       args.workers, progress=not args.no_progress, fresh=args.fresh, train_seeds=args.train_seeds,
                       split=args.split, planner_config=args.planner_config)
    if not result.rows:
        print("[overtake-bench] no policy could run; nothing written", file=sys.stderr)
        return 1
    command = "overtake-bench " + shlex.join(["leaderboard", *argv])
    paths = write_report(result.rows, out, command, result.skipped, computed=result.computed, cached=result.cached)
    print(f"[overtake-bench] {result.computed} episodes run, {result.cached} from cache; wrote {csv_path}, "
          + ", ".join(str(p) for p in paths.values()))
    if args.update_reference:
        folder = args.reference.parent
        write_rows_atomic(args.reference, result.rows)
        written = write_report(result.rows, folder, command, result.skipped, stem=args.reference.stem,
                               computed=result.computed, cached=result.cached)
        print(f"[overtake-bench] reference updated: {args.reference}, " + ", ".join(str(p) for p in written.values()))
        return 0
    return 0 if _check_reference(result, args.reference) else 1


def load_thresholds(path: Path) -> dict[str, Any]:
    """Read and check a CI thresholds file ({"suite": {...}, "policies": {name: {"min_success", "max_collision"}}})."""
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ValueError(f"thresholds file {path} does not exist") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"thresholds file {path} is not valid JSON: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("policies", {}), dict):
        raise ValueError(f"thresholds file {path} must be an object with a 'policies' object")
    for name, entry in data.get("policies", {}).items():
        if not isinstance(entry, dict) or set(entry) - {"min_success", "max_collision", "note"}:
            raise ValueError(f"{path}: policies.{name} must be an object with keys min_success / max_collision "
                             "(/ note)")
        for key in ("min_success", "max_collision"):
            v = entry.get(key)
            if v is not None and not (isinstance(v, (int, float)) and not isinstance(v, bool) and 0 <= v <= 1):
                raise ValueError(f"{path}: policies.{name}.{key} must be null or a rate in [0, 1], got {v!r}")
    suite = data.get("suite", {})
    if not isinstance(suite, dict) or set(suite) - {"episodes", "seed", "envs", "split"}:
        raise ValueError(f"{path}: 'suite' must be an object with keys episodes / seed / split / envs")
    if suite.get("split", "test") not in ("tuning", "test"):
        raise ValueError(f"{path}: suite.split must be 'tuning' or 'test', got {suite['split']!r}")
    return data


def _cmd_ci(args: argparse.Namespace, argv: Sequence[str], parser: argparse.ArgumentParser) -> int:
    import overtake_env
    from benchmarks.leaderboard import aggregate, write_report
    from benchmarks.runner import run_suite

    try:
        data = load_thresholds(args.thresholds)
    except ValueError as exc:
        _usage_error(parser, exc)
    suite = data.get("suite", {})
    envs = args.envs or suite.get("envs") or list(overtake_env.ENV_IDS)
    table = data.get("policies", {})
    policies = args.policies or [n for n, t in table.items()
                                 if t.get("min_success") is not None or t.get("max_collision") is not None]
    if not policies:
        _usage_error(parser, "no policy to check: give --policies or thresholds in the JSON file")
    _check_names(parser, policies, envs)
    episodes = args.episodes or int(suite.get("episodes", 5))
    seed = args.seed if args.seed is not None else int(suite.get("seed", 0))
    split = args.split or suite.get("split", "test")
    _check_seeds(parser, episodes, seed)
    _check_env_config(parser, policies, envs, args.env_config)
    csv_path = args.out / "ci.csv" if args.out else None
    result = run_suite(policies, envs, episodes, seed, args.env_config, csv_path, args.backend, args.workers,
                       progress=not args.no_progress, fresh=args.fresh, train_seeds=args.train_seeds, split=split)
    failed = False
    for (policy, env_id), reason in result.skipped.items():
        print(f"FAIL {policy} on {env_id}: unavailable: {reason}")
        failed = True
    pooled = aggregate([dict(r, env_id="all") for r in result.rows])
    per_env = aggregate(result.rows)
    print(f"{'policy':<16} {'env':<22} {'n':>4} {'success':>22} {'collision':>22}")
    for policy in policies:
        for env_id in [*envs, "all"]:
            e = (pooled if env_id == "all" else per_env).get((policy, env_id))
            if e is not None:
                print(f"{policy:<16} {env_id:<22} {e['episodes'].n:>4} {e['success'].format():>22} "
                      f"{e['collision'].format():>22}")
    for policy in policies:
        e = pooled.get((policy, "all"))
        if e is None:
            continue
        limits = dict(table.get(policy, {}))
        if args.min_success is not None:
            limits["min_success"] = args.min_success
        if args.max_collision is not None:
            limits["max_collision"] = args.max_collision
        success, collision = e["success"].value, e["collision"].value
        checks = []
        if limits.get("min_success") is not None:
            ok = success >= limits["min_success"]
            checks.append(ok)
            print(f"{'ok  ' if ok else 'FAIL'} {policy}: success rate {success:.3f} (min {limits['min_success']})")
        if limits.get("max_collision") is not None:
            ok = collision <= limits["max_collision"]
            checks.append(ok)
            print(f"{'ok  ' if ok else 'FAIL'} {policy}: collision rate {collision:.3f} "
                  f"(max {limits['max_collision']})")
        if not checks:
            print(f"note {policy}: no threshold set (success {success:.3f}, collision {collision:.3f})")
        failed |= not all(checks)
    if args.out and result.rows:
        write_report(result.rows, args.out, "overtake-bench " + shlex.join(["ci", *argv]), result.skipped, stem="ci",
                     computed=result.computed, cached=result.cached)
    print("ci: FAILED" if failed else "ci: passed")
    return 1 if failed else 0


DELEGATED = {
    "reproduce": ("benchmarks.figures", "main", "paper Figures 1, 7-10 and episode videos -> results/figures/"),
    "table1": ("benchmarks.table1", "main",
               "Table I: SVM-reduced search vs heuristic perturbation -> results/table1.*"),
    "train": ("benchmarks.train", "main", "train an SB3 agent -> results/models/<algo>-<env>-seed<k>.zip"),
    "learning-curves": ("benchmarks.learning_curves", "main", "plot the SB3 learning curves"),
    "svm-dataset": ("benchmarks.svm_dataset", "main_generate", "generate the selector's labelled data set"),
    "svm-train": ("benchmarks.svm_dataset", "main_train", "train the SVM-RBF primitive selector"),
    "planner-speed": ("benchmarks.planner_speed", "main", "replan cycle and stages vs Frenet, toppra"),
    "replan-ab": ("benchmarks.replan_ab", "main", "two planner versions side by side: replan cycle, outcomes"),
    "env-speed": ("benchmarks.env_speed", "main", "env steps/s against highway-fast-v0"),
}
"""Subcommands that hand their arguments to another module's ``main`` (``overtake-bench NAME --help``)."""


class Interrupted(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C's KeyboardInterrupt; ``signum`` gives the exit status 128 + signum."""

    def __init__(self, signum: int) -> None:
        super().__init__(f"signal {signum}")
        self.signum = signum


@contextlib.contextmanager
def _sigterm_raises_interrupted() -> Iterator[None]:
    """While inside, SIGTERM (``timeout``, a job scheduler) raises :class:`Interrupted`, so an
    interrupted suite saves its finished episodes (``benchmarks.runner.run_suite``); the previous
    handler is restored on exit. A no-op outside the main thread (signals go there only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum: int, frame: Any) -> None:
        raise Interrupted(signum)

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``overtake-bench`` / ``python -m benchmarks.cli``; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in DELEGATED:
        import importlib

        module, function, _ = DELEGATED[argv[0]]
        status = getattr(importlib.import_module(module), function)(argv[1:])
        return int(status or 0)
    parser = build_parser()
    args = parser.parse_args(argv)
    rest = argv[1:]
    if args.command == "list":
        return _cmd_list()
    try:
        with _sigterm_raises_interrupted():
            if args.command == "leaderboard":
                import overtake_env

                _check_names(parser, args.policies or [], args.envs or list(overtake_env.ENV_IDS))
                return _cmd_leaderboard(args, rest, parser)
            return _cmd_ci(args, rest, parser)
    except KeyboardInterrupt as exc:
        saved = " (finished episodes are in the CSV under --out; rerun the same command to resume)" \
            if getattr(args, "out", None) is not None else ""
        print(f"[overtake-bench] interrupted{saved}", file=sys.stderr)
        return 128 + (exc.signum if isinstance(exc, Interrupted) else signal.SIGINT)


if __name__ == "__main__":
    sys.exit(main())
