"""The situation rules (planners.rules), the Scene they read and the stage functions around them:
a Scene in, a decision out. Also the rule switches, the nested config and the package contracts
(no import cycle, no evaluation-seed numbers in planners/)."""

from __future__ import annotations

import ast
import math
import re
from pathlib import Path
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest

import overtake_env  # noqa: F401
from planners import HeuristicPerturbationPlanner, PaperPlanner, PlannerConfig, RulesConfig, Scene
from planners import rules as R
from planners.fallback import follow_speed, gap_follow_speed
from planners.geometry import LANE_WIDTH, VEHICLE_LENGTH, single_observation
from planners.screening import candidate_scales
from planners.search import SearchContext, out_leg_scale, overtaken_vehicle, pass_length
from planners.trajectory import EgoState

REPO = Path(__file__).resolve().parents[1]
CFG = PlannerConfig()
EXT = CFG.extensions
LANE_CHANGE_MAX = CFG.primitives.lane_change_length_range[1]


def _scene(pos, vel, ego_lateral=0.0, ego_speed=10.0, lanes_count=3):
    return Scene.from_traffic(np.array(pos, dtype=float), np.array(vel, dtype=float), ego_lateral, ego_speed,
                              lanes_count=lanes_count)


# ------------------------------------------------------------------ Scene and geometry

def test_scene_queries_and_shared_geometry_match_highway_env():
    from highway_env.road.lane import StraightLane
    from highway_env.vehicle.kinematics import Vehicle

    assert (VEHICLE_LENGTH, LANE_WIDTH) == (Vehicle.LENGTH, StraightLane.DEFAULT_WIDTH)
    scene = _scene([[30.0, 0.0], [-12.0, 0.3], [3.0, 4.0], [40.0, 4.1]], [6.0, 8.0, -9.0, 7.0], ego_lateral=0.4)
    assert scene.ego_lane == 0 and scene.lane_y(2) == 8.0 and scene.on_road(2) and not scene.on_road(3)
    assert scene.in_lane(0.0).tolist() == [True, True, False, False]
    assert scene.home_traffic(4.0).tolist() == [False, False, False, True]  # the oncoming one is not home traffic
    assert scene.nearest_ahead(scene.in_lane(0.0)) == 0 and scene.nearest_ahead(np.zeros(4, dtype=bool)) is None
    assert scene.alongside(1, EXT.pass_margin).tolist() == [False, False, True, False]
    assert scene.passed(1, 4.0) and not scene.passed(0, 4.0) and scene.passed(None, 4.0)


