"""Tests of planners.behaviour: Situation Assessment, Behaviour Specialist, Decision Broker (Fig. 3)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from overtake_env.features import DecodedObservation, FeatureLayout
from planners.behaviour import (
    Assessment,
    AssessmentConfig,
    BehaviourSpecialist,
    BrokerState,
    DecisionBroker,
    Event,
    Finding,
    Recommendation,
    RunState,
    SituationAssessment,
    SystemState,
    abort_event,
    abort_is_safe,
    assess,
    recommend,
)

W = 4.0
CFG = AssessmentConfig()  # T = 3 s, s0 = 5 m, L = 5 m, side window +-10 m, 2 s


def observe(
    vehicles: list[tuple[float, float, float]],
    ego_lateral: float = 4.0,
    ego_speed: float = 14.0,
    ego_heading: float = 0.0,
    n: int = 6,
) -> DecodedObservation:
    """Round-trip through the env's FeatureLayout: vehicles as (rel x, absolute y, V)."""
    layout = FeatureLayout(n=n)
    rel = np.array([(x, y - ego_lateral) for x, y, _ in vehicles]).reshape(-1, 2)
    vel = np.array([v for _, _, v in vehicles])
    return layout.decode(layout.encode(rel, vel, ego_speed, ego_lateral, ego_heading))


# ----------------------------------------------------------------------------- Situation Assessment
def test_no_vehicles_is_clear_view() -> None:
    a = assess(observe([]), W, 2)
    assert a.findings == {Finding.CLEAR_VIEW} and a.clear_view
    assert a.front_index is None and a.front_gap == math.inf and a.side_indices == ()
    assert a.ego_lane == 1 and np.all(a.vehicle_lane == -1)


def test_front_only() -> None:
    a = assess(observe([(30.0, 4.0, 6.0)]), W, 2)
    assert a.findings == {Finding.FRONT_VEHICLE_DETECTED}
    assert a.front_index == 0
    assert a.front_gap == pytest.approx(25.0)
    assert a.front_closing_speed == pytest.approx(8.0)
    assert a.front_time_headway == pytest.approx(25.0 / 14.0)
    assert a.front_time_to_collision == pytest.approx(25.0 / 8.0)
    assert a.following_distance == pytest.approx(5.0 + 3.0 * 14.0)
    assert not a.front_oncoming


def test_front_far_away_is_clear_but_reported() -> None:
    a = assess(observe([(60.0, 4.0, 6.0)]), W, 2)  # gap 55 m > 47 m
    assert a.findings == {Finding.CLEAR_VIEW}
    assert a.front_index == 0 and a.front_gap == pytest.approx(55.0)


@pytest.mark.parametrize("gap, detected", [(46.9, True), (47.1, False)])
def test_front_threshold_is_time_headway(gap: float, detected: bool) -> None:
    a = assess(observe([(gap + 5.0, 4.0, 6.0)]), W, 2)
    assert a.front_detected is detected
    slower = AssessmentConfig(time_headway=1.0)  # 5 + 14 = 19 m
    assert not assess(observe([(gap + 5.0, 4.0, 6.0)]), W, 2, slower).front_detected


def test_nearest_vehicle_ahead_is_the_front_vehicle_and_behind_is_ignored() -> None:
    obs = observe([(-8.0, 4.0, 6.0), (25.0, 4.0, 7.0), (40.0, 4.0, 5.0)])
    a = assess(obs, W, 2)
    assert a.front_index == 1 and a.front_gap == pytest.approx(20.0)
    behind_only = assess(observe([(-8.0, 4.0, 20.0)]), W, 2)
    assert behind_only.front_index is None and behind_only.findings == {Finding.CLEAR_VIEW}


