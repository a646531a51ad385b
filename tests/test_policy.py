"""Closed-loop and contract tests of the composed paper planner (planners.policy)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import overtake_env  # noqa: F401
from planners import HeuristicPerturbationPlanner, PaperPlanner, PlannerConfig
from planners.behaviour import BrokerState
from planners.config import ExtensionConfig, RulesConfig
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


def test_lane_keeping_drives_at_cruise_speed_when_only_a_slow_pass_is_admissible():
    """The passing lanes admit a pass only at a blocking car's speed (a second screening pass at that
    nominal speed), so the planner keeps its lane; with 80 m free ahead that lane keeping drives
    towards the cruise speed, not at the blocked pass's speed (6 m/s). Over the normalised arc length
    of the lane-keeping path (extensions.arc_length_parameter) the time scaling ramps the
    acceleration up more gently than over the primitives' u (speed 9.7 against 12.1 m/s after 3 s
    with one screening at the pass's speed). With the default speed_passes the side is screened
    again at the slower pass's speed, and the lane-keeping path, as long as that pass's leg plus two
    lane changes, is shorter: the ramp is gentler still (9.0 m/s after 3 s), and still rising."""
    env = gym.make("overtake-dense-v0", config={"duration": 3.0})
    scenario = {"ego": {"lane": 1, "x": 60.0, "speed": 8.0},
                "vehicles": [{"lane": 1, "x": 140.0, "speed": 6.0}, {"lane": 2, "x": 72.0, "speed": 8.0},
                             {"lane": 0, "x": 97.0, "speed": 6.0}]}
    info, states, actions = _episode(env, PaperPlanner(env), seed=0, scenario=scenario)
    assert set(states) == {"SYSTEM-RUN/FOLLOW-LANE"} and not info["crashed"]
    assert info["speed"] > 8.5 and info["lane_index"] == 1  # from 8 m/s, not down to the pass's 6 m/s
    assert np.all(np.diff(actions[-10:, 0]) > 0) and actions[-1, 0] > 0.5  # still ramping up towards cruise


def test_held_behind_a_slow_car_below_cruise_the_planner_overtakes_at_once():
    """At 5.6 m/s, 28 m (bumper to bumper) behind a 5.3 m/s car, the lane keeping's velocity obstacle
    holds the ego at about the car's speed just beyond the following distance of its own speed
    (5 + 3 * 5.6 = 21.8 m): the paper's Situation Assessment does not detect the front vehicle and
    the ego follows until the gap drifts within it (here after more than 10 s; where it never does,
    the episode times out, docs/planner-case-histories.md). With rule held_behind (opt-in) the
    slower car is detected within the cruise-speed following distance and passed at once."""
    scenario = {"ego": {"lane": 0, "x": 60.0, "speed": 5.6},
                "vehicles": [{"lane": 0, "x": 93.0, "speed": 5.3}, {"lane": 1, "x": 180.0, "speed": 5.2}]}
    first_overtake = {}
    for held in (False, True):
        env = gym.make("overtake-dense-v0", config={"duration": 20.0})
        planner = PaperPlanner(env, config=PlannerConfig().with_rules({"held_behind": held}))
        info, states, _ = _episode(env, planner, seed=0, scenario=scenario)
        assert not info["crashed"]
        first_overtake[held] = states.index("SYSTEM-RUN/OVERTAKE") if "SYSTEM-RUN/OVERTAKE" in states else len(states)
    assert first_overtake[False] > 100 and first_overtake[True] <= 3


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


def test_screening_again_at_the_admissible_speed_finds_the_pass_behind_a_blocker_close_ahead():
    """Fig. 8's situation closing fast (8 m/s at 16 m on the slow car, the blocker 2.4 m behind it
    at 9.5 m/s): at cruise speed the best pass admits s = 0.74 (11.1 m/s); screened once more at
    that speed (the paper screens once; ``speed_passes=1``) it is still below ``overtake_min_scale``,
    so the first replan brakes in an emergency. Screening again at each pass's admissible speed
    (``speed_passes=3``) admits the pass behind the blocker at 9.8 m/s: no emergency. (Rule
    ``escape_lane`` off: it would replace that emergency brake by a brake into the free lane.)"""
    env = gym.make("overtake-slowdown-v0")
    scenario = {"ego": {"lane": 1, "x": 60.0, "speed": 14.76},
                "vehicles": [{"lane": 1, "x": 80.9, "speed": 6.7}, {"lane": 0, "x": 78.5, "speed": 9.5}]}
    rules = RulesConfig(escape_lane=False)
    once = PaperPlanner(env, config=PlannerConfig(extensions=ExtensionConfig(speed_passes=1), rules=rules))
    planner = PaperPlanner(env, config=PlannerConfig(extensions=ExtensionConfig(speed_passes=3), rules=rules))
    for policy, first_kind in ((once, "fallback"), (planner, "overtake")):
        obs, _ = env.reset(seed=0, options={"scenario": scenario})
        policy.reset()
        policy.predict(obs)
        assert policy.plan.kind == first_kind
    assert once.plan.emergency and planner.plan.scale >= planner.config.overtake_min_scale
    info, _, _ = _episode(env, planner, seed=0, scenario=scenario)
    assert info["is_success"] and not info["crashed"] and planner.last_info["emergency_steps"] == 0
    with pytest.raises(ValueError, match="speed_passes"):
        ExtensionConfig(speed_passes=-1)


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
    one) and the early-stopping default choose the same candidate in every situation of an episode;
    only the SCP count differs. Compared situation by situation (``evaluate_candidates``, a scratch
    solver each): in closed loop two runs may part at an SCP round-off of ~1e-8 that a later
    threshold amplifies, which would say nothing about the search."""
    env = gym.make(env_id)
    primitives = PrimitiveConfig(P=grid[0], Q=grid[1])
    unbounded = ExtensionConfig(replan_admm_budget=None)  # the anytime bound may stop the default search early
    lazy = HeuristicPerturbationPlanner(env, config=PlannerConfig(primitives=primitives, extensions=unbounded))
    full = HeuristicPerturbationPlanner(env, config=PlannerConfig(primitives=primitives, time_scale_all=True))
    obs, _ = env.reset(seed=seed)
    lazy.reset()
    chosen, solved_lazy, solved_full = [], 0, 0
    while True:
        action, _ = lazy.predict(obs)
        if lazy.last_info["replanned"]:
            full.last_action = lazy.last_action.copy()  # the same ego state (its acceleration and steering)
            a, b = lazy.evaluate_candidates(obs), full.evaluate_candidates(obs)
            assert a.best_overtake == b.best_overtake
            chosen.append(a.best_overtake)
            solved_lazy += int((a.time_feasible >= 0).sum())
            solved_full += int((b.time_feasible >= 0).sum())
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break
    assert any(c is not None for c in chosen) and lazy.last_info["plan_kind"] is not None
    assert solved_full > 3 * solved_lazy


