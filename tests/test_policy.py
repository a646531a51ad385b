"""Closed-loop and contract tests of the composed paper planner (planners.policy)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import overtake_env  # noqa: F401
from planners import HeuristicPerturbationPlanner, PaperPlanner, PlannerConfig
from planners.behaviour import BrokerState
from planners.primitives import PrimitiveConfig
from planners.time_scaling import TimeScalingLimits


def _episode(env, planner, seed=None, scenario=None):
    options = None if scenario is None else {"scenario": scenario}
    obs, info = env.reset(seed=seed, options=options)
    planner.reset()
    states, actions = [], []
    while True:
        action, _ = planner.predict(obs, deterministic=True)
        actions.append(action)
        states.append(planner.last_info["state"])
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return info, states, np.array(actions)


def test_constructible_without_and_with_env():
    assert PaperPlanner().lanes_count == 2
    env = gym.make("overtake-dense-v0")
    assert PaperPlanner(env).lanes_count == 3
    with pytest.raises(ValueError, match="observation"):
        PaperPlanner(gym.make("overtake-v0", config={"observation": {"type": "kinematics"}}))
    with pytest.raises(ValueError, match="action"):
        PaperPlanner(gym.make("overtake-v0", config={"action": {"type": "discrete_meta"}}))
    with pytest.raises(ValueError, match="desired_speed"):
        PlannerConfig(desired_speed=-1.0)


def test_overtakes_clear_passing_lane_without_collision():
    env = gym.make("overtake-v0")
    planner = HeuristicPerturbationPlanner(env)
    scenario = {"ego": {"lane": 1, "x": 60.0, "speed": 14.0}, "vehicles": [{"lane": 1, "x": 95.0, "speed": 6.0}]}
    info, states, actions = _episode(env, planner, seed=0, scenario=scenario)
    assert info["is_success"] and not info["crashed"]
    assert "SYSTEM-RUN/OVERTAKE" in states
    assert env.action_space.contains(actions.astype(np.float32)[0])


def test_slows_down_and_follows_when_passing_lane_stays_blocked():
    env = gym.make("overtake-slowdown-v0", config={"duration": 20.0})
    planner = HeuristicPerturbationPlanner(env)
    # the passing lane holds a vehicle beside the front one at the same speed: no pass is possible
    scenario = {"ego": {"lane": 1, "x": 60.0, "speed": 14.0},
                "vehicles": [{"lane": 1, "x": 85.0, "speed": 5.0}, {"lane": 0, "x": 85.0, "speed": 5.0}]}
    info, states, actions = _episode(env, planner, seed=0, scenario=scenario)
    assert not info["crashed"] and not info["is_success"] and info["time"] == pytest.approx(20.0)
    assert "SYSTEM-RUN/SLOW-DOWN" in states and "SYSTEM-RUN/OVERTAKE" not in states
    assert actions[:15, 0].min() < -1.0 and info["speed"] <= 5.5 and info["front_distance"] > 2.0


def test_passes_behind_a_blocker_that_pulls_away():
    env = gym.make("overtake-slowdown-v0")
    planner = HeuristicPerturbationPlanner(env)
    scenario = {"ego": {"lane": 1, "x": 60.0, "speed": 14.0},
                "vehicles": [{"lane": 1, "x": 85.0, "speed": 5.0}, {"lane": 0, "x": 85.0, "speed": 8.0}]}
    obs, info = env.reset(seed=0, options={"scenario": scenario})
    planner.reset()
    while True:
        action, _ = planner.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        ego_x, ego_y = info["ego_state"][:2]
        if ego_y < 2.0:  # in the passing lane: always behind the blocker
            assert ego_x < info["traffic"][1, 0] - 5.0
        if terminated or truncated:
            break
    assert info["is_success"] and not info["crashed"]


@pytest.mark.parametrize("env_id,seeds", [("overtake-v0", range(6)), ("overtake-slowdown-v0", range(3))])
def test_closed_loop_sample_of_seeds(env_id, seeds):
    env = gym.make(env_id)
    planner = HeuristicPerturbationPlanner(env)
    results = [_episode(env, planner, seed=s)[0] for s in seeds]
    assert not any(r["crashed"] for r in results)
    assert sum(r["is_success"] for r in results) >= len(results) - 1


def test_deterministic_for_the_same_seed():
    env = gym.make("overtake-v0")
    a = _episode(env, HeuristicPerturbationPlanner(env), seed=3)[2]
    b = _episode(env, HeuristicPerturbationPlanner(env), seed=3)[2]
    np.testing.assert_array_equal(a, b)


def test_infeasible_time_scaling_falls_back_and_is_counted():
    env = gym.make("overtake-v0")
    # eq. (14) bounds too small for the ego's start state: every QP is infeasible
    tiny = TimeScalingLimits(v_max=20.0, ax_max=1e-3, ay_max=1e-3, alpha_max=1e-3)
    planner = PaperPlanner(env, config=PlannerConfig(limits=tiny))
    info, states, actions = _episode(env, planner, seed=0)
    assert planner.fallbacks > 0 and planner.last_info["fallbacks"] == planner.fallbacks
    assert np.all(np.isfinite(actions))


def test_broken_selector_never_crashes_an_episode():
    env = gym.make("overtake-v0")

    def selector(features, family):
        raise RuntimeError("model file missing")

    planner = PaperPlanner(env, selector=selector)
    info, _, actions = _episode(env, planner, seed=1)
    assert np.all(np.isfinite(actions))


def test_selector_subset_is_what_gets_searched():
    env = gym.make("overtake-v0")
    seen = []

    def selector(features, family):
        assert features.shape == (25,)
        seen.append(len(family))
        return np.arange(1, 11)

    planner = PaperPlanner(env, selector=selector)
    obs, _ = env.reset(seed=0)
    planner.predict(obs)
    assert seen and planner.plan.searched.tolist() == list(range(0, 11))
    assert np.isnan(planner.plan.s_res[11:]).all()


def test_bad_observation_shape_raises():
    with pytest.raises(ValueError, match="shape"):
        PaperPlanner().predict(np.zeros(7, dtype=np.float32))


def test_reports_automaton_state():
    env = gym.make("overtake-v0")
    planner = PaperPlanner(env)
    obs, _ = env.reset(seed=0)
    planner.predict(obs)
    assert planner.last_info["state"] in {s.value for s in BrokerState}
    assert planner.last_info["planning_time"] > 0.0


def _capped_actions(env, planner, seed, steps=200):
    obs, _ = env.reset(seed=seed)
    planner.reset()
    actions = []
    for _ in range(steps):
        action, _ = planner.predict(obs)
        actions.append(action)
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break
    return np.array(actions)


def test_reused_planner_drives_like_a_fresh_one():
    """An episode's actions must not depend on the episodes the planner drove before (reset() drops
    every solver state); with one OSQP instance kept across resets seed 502 differed at step 173."""
    env = gym.make("overtake-dense-v0")
    shared = HeuristicPerturbationPlanner(env)
    for seed in (500, 501):
        _capped_actions(env, shared, seed)
    reused = _capped_actions(env, shared, 502)
    fresh = _capped_actions(env, HeuristicPerturbationPlanner(env), 502)
    assert reused.shape == fresh.shape and np.array_equal(reused, fresh)


def _plan_log(env, planner, seed):
    """(candidate, kind) of every replan and the actions of one episode."""
    obs, _ = env.reset(seed=seed)
    planner.reset()
    plans, actions = [], []
    while True:
        action, _ = planner.predict(obs)
        actions.append(action)
        if planner.last_info["replanned"]:
            plans.append((planner.plan.candidate, planner.plan.kind))
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            return plans, np.array(actions)


@pytest.mark.parametrize("env_id,seed,grid", [
    ("overtake-v0", 10001, (4, 5)),
    ("overtake-dense-v0", 10002, (4, 5)),
    pytest.param("overtake-v0", 10001, (8, 10), marks=pytest.mark.slow),
])
def test_time_scaling_every_admissible_candidate_makes_the_same_choice(env_id, seed, grid):
    """The paper's search (time-scale all admissible candidates, then take the best-ranked feasible
    one) and the early-stopping default choose the same plans; only the SCP count differs."""
    env = gym.make(env_id)
    primitives = PrimitiveConfig(P=grid[0], Q=grid[1])
    lazy = HeuristicPerturbationPlanner(env, config=PlannerConfig(primitives=primitives))
    full = HeuristicPerturbationPlanner(env, config=PlannerConfig(primitives=primitives, time_scale_all=True))
    plans_lazy, actions_lazy = _plan_log(env, lazy, seed)
    plans_full, actions_full = _plan_log(env, full, seed)
    assert plans_lazy == plans_full and any(kind == "overtake" for _, kind in plans_lazy)
    np.testing.assert_allclose(actions_lazy, actions_full, atol=1e-6)
    assert full.time_scalings > 3 * lazy.time_scalings


def test_infeasible_time_scaling_moves_to_the_next_ranked_candidate(monkeypatch):
    """The optimum is the best-ranked admissible candidate whose time scaling is feasible (III-C/E):
    make the first-ranked one fail and the next one in |s_res - 1| order is chosen, no fallback."""
    from planners.velocity_obstacle import preference_order

    env = gym.make("overtake-v0")
    obs, _ = env.reset(seed=0, options={"scenario": {"ego": {"lane": 1, "x": 60.0, "speed": 14.0},
                                                      "vehicles": [{"lane": 1, "x": 95.0, "speed": 6.0}]}})
    planner = HeuristicPerturbationPlanner(env, config=PlannerConfig(time_scale_all=True))
    ev = planner.evaluate_candidates(obs)
    ranked = np.flatnonzero(ev.time_feasible >= 0)
    ranked = ranked[preference_order(ev.s_res[ranked])]
    assert len(ranked) > 2 and ev.best_overtake == ranked[0] and (ev.time_feasible[ranked] == 1).all()
    assert set(ev.profiles) == set(ranked.tolist())
    assert planner.time_scalings == 0 and planner.widenings == 0  # evaluate_candidates has no side effects
    original = PaperPlanner._profile

    def failing(self, family, j, *args):
        return None if j == ranked[0] else original(self, family, j, *args)

    monkeypatch.setattr(PaperPlanner, "_profile", failing)
    ev2 = planner.evaluate_candidates(obs)
    assert ev2.best_overtake == ranked[1] and ev2.time_feasible[ranked[0]] == 0
    lazy = HeuristicPerturbationPlanner(env)
    ev3 = lazy.evaluate_candidates(obs)
    assert ev3.best_overtake == ranked[1] and (ev3.time_feasible >= 0).sum() == 2


@pytest.mark.parametrize("env_id,seed", [
    ("overtake-twoway-v0", 10010),  # oncoming car seen mid-pass: the fallback steered back beside the overtaken car
    ("overtake-dense-v0", 10015),  # fallback held 3 m/s in front of a 6 m/s car returning to the home lane
    ("overtake-dense-v0", 10091),  # returned into a 27 m gap before a slower car, braked and was run into
])
def test_aborted_or_squeezed_pass_does_not_collide(env_id, seed):
    """Evaluation seeds that collided before the abort / return-gap fixes (issue 5)."""
    env = gym.make(env_id)
    info, states, _ = _episode(env, HeuristicPerturbationPlanner(env), seed=seed)
    assert not info["crashed"]
    assert "SYSTEM-RUN/OVERTAKE" in states


def test_return_gap_too_short_extends_the_pass_to_the_next_vehicle():
    """_platoon_end: a home-lane gap shorter than pass_margin + s0 + follow_time_headway v_next (+ 2 L)
    is no place to return to; when the next vehicle is slower the gap must still hold that after
    closing for slot_horizon seconds."""
    planner = HeuristicPerturbationPlanner()
    cfg = planner.config
    in_lane = np.ones(3, dtype=bool)
    slot = 5.0 + cfg.pass_margin + cfg.assessment.standstill_distance + cfg.follow_time_headway * 5.5
    for v_first, shrink in ((5.5, 0.0), (6.0, 0.5 * cfg.slot_horizon)):  # a steady gap, a closing gap
        vel = np.array([[v_first, 0.0], [5.5, 0.0], [5.0, 0.0]])
        short = np.array([[0.0, 0.0], [2 * 5.0 + slot + shrink - 1.0, 0.0], [400.0, 0.0]])
        long = np.array([[0.0, 0.0], [2 * 5.0 + slot + shrink + 1.0, 0.0], [400.0, 0.0]])
        assert planner._platoon_end(0, short, vel, in_lane) == 1
        assert planner._platoon_end(0, long, vel, in_lane) == 0


def test_slow_down_follow_speed_keeps_the_follow_gap():
    """_follow_speed (SLOW-DOWN, "follow the front vehicle"): the front vehicle's speed at the target
    bumper gap s0 + follow_time_headway v_front, faster/slower by gap error / follow_relaxation,
    never negative; no cap without a same-direction front vehicle."""
    from types import SimpleNamespace

    planner = HeuristicPerturbationPlanner()
    cfg = planner.config
    d = SimpleNamespace(velocity=np.array([6.0, 0.0]))
    target = cfg.assessment.standstill_distance + cfg.follow_time_headway * 6.0

    def cap(gap, index=0, oncoming=False):
        return planner._follow_speed(SimpleNamespace(front_index=index, front_oncoming=oncoming, front_gap=gap), d)

    assert cap(target) == pytest.approx(6.0)
    assert cap(target + 4.0) == pytest.approx(6.0 + 4.0 / cfg.follow_relaxation)
    assert cap(target - 4.0) == pytest.approx(6.0 - 4.0 / cfg.follow_relaxation)
    assert cap(0.0) == 0.0
    assert cap(10.0, index=None) == np.inf and cap(10.0, oncoming=True) == np.inf
    # The follow gap lies inside the Situation Assessment's detection distance, so the front
    # vehicle stays detected (and overtaking is reconsidered) while following at it.
    assert target < cfg.assessment.standstill_distance + cfg.assessment.time_headway * 6.0


def test_lane_keeping_vo_ignores_a_slow_car_beyond_its_preview():
    """candidate_scales: a slower car far ahead (the nominal lane-keeping timing reaches it after the
    lane_keep_preview) does not hold the ego at its speed; a near one still bounds s (follow it)."""
    from planners.policy import candidate_scales
    from planners.primitives import candidate_family
    from planners.trajectory import EgoState

    planner = HeuristicPerturbationPlanner()
    cfg = planner.config
    family = candidate_family(EgoState(x=0.0, y=0.0, heading=0.0, speed=15.0), 0.0, 4.0, 200.0, cfg.primitives).subset([0])
    vel = np.array([[5.0, 0.0]])

    def s_keep(x_front, config=cfg):
        return float(candidate_scales(family, np.array([[x_front, 0.0]]), vel, planner.semi_axes, 15.0, config)[0])

    assert s_keep(120.0) == pytest.approx(1.0)  # reached after ~12 s of nominal timing
    assert s_keep(120.0, PlannerConfig(lane_keep_preview=60.0)) < 0.5  # judged on every sample: follow from afar
    assert s_keep(25.0) < 0.5  # within the preview: slow down


@pytest.mark.parametrize("env_id,seed", [
    ("overtake-twoway-v0", 10004),  # SLOW-DOWN closed in to a 2 m gap for 20 s, too close to pull out: time-out
    ("overtake-dense-v0", 10013),  # lane keeping crawled at a car 90 m ahead, undetected, and was run into
    ("overtake-dense-v0", 10000),  # aborted pass: lane keeping drifted between lanes along a 380 m first segment
])
def test_follow_gap_preview_and_prompt_return_complete_the_pass(env_id, seed):
    """Evaluation seeds that timed out or collided before the follow gap, the lane-keeping preview
    and the prompt return of lane keeping (issue 5)."""
    env = gym.make(env_id)
    info, states, _ = _episode(env, HeuristicPerturbationPlanner(env), seed=seed)
    assert info["is_success"] and not info["crashed"]


def test_no_overtaking_time_scaling_when_the_decision_does_not_depend_on_it():
    """A slow car far ahead (not yet detected, FOLLOW-LANE whatever is feasible): the closed-loop
    replan time-scales only the executed lane keeping, while evaluate_candidates (and the data set's
    recording planner) still time-scale the admissible overtaking candidates (_overtake_wanted)."""
    env = gym.make("overtake-v0")
    scenario = {"ego": {"lane": 1, "x": 60.0, "speed": 14.0}, "vehicles": [{"lane": 1, "x": 190.0, "speed": 6.0}]}
    obs, _ = env.reset(seed=0, options={"scenario": scenario})
    planner = HeuristicPerturbationPlanner(env)
    ev = planner.evaluate_candidates(obs)
    assert ev.feasible and (ev.time_feasible[1:] >= 0).sum() >= 1 and not ev.assessment.front_detected
    planner.predict(obs)
    assert planner.last_info["state"] == "SYSTEM-RUN/FOLLOW-LANE" and planner.plan.kind == "lane-keep"
    assert planner.last_info["time_scalings"] == 1  # the lane-keeping plan only


def test_fallback_beside_the_overtaken_vehicle_holds_its_lane():
    """overtake-twoway-v0 seed 10055 (SVM planner): oncoming traffic seen mid-pass, the SLOW-DOWN
    fallback braked beside the overtaken car while its path steered back into that car's lane and
    collided; the fallback path now holds the ego's lane while a home-lane vehicle is alongside."""
    env = gym.make("overtake-twoway-v0")
    info, states, _ = _episode(env, PaperPlanner(env), seed=10055)
    assert info["is_success"] and not info["crashed"]