def test_side_only() -> None:
    for x in (5.0, -8.0, 0.0):
        a = assess(observe([(x, 0.0, 14.0)]), W, 2)
        assert a.findings == {Finding.SIDE_VEHICLE_DETECTED}, x
        assert a.side_indices == (0,) and a.side_lanes == (0,)
        assert a.front_index is None
    # Same speed, outside the static window: not a side vehicle.
    assert assess(observe([(12.0, 0.0, 14.0)]), W, 2).clear_view
    assert assess(observe([(-12.0, 0.0, 14.0)]), W, 2).clear_view
    # A slower vehicle ahead approaches at 8 m/s: window widens to 10 + 2 * 8 = 26 m.
    assert assess(observe([(25.0, 0.0, 6.0)]), W, 2).side_detected
    assert not assess(observe([(27.0, 0.0, 6.0)]), W, 2).side_detected
    # A faster vehicle from behind (closing 6 m/s): rear window 10 + 12 = 22 m.
    assert assess(observe([(-21.0, 0.0, 20.0)]), W, 2).side_detected
    assert not assess(observe([(-23.0, 0.0, 20.0)]), W, 2).side_detected


def test_side_vehicle_must_be_in_an_adjacent_lane() -> None:
    a = assess(observe([(0.0, 0.0, 14.0)], ego_lateral=8.0), W, 3)  # two lanes away
    assert a.clear_view and a.vehicle_lane[0] == 0
    b = assess(observe([(0.0, 8.0, 14.0), (2.0, 0.0, 14.0)], ego_lateral=4.0), W, 3)  # both neighbours
    assert b.side_indices == (0, 1) and b.side_lanes == (2, 0)


def test_front_and_side() -> None:
    a = assess(observe([(3.0, 0.0, 10.0), (30.0, 4.0, 6.0)]), W, 2)
    assert a.findings == {Finding.FRONT_VEHICLE_DETECTED, Finding.SIDE_VEHICLE_DETECTED}
    assert not a.clear_view
    assert a.side_indices == (0,) and a.front_index == 1


def test_oncoming_in_adjacent_lane_uses_closing_speed() -> None:
    # Oncoming at -7 m/s, ego 14 m/s: closing 21 m/s, front window 10 + 42 = 52 m.
    assert assess(observe([(50.0, 0.0, -7.0)]), W, 2).side_detected
    assert not assess(observe([(54.0, 0.0, -7.0)]), W, 2).side_detected
    # Once it has passed it moves away: only the static rear window applies.
    assert assess(observe([(-9.0, 0.0, -7.0)]), W, 2).side_detected
    assert not assess(observe([(-11.0, 0.0, -7.0)]), W, 2).side_detected


def test_oncoming_in_ego_lane_counts_closing_speed_for_following_distance() -> None:
    # Ego in the passing lane 0; d_safe = 5 + 3 * 21 = 68 m for the oncoming car, 47 m for a leader.
    onc = assess(observe([(70.0, 0.0, -7.0)], ego_lateral=0.0), W, 2)  # gap 65
    assert onc.front_detected and onc.front_oncoming
    assert onc.front_closing_speed == pytest.approx(21.0)
    assert onc.following_distance == pytest.approx(68.0)
    same = assess(observe([(70.0, 0.0, 7.0)], ego_lateral=0.0), W, 2)
    assert not same.front_detected and not same.front_oncoming
    assert not assess(observe([(75.0, 0.0, -7.0)], ego_lateral=0.0), W, 2).front_detected  # gap 70
    # a stopped car read slightly backwards (perception noise) is a front vehicle to pass, not oncoming
    stopped = assess(observe([(30.0, 0.0, -0.2)], ego_lateral=0.0), W, 2)
    assert stopped.front_detected and not stopped.front_oncoming


def test_absent_slots_and_off_road_vehicles_are_ignored() -> None:
    n = 4
    rel = np.array([[10.0, 0.0], [2.0, -4.0], [20.0, 0.0], [1.0, 5.0]])
    obs = DecodedObservation(
        rel_position=rel,
        distance=np.hypot(rel[:, 0], rel[:, 1]),
        ego_speed=14.0,
        velocity=np.array([5.0, 5.0, 5.0, 5.0]),
        present=np.array([False, False, False, True]),  # slot 3 sits at y = 9 m: off a 2-lane road
        ego_lateral=4.0,
        ego_heading=0.0,
    )
    a = assess(obs, W, 2)
    assert a.findings == {Finding.CLEAR_VIEW}
    assert a.vehicle_lane.tolist() == [-1] * n
    # The same slots marked present are found.
    found = assess(DecodedObservation(rel, obs.distance, 14.0, obs.velocity, np.ones(n, bool), 4.0, 0.0), W, 2)
    assert found.front_index == 0 and found.side_indices == (1,)
    # The padding FeatureLayout writes for empty slots is ignored too (x = 150, y = 0 rel).
    padded = observe([], ego_lateral=4.0)
    assert np.all(padded.rel_position[:, 1] == 0.0) and assess(padded, W, 2).front_index is None


