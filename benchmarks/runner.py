"""Episode runner of the benchmark harness: one episode -> one row of metrics; suites of
episodes on a local process pool or on Ray, cached in a per-episode CSV.

Seeds. Evaluation episodes use ``EVAL_SEED_BASE + seed + i`` (i = 0 .. episodes-1, ``seed`` >= 0),
i.e. seeds >= 10_000; training scripts must draw their env seeds below ``TRAINING_SEED_LIMIT``
(10_000), so no evaluation scenario is ever seen in training. Episodes are deterministic
(the env draws from its seeded ``np_random``, the policies are deterministic), so every
backend gives the same rows for the same seeds.

Metrics of one episode (a row; SI units, column names carry the unit):

* ``success`` (info ``is_success`` at the end), ``collision`` (``crashed``), ``offroad``,
  ``outcome`` (success / collision / offroad / timeout),
* ``time_to_complete_s`` (the episode time at success, NaN otherwise), ``mean_speed_mps``,
  ``progress_m`` (advance along the road), ``min_ttc_s`` (min of info ``min_ttc``; inf if no
  vehicle ever closed in), ``max_abs_lat_acc_mps2``, ``max_abs_jerk_mps3``,
* comfort against nuPlan's bounds (:data:`COMFORT_BOUNDS`: longitudinal acceleration in
  [-4.05, 2.40] m/s^2, |lateral acceleration| <= 4.89 m/s^2, |yaw rate| <= 0.95 rad/s,
  |longitudinal jerk| <= 4.13 m/s^3), evaluated per control step on the env's finite
  differences (no smoothing, so stricter than nuPlan's filtered signals):
  ``comfort_fraction`` (steps within all bounds) and ``comfortable`` (all steps within),
* ``planning_time_median_s``, ``planning_time_p99_s``: wall time of ``policy.predict``
  measured by the runner around every call,
* ``fallbacks``: ``policy.last_info["fallbacks"]`` after the last step (the planners count
  per episode, reset by ``reset()``); NaN if the policy reports none,
* ``steps``, ``return``, ``wall_time_s`` and ``cpu_time_s`` (the whole episode, env included;
  CPU time of the worker process, robust to a loaded machine), ``policy``,
  ``env_id``, ``seed``, ``train_seed`` (the training seed of a trained policy's checkpoint; empty
  for the others), ``config_hash`` (of the effective env config, see :func:`config_hash`),
  ``version`` (overtake-env's). Only the :data:`TIMING_FIELDS` differ between two runs of the
  same episode.

Training seeds. A trained policy (``benchmarks.policies.policy_train_seeds`` is not None, the SB3
agents) has one checkpoint per training seed; a suite runs every training seed present (or the
ones asked for) on the same evaluation seeds, one row per (policy, env, seed, training seed).

Cache. The per-episode CSV is the cache: rows whose (policy, env_id, seed, train_seed,
config_hash) are already there are not recomputed while their ``code_hash`` (the fingerprint of
the env, runner and policy code, model files and package versions,
:func:`benchmarks.policies.policy_code_hash`) equals the current one; a row computed by other
code is recomputed. Episodes run one task each and their rows stream back as they finish; the
file is rewritten through a temp file + ``os.replace`` at most every
:data:`CHECKPOINT_INTERVAL_S` seconds and once more when the suite ends, also when it is
interrupted (Ctrl-C, SIGTERM through the CLI, a failed episode), so the CSV is never half
written and a resumed run recomputes no finished episode (after a hard kill, at most the last
interval's).
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import json
import math
import multiprocessing as mp
import os
import secrets
import signal
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from benchmarks.policies import (check_train_seed, get_policy_spec, list_policies, make_policy, policy_availability,
                                 policy_code_hash, policy_env_config, policy_train_seeds)

RAY_WAIT_BATCH = 64
"""Most finished Ray tasks the backend collects per ``ray.wait``."""
CHECKPOINT_INTERVAL_S = 5.0
"""At most this often [s] the suite rewrites the per-episode CSV while episodes finish."""
EVAL_SEED_BASE = 10_000
"""First evaluation seed; evaluation seeds are EVAL_SEED_BASE + seed + i."""
TRAINING_SEED_LIMIT = 10_000
"""Training must use env seeds < this (disjoint from every evaluation seed)."""

COMFORT_BOUNDS = {
    "lon_acc_min": -4.05,  # [m/s^2]
    "lon_acc_max": 2.40,  # [m/s^2]
    "lat_acc_abs": 4.89,  # [m/s^2]
    "yaw_rate_abs": 0.95,  # [rad/s]
    "lon_jerk_abs": 4.13,  # [m/s^3]
}
"""nuPlan's ego comfort bounds (``ego_is_comfortable``)."""