def test_vo_judges_home_lane_traffic_beyond_the_overtaken_platoon_on_the_preview_only():
    """candidate_scales(preview_only=...): the nominal timing of a pass's return leg drives at cruise
    speed into a slow car further up the home lane (beyond the gap it returns to); judged on every
    sample that car held the whole pass at its speed (dense 10006: aborted). Flagged by
    _beyond_platoon, it bounds s only within the preview, as for lane keeping."""
    from planners.policy import candidate_scales
    from planners.primitives import OVERTAKE, candidate_family
    from planners.trajectory import EgoState

    planner = HeuristicPerturbationPlanner()
    cfg = planner.config
    family = candidate_family(EgoState(x=0.0, y=0.0, heading=0.0, speed=15.0), 0.0, 4.0, 65.0, cfg.primitives)
    family = family.subset(np.flatnonzero(family.kind == OVERTAKE))
    pos = np.array([[30.0, 0.0], [110.0, 0.0], [60.0, 4.0]])  # front, a slow car beyond it, a passing-lane car
    vel = np.array([[6.0, 0.0], [5.5, 0.0], [-10.0, 0.0]])  # the passing-lane car is oncoming
    beyond = planner._beyond_platoon(0, pos, vel, 0.0)
    assert beyond.tolist() == [False, True, False]
    judged = candidate_scales(family, pos[:2], vel[:2], planner.semi_axes, 15.0, cfg)
    previewed = candidate_scales(family, pos[:2], vel[:2], planner.semi_axes, 15.0, cfg, preview_only=beyond[:2])
    front_only = candidate_scales(family, pos[:1], vel[:1], planner.semi_axes, 15.0, cfg)
    assert judged.max() < cfg.overtake_min_scale <= previewed.max()
    np.testing.assert_allclose(previewed, front_only)  # beyond the 4 s preview: as if it were not there