@pytest.mark.parametrize(
    "lateral, lanes, lane", [(5.9, 3, 1), (6.1, 3, 2), (2.0, 3, 1), (-1.5, 2, 0), (11.0, 2, 1), (0.3, 1, 0)]
)
def test_ego_lane_from_lateral_position(lateral: float, lanes: int, lane: int) -> None:
    assert assess(observe([], ego_lateral=lateral), W, lanes).ego_lane == lane


def test_mid_lane_change_vehicle_in_old_lane_is_side_not_front() -> None:
    # Ego drifting from lane 1 (y = 4) to lane 0: lane index follows the nearest lane centre.
    a = assess(observe([(15.0, 4.0, 6.0)], ego_lateral=2.5), W, 2)
    assert a.ego_lane == 1 and a.front_detected and a.front_index == 0
    b = assess(observe([(15.0, 4.0, 6.0)], ego_lateral=1.5), W, 2)
    assert b.ego_lane == 0 and not b.front_detected and b.front_index is None
    assert b.side_indices == (0,) and b.side_lanes == (1,)  # 15 m < 10 + 2 * 8 m


def _reference_assess(obs: DecodedObservation, w: float, lanes: int, c: AssessmentConfig) -> tuple:
    """Straightforward per-vehicle loop re-implementation of the documented rules."""
    ego_lane = min(max(int(math.floor(obs.ego_lateral / w + 0.5)), 0), lanes - 1)
    vx = obs.ego_speed * math.cos(obs.ego_heading)
    front, best, side = None, math.inf, []
    for i in range(len(obs.present)):
        if not obs.present[i]:
            continue
        lane = int(math.floor((obs.ego_lateral + obs.rel_position[i, 1]) / w + 0.5))
        if not 0 <= lane < lanes:
            continue
        x, v = obs.rel_position[i, 0], obs.velocity[i]
        if lane == ego_lane and 0 < x < best:
            front, best = i, x
        closing = vx - v
        if abs(lane - ego_lane) == 1:
            rear = c.side_window_rear + c.side_time_window * max(-closing, 0)
            ahead = c.side_window_front + c.side_time_window * max(closing, 0)
            if -rear <= x <= ahead:
                side.append(i)
    detected = False
    if front is not None:
        gap = obs.rel_position[front, 0] - c.vehicle_length
        detected = gap < c.standstill_distance + c.time_headway * max(vx, 0.0, vx - obs.velocity[front])
    return front, detected, tuple(side), ego_lane


def test_assessment_matches_loop_reference_on_random_scenes() -> None:
    rng = np.random.default_rng(1)
    for _ in range(300):
        n = int(rng.integers(1, 8))
        lanes = int(rng.integers(1, 4))
        rel = np.column_stack([rng.uniform(-80, 120, n), rng.uniform(-10, 10, n)])
        obs = DecodedObservation(
            rel_position=rel,
            distance=np.hypot(rel[:, 0], rel[:, 1]),
            ego_speed=float(rng.uniform(0, 20)),
            velocity=rng.uniform(-10, 20, n),
            present=rng.random(n) < 0.8,
            ego_lateral=float(rng.uniform(-1, 4 * lanes - 3)),
            ego_heading=float(rng.uniform(-0.2, 0.2)),
        )
        a = assess(obs, W, lanes, CFG)
        front, detected, side, ego_lane = _reference_assess(obs, W, lanes, CFG)
        assert (a.front_index, a.front_detected, a.side_indices, a.ego_lane) == (front, detected, side, ego_lane)
        assert a.clear_view == (not detected and not side)


def test_situation_assessment_component_binds_road() -> None:
    comp = SituationAssessment(lane_width=W, lanes_count=3, config=AssessmentConfig(time_headway=1.0))
    obs = observe([(30.0, 4.0, 6.0)])
    assert comp.assess(obs).findings == {Finding.CLEAR_VIEW}  # 25 m > 5 + 14 m
    assert comp.assess(obs).front_index == 0
    assert assess(obs, W, 3).front_detected  # default 3 s headway: 25 m < 47 m


