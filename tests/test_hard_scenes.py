"""The hard hand-made scenes of issue 19 (benchmarks/hard_scenes.py): fast checks of the set and the
runner; slow closed-loop checks (``-m slow``): ``paper`` drives every feasible scene without a
collision (the issue's target), and ``idm-mobil`` witnesses the feasibility rule both ways."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import overtake_env  # noqa: F401  (registers the ids)
from benchmarks import hard_scenes as H
from overtake_env.scenario import front_vehicle_index, prevent_traffic_collisions, validate_scenario

SCENES = H.hard_scenes()
FEASIBLE = [s for s in SCENES if s.feasible]
INFEASIBLE = [s for s in SCENES if not s.feasible]
TWO_WAY = {"overtake-twoway-v0"}
THREE_LANE = {"overtake-dense-v0", "overtake-dense-reactive-v0"}


def _env(scene: H.HardScene) -> gym.Env:
    return gym.make(scene.env_id, config=scene.env_config())


def test_set_size_names_and_sigmas():
    assert len(SCENES) >= 40 and len(H.SITUATIONS) >= 20
    names = [s.name for s in SCENES]
    assert len(set(names)) == len(names)
    assert len({s.name for s in H.SITUATIONS}) == len(H.SITUATIONS)
    for situation in H.SITUATIONS:
        sigmas = sorted(s.sigma for s in SCENES if s.situation is situation)
        assert sigmas == sorted(H.SIGMAS)
    assert set(H.SIGMAS) == {0.1, 0.3}
    assert all(s.name.endswith(f"@sigma{s.sigma:g}") for s in SCENES)


def test_every_kind_present_and_feasible_set_large():
    kinds = {s.kind for s in H.SITUATIONS}
    assert kinds == set(H.KINDS)
    for kind in H.KINDS:
        if kind != "unavoidable":
            assert sum(s.kind == kind and s.feasible for s in H.SITUATIONS) >= 3, kind
    assert all(not s.feasible for s in H.SITUATIONS if s.kind == "unavoidable")
    assert all(s.feasible for s in H.SITUATIONS if s.kind != "unavoidable")
    assert len(FEASIBLE) >= 40


def test_env_ids_fit_the_scene():
    for s in H.SITUATIONS:
        vehicles = s.spec["vehicles"]
        if any(v.get("oncoming", False) for v in vehicles):
            assert s.env_id in TWO_WAY, s.name
        if s.kind == "oncoming-fast":
            assert s.env_id in TWO_WAY and any(v.get("oncoming") for v in vehicles), s.name
        if s.kind == "squeeze":
            assert s.env_id in THREE_LANE, s.name
        if max(v["lane"] for v in [s.spec["ego"], *vehicles]) >= 2:
            assert s.env_id in THREE_LANE, s.name
        assert front_vehicle_index(s.spec) is not None, f"{s.name}: no front vehicle (success undefined)"
        assert s.note


@pytest.mark.parametrize("scene", SCENES, ids=lambda s: s.name)
def test_scene_validates_and_resets_on_its_env(scene):
    env = _env(scene)
    try:
        base = env.unwrapped
        cfg = base.config
        assert cfg["noise_position_std"] == scene.sigma
        validate_scenario(scene.spec, cfg["lanes_count"], cfg["road_length"])
        replay = H.ScenarioReplay(env, scene.spec)
        obs, info = replay.reset(seed=H.NOISE_SEED)
        traffic = overtake_env.present_traffic(info)
        assert len(traffic) == len(scene.spec["vehicles"])
        np.testing.assert_allclose(traffic[:, 0], [v["x"] for v in scene.spec["vehicles"]])
        np.testing.assert_allclose(traffic[:, 1], [4.0 * v["lane"] for v in scene.spec["vehicles"]])
        np.testing.assert_allclose(info["ego_state"][:2], [scene.spec["ego"]["x"], 4.0 * scene.spec["ego"]["lane"]])
        assert not info["crashed"]
    finally:
        env.close()


def test_constant_traffic_never_runs_into_itself():
    """Constant-velocity traffic is not collision-checked against itself: a feasible scene must not
    need that (no follower catches its leader within the episode)."""
    for s in H.SITUATIONS:
        env = gym.make(s.env_id)
        try:
            cfg = env.unwrapped.config
        finally:
            env.close()
        if not s.feasible or cfg["other_vehicles_type"] != "constant":
            continue
        vehicles = validate_scenario(s.spec, cfg["lanes_count"], cfg["road_length"])["vehicles"]
        assert prevent_traffic_collisions(vehicles, cfg["duration"]) == vehicles, s.name


CONSTANT_ACTIONS = [(-5.0, 0.0), (5.0, 0.0), (0.0, 0.0)] + [(a, d) for a in (-5.0, 0.0, 5.0) for d in (-0.5, 0.5)]


@pytest.mark.parametrize("scene", INFEASIBLE, ids=lambda s: s.name)
def test_infeasible_scene_collides_whatever_the_ego_does(scene):
    """The by-construction argument, checked on the extreme constant actions (full brake, full throttle,
    either full steer, and their combinations)."""
    for action in CONSTANT_ACTIONS:
        env = H.ScenarioReplay(_env(scene), scene.spec)
        try:
            env.reset(seed=H.NOISE_SEED)
            crashed = False
            for _ in range(20):  # 2 s: every argument in the notes has contact well before
                *_, terminated, _, info = env.step(np.array(action))
                crashed = crashed or info["crashed"]
                if terminated:
                    break
            assert crashed, f"{scene.name}: constant action {action} avoids the collision"
        finally:
            env.close()


def test_run_scene_row_and_summary():
    scene = H.scene_by_name("close-start-8m-gap@sigma0.3")
    row = H.run_scene("constant-speed", scene)
    assert tuple(row) == H.CSV_FIELDS
    assert row["scene"] == scene.name and row["sigma"] == 0.3 and row["feasible"] is True
    assert row["outcome"] == "collision" and row["collision"] and row["at_fault_collision"]
    assert not row["timeout"] and not row["success"]
    rear = H.run_scene("constant-speed", H.scene_by_name("unavoidable-rear-30mps-6m-behind-boxed-in@sigma0.1"))
    assert rear["collision"] and not rear["at_fault_collision"]  # rear-ended
    summary = H.summarize([row, rear])
    assert summary == [{
        "policy": "constant-speed", "feasible": 1, "collision": 1, "at_fault_collision": 1, "success": 0,
        "timeout": 0, "offroad": 0, "collision@0.1": 0, "collision@0.3": 1, "success@0.1": 0, "success@0.3": 0,
        "infeasible": 1, "infeasible_collision": 1, "infeasible_at_fault": 0,
    }]
    md = H.render_markdown([row, rear], "cmd", "abc1234", "today")
    assert "| constant-speed | 1 | 1 | 1 | 0 | 0 | 0 | 0 | 1 | 0 | 0 | 1/1 (0) |" in md
    assert f"| {scene.name} | overtake-v0 | yes | collision* |" in md


def test_cli_writes_csv_and_md(tmp_path, capsys):
    assert H.main(["--policies", "constant-speed", "--scenes", "very-slow-front-1mps@sigma0.1", "--out",
                   str(tmp_path)]) == 0
    csv_text = (tmp_path / "hard_scenes.csv").read_text()
    assert csv_text.splitlines()[0] == ",".join(H.CSV_FIELDS)
    assert "very-slow-front-1mps@sigma0.1,very-slow-front-1mps,very-slow-front,overtake-v0,0.1,True" in csv_text
    assert "# Hard hand-made scenes" in (tmp_path / "hard_scenes.md").read_text()
    with pytest.raises(SystemExit) as exit_info:
        H.main(["--help"])
    assert exit_info.value.code == 0
    assert "usage:" in capsys.readouterr().out
    with pytest.raises(ValueError, match="unknown policy"):
        H.main(["--policies", "no-such-policy", "--out", str(tmp_path)])


KNOWN_COLLISIONS: dict[str, str] = {}  # situation name -> why it is expected to collide (a strict xfail)


def _expected(scene: H.HardScene):
    reason = KNOWN_COLLISIONS.get(scene.situation.name)
    return pytest.param(scene, marks=pytest.mark.xfail(strict=True, reason=reason)) if reason else scene


@pytest.mark.slow
@pytest.mark.parametrize("scene", [_expected(s) for s in FEASIBLE], ids=lambda s: s.name)
def test_paper_planner_never_collides_on_feasible_scenes(scene):
    """Issue 19, acceptance 3: the paper planner drives every feasible hard scene without a collision."""
    row = H.run_scene("paper", scene)
    assert not row["collision"], f"paper collides on {scene.name} (at fault: {row['at_fault_collision']})"


@pytest.mark.slow
@pytest.mark.parametrize("scene", SCENES, ids=lambda s: s.name)
def test_witness_policy_confirms_feasibility(scene):
    """The feasibility rule: idm-mobil drives every feasible scene without a collision and collides on
    every infeasible one."""
    row = H.run_scene(H.WITNESS_POLICY, scene)
    assert row["collision"] == (not scene.feasible), (scene.name, row["outcome"])
    if not scene.feasible:
        assert math.isnan(row["time_to_complete_s"])


def test_committed_results_cover_the_current_scenes():
    """results/hard_scenes/ was produced by this set: same scenes, flags and env ids (rerun the
    command in docs/hard-scenes.md after changing a scene)."""
    import csv
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "results" / "hard_scenes" / "hard_scenes.csv"
    rows = list(csv.DictReader(path.open()))
    expected = {(s.name, s.env_id, str(s.feasible)) for s in SCENES}
    for policy in H.DEFAULT_POLICIES:
        got = {(r["scene"], r["env_id"], r["feasible"]) for r in rows if r["policy"] == policy}
        assert got == expected, policy
