"""Tests of the harness: interval maths, aggregation, the resumable atomic CSV cache, the
local and Ray backends, the policy registry and the overtake-bench CLI."""

from __future__ import annotations

import csv
import importlib.util
import json
import math
import os
import sys
from collections import OrderedDict
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from benchmarks import leaderboard as L
from benchmarks import metrics as M
from benchmarks import policies as P
from benchmarks import runner as R
from benchmarks.cli import load_thresholds, main


def _same_row(a: dict, b: dict) -> bool:
    for k in R.ROW_FIELDS:
        if k in R.TIMING_FIELDS:
            continue
        x, y = a[k], b[k]
        if isinstance(x, float) and math.isnan(x):
            if not (isinstance(y, float) and math.isnan(y)):
                return False
        elif x != y:
            return False
    return True


def _synthetic_row(policy: str, env_id: str, seed: int, success: bool, collision: bool, t: float,
                   train_seed: int | None = None) -> dict:
    row = {k: False if k in M.BOOL_METRICS else 0.0 for k in R.ROW_FIELDS}
    row.update(policy=policy, env_id=env_id, seed=seed, train_seed=train_seed, config_hash="x",
               outcome="success" if success else "collision", at_fault_collision=collision,
               success=success, collision=collision, offroad=False, comfortable=success,
               score=0.9 if success else 0.0,
               time_to_complete_s=t if success else math.nan, min_ttc_s=math.inf if success else 0.0,
               steps=10, version="0", code_hash="x", platform="x86_64 test")
    return row


# --------------------------------------------------------------------------- interval maths

def test_wilson_interval_hand_computation() -> None:
    # 8 successes in 10, z = 1.959964: p = 0.8, z^2/n = 0.3841459, denominator 1.3841459,
    # centre = (0.8 + 0.1920730) / 1.3841459 = 0.716741,
    # half = 1.959964 * sqrt(0.016 + 0.00960365) / 1.3841459 = 1.959964 * 0.1600114 / 1.3841459 = 0.226578,
    # i.e. [0.490163, 0.943319] (the textbook 8/10 Wilson interval [0.490, 0.943]).
    low, high = L.wilson_interval(8, 10)
    assert low == pytest.approx(0.490163, abs=2e-6)
    assert high == pytest.approx(0.943319, abs=2e-6)
    # 0 of 10: [0, z^2 / (n + z^2)] = [0, 3.841459 / 13.841459].
    low, high = L.wilson_interval(0, 10)
    assert low == 0.0 and high == pytest.approx(3.841459 / 13.841459, abs=1e-6)
    low, high = L.wilson_interval(10, 10)
    assert high == 1.0 and low == pytest.approx(1 - 3.841459 / 13.841459, abs=1e-6)
    assert all(math.isnan(v) for v in L.wilson_interval(0, 0))
    with pytest.raises(ValueError):
        L.wilson_interval(3, 2)
    with pytest.raises(ValueError, match="confidence"):
        L.wilson_interval(1, 2, confidence=1.5)


def test_wilson_interval_coverage_brute_force() -> None:
    # Coverage of the 95 % interval by exact binomial enumeration: close to nominal (Wilson's point).
    n, p = 40, 0.3
    k = np.arange(n + 1)
    covered = np.array([lo <= p <= hi for lo, hi in (L.wilson_interval(int(i), n) for i in k)])
    coverage = float(np.sum(stats.binom.pmf(k, n, p)[covered]))
    assert 0.92 < coverage < 0.98


def test_t_interval_matches_scipy_and_drops_nan() -> None:
    x = np.array([1.0, 2.5, 3.0, 4.5, math.nan, 2.0])
    e = L.t_interval(x)
    finite = x[np.isfinite(x)]
    lo, hi = stats.t.interval(0.95, len(finite) - 1, loc=finite.mean(), scale=stats.sem(finite))
    assert e.n == 5 and e.value == pytest.approx(finite.mean())
    assert (e.low, e.high) == (pytest.approx(lo), pytest.approx(hi))
    single = L.t_interval([3.0])
    assert single.value == 3.0 and math.isnan(single.low)
    assert L.t_interval([math.nan]).n == 0


def test_bootstrap_median_with_inf() -> None:
    e = L.bootstrap_interval([1.0, 2.0, 3.0, math.inf, math.inf])
    assert e.value == 3.0 and e.low <= e.value <= e.high
    assert L.bootstrap_interval([2.0] * 7).low == 2.0
    # Reproducible (seeded).
    assert L.bootstrap_interval([1, 5, 2, 8, 3]) == L.bootstrap_interval([1, 5, 2, 8, 3])


def test_aggregate_synthetic_rows() -> None:
    rows = [_synthetic_row("a", "e", i, success=i < 7, collision=i >= 8, t=10.0 + i) for i in range(10)]
    rows += [_synthetic_row("b", "e", i, success=True, collision=False, t=5.0) for i in range(4)]
    agg = L.aggregate(rows)
    a = agg[("a", "e")]
    assert a["episodes"].n == 10
    assert a["success"].value == pytest.approx(0.7)
    assert (a["success"].low, a["success"].high) == L.wilson_interval(7, 10)
    assert a["collision"].value == pytest.approx(0.2)
    # time to complete: successful episodes only (seeds 0..6 -> 10..16 s).
    assert a["time_to_complete_s"].n == 7 and a["time_to_complete_s"].value == pytest.approx(13.0)
    assert agg[("b", "e")]["min_ttc_s"].value == math.inf
    text = L.markdown_report(rows, "overtake-bench leaderboard --x", {("ppo", "e"): "no checkpoint"},
                             version="9.9", date="2000-01-01")
    assert "overtake-bench leaderboard --x" in text and "overtake-env 9.9" in text and "2000-01-01" in text
    assert a["score"] == L.mean_interval([0.9] * 7 + [0.0] * 3)  # the score: bootstrap of the mean
    assert f"| a | e | 10 | - | {a['score'].format(digits=3)} | 0.20 [0.06, 0.51] |" in text  # score, at fault
    assert "## Training seeds" not in text
    assert "`ppo` on `e`: no checkpoint" in text
    assert "## Zero-shot rows" not in text