def test_assessment_bad_inputs() -> None:
    obs = observe([(30.0, 4.0, 6.0)])
    with pytest.raises(TypeError, match="DecodedObservation"):
        assess(np.zeros(33), W, 2)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="lane_width"):
        assess(obs, 0.0, 2)
    with pytest.raises(ValueError, match="lanes_count"):
        assess(obs, W, 0)
    with pytest.raises(ValueError, match="lanes_count"):
        assess(obs, W, 2.0)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="config"):
        assess(obs, W, 2, {"time_headway": 2.0})  # type: ignore[arg-type]
    bad_shape = DecodedObservation(obs.rel_position[:3], obs.distance, 14.0, obs.velocity, obs.present, 4.0, 0.0)
    with pytest.raises(ValueError, match="rel_position"):
        assess(bad_shape, W, 2)
    nan_v = DecodedObservation(obs.rel_position, obs.distance, 14.0, obs.velocity * np.nan, obs.present, 4.0, 0.0)
    with pytest.raises(ValueError, match="velocity"):
        assess(nan_v, W, 2)
    with pytest.raises(ValueError, match="time_headway"):
        AssessmentConfig(time_headway=-1.0)
    with pytest.raises(ValueError, match="vehicle_length"):
        AssessmentConfig(vehicle_length=0.0)
    with pytest.raises(ValueError, match="headway"):
        AssessmentConfig.from_dict({"headway": 2.0})
    assert AssessmentConfig.from_dict({"time_headway": 2.0}).time_headway == 2.0


# ----------------------------------------------------------------------------- Behaviour Specialist
def _assessment(front: bool, side: bool, oncoming: bool = False) -> Assessment:
    findings = set()
    if front:
        findings.add(Finding.FRONT_VEHICLE_DETECTED)
    if side:
        findings.add(Finding.SIDE_VEHICLE_DETECTED)
    findings = findings or {Finding.CLEAR_VIEW}
    return Assessment(
        frozenset(findings), 1, np.array([1]), 0 if front else None, 20.0 if front else math.inf, 8.0, 1.4,
        2.5, oncoming, 47.0, (0,) if side else (), (0,) if side else (),
    )


@pytest.mark.parametrize(
    "front, side, oncoming, feasible, expected",
    [
        (False, False, False, False, Recommendation.FOLLOW_LANE),
        (False, False, False, True, Recommendation.FOLLOW_LANE),
        (False, True, False, False, Recommendation.FOLLOW_LANE),
        (False, True, False, True, Recommendation.FOLLOW_LANE),
        (True, False, False, True, Recommendation.OVERTAKE),
        (True, True, False, True, Recommendation.OVERTAKE),
        (True, False, False, False, Recommendation.SLOW_DOWN),
        (True, True, False, False, Recommendation.SLOW_DOWN),
        (True, False, True, True, Recommendation.SLOW_DOWN),
        (True, True, True, False, Recommendation.SLOW_DOWN),
    ],
)
def test_specialist_truth_table(
    front: bool, side: bool, oncoming: bool, feasible: bool, expected: Recommendation
) -> None:
    a = _assessment(front, side, oncoming)
    assert recommend(a, feasible) is expected
    assert BehaviourSpecialist().recommend(a, np.bool_(feasible)) is expected


def test_specialist_bad_inputs() -> None:
    with pytest.raises(TypeError, match="assessment"):
        recommend({"findings": set()}, True)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="overtake_feasible"):
        recommend(_assessment(True, False), 1)  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- Decision Broker
def test_enum_labels_match_the_paper() -> None:
    assert [f.value for f in Finding] == ["CLEAR-VIEW", "FRONT-VEHICLE-DETECTED", "SIDE-VEHICLE-DETECTED"]
    assert [r.value for r in Recommendation] == ["FOLLOW-LANE", "SLOW-DOWN", "OVERTAKE"]
    assert [s.value for s in SystemState] == ["SYSTEM-RUN", "SYSTEM-STOP"]
    assert [s.value for s in RunState] == ["FOLLOW-LANE", "SLOW-DOWN", "OVERTAKE"]
    assert str(BrokerState.RUN_OVERTAKE) == f"{BrokerState.RUN_OVERTAKE}" == "SYSTEM-RUN/OVERTAKE"
    assert BrokerState.STOP.system is SystemState.SYSTEM_STOP and BrokerState.STOP.run is None
    for rs in RunState:
        leaf = BrokerState(f"SYSTEM-RUN/{rs.value}")
        assert leaf.system is SystemState.SYSTEM_RUN and leaf.run is rs


