"""The public stage functions of the paper planner (planners.scene, screening, verification,
fallback, timing, selector tiers): a Scene or arrays in, a decision out, checked against
kinematics, brute force or the planner's own closed loop."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import overtake_env  # noqa: F401
from planners import PaperPlanner, PlannerConfig, Scene
from planners.fallback import braking_trajectory, required_deceleration, stop_action
from planners.geometry import ellipse_semi_axes, inside_ellipse
from planners.primitives import candidate_family
from planners.selector import search_tiers
from planners.time_scaling import speed_derivatives, speed_second_derivative
from planners.timing import CandidateTiming
from planners.tracker import TrackerConfig
from planners.trajectory import EgoState, TimedTrajectory
from planners.verification import trajectory_collides

CFG = PlannerConfig()


def test_scene_from_a_real_observation_matches_the_env_traffic():
    env = gym.make("overtake-dense-v0")
    obs, info = env.reset(seed=0)
    planner = PaperPlanner(env)
    d = planner.layout.decode(obs)
    scene = Scene.from_observation(d, planner.lanes_count, planner.layout.paper_features(obs))
    assert len(scene.position) == int(d.present.sum()) and scene.lanes_count == 3
    np.testing.assert_allclose(scene.position[:, 1] - d.ego_lateral, d.rel_position[d.present, 1])
    np.testing.assert_allclose(scene.velocity[:, 0], d.velocity[d.present])
    assert scene.ego_lane == info["lane_index"]


def test_braking_profile_follows_constant_deceleration_kinematics():
    path = np.stack([np.linspace(0.0, 80.0, 401), np.zeros(401)], axis=1)
    traj = braking_trajectory(path, v0=12.0, a0=0.0, deceleration=3.0, v_end=4.0)
    s = traj.x
    np.testing.assert_allclose(traj.v, np.sqrt(np.maximum(144.0 - 6.0 * s, 16.0)), atol=1e-9)  # v^2 = v0^2 - 2 a s
    assert traj.t[np.argmax(traj.v <= 4.0 + 1e-9)] == pytest.approx((12.0 - 4.0) / 3.0, abs=0.05)  # v = v0 - a t
    stop = braking_trajectory(path, v0=12.0, a0=0.0, deceleration=3.0, v_end=0.0)
    assert stop.v[-1] < 1e-3 and stop.x[-1] == pytest.approx(144.0 / 6.0, abs=0.25)  # stopping distance v0^2 / 2a
    start = braking_trajectory(path, v0=0.5, a0=0.0, deceleration=1.5, v_end=6.0)  # the creep start-up
    assert start.v.max() == pytest.approx(6.0) and np.all(np.diff(start.v) >= -1e-12)


def test_verification_agrees_with_a_brute_force_ellipse_check():
    rng = np.random.default_rng(4)
    axes = ellipse_semi_axes(0.0, 0.0)
    t = np.linspace(0.0, 4.0, 81)
    ego = TimedTrajectory(t=t, x=12.0 * t, y=0.2 * t, heading=np.zeros_like(t), v=np.full_like(t, 12.0),
                          a=np.zeros_like(t), yaw_rate=np.zeros_like(t))
    for _ in range(200):
        pos = rng.uniform([-20.0, -6.0], [60.0, 6.0], size=(3, 2))
        vel = np.stack([rng.uniform(-10.0, 15.0, 3), np.zeros(3)], axis=1)
        keep = t <= 3.0
        brute = any(inside_ellipse(ego.x[k] - (pos[i, 0] + t[k] * vel[i, 0]), ego.y[k] - pos[i, 1], axes)
                    for i in range(3) for k in np.flatnonzero(keep))
        assert trajectory_collides(ego, pos, vel, axes, 3.0) == brute
    assert not trajectory_collides(ego, np.zeros((0, 2)), np.zeros((0, 2)), axes, 3.0)


def test_fallback_deceleration_stops_the_closing_in_the_room_left():
    axes = ellipse_semi_axes(0.0, 0.0)
    scene = Scene.from_traffic([[15.0, 0.0]], [5.0], ego_lateral=0.0, ego_speed=15.0)
    room = 15.0 - axes[0] - 1.0  # closing 10 m/s over 6.9 m: v^2 / (2 d) = 7.2 m/s^2 > the configured 3
    assert required_deceleration(scene, 0, axes, CFG, 10.0) == pytest.approx(10.0**2 / (2.0 * room))
    assert required_deceleration(scene, 0, axes, CFG, 6.0) == 6.0  # at most the action bound
    far = Scene.from_traffic([[40.0, 0.0]], [5.0], ego_lateral=0.0, ego_speed=15.0)  # 1.6 m/s^2 would do
    assert required_deceleration(far, 0, axes, CFG, 10.0) == CFG.extensions.fallback_deceleration
    assert required_deceleration(scene, None, axes, CFG, 6.0) == CFG.extensions.fallback_deceleration
    slow = Scene.from_traffic([[30.0, 0.0]], [20.0], ego_lateral=0.0, ego_speed=15.0)  # not closing
    assert required_deceleration(slow, 0, axes, CFG, 6.0) == CFG.extensions.fallback_deceleration


def test_system_stop_brakes_at_the_bound_and_steers_to_the_lane():
    tracker = TrackerConfig(acceleration_bounds=(-6.0, 3.0), steering_bounds=(-0.5, 0.5))
    moving = Scene.from_traffic(np.zeros((0, 2)), np.zeros(0), ego_lateral=1.0, ego_speed=8.0)
    action = stop_action(moving, 0.0, tracker)
    assert action[0] == -6.0 and action[1] < 0.0  # brake, steer back towards y = 0
    stopped = Scene.from_traffic(np.zeros((0, 2)), np.zeros(0), ego_lateral=0.0, ego_speed=0.0)
    assert stop_action(stopped, 0.0, tracker).tolist() == [0.0, 0.0]


def test_candidate_timing_reaches_the_target_and_counts_solves():
    timing = CandidateTiming(CFG, ellipse_semi_axes(0.0, 0.0))
    ego = EgoState(x=0.0, y=0.0, heading=0.0, speed=12.0)
    family = candidate_family(ego, 0.0, 4.0, 60.0, CFG.primitives)
    empty = Scene.from_traffic(np.zeros((0, 2)), np.zeros(0), ego_lateral=0.0, ego_speed=12.0)
    traj, creep = timing.profile(family, 0, 14.0, empty, ego)
    assert not creep and timing.solves == 1 and traj.v[0] == pytest.approx(12.0, abs=1e-3) and traj.v[-1] > 13.0
    blocker = Scene.from_traffic([[8.0, 0.0]], [0.0], ego_lateral=0.0, ego_speed=12.0)  # standing car ahead
    assert timing.profile(family, 0, 14.0, blocker, ego) is None  # verification rejects the plan
    assert timing.profile(family, 0, float("nan"), empty, ego) is None
    crawl = Scene.from_traffic(np.zeros((0, 2)), np.zeros(0), ego_lateral=0.0, ego_speed=1.0)
    slow_ego = EgoState(x=0.0, y=0.0, heading=0.0, speed=1.0)
    slow_family = candidate_family(slow_ego, 0.0, 4.0, 60.0, CFG.primitives)
    start_up, creep = timing.profile(slow_family, 0, 8.0, crawl, slow_ego)
    assert creep  # rule creep: the start-up profile, jerk-limited
    jerk = np.diff(start_up.a) / np.diff(start_up.t)
    assert np.abs(jerk).max() <= CFG.extensions.fallback_jerk + 1e-9 and start_up.a.max() > 1.0
    no_creep = CandidateTiming(CFG.with_rules({"creep": False}), ellipse_semi_axes(0.0, 0.0))
    result = no_creep.profile(slow_family, 0, 8.0, crawl, slow_ego)
    assert result is None or not result[1]


def test_arc_length_parameter_time_scales_the_same_curve_with_a_constant_path_speed():
    """extensions.arc_length_parameter (default on): the scaler gets the candidate over its normalised arc length
    (|X'| = its length, so d|X'|/du and d^2|X'|/du^2 vanish, where the primitives' u has a step in the
    latter at the joints), and the timed plan runs along the same curve as with the primitives' u."""
    off_cfg = PlannerConfig.from_dict({"extensions": {"arc_length_parameter": False}})
    on, off = CandidateTiming(CFG, ellipse_semi_axes(0.0, 0.0)), CandidateTiming(off_cfg, ellipse_semi_axes(0.0, 0.0))
    ego = EgoState(x=0.0, y=0.0, heading=0.0, speed=12.0)
    family = candidate_family(ego, 0.0, 4.0, 60.0, CFG.primitives)
    j = 5  # an overtaking candidate: three segments with two inner joints
    _, d1, d2, d3 = on.path_derivatives(family, j, on.scaler.u_grid, 3)
    _, speed_rate = speed_derivatives(d1, d2)
    length = family.arc_length_table()[1][j, -1]
    assert np.abs(speed_rate).max() < 1e-9 * length  # X'' normal to X' (needs the chain rule's u'' term)
    assert np.abs(speed_second_derivative(d1, d2, d3)).max() < 1e-8 * length
    _, u1, u2, u3 = off.path_derivatives(family, j, off.scaler.u_grid, 3)
    assert np.abs(speed_second_derivative(u1, u2, u3)).max() > 100.0  # the primitives' u: not constant
    empty = Scene.from_traffic(np.zeros((0, 2)), np.zeros(0), ego_lateral=0.0, ego_speed=12.0)
    plans = [timing.profile(family, j, 14.0, empty, ego)[0] for timing in (on, off)]
    curve = family.subset([j]).derivatives(np.linspace(0.0, 1.0, 40001), 0)[0][0]
    for plan in plans:
        gap = np.min(np.linalg.norm(np.stack([plan.x, plan.y], axis=1)[:, None, :] - curve[None], axis=-1), axis=1)
        assert gap.max() < 0.01  # on the candidate's curve (the dense sampling's spacing is ~4 mm)
        assert plan.v[0] == pytest.approx(12.0, abs=1e-3) and plan.v.max() <= 14.0 * (1.0 + 1e-2)
    assert plans[0].t[-1] == pytest.approx(plans[1].t[-1], rel=0.05)  # the same path, about the same time
    jerk = np.diff(plans[0].a) / np.diff(plans[0].t)  # between the grid points too (the u-parametrised plan of
    assert np.abs(jerk).max() <= 1.05 * CFG.limits.jerk_max  # this candidate reaches ~2x jerk_max at its joints)


