"""The situation rules: what this implementation adds to the paper's method, one named pure
function per situation, each switchable from :class:`planners.config.RulesConfig`
(``PaperPlanner(env, rules="paper")`` runs the paper's method without any of them).

Each rule is written as a sequence of named questions (after highway-env's ``mobil()``) over a
:class:`planners.scene.Scene`; the planner consults a rule only where its switch is on and uses
the paper's answer (stated in each docstring as "Off:") otherwise. The case histories that led
to each rule are in ``docs/planner-case-histories.md``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from planners.behaviour import Assessment, lane_index
from planners.config import PlannerConfig
from planners.evaluation import CandidateEvaluation
from planners.fallback import gap_follow_speed
from planners.geometry import LANE_WIDTH, VEHICLE_LENGTH
from planners.primitives import CandidateSet, prompt_lane_keeping
from planners.scene import Scene
from planners.screening import candidate_scales
from planners.trajectory import EgoState

__all__ = [
    "completing_is_sooner",
    "creep_start",
    "drop_back_speed",
    "escape_lane",
    "fallback_lane",
    "fallback_target",
    "follower_speed",
    "held_behind",
    "hold_lane",
    "pass_speed",
    "platoon_end",
    "return_time",
    "side_switch",
    "start_blocked",
]


def platoon_end(scene: Scene, first: int, in_lane: np.ndarray, config: PlannerConfig) -> int:
    """Rule ``platoon_end``. Situation: the home-lane gap after the vehicle to pass is too short to
    return into (the ego would have to brake below the passed vehicle's speed and be run into from
    behind), so the next vehicle is passed too. Returns the last vehicle of the home-lane platoon
    (``in_lane``, (n,)) that starts at ``first``. Off: ``first`` alone is passed.

    A return gap must hold ``pass_margin`` ahead of the vehicle just passed plus the SLOW-DOWN
    follow distance (``s0 + follow_time_headway * v``) behind the next one; when that next one is
    slower the gap closes, and it must still hold when the ego can be back in it
    (:func:`return_time`: the rest of the pass plus a lane change, at most ``slot_horizon``; an
    infinite horizon: no closing gap is a return gap).
    """
    ext = config.extensions
    pos, vel = scene.position, scene.velocity
    last = first
    while True:
        # Is there a next vehicle ahead of the last one in the home lane?
        nxt = in_lane & (pos[:, 0] > pos[last, 0])
        if not nxt.any():
            return last
        k = int(np.argmin(np.where(nxt, pos[:, 0], np.inf)))
        # How long a gap does the ego need there: the pass margin plus the follow distance to it?
        slot = (VEHICLE_LENGTH + ext.pass_margin + config.assessment.standstill_distance
                + ext.follow_time_headway * max(vel[k, 0], 0.0))
        # How much does the gap close (the next one slower) until the ego is back in it?
        closing = max(vel[last, 0] - vel[k, 0], 0.0)
        shrink = closing * return_time(scene, last, config) if closing > 0.0 else 0.0
        # Does the ego still fit in it? Then it returns there.
        if pos[k, 0] - pos[last, 0] - VEHICLE_LENGTH - shrink >= slot + VEHICLE_LENGTH:
            return last
        last = k


def return_time(scene: Scene, last: int, config: PlannerConfig) -> float:
    """Time [s] until the ego could be back in the home lane ahead of vehicle ``last``: passing it by
    ``pass_margin`` at the ego's speed (at least 1 m/s, also in the relative speed; none left once
    passed) plus the longest lane change at that speed; at most ``slot_horizon`` (also when the ego
    is not faster than ``last``)."""
    ext = config.extensions
    v_ego = max(scene.ego_speed, 1.0)
    ahead = float(scene.position[last, 0]) + VEHICLE_LENGTH + ext.pass_margin  # still to gain on it [m]
    gain = v_ego - float(scene.velocity[last, 0])
    if ahead > 0.0 and gain <= 0.0:
        return ext.slot_horizon
    t_pass = ahead / gain if ahead > 0.0 else 0.0
    return min(t_pass + config.primitives.lane_change_length_range[1] / v_ego, ext.slot_horizon)


def fallback_lane(scene: Scene, home_lane: int | None, config: PlannerConfig) -> float:
    """Rule ``fallback_lane``. Situation: the SLOW-DOWN fallback (or SYSTEM-STOP) after an aborted
    or blocked manoeuvre, possibly part-way between lanes or two lanes from home. Returns the lane
    centre [m] it steers to: one lane from the ego's towards the home lane (never across a lane it
    has not checked), or the ego's own lane while a vehicle is alongside in that next lane (it
    brakes behind it first); part-way into a lane with a vehicle alongside there, back to the lane
    it came from unless a vehicle is alongside there as well. Never held in (or back to) a lane with
    oncoming traffic ahead (a two-way road): there it steers on towards home, behind the vehicle
    alongside when that vehicle is ahead of the ego's front bumper (the fallback brakes for it as
    its leader). Off: the home lane's centre (the ego's own lane before a home lane is known).
    """
    margin = config.extensions.pass_margin
    here = scene.ego_lane
    home = here if home_lane is None else home_lane

    def oncoming_ahead(lane: int) -> bool:
        lane_traffic = scene.in_lane(LANE_WIDTH * lane) & scene.oncoming
        return bool((lane_traffic & (scene.position[:, 0] > -VEHICLE_LENGTH)).any())

    # Which lane is next towards home, and is a vehicle alongside there?
    target = here + int(np.sign(home - here))
    if target != here and scene.alongside(target, margin).any():
        beside = scene.alongside(target, margin)
        merge_behind = oncoming_ahead(here) and float(scene.position[beside, 0].min()) > VEHICLE_LENGTH + 0.5
        target = target if merge_behind else here
    # Is the ego part-way into its lane, from a lane where nobody is alongside?
    offset = scene.ego_lateral - LANE_WIDTH * here
    came_from = here + int(np.sign(offset))
    part_way = abs(offset) > 0.5 and scene.on_road(came_from)
    if (
        target == here
        and part_way
        and scene.alongside(here, margin).any()
        and not scene.alongside(came_from, margin).any()
        and not oncoming_ahead(came_from)
    ):
        target = came_from
    return LANE_WIDTH * float(target)


def fallback_target(scene: Scene, home_lane: int | None, config: PlannerConfig) -> float:
    """Lane centre [m] the SLOW-DOWN fallback and SYSTEM-STOP steer to: rule ``fallback_lane`` where it
    is on, else the home lane (the ego's own lane before a home lane is known)."""
    if config.rules.fallback_lane:
        return fallback_lane(scene, home_lane, config)
    return scene.lane_y(scene.ego_lane if home_lane is None else home_lane)


ESCAPE_OFFSET = 1.0
"""[m] rule ``escape_lane`` acts once the ego's centre is this far out of the fallback's lane centre."""
ESCAPE_TIME_GAP = 3.0
"""[s] rule ``escape_lane``: a vehicle behind in the lane to escape into may not close on the ego within this."""


def escape_lane(scene: Scene, y_target: float, config: PlannerConfig) -> list[float]:
    """Rule ``escape_lane``. Situation: the SLOW-DOWN fallback steering to the lane centred at
    ``y_target`` would need a brake beyond comfort behind a slower car there (e.g. at a start close
    behind a slow car, or a pass started and aborted while a slightly faster car drives ahead in the
    passing lane), and an adjacent lane of the same direction is free. Returns the centres [m] of
    the adjacent lanes to brake into instead: the one the ego is moving into when it is part-way
    out of the fallback's lane (``ESCAPE_OFFSET``), else both neighbours, the one with more room
    ahead first; a lane only when nobody is alongside there, no oncoming vehicle is ahead in it and
    no vehicle behind in it would close on the ego within ``ESCAPE_TIME_GAP``. The planner brakes
    along one instead only if that brake is comfortable and meets nobody ahead
    (``PaperPlanner._slow_down``). Off: none (the fallback lane is kept).
    """
    # Which lanes could the ego escape into: the one it is moving into, or either neighbour?
    offset = scene.ego_lateral - y_target
    home = int(lane_index(y_target, LANE_WIDTH))
    lanes = [home + int(np.sign(offset))] if abs(offset) >= ESCAPE_OFFSET else [home - 1, home + 1]
    x, vx = scene.position[:, 0], scene.velocity[:, 0]

    def room(lane: int) -> float:
        leader = scene.nearest_ahead(scene.in_lane(scene.lane_y(lane)))
        return math.inf if leader is None else float(x[leader])

    # Is the lane free: nobody alongside, no oncoming vehicle ahead, nobody closing from behind?
    def free(lane: int) -> bool:
        there = scene.in_lane(scene.lane_y(lane))
        oncoming = there & scene.oncoming & (x > -VEHICLE_LENGTH)
        closing = there & ~scene.oncoming & (x < 0.0) & (vx - scene.ego_speed > 0.0) & (
            -x < ESCAPE_TIME_GAP * (vx - scene.ego_speed) + VEHICLE_LENGTH)
        return not (scene.alongside(lane, config.extensions.pass_margin).any() or oncoming.any() or closing.any())

    ok = [lane for lane in lanes if scene.on_road(lane) and free(lane)]
    return [scene.lane_y(lane) for lane in sorted(ok, key=lambda lane: -room(lane))]


def hold_lane(
    scene: Scene,
    home_lane: int,
    ego: EgoState,
    s_return: float,
    nominal_speed: float,
    semi_axes: np.ndarray,
    config: PlannerConfig,
) -> tuple[CandidateSet, np.ndarray, np.ndarray] | None:
    """Rule ``hold_lane``. Situation: a passed overtake whose return to the home lane (s_res
    ``s_return``) is held below ``overtake_min_scale`` while it must cross a lane (a pass two lanes
    over) or a vehicle is alongside in the next lane towards home. Matching the speed of a car in
    the lane to cross would hold the ego beside it; driving on in its own lane lets it pass that
    car and return behind it at a later replan. Returns the lane keeping in the ego's own lane as
    a one-candidate family, its s_res (eqs. 2-5, at most 1) and searched indices when its s_res
    beats the return's by 0.1, else None. Off: None (the return is driven at its s_res).
    """
    lane = scene.ego_lane
    here = LANE_WIDTH * lane
    # Is the ego out of the home lane, with a lane to cross or the next lane towards home blocked?
    crossing = abs(lane - home_lane) >= 2
    if lane == home_lane or not (crossing or fallback_lane(scene, home_lane, config) == here):
        return None
    # Is driving on in its own lane clearly freer than the return?
    hold = prompt_lane_keeping(ego, here, config.primitives)
    s_hold = np.minimum(candidate_scales(hold, scene.position, scene.velocity, semi_axes, nominal_speed, config), 1.0)
    return None if not s_hold[0] >= s_return + 0.1 else (hold, s_hold, np.zeros(1, dtype=int))


def start_blocked(scene: Scene, pass_lane: int | None, config: PlannerConfig) -> bool:
    """Rule ``start_blocked``. Situation: an overtake towards ``pass_lane`` is feasible but a vehicle
    is alongside in a lane the ego would enter (up to and including the passing lane) and the ego
    is not ``min_passing_speed_gain`` faster than it. Such a start is feasible only along a
    profile that out-accelerates that car before the path crosses its lane; a replan later (the
    ego slower than planned) finds it infeasible and aborts, and the alternation drifts the ego
    towards that car. Returns whether the start must wait. Off: False.
    """
    if pass_lane is None:
        return False
    ext = config.extensions
    here = scene.ego_lane
    # Which lanes would the ego enter on the way to the passing lane?
    step = int(np.sign(pass_lane - here))
    entered = range(here + step, pass_lane + step, step) if step else ()
    # Is a vehicle alongside in one of them that the ego is not clearly faster than?
    not_slower = scene.velocity[:, 0] > scene.ego_speed - ext.min_passing_speed_gain
    return any(bool((scene.alongside(lane, ext.pass_margin) & not_slower).any()) for lane in entered)


def pass_speed(ev: CandidateEvaluation | None) -> float:
    """Speed [m/s] the best feasible overtaking candidate of ``ev`` is driven at (s_res x nominal speed)."""
    if ev is None or ev.best_overtake is None:
        return 0.0
    return float(ev.s_res[ev.best_overtake] * ev.nominal_speed)


def side_switch(
    current: CandidateEvaluation | None,
    home_lane: int,
    pass_lane: int,
    evaluate: Callable[[list[int]], CandidateEvaluation | None],
    config: PlannerConfig,
) -> CandidateEvaluation | None:
    """Rule ``side_switch``. Situation: a running pass crawls behind a car in its passing lane while a
    lane further out on the same side is free. Returns the evaluation to use: ``current`` (the
    running pass's side), or the best of the other lanes on that side (``evaluate(lanes)``) when the
    pass is driven more than ``side_switch_gain`` below cruise speed and such a lane is feasible that
    much faster. Never across the home lane and the vehicle being passed. Off: ``current``.
    """
    gain = config.extensions.side_switch_gain
    # Is the running pass feasible and slower than cruise by more than the gain?
    if current is None or not current.feasible or pass_speed(current) >= config.desired_speed - gain:
        return current
    # Which other lanes lie on the same side of the home lane?
    side = int(np.sign(pass_lane - home_lane))
    others = [home_lane + side * k for k in (1, 2) if home_lane + side * k != pass_lane]
    # Is a pass there feasible and that much faster?
    alt = evaluate(others)
    faster = alt is not None and alt.feasible and pass_speed(alt) >= pass_speed(current) + gain
    return alt if faster else current


def creep_start(ego_speed: float, v0: float, v_target: float, config: PlannerConfig) -> bool:
    """Rule ``creep``. Situation: a start-up from low speed (below ``creep_speed``, to a target more
    than 0.5 m/s above the start speed ``v0``). Near standstill ``udot = exp(Q(u))`` (eq. 6) cannot
    fit, and up to a few m/s the large log-speed rise lets the SCP's smoothness tie-breaker
    outweigh eq. (11) (the ego creeps far below its target for seconds); the candidate is then
    driven with a constant-acceleration profile (:func:`planners.fallback.braking_trajectory`).
    Returns whether to. Off: False (always the SCP time scaling).
    """
    return v_target > v0 + 0.5 and ego_speed < config.extensions.creep_speed


def drop_back_speed(scene: Scene, front: int | None, config: PlannerConfig) -> float:
    """Rule ``drop_back``. Situation: a running pass with no feasible overtaking candidate left before
    it has passed its vehicle ``front`` (e.g. oncoming traffic on a two-way road): the lane keeping
    that merges back is driven at the VO's speed, which settles at the overtaken vehicle's own
    speed once the ego is beside or just behind it, so the ego stays half in the passing lane for
    as long as the vehicle stays there. Returns a speed cap [m/s]: ``front``'s speed plus the error
    of the bumper gap along the road (negative while alongside) to ``pass_margin`` over
    ``follow_relaxation``, never negative: the ego drops back until it has a merging gap behind it
    (not the SLOW-DOWN follow distance: crawling makes the merge, whose lateral progress is along
    the path, too slow). No cap either when the ego would complete the pass sooner at its present
    speed than it could drop back at ``comfort_deceleration`` (:func:`completing_is_sooner`:
    alongside it and still closing fast, braking keeps the ego in the passing lane longest).
    Off: infinite (no cap)."""
    if front is None or not config.rules.drop_back:
        return float("inf")
    ext = config.extensions
    x, v = float(scene.position[front, 0]), float(scene.velocity[front, 0])
    if completing_is_sooner(x, scene.ego_speed - v, ext.pass_margin, ext.comfort_deceleration):
        return float("inf")
    return max(v + (x - VEHICLE_LENGTH - ext.pass_margin) / ext.follow_relaxation, 0.0)


def completing_is_sooner(x: float, closing: float, margin: float, deceleration: float) -> bool:
    """Whether a pass of a vehicle ``x`` [m] ahead (centre to centre; negative: behind), closed on at
    ``closing`` [m/s], ends sooner ahead of it than behind it: the ego is ``L + margin`` ahead
    after ``(x + L + margin) / closing`` at constant speed, and ``L + margin`` behind, braking at
    ``deceleration`` [m/s^2] relative to it, at the positive root of ``d t^2 / 2 - closing t -
    (L + margin - x) = 0``. False unless the ego is beside it (centres less than ``L`` apart along
    the road; behind it, the ego only has to follow) and closing on it."""
    if not -VEHICLE_LENGTH < x < VEHICLE_LENGTH or closing <= 0.0:
        return False
    lose = VEHICLE_LENGTH + margin - x  # [m] the ego must fall back this much to be behind
    t_complete = (x + VEHICLE_LENGTH + margin) / closing
    t_drop = (closing + math.sqrt(closing**2 + 2.0 * deceleration * lose)) / deceleration
    return t_complete < t_drop


def follower_speed(scene: Scene, lanes: np.ndarray, leader: int | None, config: PlannerConfig) -> float:
    """Rule ``follower_speed``. Situation: the SLOW-DOWN fallback with a vehicle close behind (within
    30 m) in the lanes it drives through (``lanes``, (n,)); constant-velocity traffic cannot brake,
    so an ego slower than that vehicle is run into from behind. Returns the fallback's least speed:
    that vehicle's speed, but never faster than the nearest vehicle ahead in those lanes
    (``leader``) allows (its speed, or more while the gap to it is longer than the follow distance,
    :func:`planners.fallback.gap_follow_speed`): a squeeze between the two is not resolved by
    ramming the front one, and an oncoming leader allows nothing. Off: 0 (brake as far as needed).
    """
    pos, vel = scene.position, scene.velocity
    # Is a vehicle close behind in the lanes the fallback drives through?
    behind = lanes & (pos[:, 0] < 0.0) & (pos[:, 0] > -30.0)
    if not behind.any():
        return 0.0
    v_min = float(vel[behind, 0].max())
    # How fast does the vehicle ahead let the ego go?
    if leader is not None:
        v_leader = float(vel[leader, 0])
        gap = float(pos[leader, 0]) - VEHICLE_LENGTH
        room = 0.0 if scene.oncoming[leader] else gap_follow_speed(gap, v_leader, config)
        v_min = min(v_min, max(v_leader, room, 0.0))  # an oncoming leader allows nothing
    return float(v_min)


def held_behind(scene: Scene, assessment: Assessment, config: PlannerConfig) -> bool:
    """Rule ``held_behind``. Situation: following a slower vehicle below cruise speed, the lane
    keeping's velocity obstacle holds the ego at that vehicle's speed a little beyond the following
    distance of the ego's own (low) speed, ``s0 + T v``: the Situation Assessment never detects the
    front vehicle, no overtake is ever considered and the ego follows to the end of the episode.
    Returns whether the front vehicle, same-direction and slower than cruise, is within the
    following distance at cruise speed, ``s0 + T v_desired`` (where the ego at cruise would detect
    it). Off: the paper's detection, ``s0 + T v`` alone.
    """
    front = assessment.front_index
    if front is None or assessment.front_detected or assessment.front_oncoming:
        return False
    slower = float(scene.velocity[front, 0]) < config.desired_speed
    return slower and assessment.front_gap < config.assessment.following_distance(config.desired_speed)
