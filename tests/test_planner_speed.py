"""Tests of benchmarks.planner_speed: the report's structure on one short episode, the exclusive
stage timing and the removal of its wrappers (no timing thresholds: the machine is shared)."""

from __future__ import annotations

import json
import math
import time

import pytest

pytest.importorskip("toppra")

from benchmarks import planner_speed  # noqa: E402


def _busy(seconds: float) -> None:
    end = time.process_time() + seconds
    while time.process_time() < end:
        pass


def test_stage_clock_books_nested_time_to_the_inner_stage() -> None:
    clock = planner_speed.StageClock()
    inner = clock.wrap("inner", lambda: _busy(0.02))

    def outer_body() -> None:
        _busy(0.01)
        inner()

    outer = clock.wrap("outer", outer_body)
    start = time.process_time()
    outer()
    elapsed = time.process_time() - start
    totals, calls = clock.take()
    assert calls == {"outer": 1, "inner": 1}
    assert totals["inner"] >= 0.02 and totals["outer"] >= 0.01
    assert totals["inner"] + totals["outer"] == pytest.approx(elapsed, abs=2e-3)
    assert clock.take() == ({}, {})  # take() resets


def test_instrumented_wraps_every_import_site_and_restores_them() -> None:
    import planners.screening
    import planners.search
    import planners.time_scaling

    originals = (planners.screening.candidate_scales, planners.search.candidate_scales,
                 planners.time_scaling.TimeScaler.__dict__["solve"])
    stages = [("screening", "planners.screening:candidate_scales"),
              ("time_scaling", "planners.time_scaling:TimeScaler.solve"), ("gone", "planners.nothing:here")]
    with planner_speed.instrumented(planner_speed.StageClock(), stages=stages) as missing:
        assert missing == ["planners.nothing:here"]
        assert planners.search.candidate_scales is not originals[1]
        assert planners.search.candidate_scales.__wrapped__ is originals[0]
        assert planners.screening.candidate_scales.__wrapped__ is originals[0]
        assert planners.time_scaling.TimeScaler.__dict__["solve"] is not originals[2]
    assert (planners.screening.candidate_scales, planners.search.candidate_scales,
            planners.time_scaling.TimeScaler.__dict__["solve"]) == originals


def _positive(row: dict) -> None:
    assert row["n"] > 0
    for key in ("median_ms", "p99_ms", "max_ms", "mean_ms"):
        assert math.isfinite(row[key]) and row[key] > 0, (key, row)
    assert row["median_ms"] <= row["p99_ms"] <= row["max_ms"]


def test_one_short_episode_reports_every_part(tmp_path, capsys) -> None:
    out = tmp_path / "speed.json"
    planner_speed.main(["--envs", "overtake-v0", "--episodes", "1", "--max-steps", "20", "--toppra-paths", "3",
                        "--repeats", "1", "--json", str(out)])
    text = capsys.readouterr().out
    for heading in ("Replan cycle", "Replan per stage", "Time scaling vs toppra", "load average"):
        assert heading in text
    result = json.loads(out.read_text())
    assert set(result) >= {"meta", "envs", "all", "stages", "toppra", "time_scaling_in_loop"}
    meta = result["meta"]
    assert meta["split"] == "test" and len(meta["seeds"]) == 1 and len(meta["load_avg_start"]) == 3
    assert meta["missing_stage_functions"] == []  # every stage function of the planner was found
    env = result["envs"]["overtake-v0"]
    assert env["instrumented_reproduced_actions"] is True
    assert env["step_cpu"]["n"] == env["frenet_step_cpu"]["n"] == 20  # same episode, same steps
    for row in (env["replan_cpu"], env["step_cpu"], env["frenet_step_cpu"], result["all"]["replan_cpu"]):
        _positive(row)
    for key in ("step_p99_ratio", "step_median_ratio"):
        assert math.isfinite(env[key]) and env[key] > 0
    stages = result["stages"]
    assert list(stages) == list(planner_speed.STAGE_ORDER)
    assert stages["time_scaling"]["mean_ms"] > 0 and stages["screening"]["mean_ms"] > 0
    assert sum(r["share"] for r in stages.values()) == pytest.approx(1.0)
    toppra = result["toppra"]
    assert 1 <= toppra["compared"] <= 3 and toppra["comparable"] <= toppra["recorded"]
    _positive(toppra["scp_solve_cpu"])
    _positive(toppra["toppra_solve_cpu"])
    assert math.isfinite(toppra["solve_median_ratio"]) and toppra["solve_median_ratio"] > 0
    assert math.isfinite(toppra["traversal_gap_pct"]["median"])