def test_the_replan_admm_budget_is_an_anytime_bound_counted_when_spent():
    cfg = PlannerConfig.from_dict({"extensions": {"replan_admm_budget": 30}})
    timing = CandidateTiming(cfg, ellipse_semi_axes(0.0, 0.0))
    ego = EgoState(x=0.0, y=0.0, heading=0.0, speed=12.0)
    family = candidate_family(ego, 0.0, 4.0, 60.0, cfg.primitives)
    empty = Scene.from_traffic(np.zeros((0, 2)), np.zeros(0), ego_lateral=0.0, ego_speed=12.0)
    timing.profile(family, 0, 14.0, empty, ego)  # one solve, its QPs capped at the 30 iterations left
    assert timing.solves == 1 and timing.admm_left <= 0
    assert timing.profile(family, 3, 14.0, empty, ego) is None and timing.solves == 1  # spent: no solve
    assert timing.profile(family, 4, 14.0, empty, ego) is None and timing.budget_exhausted == 1  # once a replan
    timing.new_replan()
    assert timing.admm_left == 30
    timing.profile(family, 0, 14.0, empty, ego)
    assert timing.solves == 2
    paper = CandidateTiming(PlannerConfig(time_scale_all=True), ellipse_semi_axes(0.0, 0.0))
    assert paper.admm_left is None  # the paper's search (Table I) time-scales every admissible candidate
    with pytest.raises(ValueError, match="replan_admm_budget"):
        PlannerConfig.from_dict({"extensions": {"replan_admm_budget": 0}})