def test_infeasible_time_scaling_moves_to_the_next_ranked_candidate(monkeypatch):
    """The optimum is the best-ranked admissible candidate whose time scaling is feasible (III-C/E):
    make the first-ranked one fail and the next one in |s_res - 1| order is chosen, no fallback."""
    from planners.timing import CandidateTiming
    from planners.velocity_obstacle import preference_order

    env = gym.make("overtake-v0")
    obs, _ = env.reset(seed=0, options={"scenario": {"ego": {"lane": 1, "x": 60.0, "speed": 14.0},
                                                      "vehicles": [{"lane": 1, "x": 95.0, "speed": 6.0}]}})
    planner = HeuristicPerturbationPlanner(env, config=PlannerConfig(time_scale_all=True))
    ev = planner.evaluate_candidates(obs)
    ranked = np.flatnonzero(ev.time_feasible >= 0)
    ranked = ranked[preference_order(ev.s_res[ranked])]
    assert set(ev.profiles) == set(ranked[ev.time_feasible[ranked] == 1].tolist())
    ranked = ranked[ev.time_feasible[ranked] == 1]  # the feasible ones, in rank order
    assert len(ranked) > 2 and ev.best_overtake == ranked[0]
    assert planner.time_scalings == 0 and planner.widenings == 0  # evaluate_candidates has no side effects
    original = CandidateTiming.profile

    def failing(self, family, j, *args):
        return None if j == ranked[0] else original(self, family, j, *args)

    monkeypatch.setattr(CandidateTiming, "profile", failing)
    ev2 = planner.evaluate_candidates(obs)
    assert ev2.best_overtake == ranked[1] and ev2.time_feasible[ranked[0]] == 0
    lazy = HeuristicPerturbationPlanner(env)
    ev3 = lazy.evaluate_candidates(obs)
    assert ev3.best_overtake == ranked[1] and (ev3.time_feasible == 1).sum() == 1  # stopped at the first feasible


@pytest.mark.slow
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