ROW_FIELDS = [
    "policy", "env_id", "seed", "train_seed", "config_hash", "outcome",
    "success", "collision", "offroad", "comfortable",
    "time_to_complete_s", "mean_speed_mps", "progress_m", "min_ttc_s",
    "max_abs_lat_acc_mps2", "max_abs_jerk_mps3", "comfort_fraction",
    "planning_time_median_s", "planning_time_p99_s", "fallbacks",
    "steps", "return", "wall_time_s", "cpu_time_s", "version", "code_hash",
]
"""Column order of the per-episode CSV."""
KEY_FIELDS = ("policy", "env_id", "seed", "train_seed", "config_hash")
"""The columns that identify an episode (the cache key, see :func:`row_key`)."""
TIMING_FIELDS = ("planning_time_median_s", "planning_time_p99_s", "wall_time_s", "cpu_time_s")
"""Wall-clock columns: the only ones that differ between two runs of the same episode."""
BOOL_FIELDS = ("success", "collision", "offroad", "comfortable")
INT_FIELDS = ("seed", "steps")
OPTIONAL_INT_FIELDS = ("train_seed",)
"""Integer columns that are empty (None) where they do not apply."""
LEGACY_OPTIONAL_FIELDS = ("train_seed", "code_hash")
"""Columns a CSV written before they existed may lack (read as None; a row without a code_hash is
recomputed on resume)."""
STR_FIELDS = ("policy", "env_id", "config_hash", "outcome", "version", "code_hash")

__all__ = [
    "COMFORT_BOUNDS",
    "EVAL_SEED_BASE",
    "EpisodeTask",
    "ROW_FIELDS",
    "TRAINING_SEED_LIMIT",
    "config_hash",
    "episode_metrics",
    "evaluation_seeds",
    "image_format",
    "read_rows",
    "row_key",
    "run_episode",
    "run_episodes",
    "run_suite",
    "suite_train_seeds",
    "write_atomic",
    "write_rows_atomic",
]


# --------------------------------------------------------------------------- seeds and keys

def evaluation_seeds(episodes: int, seed: int = 0) -> list[int]:
    """The fixed evaluation seeds EVAL_SEED_BASE + seed + i, i < episodes (disjoint from training)."""
    for name, value, low in (("episodes", episodes, 1), ("seed", seed, 0)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    return [EVAL_SEED_BASE + int(seed) + i for i in range(int(episodes))]


def config_hash(env_config: dict | None) -> str:
    """12-hex-digit SHA-1 of the canonical JSON of an effective env config ({} for defaults)."""
    text = json.dumps(env_config or {}, sort_keys=True, separators=(",", ":"), default=str)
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
    action config is merged in) and, for a trained policy, the training seed of its checkpoint."""

    policy: str
    env_id: str
    seed: int
    env_config: dict | None = None
    train_seed: int | None = None

    def __post_init__(self) -> None:
        if self.train_seed is not None:
            check_train_seed(self.train_seed)

    def effective_config(self) -> dict:
        return policy_env_config(self.policy, self.env_config)

    def key(self) -> EpisodeKey:
        return (self.policy, self.env_id, int(self.seed), None if self.train_seed is None else int(self.train_seed),
                config_hash(self.effective_config()))

    def group(self) -> tuple[str, str, int | None, str]:
        """What one env + policy instance serves: the key without the evaluation seed."""
        policy, env_id, _, train_seed, chash = self.key()
        return policy, env_id, train_seed, chash

    def code_hash(self) -> str:
        """:func:`benchmarks.policies.policy_code_hash` of this task's policy, env and training seed."""
        return policy_code_hash(self.policy, self.env_id, self.train_seed)