@pytest.mark.parametrize("key", list(DecisionBroker.TRANSITIONS))
def test_every_transition(key: tuple[BrokerState, Event]) -> None:
    source, event = key
    target = DecisionBroker.TRANSITIONS[key]
    broker = DecisionBroker(initial=source)
    assert broker.step(event) is target
    assert broker.state is target and broker.state == target.value
    assert broker.history[-1] == (source, event, target, True)
    assert broker.step_count == 1 and broker.ignored_count == 0
    assert broker.transition_count == int(source is not target)
    assert broker.steps_in_state == int(source is target)


def test_transition_table_structure() -> None:
    table = DecisionBroker.TRANSITIONS
    recs = [Event(r.value) for r in Recommendation]
    # Every leaf reacts to every recommendation and to an emergency.
    for state, event in itertools.product(BrokerState, recs + [Event.EMERGENCY]):
        assert (state, event) in table
    # SYSTEM-RUN -> SYSTEM-STOP on emergency from every sub-state; only resume leaves SYSTEM-STOP.
    assert all(table[(s, Event.EMERGENCY)] is BrokerState.STOP for s in BrokerState)
    leave_stop = {e for (s, e), t in table.items() if s is BrokerState.STOP and t is not BrokerState.STOP}
    assert leave_stop == {Event.RESUME} and table[(BrokerState.STOP, Event.RESUME)] is BrokerState.RUN_FOLLOW_LANE
    # Hysteresis: OVERTAKE is left only on complete, a safe abort, or an emergency.
    ot = BrokerState.RUN_OVERTAKE
    leave_ot = {e: t for (s, e), t in table.items() if s is ot and t is not ot}
    assert leave_ot == {
        Event.OVERTAKE_COMPLETE: BrokerState.RUN_FOLLOW_LANE,
        Event.ABORT_SAFE: BrokerState.RUN_SLOW_DOWN,
        Event.EMERGENCY: BrokerState.STOP,
    }
    assert table[(ot, Event.ABORT_UNSAFE)] is ot
    # Outside OVERTAKE the specialist's recommendation is the next RUN sub-state.
    for s in (BrokerState.RUN_FOLLOW_LANE, BrokerState.RUN_SLOW_DOWN):
        for e in recs:
            assert table[(s, e)].run is RunState(e.value)
    assert {s for s, _ in table} == set(BrokerState)


UNDEFINED = [k for k in itertools.product(BrokerState, Event) if k not in DecisionBroker.TRANSITIONS]


def test_undefined_pairs_are_the_documented_ones() -> None:
    expected = {
        (s, e)
        for s in (BrokerState.RUN_FOLLOW_LANE, BrokerState.RUN_SLOW_DOWN, BrokerState.STOP)
        for e in (Event.OVERTAKE_COMPLETE, Event.ABORT_SAFE, Event.ABORT_UNSAFE)
    } | {(s, Event.RESUME) for s in BrokerState if s is not BrokerState.STOP}
    assert set(UNDEFINED) == expected


@pytest.mark.parametrize("key", UNDEFINED)
def test_undefined_pair_keeps_state_or_raises_when_strict(key: tuple[BrokerState, Event]) -> None:
    source, event = key
    broker = DecisionBroker(initial=source)
    assert broker.step(event) is source
    assert broker.ignored_count == 1 and broker.transition_count == 0
    assert broker.history[-1] == (source, event, source, False)
    strict = DecisionBroker(initial=source, strict=True)
    with pytest.raises(ValueError, match="no transition"):
        strict.step(event)
    assert strict.state is source