def test_fallback_steers_one_lane_at_a_time_and_holds_beside_a_vehicle():
    """_fallback_lane_y: two lanes from home (a pass two lanes over) the SLOW-DOWN fallback steers to
    the next lane only; with a vehicle alongside in that lane it holds the centre of its own lane."""
    from types import SimpleNamespace

    planner = HeuristicPerturbationPlanner(gym.make("overtake-dense-v0"))
    planner.home_lane = 0
    d = SimpleNamespace(ego_lateral=7.4)
    far = np.array([[40.0, 4.0]])
    alongside = np.array([[2.0, 4.1]])
    assert planner._fallback_lane_y(d, far) == 4.0
    assert planner._fallback_lane_y(d, alongside) == 8.0
    assert planner._fallback_lane_y(SimpleNamespace(ego_lateral=0.9), alongside) == 0.0  # in the home lane
    assert planner._fallback_lane_y(SimpleNamespace(ego_lateral=2.0), far) == 0.0  # on the line: lane 1, one lane on
    planner.home_lane = 2
    assert planner._fallback_lane_y(SimpleNamespace(ego_lateral=0.5), far) == 4.0  # home above: one lane up
    planner.home_lane = None
    assert planner._fallback_lane_y(SimpleNamespace(ego_lateral=3.1), far) == 4.0  # no home lane yet: its own