# --------------------------------------------------------------------------- metrics

def _version() -> str:
    try:
        import overtake_env

        return str(overtake_env.__version__)
    except Exception:  # pragma: no cover - the package is always importable in this repo
        return "unknown"


def episode_metrics(infos: Sequence[dict], rewards: Sequence[float], planning_times: Sequence[float],
                    fallbacks: float = math.nan) -> dict[str, Any]:
    """Metrics of one episode from its per-step infos, rewards and predict() wall times."""
    if not infos:
        raise ValueError("an episode needs at least one step")
    if not (len(infos) == len(rewards) == len(planning_times)):
        raise ValueError(f"infos ({len(infos)}), rewards ({len(rewards)}) and planning_times "
                         f"({len(planning_times)}) must have one entry per step")
    b = COMFORT_BOUNDS
    acc = np.array([i["acceleration"] for i in infos], dtype=float)
    lat = np.array([i["lateral_acceleration"] for i in infos], dtype=float)
    yaw = np.array([i["yaw_rate"] for i in infos], dtype=float)
    jerk = np.array([i["jerk"] for i in infos], dtype=float)
    within = ((acc >= b["lon_acc_min"]) & (acc <= b["lon_acc_max"]) & (np.abs(lat) <= b["lat_acc_abs"])
              & (np.abs(yaw) <= b["yaw_rate_abs"]) & (np.abs(jerk) <= b["lon_jerk_abs"]))
    last = infos[-1]
    success = bool(last["is_success"])
    collision = any(bool(i["crashed"]) for i in infos)
    offroad = bool(last["offroad"])
    outcome = "collision" if collision else "offroad" if offroad else "success" if success else "timeout"
    times = np.asarray(planning_times, dtype=float)
    return {
        "outcome": outcome,
        "success": success,
        "collision": collision,
        "offroad": offroad,
        "comfortable": bool(within.all()),
        "time_to_complete_s": float(last["time"]) if success else math.nan,
        "mean_speed_mps": float(np.mean([i["speed"] for i in infos])),
        "progress_m": float(last["progress"]),
        "min_ttc_s": float(min(float(i["min_ttc"]) for i in infos)),
        "max_abs_lat_acc_mps2": float(np.max(np.abs(lat))),
        "max_abs_jerk_mps3": float(np.max(np.abs(jerk))),
        "comfort_fraction": float(np.mean(within)),
        "planning_time_median_s": float(np.median(times)),
        "planning_time_p99_s": float(np.percentile(times, 99)),
        "fallbacks": float(fallbacks),
        "steps": len(infos),
        "return": float(np.sum(rewards)),
    }


def _make_env(env_id: str, env_config: dict) -> Any:
    import gymnasium as gym

    import overtake_env  # noqa: F401  (registers the ids, also in a spawned worker)

    return gym.make(env_id, config=env_config)


def _play(env: Any, policy: Any, seed: int) -> dict[str, Any]:
    """Run one episode of ``policy`` on ``env`` from ``reset(seed=seed)``; return its metrics."""
    wall_start, cpu_start = time.perf_counter(), time.process_time()
    obs, _ = env.reset(seed=int(seed))
    if hasattr(policy, "reset"):
        policy.reset()
    infos, rewards, planning_times = [], [], []
    state, episode_start = None, True
    while True:
        start = time.perf_counter()
        action, state = policy.predict(obs, state=state, episode_start=np.array([episode_start]), deterministic=True)
        planning_times.append(time.perf_counter() - start)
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
    return {**episode_metrics(infos, rewards, planning_times, fallbacks), "wall_time_s": time.perf_counter() - wall_start,
            "cpu_time_s": time.process_time() - cpu_start}


def _row(task: EpisodeTask, metrics: dict[str, Any], code_hash: str) -> dict[str, Any]:
    row = {**dict(zip(KEY_FIELDS, task.key())), "version": _version(), "code_hash": code_hash, **metrics}
    return {k: row[k] for k in ROW_FIELDS}