def test_a_stitched_start_joins_the_previous_plan_with_its_jerk():
    timing = CandidateTiming(CFG, ellipse_semi_axes(0.0, 0.0))
    ego = EgoState(x=0.0, y=0.0, heading=0.0, speed=12.0, acceleration=0.8)
    family = candidate_family(ego, 0.0, 4.0, 60.0, CFG.primitives)
    empty = Scene.from_traffic(np.zeros((0, 2)), np.zeros(0), ego_lateral=0.0, ego_speed=12.0)
    traj, _ = timing.profile(family, 0, 14.0, empty, ego, start_jerk=-1.0)
    free, _ = timing.profile(family, 0, 14.0, empty, ego)
    assert traj.a[0] == pytest.approx(0.8, abs=1e-3) and free.a[0] == pytest.approx(0.8, abs=1e-3)  # eq. (13)
    assert not np.allclose(traj.a, free.a)  # the start jerk reached the SCP (its value: test_time_scaling_jerk)
    for plan in (traj, free):
        jerk = np.diff(plan.a) / np.diff(plan.t)
        assert np.abs(jerk).max() <= 1.25 * CFG.limits.jerk_max  # the jerk bound, on the output samples


def test_search_tiers_of_a_plain_callable_and_of_the_svm():
    ego = EgoState(x=0.0, y=0.0, heading=0.0, speed=12.0)
    family = candidate_family(ego, 0.0, 4.0, 60.0, CFG.primitives)
    features = np.zeros(25)
    assert search_tiers(lambda f, fam: None, features, family) == (None, None)
    label, tiers = search_tiers(lambda f, fam: np.arange(1, 5), features, family)
    assert label is None and [t.tolist() for t in tiers] == [[1, 2, 3, 4]]
    planner = PaperPlanner(gym.make("overtake-v0"))
    env = gym.make("overtake-v0")
    obs, _ = env.reset(seed=0)
    paper = planner.layout.paper_features(obs)
    label, tiers = search_tiers(planner.selector, paper, family, 0.5)
    assert 0 <= label <= planner.selector.layout.none_label and len(tiers) == 3 and len(tiers[-1]) == 80
    assert search_tiers(planner.selector, paper, family, 0.5)[0] == label  # stateless: same input, same tiers