@pytest.mark.parametrize("env_id,seed,two_lanes", [
    ("overtake-dense-v0", 10006, False),  # the return leg's nominal timing drove into a slow car beyond the gap
    ("overtake-dense-v0", 10003, None),  # a car alongside in the adjacent lane for the first 20 s
    ("overtake-dense-v0", 10014, True),  # returned into a closing gap and was run into from behind
    ("overtake-twoway-v0", 10048, False),  # a start-up at 1-2 m/s took 20 s (SCP tie-breaker), time-out
])
def test_platoon_preview_two_lane_pass_and_start_up_complete_the_pass(env_id, seed, two_lanes):
    """Evaluation seeds that timed out before the preview of traffic beyond the platoon, the return
    gap rules, passes two lanes over and the 3 m/s creep start-up (issue 5)."""
    env = gym.make(env_id)
    planner = HeuristicPerturbationPlanner(env)
    info, states, _ = _episode(env, planner, seed=seed)
    assert info["is_success"] and not info["crashed"]
    if two_lanes is not None:
        assert planner.pass_lane is not None and (abs(planner.pass_lane - planner.home_lane) == 2) == two_lanes


def test_fallback_least_speed_keeps_ahead_of_a_car_close_behind():
    """_follower_speed: the fallback does not brake below a car close behind in its lanes (constant-
    velocity traffic cannot brake), capped by the leader only as far as the follow distance needs
    (dense 20080: run into from behind with its leader 45 m ahead); an oncoming leader allows nothing."""
    planner = HeuristicPerturbationPlanner(gym.make("overtake-dense-v0"))
    pos = np.array([[-12.0, 0.0], [45.0, 0.0]])
    vel = np.array([[8.0, 0.0], [5.0, 0.0]])
    lanes = np.array([True, True])
    assert planner._follower_speed(pos, vel, lanes, 1) == pytest.approx(8.0)  # the leader is far: keep ahead
    near = np.array([[-12.0, 0.0], [12.0, 0.0]])  # gap 7 m < s0 + 1.5 s x 5 m/s: follow the leader's speed
    assert planner._follower_speed(near, vel, lanes, 1) == pytest.approx(5.0)
    oncoming = vel.copy()
    oncoming[1, 0] = -10.0
    assert planner._follower_speed(pos, oncoming, lanes, 1) == 0.0
    assert planner._follower_speed(pos[1:], vel[1:], lanes[1:], 0) == 0.0  # nobody behind