def _make_task_policy(task: EpisodeTask) -> Any:
    return make_policy(task.policy, task.env_id, task.env_config, train_seed=task.train_seed)


def run_episode(policy_name: str, env_id: str, seed: int, env_config: dict | None = None,
                train_seed: int | None = None) -> dict[str, Any]:
    """Run one evaluation episode of a registered policy (``train_seed``: which checkpoint of a
    trained policy, None for the lowest) and return its row (see module docstring)."""
    task = EpisodeTask(policy_name, env_id, int(seed), env_config, train_seed)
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


def _worker_init() -> None:
    """Pool initializer: one thread per worker (the pool provides the parallelism)."""
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def run_task(task: EpisodeTask, cache: OrderedDict | None = None, cache_size: int = WORKER_CACHE_SIZE) -> dict[str, Any]:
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


def ray_init_kwargs(workers: int, environ: Mapping[str, str] = os.environ) -> dict[str, Any]:
    """Arguments of ``ray.init`` for the ``ray`` backend: join the running cluster that
    ``RAY_ADDRESS`` names (``auto``, ``ray://host:10001``, ``host:6379``; its own CPUs set the
    parallelism, and Ray refuses ``num_cpus`` there), else start a local Ray with ``workers`` CPUs
    (also for ``RAY_ADDRESS=local``)."""
    address = environ.get("RAY_ADDRESS", "").strip()
    if address and address != "local":
        return {"address": address, "log_to_driver": False}
    return {"num_cpus": workers, "include_dashboard": False, "log_to_driver": False}


def _ray_backend(tasks: list[EpisodeTask], workers: int) -> Iterable[dict[str, Any]]:
    try:
        import ray
    except ImportError as exc:
        raise RuntimeError("the 'ray' backend needs Ray: `pip install -e '.[ray]'` (or use --backend local)") from exc
    if not ray.is_initialized():
        in_main = threading.current_thread() is threading.main_thread()
        sigterm = signal.getsignal(signal.SIGTERM) if in_main else None
        ray.init(**ray_init_kwargs(workers))
        if sigterm is not None:  # ray.init installs its own SIGTERM handler (sys.exit); keep the caller's
            signal.signal(signal.SIGTERM, sigterm)  # (None: not in the main thread, or a handler set outside Python)
    remote_task = ray.remote(num_cpus=1)(run_task)
    pending = [remote_task.remote(task) for task in tasks]
    try:
        while pending:  # up to RAY_WAIT_BATCH results per wait: one wait per result is O(tasks^2)
            done, pending = ray.wait(pending, num_returns=min(len(pending), RAY_WAIT_BATCH), timeout=1.0)
            yield from ray.get(done)
    finally:
        for ref in pending:  # interrupted: do not leave the cluster busy with this suite
            ray.cancel(ref)


def _local_backend(tasks: list[EpisodeTask], workers: int) -> Iterable[dict[str, Any]]:
    if workers <= 1:
        cache: OrderedDict = OrderedDict()  # in-process: envs and policies live for this run only
        try:
            for task in tasks:
                yield run_task(task, cache)
        finally:
            for env, *_ in cache.values():
                env.close()
        return
    # spawn, not fork: a forked torch (SB3 agents) can deadlock, and fresh workers match ray's.
    with mp.get_context("spawn").Pool(processes=workers, initializer=_worker_init) as pool:
        yield from pool.imap_unordered(run_task, tasks)


BACKENDS = ("local", "ray")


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
    source = _ray_backend(ordered, int(workers)) if backend == "ray" else _local_backend(ordered, int(workers))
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
    return [by_key[t.key()] for t in tasks]


# --------------------------------------------------------------------------- CSV cache

def _parse(field_name: str, text: str) -> Any:
    if field_name in STR_FIELDS:
        return text
    if field_name in BOOL_FIELDS:
        if text not in ("True", "False"):
            raise ValueError(f"column {field_name!r} must be True or False, got {text!r}")
        return text == "True"
    if field_name in INT_FIELDS:
        return int(text)
    if field_name in OPTIONAL_INT_FIELDS:
        return int(text) if text != "" else None
    return float(text) if text != "" else math.nan


