"""Table I bookkeeping (benchmarks.table1): saved %, outcome agreement, argument checks."""

from __future__ import annotations

import math

import pytest

from benchmarks import table1


def _result(planner, n, mode, episode, cycle, success=True, collision=False, timing=True):
    return {
        "episode": episode,
        "seed": 10_000 + episode,
        "env_id": "overtake-v0",
        "planner": planner,
        "N": n,
        "search_mode": mode,
        "timing": timing,
        "success": success,
        "collision": collision,
        "time_s": 10.0,
        "cycle": [cycle, cycle],
        "search": [cycle / 2, cycle / 2],
        "floor": [],
        "replans": 2,
        "time_scalings": 8 if mode == "paper" else 2,
        "widenings": 0,
        "fallbacks": 0,
    }


def test_saved_percentage_is_against_the_svm_planner_of_the_same_search():
    results = []
    for e in range(2):
        results += [
            _result("heuristic-81", 81, "paper", e, 0.100),
            _result("svm", 81, "paper", e, 0.025),
            _result("heuristic-81", 81, "default", e, 0.010),
            _result("svm", 81, "default", e, 0.008),
        ]
    results.append(_result("heuristic-81", 81, "default", 2, 0.010, success=False, timing=False))
    results.append(_result("svm", 81, "default", 2, 0.008, timing=False))
    rows = {(r["planner"], r["search_mode"]): r for r in table1.summarise(results)}
    assert rows[("heuristic-81", "paper")]["saved_cycle_pct"] == pytest.approx(75.0)
    assert rows[("heuristic-81", "default")]["saved_cycle_pct"] == pytest.approx(20.0)
    assert rows[("heuristic-81", "paper")]["paper_saved_pct"] == 71.81
    assert "saved_cycle_pct" not in rows[("svm", "paper")]
    # times from the timing episodes only; outcomes from every episode the row ran
    assert (
        rows[("heuristic-81", "default")]["timing_episodes"] == 2 and rows[("heuristic-81", "default")]["episodes"] == 3
    )
    assert rows[("heuristic-81", "default")]["success_rate"] == pytest.approx(2 / 3)
    assert rows[("svm", "default")]["same_outcome_as_h81"] == pytest.approx(2 / 3)
    assert rows[("svm", "paper")]["same_outcome_other_search"] == 1.0
    assert rows[("heuristic-81", "paper")]["time_scalings_per_replan"] == 4.0
    assert math.isclose(rows[("svm", "paper")]["cycle_mean_ms"], 25.0)


def test_writes_the_tables(tmp_path):
    results = []
    for e in range(2):
        for mode, (h, v) in {"paper": (0.1, 0.02), "default": (0.01, 0.009)}.items():
            results += [_result("heuristic-81", 81, mode, e, h), _result("svm", 81, mode, e, v)]
    rows = table1.summarise(results)
    table1.write_outputs(rows, results, None, tmp_path, "python -m benchmarks.table1 --episodes 2", 1.0, 2, 2)
    md = (tmp_path / "table1.md").read_text()
    assert "## Paper search" in md and "| heuristic-81 | 81 | 4 | 100.00 |" in md and "80.0" in md
    assert "{" not in md and "cycled over overtake-v0, overtake-slowdown-v0," in md  # template fields filled in
    assert (tmp_path / "table1.csv").read_text().count("\n") == 2 + len(rows)


def test_bad_arguments():
    with pytest.raises(ValueError, match="timing-episodes"):
        table1.main(["--episodes", "2", "--timing-episodes", "3"])
    with pytest.raises(ValueError, match="episodes"):
        table1.main(["--episodes", "0"])