@pytest.mark.parametrize("seed", [10016, 10030, 10095])
def test_fallback_after_a_two_lane_pass_does_not_cross_into_traffic(seed):
    """overtake-dense-v0 seeds that collided with the first two-lane passes: the SLOW-DOWN fallback
    steered straight back to the home lane across the middle lane, or drifted into a car alongside.
    (20080, whose fallback once slowed in front of the car it had passed, no longer needs a fallback
    since the start check; test_fallback_least_speed_keeps_ahead_of_a_car_close_behind covers it.)"""
    env = gym.make("overtake-dense-v0")
    planner = HeuristicPerturbationPlanner(env)
    info, _, _ = _episode(env, planner, seed=seed)
    assert not info["crashed"] and planner.fallbacks > 0


def test_after_the_pass_the_platoon_starts_at_the_vehicle_passed_last():
    """_overtaken_vehicle once the running overtake has passed (front_passed): the passed car has
    dropped more than 20 m behind before the ego is back in the home lane. It stays the start of the
    overtaken platoon (nearest home-lane vehicle behind), so a car far ahead in the home lane does not
    become a new vehicle to pass (dense 10048, 10098: the ego turned away from its home lane); a
    return gap seen to close still extends the platoon to the car ahead."""
    planner = HeuristicPerturbationPlanner(gym.make("overtake-dense-v0"))
    pos = np.array([[-25.0, 0.0], [50.0, 0.0], [10.0, 4.0]])
    vel = np.array([[7.6, 0.0], [7.4, 0.0], [6.1, 0.0]])
    assert planner._overtaken_vehicle(pos, vel, 0.0, include_alongside=True) == 1  # not latched: the window
    planner.front_passed = True
    assert planner._overtaken_vehicle(pos, vel, 0.0, include_alongside=True) == 0
    assert planner._passed(0, pos)
    closing = vel.copy()
    closing[1, 0] = 5.0  # 2.6 m/s slower: the 70 m gap closes by 52 m within slot_horizon (20 s)
    assert planner._overtaken_vehicle(pos, closing, 0.0, include_alongside=True) == 1
    assert not planner._passed(1, pos)
    assert planner._overtaken_vehicle(pos[1:], vel[1:], 0.0, include_alongside=True) is None  # nothing behind: passed
    assert planner._overtaken_vehicle(pos, vel, 0.0, include_alongside=False) == 1  # a new pass: the window ahead