def read_rows(path: str | Path) -> list[dict[str, Any]]:
    """Rows of a per-episode CSV written by :func:`write_rows_atomic` ([] if the file is absent);
    a CSV from before a :data:`LEGACY_OPTIONAL_FIELDS` column existed reads it as None."""
    path = Path(path)
    if not path.is_file():
        return []
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        columns = set(reader.fieldnames or [])
        missing = set(ROW_FIELDS) - columns - set(LEGACY_OPTIONAL_FIELDS)
        if missing:
            raise ValueError(f"{path} is not a leaderboard CSV: missing columns {sorted(missing)}")
        return [{k: _parse(k, r[k]) if k in columns else None for k in ROW_FIELDS} for r in reader]


def write_atomic(path: str | Path, write: Callable[[IO], None], binary: bool = False) -> Path:
    """Call ``write(fh)`` on a temp file in ``path``'s folder, then ``os.replace`` it onto ``path``:
    readers see the old file or the whole new one, never a half-written one (the temp file is
    removed if ``write`` fails). The file gets the permissions of the one it replaces, else those
    of a plain ``open`` (0o666 minus the umask; ``tempfile.mkstemp`` would give 0o600)."""
    path = Path(os.path.realpath(path))  # through a symlink: replace its target, keep the link
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = str(path.parent / f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)  # the kernel applies the umask
    try:
        with os.fdopen(fd, "wb" if binary else "w", **({} if binary else {"newline": ""})) as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        try:
            os.chmod(tmp, os.stat(path).st_mode & 0o7777)
        except FileNotFoundError:
            pass  # a new file: open's permissions
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def image_format(path: str | Path) -> str:
    """The matplotlib format a figure saved to ``path`` should have: its suffix (``png`` if none)."""
    return Path(path).suffix.lstrip(".").lower() or "png"


def write_rows_atomic(path: str | Path, rows: Sequence[dict[str, Any]]) -> None:
    """Write rows as CSV through :func:`write_atomic` (never half-written)."""
    def write(fh: IO) -> None:
        writer = csv.DictWriter(fh, fieldnames=ROW_FIELDS, extrasaction="ignore", lineterminator="\n")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in row.items()})

    write_atomic(path, write)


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


def run_suite(policies: Sequence[str], env_ids: Sequence[str], episodes: int, seed: int = 0,
              env_config: dict | None = None, csv_path: str | Path | None = None, backend: str = "local",
              workers: int = 1, progress: bool = True, fresh: bool = False,
              log: Callable[[str], None] = print, train_seeds: Sequence[int] | None = None) -> SuiteResult:
    """Run ``policies`` x ``env_ids`` x training seeds x evaluation seeds, resuming from ``csv_path``.

    A trained policy runs every training seed whose checkpoint is present (only those in
    ``train_seeds`` when given; others ignore ``train_seeds``), each on the same evaluation seeds.
    Unavailable policies (:func:`benchmarks.policies.policy_availability`, or none of the asked
    training seeds present) are skipped with a note through ``log``. Rows already in the CSV are
    reused unless ``fresh`` or their ``code_hash`` differs from the current
    :meth:`EpisodeTask.code_hash` (then recomputed); rows of other suites in the same CSV are kept,
    except rows of a trained policy without a training seed (a CSV from before the
    ``train_seed`` column: which checkpoint they came from is unknown), which are dropped.
    """
    seeds = evaluation_seeds(episodes, seed)
    wanted = _check_train_seeds(train_seeds)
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
            tasks.extend(EpisodeTask(name, env_id, s, env_config, t) for t in chosen for s in seeds)
        if missing:
            log(f"[overtake-bench] skipping {name} on {', '.join(missing)}: {skipped[(name, missing[0])]}"
                + (" (and likewise for the others)" if len(missing) > 1 else ""))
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
    stale = [t for t in tasks if t.key() in table and table[t.key()]["code_hash"] != current[t.group()]]
    if stale and not fresh:
        log(f"[overtake-bench] recomputing {len(stale)} cached episodes of "
            f"{', '.join(sorted({t.policy for t in stale}))}: computed by other code, model files or package "
            f"versions (code_hash differs)")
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
