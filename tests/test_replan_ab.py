"""benchmarks.replan_ab: two planner versions side by side (statistics, outcome comparison, CLI)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from benchmarks import replan_ab
from benchmarks.replan_ab import REPO, compare_outcomes, main, round_ratios, side_summary


def _episode(env_id, seed, outcome="success", sha="a", cycles=(0.01,), steps=(0.01, 0.001)):
    return {"env_id": env_id, "seed": seed, "outcome": outcome, "steps": len(steps), "actions_sha1": sha,
            "cycle_s": list(cycles), "step_s": list(steps)}


def test_side_summary_is_numpys_median_and_percentile_in_ms():
    cycles = [0.001 * k for k in range(1, 101)]
    result = {"episodes": [_episode("overtake-v0", 0, cycles=cycles[:60], steps=cycles[:60]),
                           _episode("overtake-v0", 1, cycles=cycles[60:], steps=cycles[60:] + [0.0])]}
    s = side_summary(result)
    assert s["replans"] == 100
    assert s["cycle_median_ms"] == pytest.approx(50.5)
    assert s["cycle_p99_ms"] == pytest.approx(np.percentile(np.arange(1, 101), 99))
    assert s["cycle_mean_ms"] == pytest.approx(50.5)
    with pytest.raises(ValueError, match="no replanning step"):
        side_summary({"episodes": [_episode("overtake-v0", 0, cycles=())]})


def test_round_ratios_are_current_over_baseline_per_round():
    def side(x):
        return {stat: x for stat in replan_ab.STATS}

    rounds = [{"baseline": side(10.0), "current": side(5.0)}, {"baseline": side(10.0), "current": side(20.0)},
              {"baseline": side(4.0), "current": side(4.0)}]
    r = round_ratios(rounds)["cycle_p99_ms"]
    assert r["per_round"] == [0.5, 2.0, 1.0]
    assert (r["median"], r["min"], r["max"]) == (1.0, 0.5, 2.0)
    with pytest.raises(ValueError, match="at least one round"):
        round_ratios([])


def test_compare_outcomes_lists_the_episodes_that_differ():
    base = {"episodes": [_episode("overtake-v0", 0), _episode("overtake-v0", 1, sha="b"),
                         _episode("overtake-dense-v0", 0, "timeout", sha="c")]}
    cur = {"episodes": [_episode("overtake-v0", 0), _episode("overtake-v0", 1, sha="x"),
                        _episode("overtake-dense-v0", 0, "collision", sha="d")]}
    o = compare_outcomes(base, cur)
    assert (o["episodes"], o["same_outcome"], o["identical"]) == (3, 2, 1)
    assert o["differ"] == [{"env_id": "overtake-dense-v0", "seed": 0, "baseline": "timeout", "current": "collision"}]
    with pytest.raises(ValueError, match="different episodes"):
        compare_outcomes(base, {"episodes": cur["episodes"][:2]})


def test_command_line_rejects_a_missing_or_unknown_baseline(capsys):
    for argv in ([], ["--baseline", "HEAD", "--baseline-dir", str(REPO)]):
        with pytest.raises(SystemExit):
            main(argv)
        assert "exactly one of --baseline" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--baseline", "no-such-revision-xyz"])
    assert "'no-such-revision-xyz' is not a commit" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--baseline-dir", str(REPO / "tests")])
    assert "holds no planners/ package" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--baseline-dir", str(REPO), "--envs", "overtake-v9"])
    assert "unknown id" in capsys.readouterr().err


def test_the_same_checkout_on_both_sides_drives_bit_identical_episodes(tmp_path, capsys):
    """Both workers import their side's planners (checked by the driver) and play the same seeds."""
    out = tmp_path / "ab.json"
    main(["--baseline-dir", str(REPO), "--envs", "overtake-v0,overtake-twoway-v0", "--episodes", "1",
          "--rounds", "1", "--max-steps", "7", "--json", str(out)])
    result = json.loads(out.read_text())
    assert result["outcomes"]["episodes"] == 2 and result["outcomes"]["identical"] == 2
    assert result["outcomes"]["differ"] == []
    assert all(row[side]["replans"] == 2 * 3 for row in result["rounds"] for side in ("baseline", "current"))
    assert "2 with bit-identical actions" in capsys.readouterr().out