def test_overtake_scenario_with_hysteresis() -> None:
    b = DecisionBroker()
    assert b.state == "SYSTEM-RUN/FOLLOW-LANE"
    assert b.step(Recommendation.SLOW_DOWN) == "SYSTEM-RUN/SLOW-DOWN"
    assert b.step(Recommendation.OVERTAKE) == "SYSTEM-RUN/OVERTAKE"
    for rec in [Recommendation.FOLLOW_LANE, Recommendation.SLOW_DOWN, Recommendation.OVERTAKE] * 3:
        assert b.step(rec) == "SYSTEM-RUN/OVERTAKE"  # not re-decided every cycle
    assert b.steps_in_state == 9
    assert b.step(abort_event(False)) == "SYSTEM-RUN/OVERTAKE"
    assert b.step(abort_event(True)) == "SYSTEM-RUN/SLOW-DOWN"
    assert b.step("OVERTAKE") == "SYSTEM-RUN/OVERTAKE"
    assert b.step("overtake_complete") == "SYSTEM-RUN/FOLLOW-LANE"
    assert b.step(Event.EMERGENCY) == "SYSTEM-STOP"
    assert b.system_state is SystemState.SYSTEM_STOP and b.run_state is None
    assert b.step(Recommendation.OVERTAKE) == "SYSTEM-STOP"
    assert b.step(Event.RESUME) == "SYSTEM-RUN/FOLLOW-LANE"
    assert b.run_state is RunState.FOLLOW_LANE
    assert b.step_count == 18 and b.transition_count == 7 and b.ignored_count == 0
    assert [t.target for t in b.history][-3:] == [BrokerState.STOP, BrokerState.STOP, BrokerState.RUN_FOLLOW_LANE]
    b.reset()
    assert b.step_count == 0 and b.history == () and b.state is BrokerState.RUN_FOLLOW_LANE


def test_history_is_bounded() -> None:
    b = DecisionBroker(history_size=3)
    for _ in range(10):
        b.step(Event.SLOW_DOWN)
    assert len(b.history) == 3 and b.step_count == 10


def test_broker_bad_inputs() -> None:
    with pytest.raises(ValueError, match="unknown broker state"):
        DecisionBroker(initial="SYSTEM-RUN/PARK")
    with pytest.raises(ValueError, match="history_size"):
        DecisionBroker(history_size=-1)
    b = DecisionBroker()
    with pytest.raises(ValueError, match="unknown event"):
        b.step("abort")
    with pytest.raises(TypeError, match="event"):
        b.step(3)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="safe_to_abort"):
        abort_event("yes")  # type: ignore[arg-type]
    assert b.step_count == 0


def test_abort_is_safe_against_braking_simulation() -> None:
    rng = np.random.default_rng(2)
    b, margin, dt = 4.0, 2.0, 1e-3
    for _ in range(100):
        gap, closing = float(rng.uniform(-5, 30)), float(rng.uniform(-3, 12))
        # Brute force: brake at b until the ego is no faster than the other car; track the gap.
        g, dv, g_min = gap, closing, gap
        while dv > 0:
            g -= dv * dt
            dv -= b * dt
            g_min = min(g_min, g)
        analytic = abort_is_safe(gap, closing, max_deceleration=b, min_gap=margin)
        if abs(g_min - margin) > 0.05:
            assert analytic == (g_min >= margin), (gap, closing, g_min)
    vec = abort_is_safe(np.array([30.0, 5.0, -1.0]), np.array([8.0, 8.0, 0.0]), max_deceleration=4.0)
    assert vec.tolist() == [True, False, False]
    with pytest.raises(ValueError, match="max_deceleration"):
        abort_is_safe(10.0, 1.0, max_deceleration=0.0)


def test_pipeline_assess_recommend_broker() -> None:
    broker = DecisionBroker()
    far = observe([(80.0, 4.0, 6.0)])
    near = observe([(30.0, 4.0, 6.0)])
    states = []
    for obs, feasible in [(far, True), (near, False), (near, True), (far, True)]:
        states.append(broker.step(recommend(assess(obs, W, 2), feasible)))
    assert states == [
        BrokerState.RUN_FOLLOW_LANE,
        BrokerState.RUN_SLOW_DOWN,
        BrokerState.RUN_OVERTAKE,
        BrokerState.RUN_OVERTAKE,  # clear view again, but the overtake runs until complete
    ]
