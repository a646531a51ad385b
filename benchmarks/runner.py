"""Episode runner of the benchmark harness: one episode -> one row of metrics; suites of
episodes on an execution backend (:mod:`benchmarks.backends`), cached in a per-episode CSV
(:mod:`benchmarks.results_io`). The metrics are :mod:`benchmarks.metrics`' (nuPlan's definitions).

Seeds. Evaluation episodes use ``SPLITS[split] + seed + i`` (i = 0 .. episodes-1, ``seed`` >= 0,
``seed + episodes`` <= :data:`SPLIT_SIZE`): the ``tuning`` split (seeds 10_000-19_999) is where
rules and hyperparameters are tuned, the ``test`` split (30_000-39_999, the default of the
leaderboard, Table I and CI) is only evaluated on; 20_000-29_999 are retired (an earlier session
looked at them). Training scripts draw their env seeds below ``TRAINING_SEED_LIMIT`` (10_000), so
no evaluation scenario is ever seen in training. Episodes are deterministic (the env draws from
its seeded ``np_random``, the policies are deterministic), so every backend gives the same rows
for the same seeds.

A row: the key (``policy``, ``env_id``, ``seed``, ``train_seed`` (the training seed of a trained
policy's checkpoint; empty for the others), ``config_hash`` (of the effective env config, see
:func:`config_hash`)), the metrics of :func:`benchmarks.metrics.episode_metrics`, ``wall_time_s``
and ``cpu_time_s`` (the whole episode, env included; CPU time of the worker process),
``version`` (overtake-env's) and ``code_hash``. Planning times are the wall time of
``policy.predict`` measured around every call; ``fallbacks`` is ``policy.last_info["fallbacks"]``
after the last step (NaN if the policy reports none). Only the :data:`TIMING_FIELDS` differ
between two runs of the same episode.

Training seeds. A trained policy (``benchmarks.policies.policy_train_seeds`` is not None, the SB3
agents) has one checkpoint per training seed; a suite runs every training seed present (or the
ones asked for) on the same evaluation seeds, one row per (policy, env, seed, training seed).

Cache. The per-episode CSV is the cache: rows whose (policy, env_id, seed, train_seed,
config_hash) are already there are not recomputed while their ``code_hash`` (the fingerprint of
the code the policy, env and harness import, model files and package versions,
:func:`benchmarks.policies.policy_code_hash`) equals the current one and they have every column;
other rows are recomputed. Episodes run one task each and their rows stream back as they finish;
the file is rewritten through a temp file + ``os.replace`` at most every
:data:`CHECKPOINT_INTERVAL_S` seconds and once more when the suite ends, also when it is
interrupted (Ctrl-C, SIGTERM through the CLI, a failed episode), so the CSV is never half
written and a resumed run recomputes no finished episode (after a hard kill, at most the last
interval's).
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import math
import time
from collections import OrderedDict
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.backends import BACKENDS, local_backend, ray_backend, ray_init_kwargs
from benchmarks.metrics import COMFORT_BOUNDS, episode_metrics
from benchmarks.policies import (
    check_planner_config,
    check_train_seed,
    get_policy_spec,
    list_policies,
    make_policy,
    policy_availability,
    policy_code_hash,
    policy_env_config,
    policy_train_seeds,
    takes_planner_config,
)
from benchmarks.results_io import (
    KEY_FIELDS,
    ROW_FIELDS,
    TIMING_FIELDS,
    image_format,
    read_rows,
    row_is_complete,
    write_atomic,
    write_rows_atomic,
)

CHECKPOINT_INTERVAL_S = 5.0
"""At most this often [s] the suite rewrites the per-episode CSV while episodes finish."""
SPLITS = {"tuning": 10_000, "test": 30_000}
"""Evaluation split -> its first seed. Tune on ``tuning``; report ``test``."""
SPLIT_SIZE = 10_000
"""Seeds per split: a split's seeds are SPLITS[split] .. SPLITS[split] + SPLIT_SIZE - 1."""
RETIRED_SEEDS = range(20_000, 30_000)
"""Seeds an earlier session looked at while tuning: in no split."""
DEFAULT_SPLIT = "test"
"""The split of the leaderboard, Table I and CI."""
EVAL_SEED_BASE = min(SPLITS.values())
"""Lowest evaluation seed (every evaluation seed is >= this)."""
TRAINING_SEED_LIMIT = 10_000
"""Training must use env seeds < this (disjoint from every evaluation seed)."""