def test_observation_batch_helper_rejects_bad_shapes_and_nan():
    obs, batched = single_observation(np.zeros((1, 4)), 4)
    assert obs.shape == (4,) and batched
    with pytest.raises(ValueError, match="shape"):
        single_observation(np.zeros((2, 4)), 4)
    for bad in (np.array([0.0, np.nan, 0.0, 0.0]), np.array([[0.0, 0.0, np.inf, 0.0]])):
        with pytest.raises(ValueError, match="NaN"):
            single_observation(bad, 4, "PaperPlanner")
    env = gym.make("overtake-v0")
    obs, _ = env.reset(seed=0)
    obs = obs.copy()
    obs[3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        PaperPlanner(env).predict(obs)


def test_a_stopped_vehicle_with_a_noisy_backward_speed_is_not_oncoming():
    """Oncoming means driving towards -x faster than ONCOMING_SPEED: a stopped car read at -0.2 m/s
    (perception noise) is same-direction traffic everywhere: home traffic, no oncoming leader for
    the fallback lane, and the fallback's braking check meets it."""
    from planners.behaviour import ONCOMING_SPEED
    from planners.fallback import braking_conflict, braking_trajectory

    assert -1.0 <= ONCOMING_SPEED < -0.2
    scene = _scene([[30.0, 4.0], [60.0, 0.0]], [-0.2, -9.0], ego_lateral=4.0, ego_speed=12.0, lanes_count=2)
    assert scene.oncoming.tolist() == [False, True]
    assert scene.home_traffic(4.0).tolist() == [True, False]
    path = np.stack([np.linspace(0.0, 80.0, 401), np.full(401, 4.0)], axis=1)
    coast = braking_trajectory(path, v0=12.0, a0=0.0, deceleration=0.5, v_end=11.0)
    assert braking_conflict(coast, scene, 0.1, CFG) < 3.0  # the stopped car 25 m ahead is met
    oncoming_only = _scene([[30.0, 4.0]], [-9.0], ego_lateral=4.0, ego_speed=12.0, lanes_count=2)
    assert braking_conflict(coast, oncoming_only, 0.1, CFG) == math.inf  # oncoming traffic is not its concern
    # the lane the ego came from is held against a stopped car there, not against an oncoming one
    beside = [[1.0, 4.0]]
    assert R.fallback_lane(_scene(beside + [[40.0, 0.0]], [5.0, -0.2], 2.5, lanes_count=2), 1, CFG) == 0.0
    assert R.fallback_lane(_scene(beside + [[40.0, 0.0]], [5.0, -9.0], 2.5, lanes_count=2), 1, CFG) == 4.0


# ------------------------------------------------------------------ rules

def test_platoon_end_passes_a_vehicle_whose_return_gap_is_too_short():
    """A home-lane gap shorter than pass_margin + s0 + follow_time_headway v_next (+ 2 L) is no place
    to return to; when the next vehicle is slower the gap must still hold when the ego can be back
    in it (return_time: the rest of the pass at the ego's speed plus the longest lane change)."""
    in_lane = np.ones(3, dtype=bool)
    slot = VEHICLE_LENGTH + EXT.pass_margin + CFG.assessment.standstill_distance + EXT.follow_time_headway * 5.5
    ego_speed = 10.0
    t_back = (VEHICLE_LENGTH + EXT.pass_margin) / (ego_speed - 6.0) + LANE_CHANGE_MAX / ego_speed
    for v_first, shrink in ((5.5, 0.0), (6.0, 0.5 * t_back)):  # a steady gap, a closing gap
        vel = [v_first, 5.5, 5.0]
        short = _scene([[0.0, 0.0], [2 * VEHICLE_LENGTH + slot + shrink - 1.0, 0.0], [400.0, 0.0]], vel)
        long = _scene([[0.0, 0.0], [2 * VEHICLE_LENGTH + slot + shrink + 1.0, 0.0], [400.0, 0.0]], vel)
        assert R.platoon_end(short, 0, in_lane, CFG) == 1
        assert R.platoon_end(long, 0, in_lane, CFG) == 0


def test_return_time_is_the_rest_of_the_pass_plus_a_lane_change_at_most_slot_horizon():
    """Passed already: one lane change; still to pass: plus the gain at the relative speed; not faster
    than the vehicle (or too far to matter): slot_horizon."""
    ego_speed = 10.0
    lane_change = LANE_CHANGE_MAX / ego_speed
    passed = _scene([[-(VEHICLE_LENGTH + EXT.pass_margin) - 1.0, 0.0]], [6.0], ego_speed=ego_speed)
    assert R.return_time(passed, 0, CFG) == pytest.approx(lane_change)
    behind = _scene([[3.0, 0.0]], [6.0], ego_speed=ego_speed)
    gain = 3.0 + VEHICLE_LENGTH + EXT.pass_margin
    assert R.return_time(behind, 0, CFG) == pytest.approx(gain / 4.0 + lane_change)
    assert R.return_time(_scene([[3.0, 0.0]], [10.0], ego_speed=ego_speed), 0, CFG) == EXT.slot_horizon
    assert R.return_time(_scene([[300.0, 0.0]], [9.0], ego_speed=ego_speed), 0, CFG) == EXT.slot_horizon


def _ctx(scene, front_passed=False, rules=None, running=True):
    cfg = CFG if rules is None else CFG.with_rules(rules)
    return SearchContext(scene=scene, assessment=None, ego=None, config=cfg, semi_axes=np.ones(2), home_lane=0,
                         timing=None, selector=None, running_overtake=running, front_passed=front_passed)


def test_partial_lane_change_shortens_the_lane_change_out_and_counts_it_towards_the_gain():
    """extensions.partial_lane_change (default on): an ego at rest in the passing lane gets lane changes
    out of about sqrt(share) of their length (share: to the farthest passing leg, half the lateral
    span), and the passing leg is shorter by the shortest of them; off, both are the paper's."""
    off = PlannerConfig.from_dict({"extensions": {"partial_lane_change": False}})
    scene = _scene([[6.0, 0.0]], [9.0], ego_lateral=LANE_WIDTH, ego_speed=15.0)
    ego = EgoState(x=0.0, y=LANE_WIDTH, heading=0.0, speed=15.0)

    def ctx(cfg):
        return SearchContext(scene=scene, assessment=None, ego=ego, config=cfg, semi_axes=np.ones(2), home_lane=0,
                             timing=None, selector=None, running_overtake=True)

    assert out_leg_scale(ctx(off), 1) is None  # off: the paper's candidates and pass-leg credit
    scale = out_leg_scale(ctx(CFG), 1)
    share = 0.5 * CFG.primitives.lateral_span / LANE_WIDTH
    assert math.sqrt(share) <= scale <= math.sqrt(share) + 0.02
    lc_min = CFG.primitives.lane_change_length_range[0]
    needed = 15.0 * (6.0 + VEHICLE_LENGTH + EXT.pass_margin) / (15.0 - 9.0)
    assert pass_length(scene, 0, 15.0, 0.0, off) == pytest.approx(needed)  # in the lane: no credit
    assert pass_length(scene, 0, 15.0, 0.0, CFG, scale) == pytest.approx(needed - scale * lc_min)


def test_after_the_pass_the_platoon_starts_at_the_vehicle_passed_last():
    """Once the running overtake has passed (front_passed), the passed car (dropped more than 20 m
    behind) stays the start of the overtaken platoon, so a car far ahead in the home lane is not a
    new one to pass; a return gap seen to close still extends the platoon (rule platoon_end)."""
    pos = [[-25.0, 0.0], [20.0, 0.0], [10.0, 4.0]]
    scene = _scene(pos, [7.6, 7.4, 6.1])
    assert overtaken_vehicle(_ctx(scene), 0.0, include_alongside=True) == 1  # not latched: the window
    assert overtaken_vehicle(_ctx(scene, front_passed=True), 0.0, include_alongside=True) == 0
    closing = _scene(pos, [7.6, 5.0, 6.1])  # 2.6 m/s slower: the 40 m gap closes by 18 m during the 7 s return
    assert overtaken_vehicle(_ctx(closing, front_passed=True), 0.0, include_alongside=True) == 1
    assert overtaken_vehicle(_ctx(closing, front_passed=True, rules={"platoon_end": False}), 0.0, True) == 0
    assert overtaken_vehicle(_ctx(_scene(pos[1:], [7.4, 6.1]), front_passed=True), 0.0, True) is None
    assert overtaken_vehicle(_ctx(scene, running=False), 0.0, include_alongside=False) == 1


def test_fallback_lane_steps_one_lane_at_a_time_and_holds_beside_a_vehicle():
    """Two lanes from home the fallback steers to the next lane only; with a vehicle alongside there
    it holds its own lane; part-way into a lane beside a car it goes back unless one is beside there too."""
    far, alongside = [[40.0, 4.0]], [[2.0, 4.1]]
    assert R.fallback_lane(_scene(far, [5.0], 7.4), 0, CFG) == 4.0
    assert R.fallback_lane(_scene(alongside, [5.0], 7.4), 0, CFG) == 8.0
    assert R.fallback_lane(_scene(alongside, [5.0], 0.9), 0, CFG) == 0.0  # in the home lane
    assert R.fallback_lane(_scene(far, [5.0], 2.0), 0, CFG) == 0.0  # on the line: lane 1, one lane on
    assert R.fallback_lane(_scene(far, [5.0], 0.5), 2, CFG) == 4.0  # home above: one lane up
    assert R.fallback_lane(_scene(far, [5.0], 3.1), None, CFG) == 4.0  # no home lane yet: its own
    beside, both = [[1.0, 4.0]], [[1.0, 4.0], [-2.0, 0.1]]
    assert R.fallback_lane(_scene(beside, [5.0], 2.5), 1, CFG) == 0.0
    assert R.fallback_lane(_scene(both, [5.0, 5.0], 2.5), 1, CFG) == 4.0
    assert R.fallback_lane(_scene(beside, [5.0], 3.8), 1, CFG) == 4.0
    assert R.fallback_lane(_scene([[30.0, 4.0]], [5.0], 2.5), 1, CFG) == 4.0


def test_escape_lane_offers_the_free_lane_the_ego_moves_into_or_either_free_neighbour():
    """Part-way out of the fallback's lane (y = 4) towards lane 0: that lane, unless someone is alongside
    there, an oncoming car is ahead in it or a faster car behind in it would close within 3 s; from the
    lane centre both neighbours on the road, the one with more room ahead first."""
    ahead = [[15.0, 0.0]]  # a faster car ahead in the lane to escape into does not block it
    assert R.escape_lane(_scene(ahead, [9.0], 2.8, lanes_count=2), 4.0, CFG) == [0.0]
    assert R.escape_lane(_scene([[2.0, 0.0]], [9.0], 2.8, lanes_count=2), 4.0, CFG) == []  # alongside
    assert R.escape_lane(_scene([[60.0, 0.0]], [-9.0], 2.8, lanes_count=2), 4.0, CFG) == []  # oncoming ahead
    assert R.escape_lane(_scene([[-15.0, 0.0]], [15.0], 2.8, lanes_count=2), 4.0, CFG) == []  # closing from behind
    assert R.escape_lane(_scene([[-15.0, 0.0]], [6.0], 2.8, lanes_count=2), 4.0, CFG) == [0.0]  # a slower one behind
    centred = _scene([[15.0, 0.0], [40.0, 8.0]], [9.0, 9.0], 4.0)
    assert R.escape_lane(centred, 4.0, CFG) == [8.0, 0.0]
    assert R.escape_lane(_scene(ahead, [9.0], 4.0, lanes_count=2), 4.0, CFG) == [0.0]  # lane 2 is off the road


def test_fallback_target_is_the_rule_or_with_it_off_the_home_lane():
    scene = _scene([[2.0, 4.1]], [5.0], 7.4)
    assert R.fallback_target(scene, 0, CFG) == R.fallback_lane(scene, 0, CFG) == 8.0
    off = CFG.with_rules({"fallback_lane": False})
    assert R.fallback_target(scene, 0, off) == 0.0 and R.fallback_target(scene, None, off) == 8.0


def test_drop_back_caps_the_merge_until_completing_the_pass_is_sooner():
    """An aborted pass drops back behind its vehicle at its speed plus the gap error over
    follow_relaxation; not when, beside it and still closing fast, it would be ahead sooner at its
    present speed than behind it braking at comfort_deceleration (brute-force kinematics)."""
    margin, b = EXT.pass_margin, EXT.comfort_deceleration

    def behind_time(x, closing, dt=1e-3):  # ego brakes at b relative to the vehicle until it is L + margin behind
        t = 0.0
        while x < VEHICLE_LENGTH + margin:
            t += dt
            x += (b * t - closing) * dt
        return t

    for x, closing in [(3.1, 6.2), (3.1, 1.0), (-2.0, 3.0), (4.5, 8.0), (0.0, 4.0), (-4.0, 0.5)]:
        ahead_time = (x + VEHICLE_LENGTH + margin) / closing
        expected = ahead_time < behind_time(x, closing)
        assert R.completing_is_sooner(x, closing, margin, b) == expected, (x, closing)
    assert R.completing_is_sooner(3.1, 6.2, margin, b) and not R.completing_is_sooner(3.1, 1.0, margin, b)
    assert not R.completing_is_sooner(8.7, 6.9, margin, b)  # behind it (bumper gap > 0): follow, however fast
    assert not R.completing_is_sooner(-2.0, -1.0, margin, b)  # not closing: it never gets ahead
    gap_error = 3.1 - VEHICLE_LENGTH - margin
    slow = _scene([[3.1, 4.0]], [8.0], ego_lateral=1.5, ego_speed=9.0, lanes_count=2)
    assert R.drop_back_speed(slow, 0, CFG) == pytest.approx(8.0 + gap_error / EXT.follow_relaxation)
    fast = _scene([[3.1, 4.0]], [8.0], ego_lateral=1.5, ego_speed=14.2, lanes_count=2)
    assert R.drop_back_speed(fast, 0, CFG) == math.inf
    assert R.drop_back_speed(slow, None, CFG) == math.inf
    assert R.drop_back_speed(slow, 0, CFG.with_rules({"drop_back": False})) == math.inf


def test_follower_speed_keeps_ahead_of_a_car_close_behind():
    """The fallback does not brake below a car close behind in its lanes, capped by the leader only as
    far as the follow distance needs; an oncoming leader allows nothing; nobody behind: no floor."""
    lanes = np.array([True, True])
    assert R.follower_speed(_scene([[-12.0, 0.0], [45.0, 0.0]], [8.0, 5.0]), lanes, 1, CFG) == pytest.approx(8.0)
    near = _scene([[-12.0, 0.0], [12.0, 0.0]], [8.0, 5.0])  # gap 7 m < s0 + 1.5 s x 5 m/s: the leader's speed
    assert R.follower_speed(near, lanes, 1, CFG) == pytest.approx(5.0)
    assert R.follower_speed(_scene([[-12.0, 0.0], [45.0, 0.0]], [8.0, -10.0]), lanes, 1, CFG) == 0.0
    assert R.follower_speed(_scene([[45.0, 0.0]], [5.0]), lanes[1:], 0, CFG) == 0.0


def test_slow_down_follow_speed_keeps_the_follow_gap():
    """SLOW-DOWN follows the front vehicle at s0 + follow_time_headway v_front, faster/slower by gap
    error / follow_relaxation, never negative; no cap without a same-direction front vehicle."""
    target = CFG.assessment.standstill_distance + EXT.follow_time_headway * 6.0
    speeds = np.array([6.0, 0.0])
    assert follow_speed(0, False, target, speeds, CFG) == pytest.approx(6.0)
    assert follow_speed(0, False, target + 4.0, speeds, CFG) == pytest.approx(6.0 + 4.0 / EXT.follow_relaxation)
    assert follow_speed(0, False, target - 4.0, speeds, CFG) == pytest.approx(6.0 - 4.0 / EXT.follow_relaxation)
    assert follow_speed(0, False, 0.0, speeds, CFG) == 0.0 == gap_follow_speed(0.0, 6.0, CFG)
    assert follow_speed(None, False, 10.0, speeds, CFG) == np.inf and follow_speed(0, True, 10.0, speeds, CFG) == np.inf
    # the follow gap lies inside the Situation Assessment's detection distance (the front vehicle stays detected)
    assert target < CFG.assessment.standstill_distance + CFG.assessment.time_headway * 6.0


def test_hold_lane_drives_on_when_the_return_crosses_a_blocked_lane():
    """After a pass two lanes over, the return across the middle lane is held by a car there: lane
    keeping in the ego's own lane is offered when faster by 0.1; not in the home lane, nor one lane
    from home without a vehicle alongside."""
    ego = EgoState(x=0.0, y=8.0, heading=0.0, speed=12.0)
    pos, vel = [[-20.0, 0.0], [12.0, 4.0]], [7.6, 6.1]
    scene = _scene(pos, vel, 8.0, 12.0)
    axes = np.array([7.5, 3.0])
    hold = R.hold_lane(scene, 0, ego, 0.3, 15.0, axes, CFG)
    assert hold is not None
    family, s_hold, searched = hold
    assert len(family) == 1 and searched.tolist() == [0] and s_hold[0] >= 0.4
    np.testing.assert_allclose(family.derivatives(np.linspace(0.0, 1.0, 20), 0)[0][0][:, 1], 8.0, atol=1e-6)
    s_vo = candidate_scales(family, scene.position, scene.velocity, axes, 15.0, CFG)
    np.testing.assert_allclose(s_hold, np.minimum(s_vo, 1.0))
    assert R.hold_lane(scene, 0, ego, float(s_hold[0]), 15.0, axes, CFG) is None  # not faster by 0.1
    home = EgoState(x=0.0, y=0.3, heading=0.0, speed=12.0)
    assert R.hold_lane(_scene(pos, vel, 0.3, 12.0), 0, home, 0.3, 15.0, axes, CFG) is None
    one = EgoState(x=0.0, y=4.0, heading=0.0, speed=12.0)
    assert R.hold_lane(_scene([[-20.0, 0.0], [50.0, 0.0]], vel, 4.0, 12.0), 0, one, 0.3, 15.0, axes, CFG) is None
    assert R.hold_lane(_scene([[-20.0, 0.0], [3.0, 0.1]], vel, 4.0, 12.0), 0, one, 0.3, 15.0, axes, CFG) is not None


def test_start_blocked_beside_a_car_in_a_lane_it_enters():
    """A feasible overtake does not start while a vehicle is alongside in a lane the ego would enter
    (the passing lane, or the lane crossed two lanes over) unless the ego is min_passing_speed_gain faster."""
    middle = [[1.5, 4.0], [22.0, 8.0]]
    assert R.start_blocked(_scene(middle, [6.5, 7.0], 8.0, 7.0), 1, CFG)
    assert R.start_blocked(_scene(middle, [6.5, 7.0], 8.0, 7.0), 0, CFG)  # crossed on the way
    assert not R.start_blocked(_scene(middle, [4.0, 7.0], 8.0, 7.0), 1, CFG)  # 3 m/s slower: it pulls ahead
    assert not R.start_blocked(_scene([[30.0, 4.0], [22.0, 8.0]], [6.5, 7.0], 8.0, 7.0), 1, CFG)
    assert not R.start_blocked(_scene(middle, [6.5, 7.0], 8.0, 7.0), None, CFG)


def test_held_behind_detects_a_slower_front_vehicle_within_the_cruise_following_distance():
    """Below cruise, a slower front vehicle beyond s0 + T v but within s0 + T v_desired (5 + 3 * 15 =
    50 m bumper to bumper) is detected; not a faster one, not one beyond that, not an oncoming one,
    and nothing changes where the paper's detection already holds."""
    scene = _scene([[28.0, 0.0], [-4.0, 4.0]], [5.3, 5.6], 0.0, 5.8)
    found = SimpleNamespace(front_index=0, front_detected=False, front_oncoming=False, front_gap=23.0)
    assert R.held_behind(scene, found, CFG)
    assert not R.held_behind(scene, SimpleNamespace(**{**vars(found), "front_gap": 51.0}), CFG)
    assert not R.held_behind(scene, SimpleNamespace(**{**vars(found), "front_detected": True}), CFG)
    assert not R.held_behind(scene, SimpleNamespace(**{**vars(found), "front_oncoming": True}), CFG)
    assert not R.held_behind(scene, SimpleNamespace(**{**vars(found), "front_index": None}), CFG)
    assert not R.held_behind(_scene([[28.0, 0.0]], [15.5], 0.0, 5.8), found, CFG)  # not slower than cruise


def test_side_switch_moves_a_crawling_pass_to_a_faster_lane_on_its_side():
    """A running pass keeps its lane unless driven more than side_switch_gain below cruise and another
    lane on the same side of the home lane (never across it) is feasible that much faster."""
    gain, cruise = EXT.side_switch_gain, CFG.desired_speed

    def ev(lane, speed):
        return SimpleNamespace(
            feasible=speed is not None,
            s_res=np.array([np.nan, 1.0]),
            best_overtake=None if speed is None else 1,
            nominal_speed=speed or 0.0,
            pass_lane=lane,
        )

    asked = []

    def evaluate(speeds):
        def best(lanes):
            asked.append(list(lanes))
            on_road = [lane for lane in lanes if lane >= 0]
            return ev(on_road[0], speeds.get(on_road[0])) if on_road else None

        return best

    assert R.side_switch(ev(1, 8.0), 0, 1, evaluate({2: 8.0 + gain + 0.5}), CFG).pass_lane == 2
    assert asked == [[2]]  # the same side only
    assert R.side_switch(ev(1, 8.0), 0, 1, evaluate({2: 8.0 + gain - 0.5}), CFG).pass_lane == 1
    asked.clear()
    assert R.side_switch(ev(1, cruise - gain + 0.1), 0, 1, evaluate({2: cruise}), CFG).pass_lane == 1
    assert asked == []  # fast enough: no other side evaluated
    assert R.side_switch(ev(0, 8.0), 1, 0, evaluate({2: cruise}), CFG).pass_lane == 0
    assert asked == [[-1]]  # lane 2 lies across the home lane: only lane -1 (off the road) is on its side


def test_creep_start_only_below_the_creep_speed():
    assert R.creep_start(1.0, 1.0, 8.0, CFG)
    assert not R.creep_start(EXT.creep_speed + 0.1, 3.1, 8.0, CFG)
    assert not R.creep_start(1.0, 1.0, 1.2, CFG)  # not a start-up


# ------------------------------------------------------------------ switches and config


def test_rule_switches_presets_and_nested_config():
    assert (
        RulesConfig.coerce("paper").active() == ()
        and set(RulesConfig.coerce("all").active()) == set(RulesConfig().active())
        and len(RulesConfig().active()) == 9
        and RulesConfig().escape_lane and not RulesConfig().held_behind  # held_behind is opt-in (docs/planner.md)
    )
    assert RulesConfig.coerce({"hold_lane": False}).active() == tuple(
        n for n in RulesConfig().active() if n != "hold_lane"
    )
    with pytest.raises(ValueError, match="rules must be one of"):
        RulesConfig.coerce("none")
    with pytest.raises(ValueError, match="unknown RulesConfig key"):
        RulesConfig.coerce({"hold": False})
    with pytest.raises(TypeError, match="hold_lane must be a bool"):
        RulesConfig(hold_lane=1)
    cfg = PlannerConfig.from_dict(
        {
            "desired_speed": 12.0,
            "extensions": {"pass_margin": 6.0},
            "rules": {"creep": False},
            "primitives": {"P": 4, "Q": 5},
        }
    )
    assert cfg.desired_speed == 12.0 and cfg.extensions.pass_margin == 6.0 and cfg.extensions.slot_horizon == 20.0
    assert not cfg.rules.creep and cfg.rules.hold_lane and cfg.primitives.n_overtaking == 20
    with pytest.raises(ValueError, match="unknown PlannerConfig key"):
        PlannerConfig.from_dict({"pass_margin": 6.0})  # an extension parameter, not the paper's
    with pytest.raises(ValueError, match="ExtensionConfig.pass_margin"):
        PlannerConfig.from_dict({"extensions": {"pass_margin": -1.0}})
    with pytest.raises(TypeError, match="RulesConfig"):
        PlannerConfig(rules="paper")
    env = gym.make("overtake-v0")
    assert PaperPlanner(env, rules="paper").config.rules == RulesConfig.paper()
    assert PaperPlanner(env).config.rules == RulesConfig()
    assert HeuristicPerturbationPlanner(env, rules={"side_switch": False}).config.rules.side_switch is False


def test_paper_only_and_an_ablated_rule_run_an_episode():
    """rules='paper' (every rule off) and one rule ablated both drive a whole episode; the
    registered ``paper-only`` policy is PaperPlanner(env, rules='paper')."""
    from benchmarks.policies import get_policy_spec, make_policy

    assert "situation rule" in get_policy_spec("paper-only").description
    policy = make_policy("paper-only", "overtake-v0")
    assert policy.config.rules == RulesConfig.paper() and policy.selector is not None
    env = gym.make("overtake-v0", config={"duration": 6.0})
    for planner in (policy, PaperPlanner(env, rules={"start_blocked": False})):
        obs, _ = env.reset(seed=1)
        planner.reset()
        while True:
            action, _ = planner.predict(obs)
            obs, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                break
        assert np.all(np.isfinite(action)) and info["time"] > 0


def test_deprecated_aliases_warn_and_give_the_paper_planner():
    import planners

    with pytest.warns(DeprecationWarning, match="SvmPaperPlanner"):
        assert planners.SvmPaperPlanner is PaperPlanner
    with pytest.warns(DeprecationWarning, match="make_paper_planner"):
        assert planners.make_paper_planner is PaperPlanner
    assert set(planners.__all__) <= set(dir(planners)) and planners.__doc__
    with pytest.raises(AttributeError):
        planners.nothing_here  # noqa: B018


# ------------------------------------------------------------------ package contracts

PACKAGES = ("overtake_env", "planners", "benchmarks")


def _module_imports() -> dict[str, set[str]]:
    """Module -> the distribution modules it imports at module level (``TYPE_CHECKING`` blocks included: a type-only
    import is still a dependency between the two modules), not inside functions."""
    files = {}
    for pkg in PACKAGES:
        for path in (REPO / pkg).rglob("*.py"):
            parts = path.relative_to(REPO).with_suffix("").parts
            files[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    graph = {}
    for name, path in files.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        found = set()
        tree = ast.parse(path.read_text(), filename=str(path))
        todo = list(tree.body)
        while todo:
            node = todo.pop()
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                continue
            if isinstance(node, ast.Import):
                found.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    base = ".".join(
                        [*package.split(".")[: len(package.split(".")) - node.level + 1], *([base] if base else [])]
                    )
                found.add(base)
                found.update(f"{base}.{a.name}" for a in node.names)
            todo.extend(ast.iter_child_nodes(node))
        graph[name] = {m for m in found if m in files and m != name}
    return graph


def test_no_import_cycle_between_modules_of_the_distribution():
    graph = _module_imports()
    assert {"planners.policy", "planners.selector", "planners.rules", "benchmarks.runner"} <= set(graph)
    state: dict[str, int] = {}

    def visit(node, path):
        state[node] = 1
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                raise AssertionError("import cycle: " + " -> ".join([*path, node, nxt]))
            if nxt not in state:
                visit(nxt, [*path, node])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [])
    assert "planners.policy" not in graph["planners.selector"]  # the old cycle


def test_no_evaluation_seed_numbers_in_the_planner():
    """Rules name the situation they handle; case histories (with seeds) live in docs/: no comment or
    string in planners/ cites a number of the evaluation seed ranges (10 000-10 999, 20 000-..., 30 000-...)."""
    import io
    import tokenize

    for path in (REPO / "planners").rglob("*.py"):
        tokens = tokenize.generate_tokens(io.StringIO(path.read_text()).readline)
        text = " ".join(t.string for t in tokens if t.type in (tokenize.COMMENT, tokenize.STRING))
        hits = re.findall(r"\b(?:[123]0\d{3})\b", text)
        assert not hits, f"{path.name} cites {hits}"