def test_lane_keeping_vo_ignores_a_slow_car_beyond_its_preview():
    """candidate_scales: a slower car far ahead (the nominal lane-keeping timing reaches it after the
    lane_keep_preview) does not hold the ego at its speed; a near one still bounds s (follow it)."""
    from planners.primitives import candidate_family
    from planners.screening import candidate_scales
    from planners.trajectory import EgoState

    planner = HeuristicPerturbationPlanner()
    cfg = planner.config
    ego = EgoState(x=0.0, y=0.0, heading=0.0, speed=15.0)
    family = candidate_family(ego, 0.0, 4.0, 200.0, cfg.primitives).subset([0])
    vel = np.array([[5.0, 0.0]])

    def s_keep(x_front, config=cfg):
        return float(candidate_scales(family, np.array([[x_front, 0.0]]), vel, planner.semi_axes, 15.0, config)[0])

    assert s_keep(120.0) == pytest.approx(1.0)  # reached after ~12 s of nominal timing
    assert (
        s_keep(120.0, PlannerConfig.from_dict({"extensions": {"lane_keep_preview": 60.0}})) < 0.5
    )  # judged on every sample: follow from afar
    assert s_keep(25.0) < 0.5  # within the preview: slow down


@pytest.mark.slow
@pytest.mark.parametrize(
    "env_id,seed",
    [
        ("overtake-twoway-v0", 10004),  # SLOW-DOWN closed in to a 2 m gap for 20 s, too close to pull out: time-out
        ("overtake-dense-v0", 10013),  # lane keeping crawled at a car 90 m ahead, undetected, and was run into
        ("overtake-dense-v0", 10000),  # aborted pass: lane keeping drifted between lanes along a 380 m first segment
    ],
)
def test_follow_gap_preview_and_prompt_return_complete_the_pass(env_id, seed):
    """Evaluation seeds that timed out or collided before the follow gap, the lane-keeping preview
    and the prompt return of lane keeping (issue 5)."""
    env = gym.make(env_id)
    info, states, _ = _episode(env, HeuristicPerturbationPlanner(env), seed=seed)
    assert info["is_success"] and not info["crashed"]


@pytest.mark.slow
@pytest.mark.parametrize(
    "seed,must_succeed",
    [
        (10007, True),  # a car two lanes over changes into the passing lane beside the ego as it pulls out
        (10226, False),  # a car from the far lane changes into the passing lane ahead as the ego changes into it
    ],
)
def test_a_car_merging_into_the_passing_lane_is_not_hit(seed, must_succeed):
    """Tuning seeds of overtake-dense-reactive-v0 where the ego collided before the lateral filter
    and the merge prediction (PlannerConfig.perception, extensions.merge_offset / merge_lookahead;
    with both off it still does) and the shorter prompt return."""
    env = gym.make("overtake-dense-reactive-v0")
    info, _, _ = _episode(env, HeuristicPerturbationPlanner(env), seed=seed)
    assert not info["crashed"]
    assert info["is_success"] or not must_succeed


def test_no_overtaking_time_scaling_when_the_decision_does_not_depend_on_it():
    """A slow car far ahead (not yet detected, FOLLOW-LANE whatever is feasible): the closed-loop
    replan time-scales only the executed lane keeping, while evaluate_candidates (and the data set's
    recording planner) still time-scale the admissible overtaking candidates (planners.search.overtake_wanted)."""
    env = gym.make("overtake-v0")
    scenario = {"ego": {"lane": 1, "x": 60.0, "speed": 14.0}, "vehicles": [{"lane": 1, "x": 190.0, "speed": 6.0}]}
    obs, _ = env.reset(seed=0, options={"scenario": scenario})
    planner = HeuristicPerturbationPlanner(env)
    ev = planner.evaluate_candidates(obs)
    assert ev.feasible and (ev.time_feasible[1:] >= 0).sum() >= 1 and not ev.assessment.front_detected
    planner.predict(obs)
    assert planner.last_info["state"] == "SYSTEM-RUN/FOLLOW-LANE" and planner.plan.kind == "lane-keep"
    assert planner.last_info["time_scalings"] == 1  # the lane-keeping plan only


@pytest.mark.slow
def test_fallback_beside_the_overtaken_vehicle_holds_its_lane():
    """overtake-twoway-v0 seed 10055 (SVM planner): oncoming traffic seen mid-pass, the SLOW-DOWN
    fallback braked beside the overtaken car while its path steered back into that car's lane and
    collided; the fallback path now holds the ego's lane while a home-lane vehicle is alongside."""
    env = gym.make("overtake-twoway-v0")
    info, states, _ = _episode(env, PaperPlanner(env), seed=10055)
    assert info["is_success"] and not info["crashed"]