def test_blocked_return_leg_holds_the_own_lane():
    """_hold_lane: after a pass two lanes over, the return across the middle lane is held by a car
    there (s_return low); lane keeping in the ego's own lane is offered when it is faster by 0.1, and
    not in the home lane, nor one lane from home without a vehicle alongside (the return then
    follows the home-lane traffic as lane keeping does)."""
    from planners.policy import candidate_scales
    from types import SimpleNamespace

    planner = HeuristicPerturbationPlanner(gym.make("overtake-dense-v0"))
    planner.home_lane = 0
    obs_like = dict(ego_speed=12.0, ego_heading=0.0)
    d = SimpleNamespace(ego_lateral=8.0, **obs_like)
    pos = np.array([[-20.0, 0.0], [12.0, 4.0]])  # the passed car, a slower car ahead in the middle lane
    vel = np.array([[7.6, 0.0], [6.1, 0.0]])
    hold = planner._hold_lane(d, pos, vel, 15.0, s_return=0.3)
    assert hold is not None
    family, s_hold, searched = hold
    assert len(family) == 1 and searched.tolist() == [0] and s_hold[0] >= 0.4
    path = family.derivatives(np.linspace(0.0, 1.0, 20), 0)[0][0]
    np.testing.assert_allclose(path[:, 1], 8.0, atol=1e-6)  # straight on in its own lane
    np.testing.assert_allclose(s_hold, candidate_scales(family, pos, vel, planner.semi_axes, 15.0, planner.config))
    assert planner._hold_lane(d, pos, vel, 15.0, s_return=float(s_hold[0])) is None  # not faster by 0.1
    assert planner._hold_lane(SimpleNamespace(ego_lateral=0.3, **obs_like), pos, vel, 15.0, 0.3) is None  # home
    one_over = SimpleNamespace(ego_lateral=4.0, **obs_like)
    far_ahead = np.array([[-20.0, 0.0], [50.0, 0.0]])
    assert planner._hold_lane(one_over, far_ahead, vel, 15.0, 0.3) is None  # follow the home lane instead
    alongside = np.array([[-20.0, 0.0], [3.0, 0.1]])
    assert planner._hold_lane(one_over, alongside, vel, 15.0, 0.3) is not None