def test_slow_down_without_a_jerk_limit_brakes_at_the_needed_rate_and_flags_it():
    from planners.fallback import slow_down_profile

    cfg = PlannerConfig.from_dict({"extensions": {"fallback_jerk": None}})
    axes = ellipse_semi_axes(0.0, 0.0)
    path = np.stack([np.linspace(0.0, 80.0, 401), np.zeros(401)], axis=1)
    close = Scene.from_traffic([[15.0, 0.0]], [5.0], ego_lateral=0.0, ego_speed=15.0)  # needs 7.2 m/s^2
    traj, emergency = slow_down_profile(path, close, 0, 15.0, 0.0, 0.0, axes, 0.0, cfg, 10.0)
    assert emergency and traj.a[0] == pytest.approx(-required_deceleration(close, 0, axes, cfg, 10.0))
    far = Scene.from_traffic([[40.0, 0.0]], [5.0], ego_lateral=0.0, ego_speed=15.0)
    traj, emergency = slow_down_profile(path, far, 0, 15.0, 0.0, 0.0, axes, 0.0, cfg, 10.0)
    assert not emergency and traj.a[0] == pytest.approx(-cfg.extensions.fallback_deceleration)


def test_slow_down_brakes_beyond_comfort_only_for_an_imminent_conflict():
    """Accelerating at 2 m/s^2 towards a 5 m/s car with a 10 m/s floor (rule follower_speed), the
    jerk-limited profile meets the car in the end wherever it is. Within EMERGENCY_HORIZON of that
    the brake is at once (an emergency); later, the comfortable ramp is kept (the next replans
    brake for it from there) although braking at once would meet the car later still."""
    from planners.fallback import (
        EMERGENCY_HORIZON,
        FALLBACK_CHECK_HORIZON,
        braking_conflict,
        braking_trajectory,
        slow_down_profile,
    )

    cfg, axes = PlannerConfig(), ellipse_semi_axes(0.0, 0.0)
    ext = cfg.extensions
    path = np.stack([np.linspace(0.0, 200.0, 1001), np.zeros(1001)], axis=1)
    for x, imminent in [(25.0, True), (40.0, False), (50.0, False)]:
        scene = Scene.from_traffic([[x, 0.0]], [5.0], ego_lateral=0.0, ego_speed=14.0)
        comfortable = braking_trajectory(path, 14.0, 2.0, ext.comfort_deceleration, 10.0, ext.fallback_jerk)
        hard = braking_trajectory(path, 14.0, 2.0, required_deceleration(scene, 0, axes, cfg, 10.0), 10.0)
        t_soft, t_hard = braking_conflict(comfortable, scene, 0.0, cfg), braking_conflict(hard, scene, 0.0, cfg)
        assert t_soft < t_hard  # braking at once always postpones the conflict here
        assert (t_soft < EMERGENCY_HORIZON) == imminent and t_soft < FALLBACK_CHECK_HORIZON
        traj, emergency = slow_down_profile(path, scene, 0, 14.0, 2.0, 10.0, axes, 0.0, cfg, 10.0)
        assert emergency == imminent, x
        if not imminent:  # the ramp: the acceleration falls from a0 at the fallback jerk
            assert traj.a[0] == pytest.approx(2.0, abs=ext.fallback_jerk * 0.1)