def test_a_fallback_that_would_brake_beyond_comfort_escapes_into_the_free_lane():
    """overtake-slowdown-v0 tuning seed 10007: a start 21 m behind a 6 m/s car with a 9 m/s car just
    ahead in the passing lane; the pass toward the passing lane is aborted part-way and the fallback
    back to the home lane needs an emergency brake (3 steps at the action bound). Rule escape_lane
    brakes comfortably behind the 9 m/s car instead: no emergency step (the rule is on by default). The
    situation arises with the paper's lane changes out of full length (``partial_lane_change`` off; with
    the default shorter ones this start needs no emergency brake) on the primitives' own u, screened
    once more at the admissible speed (``speed_passes=1``; with the default 3 the pass behind the 9 m/s
    car is found without an emergency either)."""
    env = gym.make("overtake-slowdown-v0")
    paper_geometry = PlannerConfig.from_dict(
        {"extensions": {"partial_lane_change": False, "arc_length_parameter": False, "speed_passes": 1}})
    off = PaperPlanner(env, config=paper_geometry.with_rules({"escape_lane": False}))
    info_off, _, _ = _episode(env, off, seed=10007)
    planner = PaperPlanner(env, config=paper_geometry)
    info, _, _ = _episode(env, planner, seed=10007)
    assert off.emergency_steps > 0 and planner.emergency_steps == 0
    assert info["is_success"] and not info["crashed"]


def test_every_fallback_braking_beyond_comfort_is_counted_as_an_emergency():
    """A SLOW-DOWN plan not flagged as an emergency brakes at most at comfort_deceleration (or at what
    it starts from, ramping out of an earlier brake); every other one is counted in emergency_steps.
    dense-reactive tuning seed 10281 at the default noise: a fallback whose brake in its own lane and
    whose escape into the free lane (rule escape_lane) both brake at the action bound at once; the
    escape was returned unflagged, so its steps went uncounted."""
    env = gym.make("overtake-dense-reactive-v0")
    planner = PaperPlanner(env)
    comfort = planner.config.extensions.comfort_deceleration
    obs, _ = env.reset(seed=10281)
    flagged = 0
    for _ in range(40):
        action, _ = planner.predict(obs)
        plan = planner.plan
        if plan.kind == "fallback" and planner.last_info["replanned"]:
            if plan.emergency:
                flagged += 1
            else:
                floor = min(float(planner.start.acceleration), -comfort)
                assert plan.trajectory.a.min() >= floor - 1e-9, planner.last_info["state"]
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break
    assert flagged >= 1 and planner.last_info["emergency_steps"] >= 3 * flagged


def test_lane_keep_speed_passes_let_the_ego_close_in_on_a_slow_car_far_ahead():
    """At cruise-speed nominal timing the VO judges a 5 m/s car 40 m ahead from samples that reach it
    within the lane-keeping preview, and holds the ego at about that car's speed, 40 m behind it
    (too far for it to be a front vehicle to pass). With ``lane_keep_speed_passes`` the lane keeping
    is screened again at slower nominal speeds (bisection on admissibility at the speed's own timing):
    faster than that verdict, at most the cruise speed, and admissible at its own nominal timing."""
    from planners.screening import candidate_scales

    env = gym.make("overtake-v0", config={"noise_position_std": 0.0, "noise_velocity_std": 0.0})
    scenario = {"ego": {"lane": 1, "x": 60.0, "speed": 6.0}, "vehicles": [{"lane": 1, "x": 100.0, "speed": 5.0}]}
    obs, _ = env.reset(seed=0, options={"scenario": scenario})
    plain = PaperPlanner(env)
    passes = PaperPlanner(env, config=PlannerConfig.from_dict({"extensions": {"lane_keep_speed_passes": 4}}))
    ev_plain, ev = plain.evaluate_candidates(obs), passes.evaluate_candidates(obs)
    v_plain, v = ev_plain.s_res[0] * ev_plain.nominal_speed, ev.s_res[0] * ev.nominal_speed
    assert v_plain < 8.0 < v <= passes.config.desired_speed
    ahead = np.array([[40.0, 4.0]]), np.array([[5.0, 0.0]])  # the car: 40 m ahead of the ego, in lane 1 (no noise)
    assert candidate_scales(ev.family.subset([0]), *ahead, passes.semi_axes, float(v), passes.config)[0] >= 1.0
    assert candidate_scales(ev.family.subset([0]), *ahead, passes.semi_axes, 15.0, passes.config)[0] < 1.0
    with pytest.raises(ValueError, match="lane_keep_speed_passes"):
        PlannerConfig.from_dict({"extensions": {"lane_keep_speed_passes": 11}})