__all__ = [
    "BACKENDS",
    "COMFORT_BOUNDS",
    "DEFAULT_SPLIT",
    "EVAL_SEED_BASE",
    "EpisodeTask",
    "KEY_FIELDS",
    "ROW_FIELDS",
    "SPLITS",
    "SuiteResult",
    "TIMING_FIELDS",
    "TRAINING_SEED_LIMIT",
    "check_split",
    "config_hash",
    "episode_metrics",
    "evaluation_seeds",
    "image_format",
    "ray_init_kwargs",
    "read_rows",
    "row_key",
    "run_episode",
    "run_episodes",
    "run_suite",
    "run_task",
    "runtime_platform",
    "split_of_seed",
    "suite_train_seeds",
    "write_atomic",
    "write_rows_atomic",
]


# --------------------------------------------------------------------------- seeds and keys

def check_split(split: Any) -> str:
    """``split`` if it names one of :data:`SPLITS`, else a ValueError naming the allowed ones."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {sorted(SPLITS)}, got {split!r}")
    return split


def evaluation_seeds(episodes: int, seed: int = 0, split: str = DEFAULT_SPLIT) -> list[int]:
    """The fixed evaluation seeds SPLITS[split] + seed + i, i < episodes (disjoint from training)."""
    for name, value, low in (("episodes", episodes, 1), ("seed", seed, 0)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    if int(seed) + int(episodes) > SPLIT_SIZE:
        raise ValueError(f"seed + episodes must be <= {SPLIT_SIZE} (the size of a split), got {seed} + {episodes}")
    return [SPLITS[check_split(split)] + int(seed) + i for i in range(int(episodes))]


def split_of_seed(seed: int) -> str | None:
    """The split an evaluation seed belongs to (None: a training, retired or out-of-range seed)."""
    return next((name for name, base in SPLITS.items() if base <= seed < base + SPLIT_SIZE), None)


def config_hash(env_config: dict | None, planner_config: dict | None = None) -> str:
    """12-hex-digit SHA-1 of the canonical JSON of an effective env config ({} for defaults), and of a
    planner policy's ``planner_config`` override if one is given (None: the env config's hash alone,
    so rows without an override keep their hash)."""
    payload: Any = env_config or {}
    if planner_config is not None:
        payload = {"env_config": payload, "planner_config": planner_config}
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:12]


EpisodeKey = tuple[str, str, int, int | None, str]
"""(policy, env_id, seed, train_seed, config_hash): one episode, the cache key."""


def row_key(row: dict[str, Any]) -> EpisodeKey:
    """The :data:`KEY_FIELDS` of a row (the cache key; equal to its task's :meth:`EpisodeTask.key`)."""
    train_seed = row.get("train_seed")
    return (row["policy"], row["env_id"], int(row["seed"]), None if train_seed is None else int(train_seed),
            row["config_hash"])


@dataclass(frozen=True)
class EpisodeTask:
    """One episode to run: policy name, env id, seed, the user's env config (before the policy's
    action config is merged in), for a trained policy the training seed of its checkpoint and, for
    a planner policy, a :class:`planners.config.PlannerConfig` override (``planner_config``, nested
    dict; part of the cache key through :func:`config_hash`)."""

    policy: str
    env_id: str
    seed: int
    env_config: dict | None = None
    train_seed: int | None = None
    planner_config: dict | None = None

    def __post_init__(self) -> None:
        if self.train_seed is not None:
            check_train_seed(self.train_seed)
        if self.planner_config is not None and not takes_planner_config(self.policy):
            raise ValueError(f"policy {self.policy!r} is not a planner policy; planner_config must be None")

    def effective_config(self) -> dict:
        return policy_env_config(self.policy, self.env_config)

    def key(self) -> EpisodeKey:
        return (self.policy, self.env_id, int(self.seed), None if self.train_seed is None else int(self.train_seed),
                config_hash(self.effective_config(), self.planner_config))

    def group(self) -> tuple[str, str, int | None, str]:
        """What one env + policy instance serves: the key without the evaluation seed."""
        policy, env_id, _, train_seed, chash = self.key()
        return policy, env_id, train_seed, chash

    def code_hash(self) -> str:
        """:func:`benchmarks.policies.policy_code_hash` of this task's policy, env and training seed."""
        return policy_code_hash(self.policy, self.env_id, self.train_seed)


# --------------------------------------------------------------------------- one episode

def _version() -> str:
    try:
        import overtake_env

        return str(overtake_env.__version__)
    except Exception:  # pragma: no cover - the package is always importable in this repo
        return "unknown"


def _scenario_reference(env: Any) -> tuple[float | None, float | None]:
    """(reference speed, speed limit of the ego's lane) of the scenario just reset [m/s], from the
    env's public config and road (None where the env has none)."""
    base = env.unwrapped
    reference = base.config.get("reference_speed") if isinstance(getattr(base, "config", None), dict) else None
    lane = getattr(getattr(base, "vehicle", None), "lane", None)
    limit = getattr(lane, "speed_limit", None)
    return (None if reference is None else float(reference)), (None if limit is None else float(limit))


def _make_env(env_id: str, env_config: dict) -> Any:
    import gymnasium as gym

    import overtake_env  # noqa: F401  (registers the ids, also in a spawned worker)

    return gym.make(env_id, config=env_config)


def _play(env: Any, policy: Any, seed: int) -> dict[str, Any]:
    """Run one episode of ``policy`` on ``env`` from ``reset(seed=seed)``; return its metrics."""
    wall_start, cpu_start = time.perf_counter(), time.process_time()
    obs, reset_info = env.reset(seed=int(seed))
    reference_speed, speed_limit = _scenario_reference(env)
    if hasattr(policy, "reset"):
        policy.reset()
    infos, rewards, planning_times, emergency = [], [], [], []
    state, episode_start, emergencies = None, True, 0
    while True:
        start = time.perf_counter()
        action, state = policy.predict(obs, state=state, episode_start=np.array([episode_start]), deterministic=True)
        planning_times.append(time.perf_counter() - start)
        count = _emergency_count(policy)
        emergency.append(count is not None and count > emergencies)
        emergencies = emergencies if count is None else count
        episode_start = False
        obs, reward, terminated, truncated, info = env.step(action)
        infos.append(info)
        rewards.append(float(reward))
        if terminated or truncated:
            break
    last_info = getattr(policy, "last_info", None)
    fallbacks = math.nan
    if isinstance(last_info, dict) and last_info.get("fallbacks") is not None:
        fallbacks = float(last_info["fallbacks"])
    reports = _emergency_count(policy) is not None
    metrics = episode_metrics(infos, rewards, planning_times, fallbacks, initial_info=reset_info,
                              reference_speed=reference_speed, speed_limit=speed_limit,
                              emergency=emergency if reports else None)
    return {**metrics, "wall_time_s": time.perf_counter() - wall_start, "cpu_time_s": time.process_time() - cpu_start}


def _emergency_count(policy: Any) -> int | None:
    """The policy's running count of emergency-braking steps (``last_info["emergency_steps"]``), if it reports one."""
    info = getattr(policy, "last_info", None)
    value = info.get("emergency_steps") if isinstance(info, dict) else None
    return None if value is None else int(value)


@functools.cache
def runtime_platform() -> str:
    """Where an episode ran, as far as its floating point depends on it: the machine and the highest
    SIMD level NumPy dispatches its kernels to on this CPU (e.g. ``x86_64 X86_V4`` with AVX-512,
    ``x86_64 X86_V3`` with AVX2). NumPy picks its kernels of sin, cos, exp, ... at run time, and
    they differ in the last bits between levels, so a closed-loop episode can differ in its last
    bits, and then diverge, on another CPU (the ``platform`` column; docs/benchmark.md)."""
    import platform

    try:
        from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    except ImportError:  # another NumPy layout: the machine alone
        return platform.machine()
    active = [name for name in __cpu_dispatch__ if __cpu_features__.get(name)]
    return f"{platform.machine()} {active[-1] if active else 'baseline'}"


def _row(task: EpisodeTask, metrics: dict[str, Any], code_hash: str) -> dict[str, Any]:
    row = {**dict(zip(KEY_FIELDS, task.key(), strict=True)), "version": _version(), "code_hash": code_hash,
           "platform": runtime_platform(), **metrics}
    return {k: row[k] for k in ROW_FIELDS}


def _make_task_policy(task: EpisodeTask) -> Any:
    return make_policy(task.policy, task.env_id, task.env_config, train_seed=task.train_seed,
                       planner_config=task.planner_config)


def run_episode(policy_name: str, env_id: str, seed: int, env_config: dict | None = None,
                train_seed: int | None = None, planner_config: dict | None = None) -> dict[str, Any]:
    """Run one evaluation episode of a registered policy (``train_seed``: which checkpoint of a
    trained policy, None for the lowest; ``planner_config``: a planner policy's config override)
    and return its row (see module docstring)."""
    task = EpisodeTask(policy_name, env_id, int(seed), env_config, train_seed, planner_config)
    config = task.effective_config()
    env = _make_env(env_id, config)
    try:
        policy = _make_task_policy(task)
        return _row(task, _play(env, policy, seed), task.code_hash())
    finally:
        env.close()


# --------------------------------------------------------------------------- workers

WORKER_CACHE_SIZE = 4
"""Groups (:meth:`EpisodeTask.group`) whose env and policy a worker keeps: the tasks arrive
ordered by group, so a few suffice, and the memory of a long suite stays bounded."""
_WORKER_CACHE: OrderedDict[tuple[str, str, int | None, str], tuple[Any, Any, str]] = OrderedDict()
"""Per-process :meth:`EpisodeTask.group` -> (env, policy, code hash), least recently used first."""


def run_task(task: EpisodeTask, cache: OrderedDict | None = None,
             cache_size: int = WORKER_CACHE_SIZE) -> dict[str, Any]:
    """Run one episode in this process and return its row, reusing the env and policy of its
    (policy, env, training seed, config) group from ``cache`` (default: this worker process's
    cache; the least recently used group beyond ``cache_size`` is closed and dropped)."""
    if isinstance(cache_size, bool) or not isinstance(cache_size, int) or cache_size < 1:
        raise ValueError(f"cache_size must be an integer >= 1, got {cache_size!r}")
    cache = _WORKER_CACHE if cache is None else cache
    key = task.group()
    if key in cache:
        cache.move_to_end(key)
    else:
        env = _make_env(task.env_id, task.effective_config())
        try:
            cache[key] = (env, _make_task_policy(task), task.code_hash())
        except BaseException:
            env.close()
            raise
        while len(cache) > cache_size:
            cache.popitem(last=False)[1][0].close()
    env, policy, code_hash = cache[key]
    try:
        metrics = _play(env, policy, task.seed)
    except Exception as exc:  # name the episode: a worker's traceback alone does not
        trained = "" if task.train_seed is None else f" (training seed {task.train_seed})"
        raise RuntimeError(f"episode failed: policy {task.policy!r}{trained} on {task.env_id!r}, seed {task.seed}: "
                           f"{type(exc).__name__}: {exc}") from exc
    return _row(task, metrics, code_hash)


def _ordered_by_group(tasks: Sequence[EpisodeTask]) -> list[EpisodeTask]:
    """``tasks`` with each group's episodes together (first-appearance order of the groups), so
    a worker's small env/policy cache hits."""
    groups: dict[tuple, list[EpisodeTask]] = {}
    for task in tasks:
        groups.setdefault(task.group(), []).append(task)
    return [t for group in groups.values() for t in group]


def run_episodes(tasks: Sequence[EpisodeTask], backend: str = "local", workers: int = 1, progress: bool = True,
                 on_row: Callable[[dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """Run episodes on a backend (``local``: a spawn process pool of ``workers``, serial for 1;
    ``ray``: Ray core tasks), one task per episode, and return their rows in the order of
    ``tasks``. ``on_row`` is called with the row of every finished episode, as it finishes (the
    suite uses it to checkpoint the CSV)."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    tasks = list(tasks)
    if not tasks:
        return []
    ordered = _ordered_by_group(tasks)
    cache: OrderedDict = OrderedDict()  # in-process (serial) only: envs and policies live for this run
    if backend == "ray":
        source = ray_backend(run_task, ordered, int(workers))
    else:
        source = local_backend(functools.partial(run_task, cache=cache) if workers <= 1 else run_task, ordered,
                               int(workers))
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(tasks), unit="episode", desc=f"{backend} x{workers}", dynamic_ncols=True)
    by_key: dict[EpisodeKey, dict[str, Any]] = {}
    try:  # closing: stop the pool / cancel the Ray tasks now, also when the loop body raises
        with contextlib.closing(source):
            for row in source:
                by_key[row_key(row)] = row
                if on_row is not None:
                    on_row(row)
                if bar is not None:
                    bar.update(1)
    finally:
        if bar is not None:
            bar.close()
        for env, *_ in cache.values():
            env.close()
    return [by_key[t.key()] for t in tasks]


# --------------------------------------------------------------------------- suites

@dataclass
class SuiteResult:
    """Rows of a suite (cached + new, for the requested tasks only), how many were computed, and
    the policies skipped per env with the reason."""

    rows: list[dict[str, Any]]
    computed: int
    cached: int
    skipped: dict[tuple[str, str], str] = field(default_factory=dict)


def _check_train_seeds(train_seeds: Sequence[int] | None) -> list[int] | None:
    if train_seeds is None:
        return None
    if isinstance(train_seeds, (str, bytes)) or not isinstance(train_seeds, Iterable):
        raise TypeError(f"train_seeds must be a sequence of integers or None, got {type(train_seeds).__name__}")
    out = sorted({check_train_seed(t) for t in train_seeds})
    if not out:
        raise ValueError("train_seeds must be None (every seed present) or a non-empty sequence of integers >= 0")
    return out


def suite_train_seeds(policy: str, env_id: str, train_seeds: Sequence[int] | None = None) -> list[int | None]:
    """The training seeds a suite runs for ``policy`` on ``env_id``: ``[None]`` for a policy that is
    not trained, else the seeds present (:func:`benchmarks.policies.policy_train_seeds`), restricted
    to ``train_seeds`` when given (possibly [])."""
    present = policy_train_seeds(policy, env_id)
    if present is None:
        return [None]
    wanted = _check_train_seeds(train_seeds)
    return [t for t in present if wanted is None or t in wanted]


def _suite_tasks(policies: Sequence[str], env_ids: Sequence[str], seeds: Sequence[int], env_config: dict | None,
                 wanted: list[int] | None, log: Callable[[str], None], planner_config: dict | None = None
                 ) -> tuple[list[EpisodeTask], dict[tuple[str, str], str]]:
    """The episodes of a suite and the (policy, env) pairs skipped with the reason (logged)."""
    skipped: dict[tuple[str, str], str] = {}
    tasks = []
    for name in policies:
        missing = []
        for env_id in env_ids:
            reason = policy_availability(name, env_id)
            chosen = suite_train_seeds(name, env_id, wanted) if reason is None else []
            if reason is None and not chosen:
                reason = (f"no checkpoint with training seed in {wanted} for {env_id}; "
                          f"training seeds present: {policy_train_seeds(name, env_id)}")
            if reason is not None:
                skipped[(name, env_id)] = reason
                missing.append(env_id)
                continue
            if wanted is not None and len(chosen) < len(wanted):
                log(f"[overtake-bench] {name} on {env_id}: training seeds "
                    f"{[t for t in wanted if t not in chosen]} not present; running {chosen}")
            override = planner_config if takes_planner_config(name) else None
            tasks.extend(EpisodeTask(name, env_id, s, env_config, t, override) for t in chosen for s in seeds)
        if missing:
            log(f"[overtake-bench] skipping {name} on {', '.join(missing)}: {skipped[(name, missing[0])]}"
                + (" (and likewise for the others)" if len(missing) > 1 else ""))
    return tasks, skipped


def run_suite(policies: Sequence[str], env_ids: Sequence[str], episodes: int, seed: int = 0,
              env_config: dict | None = None, csv_path: str | Path | None = None, backend: str = "local",
              workers: int = 1, progress: bool = True, fresh: bool = False,
              log: Callable[[str], None] = print, train_seeds: Sequence[int] | None = None,
              split: str = DEFAULT_SPLIT, planner_config: dict | None = None) -> SuiteResult:
    """Run ``policies`` x ``env_ids`` x training seeds x evaluation seeds of ``split``, resuming from
    ``csv_path``.

    A trained policy runs every training seed whose checkpoint is present (only those in
    ``train_seeds`` when given; others ignore ``train_seeds``), each on the same evaluation seeds.
    Unavailable policies (:func:`benchmarks.policies.policy_availability`, or none of the asked
    training seeds present) are skipped with a note through ``log``. Rows already in the CSV are
    reused unless ``fresh`` or their ``code_hash`` differs from the current
    :meth:`EpisodeTask.code_hash` or they lack a column (then recomputed); rows of other suites in
    the same CSV are kept, except rows of a trained policy without a training seed (a CSV from before the
    ``train_seed`` column: which checkpoint they came from is unknown), which are dropped.

    ``planner_config`` (a nested dict of :class:`planners.config.PlannerConfig` fields, validated
    here) replaces the defaults of the planner policies (``paper``, ``paper-only``, ``heuristic``;
    an ablation or a tuning run); the other policies run as they are, so their cached rows stay
    valid, and the planner rows get their own :func:`config_hash`.
    """
    seeds = evaluation_seeds(episodes, seed, split)
    if planner_config is not None:
        check_planner_config(planner_config)
    tasks, skipped = _suite_tasks(policies, env_ids, seeds, env_config, _check_train_seeds(train_seeds), log,
                                  planner_config)
    existing = [] if csv_path is None else read_rows(csv_path)
    known = set(list_policies())
    legacy = [r for r in existing if r["train_seed"] is None and r["policy"] in known
              and get_policy_spec(r["policy"]).train_seeds is not None]
    if legacy:
        log(f"[overtake-bench] dropping {len(legacy)} rows of {', '.join(sorted({r['policy'] for r in legacy}))} "
            f"from {csv_path}: they have no training seed (written before the train_seed column)")
    table = {row_key(r): r for r in existing}
    for row in legacy:
        del table[row_key(row)]
    current = {t.group(): t.code_hash() for t in {t.group(): t for t in tasks}.values()}
    stale = [t for t in tasks if t.key() in table and (table[t.key()]["code_hash"] != current[t.group()]
                                                       or not row_is_complete(table[t.key()]))]
    if stale and not fresh:
        log(f"[overtake-bench] recomputing {len(stale)} cached episodes of "
            f"{', '.join(sorted({t.policy for t in stale}))}: computed by other code, model files or package "
            f"versions (code_hash differs or columns are missing)")
    stale_keys = {t.key() for t in stale}
    todo = list(tasks) if fresh else [t for t in tasks if t.key() not in table or t.key() in stale_keys]
    cached = len(tasks) - len(todo)
    if cached:
        log(f"[overtake-bench] {cached} of {len(tasks)} episodes found in {csv_path}; running {len(todo)}")

    unsaved = 0
    last_save = time.monotonic()

    def save() -> None:
        nonlocal unsaved, last_save
        if csv_path is not None:
            write_rows_atomic(csv_path, _sorted_rows(table.values()))
        unsaved, last_save = 0, time.monotonic()

    def checkpoint(row: dict[str, Any]) -> None:
        nonlocal unsaved
        table[row_key(row)] = row
        unsaved += 1
        if time.monotonic() - last_save >= CHECKPOINT_INTERVAL_S:
            save()

    try:
        run_episodes(todo, backend=backend, workers=workers, progress=progress, on_row=checkpoint)
    except BaseException:  # Ctrl-C, SIGTERM via the CLI, a failed episode: keep every finished one
        if unsaved:
            try:
                save()
            except Exception as exc:  # do not hide the original error behind this one
                log(f"[overtake-bench] could not save the finished episodes to {csv_path}: {exc}")
        raise
    if unsaved or not todo:
        save()
    return SuiteResult(rows=[table[t.key()] for t in tasks], computed=len(todo), cached=cached, skipped=skipped)


def _sorted_rows(rows: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    return sorted(rows, key=lambda r: (r["policy"], r["env_id"], r["config_hash"],
                                       -1 if r["train_seed"] is None else int(r["train_seed"]), int(r["seed"])))