def test_overtake_does_not_start_beside_a_car_in_a_lane_it_enters():
    """_start_blocked: a feasible overtake does not start while a vehicle is alongside in a lane the
    ego would enter (the passing lane, or the lane crossed on the way two lanes over) unless the
    ego is min_passing_speed_gain faster than it."""
    from types import SimpleNamespace

    planner = HeuristicPerturbationPlanner(gym.make("overtake-dense-v0"))
    d = SimpleNamespace(ego_lateral=8.0, ego_speed=7.0)
    alongside_middle = np.array([[1.5, 4.0], [22.0, 8.0]])
    vel = np.array([[6.5, 0.0], [7.0, 0.0]])
    assert planner._start_blocked(1, alongside_middle, vel, d)
    assert planner._start_blocked(0, alongside_middle, vel, d)  # crossed on the way two lanes over
    slower = np.array([[4.0, 0.0], [7.0, 0.0]])  # 3 m/s slower: the ego pulls ahead before it turns in
    assert not planner._start_blocked(1, alongside_middle, slower, d)
    ahead = np.array([[30.0, 4.0], [22.0, 8.0]])
    assert not planner._start_blocked(1, ahead, vel, d)
    assert not planner._start_blocked(None, alongside_middle, vel, d)


def test_fallback_part_way_into_a_lane_beside_a_car_goes_back():
    """_fallback_lane_y: part-way into a lane (y = 2.5 m, nearest centre 4 m) with a car alongside
    there, the fallback goes back to the lane it came from instead of finishing the lane change;
    with a car alongside there too, or centred in its lane, it holds the nearest lane centre."""
    from types import SimpleNamespace

    planner = HeuristicPerturbationPlanner(gym.make("overtake-dense-v0"))
    planner.home_lane = 1
    beside = np.array([[1.0, 4.0]])
    assert planner._fallback_lane_y(SimpleNamespace(ego_lateral=2.5), beside) == 0.0
    both = np.array([[1.0, 4.0], [-2.0, 0.1]])
    assert planner._fallback_lane_y(SimpleNamespace(ego_lateral=2.5), both) == 4.0
    assert planner._fallback_lane_y(SimpleNamespace(ego_lateral=3.8), beside) == 4.0
    assert planner._fallback_lane_y(SimpleNamespace(ego_lateral=2.5), np.array([[30.0, 4.0]])) == 4.0