def test_by_env_summary_cells_and_policy_order() -> None:
    # a: 3 of 4 successes on e1 (score 0.9 each), no run on e2; b: 1 of 2 on both envs.
    rows = [_synthetic_row("a", "e1", i, success=i < 3, collision=i == 3, t=5.0) for i in range(4)]
    rows += [_synthetic_row("b", env, i, success=i == 0, collision=i == 1, t=5.0)
             for env in ("e1", "e2") for i in range(2)]
    agg = L.aggregate(rows)
    lines = L.by_env_table(agg, ["b", "a"])
    assert lines[0] == "| policy | `e1` | `e2` |"
    assert lines[2] == "| b | 0.450 / 0.50 / 0.50 | 0.450 / 0.50 / 0.50 |"
    assert lines[3] == "| a | 0.675 / 0.75 / 0.25 | - |"
    text = L.markdown_report(rows, "cmd", version="0", date="d")
    summary = text.split("## Score / success / at-fault collision by env")[1]
    assert summary.index("| a |") < summary.index("| b |")  # ranked by the pooled mean score


def test_markdown_names_the_zero_shot_rows() -> None:
    rows = [_synthetic_row("ppo", env, i, success=True, collision=False, t=5.0)
            for env in ("overtake-v0", "overtake-reactive-v0") for i in range(2)]
    text = L.markdown_report(rows, "cmd", version="0", date="d")
    assert "- `ppo` on `overtake-reactive-v0`: checkpoints trained on `overtake-v0`" in text
    assert "`ppo` on `overtake-v0`:" not in text.split("## Zero-shot rows")[1]


# --------------------------------------------------------------------------- CSV cache

def test_atomic_write_roundtrip_and_no_temp_files(tmp_path: Path) -> None:
    rows = [_synthetic_row("a", "e", i, success=i % 2 == 0, collision=False, t=3.25) for i in range(5)]
    path = tmp_path / "out" / "lb.csv"
    R.write_rows_atomic(path, rows)
    assert sorted(p.name for p in path.parent.iterdir()) == ["lb.csv"]
    back = R.read_rows(path)
    assert len(back) == 5 and all(_same_row(x, y) for x, y in zip(rows, back, strict=True))
    assert back[1]["min_ttc_s"] == 0.0 and back[0]["min_ttc_s"] == math.inf
    with path.open() as fh:
        assert next(csv.reader(fh)) == R.ROW_FIELDS


def test_atomic_write_keeps_permissions_or_uses_those_of_open(tmp_path: Path) -> None:
    mask = os.umask(0o027)
    try:
        fresh = R.write_atomic(tmp_path / "new.md", lambda fh: fh.write("x"))
        assert fresh.stat().st_mode & 0o777 == 0o640  # 0o666 minus the umask, not mkstemp's 0o600
    finally:
        os.umask(mask)
    os.chmod(fresh, 0o604)
    R.write_atomic(fresh, lambda fh: fh.write(b"y"), binary=True)
    assert fresh.stat().st_mode & 0o777 == 0o604 and fresh.read_text() == "y"


def test_atomic_write_failure_leaves_old_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "lb.csv"
    rows = [_synthetic_row("a", "e", i, True, False, 1.0) for i in range(3)]
    R.write_rows_atomic(path, rows)
    before = path.read_bytes()
    calls = {"n": 0}
    original = csv.DictWriter.writerow

    def failing(self, row):  # noqa: ANN001
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt  # an interrupted run half-way through the file
        return original(self, row)

    monkeypatch.setattr(csv.DictWriter, "writerow", failing)
    with pytest.raises(KeyboardInterrupt):
        R.write_rows_atomic(path, rows + rows)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lb.csv"]