def test_the_rest_of_a_timed_trajectory_starts_at_its_state_at_that_time():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    traj = TimedTrajectory(t=t, x=10.0 * t, y=np.zeros(4), heading=np.zeros(4), v=np.full(4, 10.0),
                           a=np.array([0.0, 1.0, 2.0, 3.0]), yaw_rate=np.zeros(4))
    rest = traj.after(1.5, dx=12.0)
    assert rest.t.tolist() == [0.0, 0.5, 1.5]  # re-timed from 1.5 s
    assert rest.x.tolist() == pytest.approx([3.0, 8.0, 18.0])  # 15 m at 1.5 s, in a frame 12 m further on
    assert rest.a[0] == pytest.approx(1.5)  # the interpolated state first
    assert traj.after(3.0) is None and traj.after(5.0) is None  # less than one interval left
    with pytest.raises(ValueError, match="finite"):
        traj.after(math.nan)


def test_plan_reuse_keeps_a_followed_plan_until_it_fails_verification_or_the_target_moves():
    cfg = PlannerConfig.from_dict({"extensions": {"plan_reuse": True}})
    timing = CandidateTiming(cfg, ellipse_semi_axes(0.0, 0.0))
    ego = EgoState(x=0.0, y=0.0, heading=0.0, speed=12.0)
    empty = Scene.from_traffic(np.zeros((0, 2)), np.zeros(0), ego_lateral=0.0, ego_speed=12.0)
    family = candidate_family(ego, 0.0, 4.0, 60.0, cfg.primitives)
    plan, _ = timing.profile(family, 0, 14.0, empty, ego)
    assert timing.solves == 1

    def replan_at(t: float, timing: CandidateTiming = timing, plan: TimedTrajectory = plan) -> tuple[EgoState, object]:
        """A replan of ``timing`` stitched to ``plan`` at its time t, in the frame of the ego there."""
        state = plan.at(t)
        timing.new_replan(plan, t, float(state["x"]))
        start = EgoState(x=0.0, y=float(state["y"]), heading=float(state["heading"]), speed=float(state["v"]),
                         acceleration=float(state["a"]))
        return start, candidate_family(start, 0.0, 4.0, 60.0, cfg.primitives)

    start, again = replan_at(0.3)
    kept, _ = timing.profile(again, 0, 14.0, empty, start)
    assert timing.solves == 1 and timing.kept == 1  # the rest of the plan, no SCP solve
    assert kept.x[0] == pytest.approx(0.0, abs=1e-9) and kept.v[0] == pytest.approx(plan.at(0.3)["v"])
    assert kept.duration == pytest.approx(plan.duration - 0.3)
    timing.new_replan(plan, 0.3, float(plan.at(0.3)["x"]))
    faster, _ = timing.profile(again, 0, 14.0 + 2.0 * cfg.extensions.plan_reuse_speed_tolerance, empty, start)
    assert timing.solves == 2 and faster is not kept  # another target speed: solved again
    start, again = replan_at(0.3)
    blocked = Scene.from_traffic([[30.0, 0.0]], [0.0], ego_lateral=0.0, ego_speed=12.0)  # a car stopped on the path
    assert timing.profile(again, 0, 14.0, blocked, start) is None and timing.kept == 1  # never kept unverified
    start, again = replan_at(0.3)
    assert timing.profile(again, 3, 14.0, empty, start)[0] is not kept  # another path (a lane change): solved
    loose = CandidateTiming(PlannerConfig.from_dict({"extensions": {"plan_reuse": True,
                                                                    "plan_reuse_path_tolerance": 10.0}}),
                            ellipse_semi_axes(0.0, 0.0))
    first, _ = loose.profile(family, 0, 14.0, empty, ego)
    loose.new_replan(first, 0.3, float(first.at(0.3)["x"]))
    loose.profile(again, 3, 14.0, empty, start)
    assert loose.kept == 0 and loose.solves == 2  # a lane-keeping plan never stands in for an overtaking candidate
    start, again = replan_at(cfg.extensions.plan_reuse_max_age + 0.1)
    assert timing.profile(again, 0, 14.0, empty, start)[0] is not kept and timing.kept == 1  # too old: solved
    capped_cfg = PlannerConfig.from_dict({"extensions": {"plan_reuse": True}, "time_scaling": {"admm_budget": 60}})
    capped = CandidateTiming(capped_cfg, ellipse_semi_axes(0.0, 0.0))
    first, _ = capped.profile(family, 0, 14.0, empty, ego)  # a feasible iterate at the ADMM cap, not converged
    start, again = replan_at(0.3, capped, first)
    capped.profile(again, 0, 14.0, empty, start)
    assert capped.kept == 0 and capped.solves == 2  # only converged plans are kept
    off = CandidateTiming(CFG, ellipse_semi_axes(0.0, 0.0))
    first, _ = off.profile(family, 0, 14.0, empty, ego)
    off.new_replan(first, 0.3, float(first.at(0.3)["x"]))
    off.profile(again, 0, 14.0, empty, start)
    assert off.solves == 2 and off.kept == 0  # plan_reuse is off by default
    with pytest.raises(TypeError, match="plan_reuse"):
        PlannerConfig.from_dict({"extensions": {"plan_reuse": 1}})