@pytest.mark.parametrize("planner_cls,seed", [
    (HeuristicPerturbationPlanner, 10098), (PaperPlanner, 10048), (PaperPlanner, 10029), (PaperPlanner, 10075),
])
def test_pass_latch_lane_hold_and_start_check_complete_the_pass(planner_cls, seed):
    """overtake-dense-v0 evaluation seeds that timed out: the passed car dropped out of the 20 m
    window before the ego was back and the next home-lane car became a new pass (10048, 10098);
    the return across a lane blocked by a car matched that car's speed (10098); overtakes started
    and aborted every other replan beside a car in the passing lane (10029, 10075)."""
    env = gym.make("overtake-dense-v0")
    info, _, _ = _episode(env, planner_cls(env), seed=seed)
    assert info["is_success"] and not info["crashed"]


def test_a_crawling_pass_switches_to_a_faster_lane_on_its_side():
    """_evaluate_sides during a running pass: its own passing lane unless that pass is driven more
    than side_switch_gain below cruise speed and another lane on the same side of the home lane
    (never across it) is feasible side_switch_gain faster (dense 10014: 27 s behind a car)."""
    from types import SimpleNamespace

    planner = HeuristicPerturbationPlanner(gym.make("overtake-dense-v0"))
    gain = planner.config.side_switch_gain
    speeds = {}
    asked = []

    def fake_best_side(d, obs, home_lane, lanes, running_overtake):
        asked.append(list(lanes))
        lane = lanes[0]
        return SimpleNamespace(feasible=lane in speeds, s_res=np.array([np.nan, 1.0]), best_overtake=1 if lane in speeds else None,
                               nominal_speed=speeds.get(lane, 0.0), pass_lane=lane)

    planner._best_side = fake_best_side
    cruise = planner.config.desired_speed
    speeds.update({1: 8.0, 2: 8.0 + gain + 0.5})
    assert planner._evaluate_sides(None, None, 0, True, pass_lane=1).pass_lane == 2
    assert asked == [[1], [2]]  # the same side only: lane -1 does not exist, never across the home lane
    speeds[2] = 8.0 + gain - 0.5
    assert planner._evaluate_sides(None, None, 0, True, pass_lane=1).pass_lane == 1  # not faster enough
    asked.clear()
    speeds[1] = cruise - gain + 0.1
    assert planner._evaluate_sides(None, None, 0, True, pass_lane=1).pass_lane == 1
    assert asked == [[1]]  # fast enough: no other side evaluated
    asked.clear()
    speeds.clear()
    speeds.update({0: 8.0, 2: cruise})  # home lane 1, running on lane 0: lane 2 lies across the home lane
    assert planner._evaluate_sides(None, None, 1, True, pass_lane=0).pass_lane == 0
    assert asked == [[0], [-1]]  # only lane -1 (off the road: _best_side skips it) is on its side