def test_config_overrides_and_the_baseline_comparison(tmp_path, capsys) -> None:
    """--limits/--time-scaling/--extensions reach the planner's time scaler (the jerk bound shows in the recorded
    solves' limits and the report); --baseline re-solves the recorded problems with another
    time_scaling.py side by side (here a copy of the current one: same outcomes and traversal times)."""
    import shutil

    import planners.time_scaling

    baseline = tmp_path / "baseline_time_scaling.py"
    shutil.copy(planners.time_scaling.__file__, baseline)
    out = tmp_path / "speed.json"
    planner_speed.main(["--envs", "overtake-v0", "--episodes", "1", "--max-steps", "12", "--toppra-paths", "2",
                        "--repeats", "1", "--limits", "ax_max=2.4,jerk_max=3.5",
                        "--time-scaling", "project_start_state=True", "--extensions", "plan_reuse=False",
                        "--baseline", str(baseline),
                        "--baseline-paths", "3", "--json", str(out)])
    text = capsys.readouterr().out
    assert "planner config overrides" in text and "SCP vs baseline" in text
    result = json.loads(out.read_text())
    assert result["meta"]["overrides"] == {"limits": {"ax_max": 2.4, "jerk_max": 3.5},
                                           "time_scaling": {"project_start_state": True},
                                           "extensions": {"plan_reuse": False}}
    assert result["all"]["kept_plans"] == 0  # the extension reached the planner: no plan kept
    base = result["baseline"]
    assert 1 <= base["compared"] <= 3
    assert base["feasible"]["current"] == base["feasible"]["baseline"]
    assert base["status"]["current"] == base["status"]["baseline"]
    assert abs(base["traversal_rel_diff"]["max"]) <= 1e-9 and abs(base["traversal_rel_diff"]["min"]) <= 1e-9
    _positive(base["current_cpu"])
    _positive(base["baseline_cpu"])
    loop = result["time_scaling_in_loop"]
    assert loop["n"] > 0 and 0 <= loop["capped"] <= loop["n"]
    with pytest.raises(ValueError, match="NAME=VALUE"):
        planner_speed.parse_overrides("jerk_max")


@pytest.mark.parametrize("argv, name", [(["--envs", "no-such-v0"], "--envs"), (["--episodes", "0"], "--episodes"),
                                        (["--split", "training"], "--split"), (["--limits", "ax_max"], "--limits")])
def test_bad_arguments_name_the_option(argv, name, capsys) -> None:
    with pytest.raises(SystemExit) as exit_info:
        planner_speed.main(argv)
    assert exit_info.value.code == 2
    assert name in capsys.readouterr().err


def test_apply_overrides_rebuilds_the_time_scaler_with_them() -> None:
    env, paper = planner_speed._make(planner_speed.PAPER, "overtake-v0")
    planner_speed.apply_overrides(paper, {"limits": {"jerk_max": 3.5, "ax_max": 2.4},
                                          "time_scaling": {"project_start_state": True}})
    scaler = paper.timing.scaler
    assert scaler.limits.jerk_max == 3.5 and scaler.limits.ax_max == 2.4 and scaler.config.project_start_state
    env.close()