def test_vo_judges_home_lane_traffic_beyond_the_overtaken_platoon_on_the_preview_only():
    """candidate_scales(preview_only=...): the nominal timing of a pass's return leg drives at cruise
    speed into a slow car further up the home lane (beyond the gap it returns to); judged on every
    sample that car held the whole pass at its speed (dense 10006: aborted). Flagged by
    planners.search.beyond_platoon, it bounds s only within the preview, as for lane keeping."""
    from planners.primitives import OVERTAKE, candidate_family
    from planners.scene import Scene
    from planners.screening import candidate_scales
    from planners.search import beyond_platoon
    from planners.trajectory import EgoState

    planner = HeuristicPerturbationPlanner()
    cfg = planner.config
    family = candidate_family(EgoState(x=0.0, y=0.0, heading=0.0, speed=15.0), 0.0, 4.0, 65.0, cfg.primitives)
    family = family.subset(np.flatnonzero(family.kind == OVERTAKE))
    pos = np.array([[30.0, 0.0], [110.0, 0.0], [60.0, 4.0]])  # front, a slow car beyond it, a passing-lane car
    vel = np.array([[6.0, 0.0], [5.5, 0.0], [-10.0, 0.0]])  # the passing-lane car is oncoming
    beyond = beyond_platoon(Scene.from_traffic(pos, vel, ego_lateral=0.0), 0, 0.0)
    assert beyond.tolist() == [False, True, False]
    judged = candidate_scales(family, pos[:2], vel[:2], planner.semi_axes, 15.0, cfg)
    previewed = candidate_scales(family, pos[:2], vel[:2], planner.semi_axes, 15.0, cfg, preview_only=beyond[:2])
    front_only = candidate_scales(family, pos[:1], vel[:1], planner.semi_axes, 15.0, cfg)
    assert judged.max() < cfg.overtake_min_scale <= previewed.max()
    np.testing.assert_allclose(previewed, front_only)  # beyond the 4 s preview: as if it were not there


@pytest.mark.slow
@pytest.mark.parametrize(
    "env_id,seed,two_lanes",
    [
        ("overtake-dense-v0", 10006, False),  # the return leg's nominal timing drove into a slow car beyond the gap
        ("overtake-dense-v0", 10003, None),  # a car alongside in the adjacent lane for the first 20 s
        ("overtake-dense-v0", 10014, None),  # returned into a closing gap and was run into from behind (passed two
        # lanes over until session 15; with the partial lane change out it passes in the adjacent lane)
        ("overtake-dense-v0", 10016, True),  # no feasible pass in the adjacent lanes: a pass two lanes over
        ("overtake-twoway-v0", 10048, False),  # a start-up at 1-2 m/s took 20 s (SCP tie-breaker), time-out
    ],
)
def test_platoon_preview_two_lane_pass_and_start_up_complete_the_pass(env_id, seed, two_lanes):
    """Evaluation seeds that timed out before the preview of traffic beyond the platoon, the return
    gap rules, passes two lanes over and the 3 m/s creep start-up (issue 5)."""
    env = gym.make(env_id)
    planner = HeuristicPerturbationPlanner(env)
    info, states, _ = _episode(env, planner, seed=seed)
    assert info["is_success"] and not info["crashed"]
    if two_lanes is not None:
        assert planner.pass_lane is not None and (abs(planner.pass_lane - planner.home_lane) == 2) == two_lanes


@pytest.mark.slow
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


@pytest.mark.slow
@pytest.mark.parametrize(
    "planner_cls,seed",
    [
        (HeuristicPerturbationPlanner, 10098),
        (PaperPlanner, 10048),
        (PaperPlanner, 10029),
        (PaperPlanner, 10075),
    ],
)
def test_pass_latch_lane_hold_and_start_check_complete_the_pass(planner_cls, seed):
    """overtake-dense-v0 evaluation seeds that timed out: the passed car dropped out of the 20 m
    window before the ego was back and the next home-lane car became a new pass (10048, 10098);
    the return across a lane blocked by a car matched that car's speed (10098); overtakes started
    and aborted every other replan beside a car in the passing lane (10029, 10075)."""
    env = gym.make("overtake-dense-v0")
    info, _, _ = _episode(env, planner_cls(env), seed=seed)
    assert info["is_success"] and not info["crashed"]