def test_resume_skips_finished_episodes(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls = []
    real_play = R._play

    def counting(env, policy, seed):  # noqa: ANN001
        calls.append(seed)
        return real_play(env, policy, seed)

    monkeypatch.setattr(R, "_play", counting)
    path = tmp_path / "lb.csv"
    first = R.run_suite(["constant-speed"], ["overtake-v0"], 3, csv_path=path, progress=False, log=lambda m: None)
    assert len(calls) == 3 and first.computed == 3 and first.cached == 0
    second = R.run_suite(["constant-speed"], ["overtake-v0"], 5, csv_path=path, progress=False, log=lambda m: None)
    assert calls[3:] == [30_003, 30_004] and second.cached == 3
    third = R.run_suite(["constant-speed"], ["overtake-v0"], 5, csv_path=path, progress=False, log=lambda m: None)
    assert len(calls) == 5 and third.computed == 0
    assert [r["seed"] for r in third.rows] == R.evaluation_seeds(5)
    assert all(_same_row(a, b) for a, b in zip(second.rows, third.rows, strict=True))
    # Another env config is another cache key.
    R.run_suite(["constant-speed"], ["overtake-v0"], 2, env_config={"duration": 20.0}, csv_path=path,
                progress=False, log=lambda m: None)
    assert len(calls) == 7 and len(R.read_rows(path)) == 7
    R.run_suite(["constant-speed"], ["overtake-v0"], 1, csv_path=path, progress=False, fresh=True, log=lambda m: None)
    assert len(calls) == 8 and len(R.read_rows(path)) == 7


def test_planner_config_override_is_its_own_cache_key_and_reaches_the_planner(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    played = []
    real_play = R._play

    def recording(env, policy, seed):  # noqa: ANN001
        played.append((type(policy).__name__, getattr(getattr(policy, "config", None), "vo", None)))
        return real_play(env, policy, seed)

    monkeypatch.setattr(R, "_play", recording)
    path = tmp_path / "lb.csv"
    quiet = {"csv_path": path, "progress": False, "log": lambda m: None, "split": "tuning"}
    plain = R.run_suite(["paper", "constant-speed"], ["overtake-v0"], 1, **quiet)
    tuned = R.run_suite(["paper", "constant-speed"], ["overtake-v0"], 1, planner_config={"vo": {"k_sigma": 2.5}},
                        **quiet)
    # Only the planner ran again, with the override; the baseline's row came from the cache.
    assert tuned.computed == 1 and tuned.cached == 1
    assert played[-1][0] == "PaperPlanner" and played[-1][1].k_sigma == 2.5 and played[0][1].k_sigma != 2.5
    keys = {r["policy"]: (R.row_key(a), R.row_key(r)) for a, r in zip(plain.rows, tuned.rows, strict=True)}
    assert keys["constant-speed"][0] == keys["constant-speed"][1]
    assert keys["paper"][0] != keys["paper"][1] and len(R.read_rows(path)) == 3
    # Without an override a row keeps the env config's hash (the committed reference stays valid).
    env_config = P.policy_env_config("paper")
    assert R.config_hash(env_config, None) == R.config_hash(env_config) != R.config_hash(env_config, {})


def test_planner_config_errors_name_the_policy_or_the_field() -> None:
    with pytest.raises(ValueError, match="planner policies only"):
        P.make_policy("frenet", "overtake-v0", planner_config={"vo": {"k_sigma": 2.5}})
    with pytest.raises(ValueError, match="k_sigmaa"):
        P.check_planner_config({"vo": {"k_sigmaa": 2.5}})
    with pytest.raises(TypeError, match="planner_config must be a dict"):
        P.check_planner_config([("vo", {})])
    with pytest.raises(ValueError, match="not a planner policy"):
        R.EpisodeTask("frenet", "overtake-v0", 10_000, planner_config={})
    with pytest.raises(ValueError, match="unknown PlannerConfig key"):
        R.run_suite(["paper"], ["overtake-v0"], 1, planner_config={"voo": {}}, progress=False, log=lambda m: None)
    for argv, message in ((["--policies", "frenet", "--planner-config", "{}"], "applies to the planner policies"),
                          (["--policies", "paper", "--planner-config", '{"vo": 3}'], "--planner-config"),
                          (["--policies", "paper", "--planner-config", "[1]"], "must be a JSON object")):
        with pytest.raises(SystemExit) as exc:
            main(["leaderboard", "--envs", "overtake-v0", "--episodes", "1", *argv])
        assert exc.value.code == 2, message


def test_interrupted_suite_keeps_every_finished_episode(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls = []
    real_play = R._play

    def failing_third(env, policy, seed):  # noqa: ANN001 -- the run is cut off at its third episode
        calls.append(seed)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real_play(env, policy, seed)

    monkeypatch.setattr(R, "_play", failing_third)
    monkeypatch.setattr(R, "CHECKPOINT_INTERVAL_S", 3600.0)  # no periodic save: the final one must do it
    path = tmp_path / "lb.csv"
    with pytest.raises(KeyboardInterrupt):
        R.run_suite(["constant-speed"], ["overtake-v0"], 5, csv_path=path, progress=False, log=lambda m: None)
    assert [r["seed"] for r in R.read_rows(path)] == [30_000, 30_001]
    assert not [p for p in tmp_path.iterdir() if p.name != "lb.csv"]  # no temp file left behind
    resumed = R.run_suite(["constant-speed"], ["overtake-v0"], 5, csv_path=path, progress=False, log=lambda m: None)
    assert calls[3:] == [30_002, 30_003, 30_004] and resumed.cached == 2 and resumed.computed == 3


def test_suite_checkpoints_the_csv_while_episodes_finish(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    saved = []
    real_write = R.write_rows_atomic
    monkeypatch.setattr(R, "write_rows_atomic", lambda path, rows: saved.append(len(rows)) or real_write(path, rows))
    monkeypatch.setattr(R, "CHECKPOINT_INTERVAL_S", 0.0)  # save after every finished episode
    R.run_suite(["constant-speed"], ["overtake-v0"], 3, csv_path=tmp_path / "lb.csv", progress=False,
                log=lambda m: None)
    assert saved == [1, 2, 3]


def test_sigterm_raises_interrupted_and_the_cli_exits_143(monkeypatch: pytest.MonkeyPatch) -> None:
    import signal

    from benchmarks import cli

    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(cli.Interrupted) as caught:
        with cli._sigterm_raises_interrupted():
            os.kill(os.getpid(), signal.SIGTERM)
            import time
            time.sleep(1.0)  # the handler runs before this returns
    assert caught.value.signum == signal.SIGTERM and signal.getsignal(signal.SIGTERM) is before

    def terminated(args, rest, parser):  # noqa: ANN001
        raise cli.Interrupted(signal.SIGTERM)

    monkeypatch.setattr(cli, "_cmd_leaderboard", terminated)
    assert main(["leaderboard", "--policies", "constant-speed", "--episodes", "1"]) == 143
    monkeypatch.setattr(cli, "_cmd_leaderboard", lambda args, rest, parser: (_ for _ in ()).throw(KeyboardInterrupt()))
    assert main(["leaderboard", "--policies", "constant-speed", "--episodes", "1"]) == 130


def test_worker_cache_keeps_the_latest_groups_and_closes_the_rest(monkeypatch: pytest.MonkeyPatch) -> None:
    closed = []
    made = []

    class FakeEnv:
        def __init__(self, env_id: str) -> None:
            self.env_id = env_id

        def close(self) -> None:
            closed.append(self.env_id)

    monkeypatch.setattr(R, "_make_env", lambda env_id, config: made.append(env_id) or FakeEnv(env_id))
    monkeypatch.setattr(R, "_make_task_policy", lambda task: None)
    monkeypatch.setattr(R, "_play", lambda env, policy, seed: {"seed": seed})
    monkeypatch.setattr(R, "_row", lambda task, metrics, code_hash: metrics)
    cache: OrderedDict = OrderedDict()
    env_ids = ["overtake-v0", "overtake-dense-v0", "overtake-v0", "overtake-twoway-v0"]
    for i, env_id in enumerate(env_ids):
        task = R.EpisodeTask("constant-speed", env_id, 10_000 + i)
        assert R.run_task(task, cache, cache_size=2) == {"seed": 10_000 + i}
    # overtake-v0 was reused (no second env), and it was used more recently than dense, so dense went
    assert made == ["overtake-v0", "overtake-dense-v0", "overtake-twoway-v0"] and closed == ["overtake-dense-v0"]
    assert [k[1] for k in cache] == ["overtake-v0", "overtake-twoway-v0"]


def test_evaluation_seeds_of_the_splits_are_disjoint_from_training_and_each_other() -> None:
    test = R.evaluation_seeds(100, seed=3)  # the test split by default
    assert test[0] == 30_003 and len(test) == 100 and min(test) >= R.TRAINING_SEED_LIMIT
    tuning = R.evaluation_seeds(100, seed=3, split="tuning")
    assert tuning[0] == 10_003 and not set(tuning) & set(test)
    assert {R.split_of_seed(s) for s in test} == {"test"} and {R.split_of_seed(s) for s in tuning} == {"tuning"}
    assert R.split_of_seed(25_000) is None and R.split_of_seed(9_999) is None  # retired, training
    assert R.evaluation_seeds(1, seed=R.SPLIT_SIZE - 1) == [39_999]
    for bad in ((0, 0), (5, -1), (2.5, 0), (2, R.SPLIT_SIZE - 1)):
        with pytest.raises(ValueError):
            R.evaluation_seeds(*bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="split must be one of"):
        R.evaluation_seeds(1, split="val")


# --------------------------------------------------------------------------- backends

def test_local_pool_equals_serial() -> None:
    # more (policy, env) groups than a worker caches, interleaved, so envs and policies are evicted
    # and rebuilt: every episode must still equal the serial run's
    groups = [(p, e) for e in ("overtake-v0", "overtake-dense-v0", "overtake-twoway-v0")
              for p in ("constant-speed", "idm-mobil")]
    assert len(groups) > R.WORKER_CACHE_SIZE
    tasks = [R.EpisodeTask(p, e, s) for s in R.evaluation_seeds(2) for p, e in groups]
    serial = R.run_episodes(tasks, workers=1, progress=False)
    pooled = R.run_episodes(tasks, workers=2, progress=False)
    assert [r["seed"] for r in pooled] == [t.seed for t in tasks]
    assert all(_same_row(a, b) for a, b in zip(serial, pooled, strict=True))


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray is not installed (`pip install -e '.[ray]'`)")
def test_ray_backend_equals_local() -> None:
    import ray

    tasks = [R.EpisodeTask(p, "overtake-twoway-v0", s) for p in ("constant-speed", "idm-mobil")
             for s in R.evaluation_seeds(3)]
    local = R.run_episodes(tasks, workers=1, progress=False)
    try:
        remote = R.run_episodes(tasks, backend="ray", workers=2, progress=False)
    finally:
        ray.shutdown()
    assert all(_same_row(a, b) for a, b in zip(local, remote, strict=True))


def test_ray_init_joins_the_cluster_of_ray_address_else_starts_a_local_one() -> None:
    # Ray refuses num_cpus when it joins a running cluster, so the address case must not pass it
    assert R.ray_init_kwargs(2, {}) == {"num_cpus": 2, "include_dashboard": False, "log_to_driver": False}
    assert R.ray_init_kwargs(3, {"RAY_ADDRESS": "local"})["num_cpus"] == 3
    assert R.ray_init_kwargs(3, {"RAY_ADDRESS": " "})["num_cpus"] == 3
    joined = R.ray_init_kwargs(3, {"RAY_ADDRESS": "ray://head:10001"})
    assert joined == {"address": "ray://head:10001", "log_to_driver": False}


def test_ray_missing_gives_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(RuntimeError, match=r"pip install -e '\.\[ray\]'"):
        R.run_episodes([R.EpisodeTask("constant-speed", "overtake-v0", 10_000)], backend="ray", progress=False)
    with pytest.raises(ValueError, match="backend"):
        R.run_episodes([], backend="dask")


# --------------------------------------------------------------------------- registry

def test_registry_names_and_action_configs() -> None:
    names = P.list_policies()
    for name in ("constant-speed", "idm-mobil", "frenet", "heuristic", "paper", "ppo", "sac", "dqn"):
        assert name in names
    assert P.policy_env_config("dqn", {"duration": 5.0}) == {"duration": 5.0, "action": {"type": "discrete_meta"}}
    assert P.policy_env_config("ppo")["action"] == {"type": "continuous", "normalized": True}
    assert "action" not in P.policy_env_config("frenet")
    with pytest.raises(ValueError, match="needs action config"):
        P.policy_env_config("sac", {"action": {"type": "discrete_meta"}})
    with pytest.raises(ValueError, match="unknown policy 'nope'"):
        P.make_policy("nope", "overtake-v0")
    with pytest.raises(ValueError, match="already registered"):
        P.register_policy("frenet", lambda e, c: None, description="")


def test_missing_checkpoint_names_file_and_training_command(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OVERTAKE_MODELS_DIR", str(tmp_path))
    with pytest.raises(P.PolicyUnavailable) as err:
        P.make_policy("sac", "overtake-slowdown-v0")
    message = str(err.value)
    assert str(tmp_path / "sac-overtake-slowdown-v0-seed0.zip") in message
    assert "python -m benchmarks.train --algo sac --env overtake-slowdown-v0" in message
    assert P.train_command("ppo", "overtake-v0", 2) == ("python -m benchmarks.train --algo ppo --env overtake-v0 "
                                                        "--steps 300000 --seed 2")
    with pytest.raises(ValueError, match="unknown RL algorithm"):
        P.train_command("a2c", "overtake-v0")
    assert P.policy_availability("sac", "overtake-slowdown-v0") == message
    # The suite skips it with a note instead of failing.
    notes = []
    result = R.run_suite(["sac", "constant-speed"], ["overtake-v0"], 1, progress=False, log=notes.append)
    assert ("sac", "overtake-v0") in result.skipped and any("skipping sac" in n for n in notes)
    assert {r["policy"] for r in result.rows} == {"constant-speed"}


def test_planner_import_failure_is_reported(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "planners", None)
    monkeypatch.setitem(sys.modules, "planners.policy", None)
    reason = P.policy_availability("paper", "overtake-v0")
    assert reason is not None and "cannot import PaperPlanner" in reason
    with pytest.raises(P.PolicyUnavailable, match="from planners import PaperPlanner"):
        P.make_policy("paper", "overtake-v0")


def test_rl_checkpoint_loads_and_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import gymnasium as gym
    from stable_baselines3 import PPO

    env = gym.make("overtake-v0", config=P.policy_env_config("ppo"))
    PPO("MlpPolicy", env, n_steps=8, batch_size=8, seed=0, device="cpu",
        policy_kwargs={"net_arch": [8]}).save(tmp_path / "ppo-overtake-v0-seed2.zip")
    (tmp_path / "ppo-overtake-v0-seed2.json").write_text(json.dumps(
        {"env_id": "overtake-v0", "action": {"type": "continuous", "normalized": True}}))
    monkeypatch.setenv("OVERTAKE_MODELS_DIR", str(tmp_path))
    assert P.find_checkpoint("ppo", "overtake-v0").name == "ppo-overtake-v0-seed2.zip"
    row = R.run_episode("ppo", "overtake-v0", 10_000, {"duration": 3.0})
    assert row["policy"] == "ppo" and row["steps"] >= 1 and row["train_seed"] is None
    # A second training seed: both are found, each loads its own file, a suite runs both.
    (tmp_path / "ppo-overtake-v0-seed10.zip").write_bytes((tmp_path / "ppo-overtake-v0-seed2.zip").read_bytes())
    assert P.policy_train_seeds("ppo", "overtake-v0") == [2, 10]
    assert P.policy_train_seeds("frenet", "overtake-v0") is None
    assert P.make_policy("ppo", "overtake-v0", train_seed=10).path.name == "ppo-overtake-v0-seed10.zip"
    with pytest.raises(P.PolicyUnavailable, match=r"training seed 3: .*present: \[2, 10\].*--steps 300000 --seed 3"):
        P.make_policy("ppo", "overtake-v0", train_seed=3)
    tasks = [R.EpisodeTask("ppo", "overtake-v0", 10_000, {"duration": 2.0}, t) for t in (2, 10)]
    serial = R.run_episodes(tasks, progress=False)
    assert [r["train_seed"] for r in serial] == [2, 10]
    # same weights, same episode (the code hash names the checkpoint file, so it differs)
    assert _same_row(dict(serial[0], train_seed=10, code_hash=serial[1]["code_hash"]), serial[1])
    (tmp_path / "ppo-overtake-v0-seed2.json").write_text(json.dumps({"env_id": "overtake-dense-v0"}))
    with pytest.raises(ValueError, match="env_id"):
        P.make_policy("ppo", "overtake-v0")


# --------------------------------------------------------------------------- training seeds

class _SeededAgent:
    """A stand-in for one training seed's checkpoint: reports its seed as ``fallbacks`` (so every
    row shows which agent played it) and brakes harder the higher the seed (different outcomes)."""

    def __init__(self, train_seed: int) -> None:
        self.train_seed = train_seed
        self.last_info = {"fallbacks": float(train_seed)}

    def predict(self, obs, state=None, episode_start=None, deterministic=True):  # noqa: ANN001
        return np.array([-1.0 * self.train_seed, 0.0]), state


@pytest.fixture
def fake_trained_policy():
    """Registers ``fake-rl-test`` with training seeds {0, 1, 2} (a mutable list) and counts builds."""
    present = [0, 1, 2]
    built: list[int | None] = []

    def factory(env_id: str, env_config: dict, train_seed: int | None = None) -> _SeededAgent:
        seed = present[0] if train_seed is None else train_seed
        if seed not in present:
            raise P.PolicyUnavailable(f"no seed {seed}")
        built.append(train_seed)
        return _SeededAgent(seed)

    P.register_policy("fake-rl-test", factory, description="seeded stand-in", kind="rl", overwrite=True,
                      train_seeds=lambda env_id: list(present))
    try:
        yield present, built
    finally:
        P._REGISTRY.pop("fake-rl-test")


def test_trained_rows_pool_every_training_seed(tmp_path: Path, fake_trained_policy, monkeypatch) -> None:
    present, built = fake_trained_policy
    played = []
    real_play = R._play

    def counting(env, policy, seed):  # noqa: ANN001
        played.append((getattr(policy, "train_seed", -1), seed))  # -1: the baseline
        return real_play(env, policy, seed)

    monkeypatch.setattr(R, "_play", counting)
    path = tmp_path / "lb.csv"
    config = {"duration": 2.0}
    run = dict(env_config=config, csv_path=path, progress=False, log=lambda m: None)
    first = R.run_suite(["fake-rl-test", "constant-speed"], ["overtake-v0"], 2, **run)
    # Every training seed plays the same evaluation seeds; the baseline has no training seed.
    assert sorted(played) == [(t, s) for t in (-1, 0, 1, 2) for s in (30_000, 30_001)]
    assert sorted(built) == [0, 1, 2]
    rl = [r for r in first.rows if r["policy"] == "fake-rl-test"]
    assert [(r["train_seed"], r["seed"]) for r in rl] == [(t, s) for t in (0, 1, 2) for s in (30_000, 30_001)]
    assert all(r["fallbacks"] == r["train_seed"] for r in rl), "a row was played by another seed's agent"
    assert all(r["train_seed"] is None for r in first.rows if r["policy"] == "constant-speed")
    with path.open() as fh:
        header = next(csv.reader(fh))
        body = list(csv.DictReader(path.open()))
    assert "train_seed" in header and {r["train_seed"] for r in body if r["policy"] == "constant-speed"} == {""}
    # The row pools all seed x episode results.
    agg = L.aggregate(first.rows)
    e = agg[("fake-rl-test", "overtake-v0")]
    assert e["episodes"].n == 6 and e["train_seeds"].n == 3
    assert agg[("constant-speed", "overtake-v0")]["train_seeds"].n == 0
    assert e["fallbacks"].value == pytest.approx(1.0)  # mean of 0, 0, 1, 1, 2, 2
    assert e["success"].value == pytest.approx(sum(r["success"] for r in rl) / 6)
    per_seed = L.aggregate(first.rows, by_train_seed=True)
    assert {k for k in per_seed if k[0] == "fake-rl-test"} == {("fake-rl-test", "overtake-v0", t) for t in (0, 1, 2)}
    assert per_seed[("fake-rl-test", "overtake-v0", 2)]["fallbacks"].value == 2.0
    md = L.markdown_report(first.rows, "cmd", version="0", date="d")
    assert "| fake-rl-test | overtake-v0 | 6 | 3 | " in md and "| constant-speed | overtake-v0 | 2 | - | " in md
    assert "## Training seeds" in md and "| fake-rl-test | overtake-v0 | 1 | 2 | " in md and "(!) `" not in md

    # Resume: the cache key has the training seed; a new checkpoint runs only its own episodes.
    played.clear()
    again = R.run_suite(["fake-rl-test", "constant-speed"], ["overtake-v0"], 2, **run)
    assert played == [] and again.cached == 8
    assert all(_same_row(a, b) for a, b in zip(first.rows, again.rows, strict=True))
    present.append(5)
    fourth = R.run_suite(["fake-rl-test"], ["overtake-v0"], 2, **run)
    assert sorted(played) == [(5, 30_000), (5, 30_001)] and fourth.computed == 2 and fourth.cached == 6
    assert len(R.read_rows(path)) == 10

    # --train-seeds restricts; one seed is flagged in the report with the command to train more.
    played.clear()
    notes: list[str] = []
    only = R.run_suite(["fake-rl-test", "constant-speed"], ["overtake-v0"], 2, train_seeds=[1, 7],
                       **dict(run, log=notes.append))
    assert played == [] and {r["train_seed"] for r in only.rows if r["policy"] == "fake-rl-test"} == {1}
    assert any("[7] not present" in n for n in notes)
    md = L.markdown_report(only.rows, "cmd", version="0", date="d")
    assert "| fake-rl-test | overtake-v0 | 2 | 1 (!) | " in md
    assert "- (!) `fake-rl-test` on `overtake-v0`: 1 training seed (1), fewer than 3" in md
    none = R.run_suite(["fake-rl-test"], ["overtake-v0"], 2, train_seeds=[9], **run)
    assert none.rows == [] and "training seeds present: [0, 1, 2, 5]" in none.skipped[("fake-rl-test", "overtake-v0")]
    for bad in ([-1], [True], []):
        with pytest.raises(ValueError, match="train_seed"):
            R.run_suite(["fake-rl-test"], ["overtake-v0"], 1, train_seeds=bad, progress=False, log=lambda m: None)
    with pytest.raises(ValueError, match="no training seeds"):
        P.make_policy("constant-speed", "overtake-v0", train_seed=0)
    with pytest.raises(ValueError, match="train_seed"):
        R.EpisodeTask("fake-rl-test", "overtake-v0", 10_000, train_seed=-2)


def test_legacy_csv_without_train_seed(tmp_path: Path, fake_trained_policy) -> None:
    # A CSV written before the train_seed column: baseline rows are reused, trained rows (which
    # checkpoint played them is unknown) are dropped and recomputed per training seed.
    rows = [_synthetic_row("constant-speed", "overtake-v0", 30_000, False, True, 0.0),
            _synthetic_row("fake-rl-test", "overtake-v0", 30_000, True, False, 1.0)]
    rows[0]["config_hash"] = R.config_hash(P.policy_env_config("constant-speed"))
    rows[0]["code_hash"] = P.policy_code_hash("constant-speed", "overtake-v0")
    path = tmp_path / "old.csv"
    with path.open("w", newline="") as fh:
        old_columns = [f for f in R.ROW_FIELDS if f not in ("train_seed", "score", *M.COMFORT_FIELDS)]
        writer = csv.DictWriter(fh, fieldnames=old_columns, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    assert [r["train_seed"] for r in R.read_rows(path)] == [None, None]
    notes: list[str] = []
    result = R.run_suite(["constant-speed", "fake-rl-test"], ["overtake-v0"], 1, csv_path=path, progress=False,
                         log=notes.append)
    # the baseline row lacks the columns added since (score, comfort, ...): recomputed as well
    assert result.cached == 0 and result.computed == 4
    assert any("dropping 1 rows of fake-rl-test" in n for n in notes)
    assert any("recomputing 1 cached episodes of constant-speed" in n for n in notes)
    assert sorted((r["policy"], r["train_seed"] if r["train_seed"] is not None else -1) for r in R.read_rows(path)) == [
        ("constant-speed", -1), ("fake-rl-test", 0), ("fake-rl-test", 1), ("fake-rl-test", 2)]


def test_vecnormalize_statistics_are_applied_and_hashed(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import gymnasium as gym
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    import overtake_env  # noqa: F401  (registers the ids)

    config = P.policy_env_config("ppo")
    env = gym.make("overtake-v0", config=config)
    PPO("MlpPolicy", env, n_steps=8, batch_size=8, seed=0, device="cpu",
        policy_kwargs={"net_arch": [8]}).save(tmp_path / "ppo-overtake-v0-seed0.zip")
    monkeypatch.setenv("OVERTAKE_MODELS_DIR", str(tmp_path))
    without = P.policy_code_hash("ppo", "overtake-v0", 0)
    assert P.make_policy("ppo", "overtake-v0", train_seed=0).obs_rms is None
    vec = VecNormalize(DummyVecEnv([lambda: gym.make("overtake-v0", config=config)]), clip_obs=5.0)
    vec.obs_rms.mean[:] = 1.0
    vec.obs_rms.var[:] = 4.0
    vec.save(str(tmp_path / "ppo-overtake-v0-seed0.vecnormalize.pkl"))
    assert P.policy_code_hash("ppo", "overtake-v0", 0) != without  # the statistics are part of the hash
    policy = P.make_policy("ppo", "overtake-v0", train_seed=0)
    assert policy.clip_obs == 5.0
    seen = []
    monkeypatch.setattr(policy.model, "predict", lambda o, **kw: seen.append(o) or (np.zeros(2, np.float32), None))
    obs, _ = env.reset(seed=10_000)
    policy.predict(obs)
    np.testing.assert_allclose(seen[0], np.clip((obs - 1.0) / np.sqrt(4.0 + policy.epsilon), -5.0, 5.0), rtol=1e-6)


def test_files_fingerprint_sees_bytes_names_and_missing_files(tmp_path: Path) -> None:
    pkg = tmp_path / "pkg"
    (pkg / "__pycache__").mkdir(parents=True)
    (pkg / "a.py").write_text("x = 1\n")
    (pkg / "data.bin").write_bytes(b"\x00\x01")
    base = P.files_fingerprint(["pkg"], root=tmp_path)
    assert len(base) == 12 and base == P.files_fingerprint([pkg], root=tmp_path)  # relative or absolute
    (pkg / "__pycache__" / "a.cpython-312.pyc").write_bytes(b"compiled")
    (pkg / ".hidden").write_text("editor state")
    assert P.files_fingerprint(["pkg"], root=tmp_path) == base  # caches and hidden files do not count
    (pkg / "a.py").write_text("x = 2\n")
    changed = P.files_fingerprint(["pkg"], root=tmp_path)
    assert changed != base
    (pkg / "a.py").write_text("x = 1\n")
    assert P.files_fingerprint(["pkg"], root=tmp_path) == base
    (pkg / "a.py").rename(pkg / "b.py")  # same bytes, another name
    assert P.files_fingerprint(["pkg"], root=tmp_path) != base
    (pkg / "b.py").rename(pkg / "a.py")
    assert P.files_fingerprint(["pkg", "pkg/a.py"], root=tmp_path) == base  # a file listed twice counts once
    assert P.files_fingerprint(["pkg", "extra.pkl"], root=tmp_path) != base  # a missing file is part of it
    (tmp_path / "extra.pkl").write_bytes(b"")
    empty = P.files_fingerprint(["pkg", "extra.pkl"], root=tmp_path)
    assert empty not in (base, P.files_fingerprint(["pkg", "nope"], root=tmp_path))
    assert P.files_fingerprint(["pkg"], extra={"torch": "1"}, root=tmp_path) != P.files_fingerprint(
        ["pkg"], extra={"torch": "2"}, root=tmp_path)


def test_policy_code_hash_of_the_registered_policies() -> None:
    h = P.policy_code_hash
    # The baselines share their package (whose Frenet lattice imports the planner's ellipse), the
    # two planners planners/; each checkpoint differs.
    assert h("constant-speed", "overtake-v0") == h("idm-mobil", "overtake-dense-v0") == h("frenet", "overtake-v0")
    assert h("paper", "overtake-v0") == h("heuristic", "overtake-v0") != h("frenet", "overtake-v0")
    baseline_files = {p.relative_to(P.REPO_ROOT).as_posix() for p in P._baseline_sources("overtake-v0", None)}
    assert {"benchmarks/baselines/frenet.py", "overtake_env/env.py"} <= baseline_files
    assert not any(f.startswith("benchmarks/baselines") for f in
                   (p.relative_to(P.REPO_ROOT).as_posix() for p in P._planner_sources("overtake-v0", None)))
    seeds = P.policy_train_seeds("ppo", "overtake-v0")
    if len(seeds) >= 2:
        assert h("ppo", "overtake-v0", seeds[0]) != h("ppo", "overtake-v0", seeds[1])
        assert h("ppo", "overtake-v0", None) == h("ppo", "overtake-v0", seeds[0])  # None: the lowest seed
    with pytest.raises(ValueError, match="unknown policy"):
        h("nope", "overtake-v0")
    with pytest.raises(TypeError, match="sources"):
        P.register_policy("bad-sources-test", lambda e, c: None, description="", sources=["x.py"])


def test_changed_policy_code_recomputes_cached_rows(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    source = tmp_path / "my_policy.py"
    source.write_text("GAIN = 1\n")
    P.register_policy("code-test", P._baseline_factory("ConstantSpeedPolicy"), description="", overwrite=True,
                      sources=lambda env_id, train_seed: [source])
    calls = []
    real_play = R._play
    monkeypatch.setattr(R, "_play", lambda env, policy, seed: calls.append(seed) or real_play(env, policy, seed))
    path, notes = tmp_path / "lb.csv", []
    run = dict(env_config={"duration": 2.0}, csv_path=path, progress=False, log=notes.append)
    try:
        first = R.run_suite(["code-test", "constant-speed"], ["overtake-v0"], 2, **run)
        assert first.computed == 4 and {r["code_hash"] for r in first.rows} == {
            P.policy_code_hash("code-test", "overtake-v0"), P.policy_code_hash("constant-speed", "overtake-v0")}
        assert R.run_suite(["code-test", "constant-speed"], ["overtake-v0"], 2, **run).cached == 4
        source.write_text("GAIN = 2\n")  # the policy's code changed: only its rows are recomputed
        calls.clear()
        third = R.run_suite(["code-test", "constant-speed"], ["overtake-v0"], 2, **run)
        assert third.computed == 2 and third.cached == 2 and calls == [30_000, 30_001]
        assert any("recomputing 2 cached episodes of code-test" in n for n in notes)
        assert {r["code_hash"] for r in R.read_rows(path) if r["policy"] == "code-test"} == {
            P.policy_code_hash("code-test", "overtake-v0")}
        assert len(R.read_rows(path)) == 4
        # A row without a code hash (a CSV from before the column) is recomputed too.
        rows = R.read_rows(path)
        rows[0]["code_hash"] = None
        R.write_rows_atomic(path, rows)
        assert R.read_rows(path)[0]["code_hash"] == ""
        assert R.run_suite(["code-test", "constant-speed"], ["overtake-v0"], 2, **run).computed == 1
    finally:
        P._REGISTRY.pop("code-test")


# --------------------------------------------------------------------------- CLI

def _cells(md: str, heading: str) -> list[dict[str, str]]:
    """The rows of the Markdown table under ``## heading`` as header -> cell."""
    lines = md.split(f"## {heading}", 1)[1].strip().splitlines()
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    rows = []
    for line in lines[2:]:
        if not line.startswith("|"):
            break
        rows.append(dict(zip(header, (c.strip() for c in line.strip("|").split("|")), strict=True)))
    return rows


def test_cli_leaderboard_run_folder_reference_check_and_exit_status(tmp_path: Path, capsys: pytest.CaptureFixture,
                                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # the default run folder is runs/leaderboard/<UTC time>/ below the working folder
    suite = ["leaderboard", "--policies", "constant-speed,idm-mobil", "--envs", "overtake-v0", "--episodes", "2",
             "--workers", "1", "--no-progress"]
    reference = tmp_path / "ref" / "leaderboard.csv"
    assert main([*suite, "--reference", str(reference)]) == 1  # no reference: not reproduced
    out = capsys.readouterr().out
    assert "is missing or empty: nothing to compare" in out
    (run,) = (tmp_path / "runs" / "leaderboard").iterdir()
    rows = R.read_rows(run / "leaderboard.csv")
    assert len(rows) == 4 and {r["policy"] for r in rows} == {"constant-speed", "idm-mobil"}
    assert {r["seed"] for r in rows} == {30_000, 30_001}  # the test split
    md = (run / "leaderboard.md").read_text()
    import overtake_env

    assert "overtake-bench leaderboard --policies constant-speed,idm-mobil" in md and "Rows: 4 computed, 0 from" in md
    assert f"overtake-env {overtake_env.__version__}" in md and "| constant-speed | overtake-v0 | 2 |" in md
    assert (run / "leaderboard.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    reference.parent.mkdir()
    reference.write_bytes((run / "leaderboard.csv").read_bytes())
    resumed = [*suite, "--out", str(run), "--reference", str(reference)]
    assert main(resumed) == 0  # resumed from the cache, equal to the reference
    out = capsys.readouterr().out
    assert "0 episodes run, 4 from cache" in out and "reference reproduced: all 4 rows equal" in out
    assert "Rows: 0 computed, 4 from the cache." in (run / "leaderboard.md").read_text()

    changed = R.read_rows(reference)
    changed[0]["steps"] += 1
    R.write_rows_atomic(reference, changed)
    assert main(resumed) == 1
    out = capsys.readouterr().out
    assert "DIFF " in out and "steps" in out and "reference NOT reproduced: 1 of 4 compared rows differ" in out
    assert main([*suite, "--split", "tuning", "--reference", str(reference)]) == 1  # other seeds: not in it
    assert "4 of 4 rows of this run are not in the reference" in capsys.readouterr().out

    with pytest.raises(SystemExit) as exit_info:
        main([*suite, "--update-reference"])  # never for a quick run
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "--update-reference writes the committed reference" in err and len(err.strip().splitlines()) == 1


def test_cli_leaderboard_update_reference_writes_the_reference_folder(tmp_path: Path, capsys: pytest.CaptureFixture,
                                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    import overtake_env
    from benchmarks import cli

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(cli, "DEFAULT_EPISODES", 2)  # a small stand-in for the default suite
    monkeypatch.setattr(P, "list_policies", lambda: ["constant-speed"])
    monkeypatch.setattr(overtake_env, "ENV_IDS", {"overtake-v0": overtake_env.ENV_IDS["overtake-v0"]})
    reference = tmp_path / "results" / "leaderboard.csv"
    argv = ["leaderboard", "--workers", "1", "--no-progress", "--reference", str(reference)]
    assert main([*argv, "--update-reference"]) == 0
    written = sorted(p.name for p in reference.parent.iterdir())
    assert written == ["leaderboard.csv", "leaderboard.md", "leaderboard.png"]
    assert len(R.read_rows(reference)) == 2
    assert main(argv) == 0 and "reference reproduced: all 2 rows" in capsys.readouterr().out


def test_two_episode_leaderboard_prints_no_interval_outside_its_metric_range(tmp_path: Path) -> None:
    argv = ["leaderboard", "--policies", "constant-speed,idm-mobil", "--envs", "overtake-v0,overtake-twoway-v0",
            "--episodes", "2", "--workers", "1", "--out", str(tmp_path), "--no-progress", "--reference",
            str(tmp_path / "none.csv")]
    main(argv)
    rows = R.read_rows(tmp_path / "leaderboard.csv")
    for entry in L.aggregate(rows).values():
        for metric, e in entry.items():
            low, high = L.METRIC_RANGES.get(metric, (-math.inf, math.inf))
            for x in (e.value, e.low, e.high):
                assert math.isnan(x) or low <= x <= high, (metric, e)
    md = (tmp_path / "leaderboard.md").read_text()
    unit = {label for key, label, _, _ in (*L.MAIN_COLUMNS, *L.COMFORT_COLUMNS)
            if L.METRIC_RANGES.get(key) == L.UNIT_INTERVAL}
    non_negative = {label for key, label, _, _ in (*L.MAIN_COLUMNS, *L.COMFORT_COLUMNS, *L.DETAIL_COLUMNS)
                    if L.METRIC_RANGES.get(key) == L.NON_NEGATIVE}
    checked = 0
    for heading in ("Ranking (all envs pooled)", "Results per env (ranked by score)", "Comfort (nuPlan's six metrics)",
                    "Details"):
        for row in _cells(md, heading):
            for label, cell in row.items():
                if cell == "-" or not (label in unit or label in non_negative):
                    continue
                numbers = [float(x) for x in cell.replace("[", " ").replace("]", " ").replace(",", " ").split()]
                assert all(x >= 0 for x in numbers), (heading, label, cell)
                assert label not in unit or all(x <= 1 for x in numbers), (heading, label, cell)
                checked += 1
    assert checked > 50


def test_cli_ci_thresholds(tmp_path: Path) -> None:
    base = ["ci", "--policies", "constant-speed", "--envs", "overtake-v0", "--episodes", "2", "--workers", "1",
            "--no-progress"]
    assert main(base + ["--max-collision", "0.5"]) == 1  # the floor crashes every time
    assert main(base + ["--max-collision", "1.0", "--min-success", "0.0"]) == 0
    thresholds = tmp_path / "t.json"
    thresholds.write_text(json.dumps({"suite": {"episodes": 2, "envs": ["overtake-v0"]},
                                      "policies": {"constant-speed": {"min_success": 0.5}}}))
    assert main(["ci", "--thresholds", str(thresholds), "--workers", "1", "--no-progress"]) == 1
    data = load_thresholds(Path(__file__).resolve().parents[1] / "benchmarks" / "ci_thresholds.json")
    assert {"paper", "frenet", "idm-mobil"} <= set(data["policies"])
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"policies": {"frenet": {"min_success": 2}}}))
    with pytest.raises(ValueError, match="rate in"):
        load_thresholds(bad)


def test_cli_list(capsys: pytest.CaptureFixture) -> None:
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "frenet" in out and "discrete_meta" in out and "baseline" in out


def test_failing_policy_names_the_episode(monkeypatch: pytest.MonkeyPatch) -> None:
    class Broken:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):  # noqa: ANN001
            raise ZeroDivisionError("boom")

    P.register_policy("broken-test", lambda env_id, config: Broken(), description="raises", overwrite=True)
    try:
        with pytest.raises(RuntimeError, match="'broken-test' on 'overtake-v0', seed 10000: ZeroDivisionError: boom"):
            R.run_episodes([R.EpisodeTask("broken-test", "overtake-v0", 10_000)], progress=False)
    finally:
        P._REGISTRY.pop("broken-test")


def test_cli_rejects_unknown_names() -> None:
    with pytest.raises(SystemExit):
        main(["leaderboard", "--policies", "nope", "--episodes", "1"])
    with pytest.raises(SystemExit):
        main(["leaderboard", "--envs", "highway-v0", "--episodes", "1"])
    with pytest.raises(SystemExit):
        main(["leaderboard", "--episodes", "0"])
    with pytest.raises(SystemExit):
        main(["leaderboard", "--train-seeds", "0,x"])
    with pytest.raises(SystemExit, match="2"):
        main(["leaderboard", "--seed", "9999", "--episodes", "2"])  # beyond the split
    from benchmarks.cli import build_parser

    assert build_parser().parse_args(["leaderboard", "--train-seeds", "2,0,2"]).train_seeds == [0, 2]
    assert build_parser().parse_args(["ci"]).train_seeds is None


@pytest.mark.parametrize(("config", "named"), [
    ('{"foo": 1}', "'foo'"),
    ('{"observation": {"type": "kinematics", "vehicles_cnt": 3}}', "vehicles_cnt"),
    ('{"duration": -1}', "duration"),
    ('{"action": {"type": "discrete_meta"}}', "needs action config"),
])
@pytest.mark.parametrize("command", ["leaderboard", "ci"])
def test_cli_env_config_errors_are_one_line_usage_errors_before_any_episode(
        config: str, named: str, command: str, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch) -> None:
    def no_suite(*args, **kwargs):  # noqa: ANN002, ANN003
        raise AssertionError("a suite ran despite the bad config")

    monkeypatch.setattr(R, "run_suite", no_suite)
    with pytest.raises(SystemExit) as exit_info:
        main([command, "--policies", "ppo" if "action" in config else "constant-speed", "--episodes", "1",
              "--env-config", config])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("overtake-bench: error: --env-config") and named in err[0], err


def test_a_difference_on_another_platform_is_explained_with_the_outcomes_it_keeps() -> None:
    import platform

    reference = [_synthetic_row("a", "e", s, True, False, 5.0) for s in range(3)]
    run = [dict(r) for r in reference]
    run[0]["score"] = 0.8  # a continuous metric moved, the outcome kept
    run[1].update(success=False, collision=True, outcome="collision")  # an outcome changed
    for row in run:
        row["platform"] = "x86_64 X86_V3"
    comparison = L.compare_with_reference(run, reference)
    assert not comparison.reproduced and len(comparison.differing) == 2
    text = "\n".join(L.comparison_report(comparison, run, reference, "ref.csv"))
    assert "ran on x86_64 X86_V3, their reference rows on x86_64 test" in text
    assert "1 of the 2 differing rows keep the reference's outcome" in text
    same = [dict(r, platform="x86_64 test") for r in run]  # the reference's own platform: no such line
    assert "NumPy dispatches" not in "\n".join(L.comparison_report(L.compare_with_reference(same, reference), same,
                                                                    reference, "ref.csv"))
    assert R.runtime_platform().startswith(platform.machine())