def test_merge_offset_predicts_a_vehicle_off_its_lane_centre_in_the_lane_it_is_moving_towards():
    """extensions.merge_offset: a vehicle more than the offset off its lane centre is also
    predicted at the centre of the neighbouring lane it is off towards (a lane change); then a plan
    into that lane beside it fails the plan check, which it passes with the observed vehicles only."""
    pos = np.array([[6.0, 6.8], [30.0, 4.3], [50.0, -1.3]])  # merging towards lane 1; on its lane; off the road edge
    scene = Scene.from_traffic(pos, np.array([12.0, 12.0, 12.0]), ego_lateral=0.0, ego_speed=12.0, lanes_count=3)
    position, velocity, source = scene.collision_traffic(1.0)
    assert source.tolist() == [0, 1, 2, 0]
    np.testing.assert_allclose(position[3], [6.0, 4.0])
    np.testing.assert_allclose(velocity[3], velocity[0])
    same = scene.collision_traffic(None)
    assert same[0] is scene.position and same[2].tolist() == [0, 1, 2]
    assert scene.collision_traffic(1.5)[2].tolist() == [0, 1, 2]
    # A lane change from lane 0 into lane 1 at the merging car's speed, 6 m behind it.
    t = np.linspace(0.0, 4.0, 41)
    y = 4.0 * np.clip(t / 3.0, 0.0, 1.0)
    traj = TimedTrajectory(t=t, x=12.0 * t, y=y, heading=np.zeros_like(t), v=np.full_like(t, 12.0), a=np.zeros_like(t),
                           yaw_rate=np.zeros_like(t))
    no_merge_cfg = PlannerConfig.from_dict({"extensions": {"merge_offset": None}})
    plain = CandidateTiming(no_merge_cfg, ellipse_semi_axes(0.0, 0.0))
    merge_cfg = PlannerConfig.from_dict({"extensions": {"merge_offset": 1.0}})
    merging = CandidateTiming(merge_cfg, ellipse_semi_axes(0.0, 0.0))
    assert plain.verified(traj, scene) and not merging.verified(traj, scene)
    with pytest.raises(ValueError, match="merge_offset"):
        PlannerConfig.from_dict({"extensions": {"merge_offset": 0.0}})
