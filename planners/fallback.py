"""Stage 6, fallback (II-B 2 SLOW-DOWN and the SYSTEM-STOP state of Fig. 3) as one component:
the braking profile along a prompt lane keeping when no plan is admissible, the SLOW-DOWN
follow speed, the constant-acceleration start-up profile (creep), and SYSTEM-STOP's hard brake.

The planner decides *where* the fallback steers and the least speed it keeps (the situation
rules ``fallback_lane`` and ``follower_speed`` of :mod:`planners.rules`); this module builds
the profile from those. Nothing here raises inside an episode for a valid Scene.
"""

from __future__ import annotations

import math

import numpy as np

from planners.config import PlannerConfig
from planners.scene import Scene
from planners.tracker import TrackerConfig
from planners.trajectory import TimedTrajectory
from planners.verification import oriented_plan_conflict

PROFILE_STEP = 0.05
"""[s] time step of the jerk-limited speed profiles (:func:`speed_profile`): half a control period."""
FALLBACK_CHECK_HORIZON = 8.0
"""[s] how far ahead :func:`slow_down_profile` checks a braking profile against the vehicles ahead (the
profile is recomputed every replan; a stopped profile would otherwise last for ever)."""
EMERGENCY_HORIZON = 3.0
"""[s] :func:`slow_down_profile` brakes beyond comfort only when its comfortable profile meets a vehicle
within this: "imminent". A later conflict is left to the next replans, which brake for it from the
jerk-limited ramp already begun (the profile is recomputed every replan)."""
PROFILE_HORIZON = 60.0
"""[s] longest jerk-limited profile (a stop from 40 m/s at 1 m/s^2 takes 40 s)."""

__all__ = [
    "PROFILE_STEP",
    "braking_conflict",
    "braking_trajectory",
    "follow_speed",
    "gap_follow_speed",
    "required_deceleration",
    "slow_down_profile",
    "speed_profile",
    "stop_action",
]


def speed_profile(v0: float, a0: float, acceleration: float, v_end: float, jerk: float, length: float,
                  dt: float = PROFILE_STEP) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Jerk-limited speed change from ``(v0, a0)`` to ``v_end`` (a brake, or a start-up when ``v_end > v0``)
    with ``|a| <= acceleration`` and ``|da/dt| <= jerk``, over at most ``length`` [m] of path.

    The acceleration aims at ``-+acceleration`` but never beyond the envelope ``-+sqrt(2 jerk |v - v_end|)``,
    along which it reaches 0 exactly at ``v_end`` while changing at the rate ``jerk`` (``d/dt sqrt(2 J
    (v - v_e)) = J``), and it moves towards its aim by at most ``jerk * dt`` per step; the state is
    integrated exactly for the piecewise-constant jerk. Returns (t, s, v, a) sampled every ``dt``
    until the speed settles at ``v_end`` (or standstill) or the path ends.
    """
    sign = 1.0 if v_end > v0 else -1.0
    t, s, v, a = 0.0, 0.0, float(v0), float(a0)
    out = [(t, s, v, a)]
    step = jerk * dt
    for _ in range(int(PROFILE_HORIZON / dt)):
        gap = sign * (v_end - v)
        if gap <= 0.5 * step * dt and abs(a) <= step:  # settled (or overshot): the last step takes a to 0
            out.append((t + dt, s + v * dt + a * dt**2 / 3.0, v + 0.5 * a * dt, 0.0))
            break
        # the envelope one step ahead, so that a rides it instead of lagging a step behind
        ahead = max(sign * (v_end - v - a * dt), 0.0)
        aim = sign * min(acceleration, math.sqrt(2.0 * jerk * ahead))
        j = min(max(aim - a, -step), step) / dt
        v_next = v + a * dt + 0.5 * j * dt**2
        if v_next <= 0.0:  # standstill within this step: stop there
            out.append((t + dt, s + max(v, 0.0) * dt / 2.0, 0.0, 0.0))
            break
        s += v * dt + 0.5 * a * dt**2 + j * dt**3 / 6.0
        t, v, a = t + dt, v_next, a + j * dt
        out.append((t, s, v, a))
        if s >= length:
            break
    arr = np.array(out)
    return arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3]


def braking_trajectory(path_xy: np.ndarray, v0: float, a0: float, deceleration: float, v_end: float,
                       jerk: float | None = None) -> TimedTrajectory:
    """SLOW-DOWN fallback: brake along ``path_xy`` (k, 2) at ``deceleration`` from ``v0`` to ``v_end`` (or standstill);
    with ``v_end > v0`` it is the start-up profile instead: accelerate at ``deceleration`` up to ``v_end``.

    ``jerk`` [m/s^3]: the acceleration changes at most this fast, from ``a0`` on and back to 0 at ``v_end``
    (:func:`speed_profile`); None: the acceleration steps to ``deceleration`` at once and back to 0 at
    ``v_end`` (an emergency brake)."""
    seg = np.hypot(*np.diff(path_xy, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    v_end = max(v_end, 0.0)
    heading = np.unwrap(np.arctan2(*np.diff(path_xy, axis=0).T[::-1]))
    heading = np.concatenate([heading, heading[-1:]])
    if jerk is not None:
        return _jerk_limited_trajectory(path_xy, s, heading, v0, a0, deceleration, v_end, jerk)
    if v_end > v0:
        v = np.sqrt(np.minimum(v0**2 + 2.0 * deceleration * s, v_end**2))
    else:
        v = np.sqrt(np.maximum(v0**2 - 2.0 * deceleration * s, v_end**2))
    stopped = v < 1e-3
    v_mid = 0.5 * (v[1:] + v[:-1])
    dt = np.where(v_mid > 1e-3, seg / np.maximum(v_mid, 1e-3), 0.1)
    t = np.concatenate([[0.0], np.cumsum(dt)])
    a = np.where(np.abs(v - v_end) > 1e-6, np.sign(v_end - v0) * deceleration, 0.0)
    keep = ~stopped | (np.arange(len(v)) == np.argmax(stopped))
    return TimedTrajectory(t=t[keep], x=path_xy[keep, 0], y=path_xy[keep, 1], heading=heading[keep],
                           v=v[keep], a=a[keep], yaw_rate=np.zeros(int(keep.sum())))


def _jerk_limited_trajectory(path_xy: np.ndarray, s_path: np.ndarray, heading: np.ndarray, v0: float, a0: float,
                             acceleration: float, v_end: float, jerk: float) -> TimedTrajectory:
    """:func:`speed_profile` along the path, then the rest of the path at ``v_end`` (if moving)."""
    t, s, v, a = speed_profile(v0, a0, acceleration, v_end, jerk, float(s_path[-1]))
    if v[-1] > 1e-3 and s[-1] < s_path[-1] - 1e-6:  # cruise on at the settled speed to the path end
        rest = s_path[s_path > s[-1] + 1e-6]
        t = np.concatenate([t, t[-1] + (rest - s[-1]) / v[-1]])
        s, v, a = np.concatenate([s, rest]), np.concatenate([v, np.full(len(rest), v[-1])]), np.concatenate(
            [a, np.zeros(len(rest))])
    s = np.minimum(s, s_path[-1])
    keep = np.concatenate([[True], np.diff(s) > 1e-9]) if v[-1] <= 1e-3 else np.ones(len(s), dtype=bool)
    keep[-1] = True
    t, s, v, a = t[keep], s[keep], v[keep], a[keep]
    psi = np.interp(s, s_path, heading)
    yaw_rate = np.gradient(psi, t) if len(t) > 1 else np.zeros(len(t))
    return TimedTrajectory(t=t, x=np.interp(s, s_path, path_xy[:, 0]), y=np.interp(s, s_path, path_xy[:, 1]),
                           heading=psi, v=v, a=a, yaw_rate=yaw_rate)


def gap_follow_speed(gap: float, v_front: float, config: PlannerConfig) -> float:
    """Speed [m/s] that follows a vehicle at bumper gap ``gap`` [m]: ``v_front`` plus the gap error
    to ``s0 + follow_time_headway * v_front`` over ``follow_relaxation``, never negative."""
    ext = config.extensions
    v_front = max(v_front, 0.0)
    target = config.assessment.standstill_distance + ext.follow_time_headway * v_front
    return max(v_front + (gap - target) / ext.follow_relaxation, 0.0)


def follow_speed(front_index: int | None, front_oncoming: bool, front_gap: float, slot_speed: np.ndarray,
                 config: PlannerConfig) -> float:
    """SLOW-DOWN's speed cap [m/s] (II-B 2, "follow the front vehicle"): :func:`gap_follow_speed` of
    the Situation Assessment's front vehicle (slot ``front_index`` of ``slot_speed``). The VO alone
    would let the ego close in to its ellipse, too close to pull out and overtake later; this gap
    lies inside the assessment's detection distance (time headway 3 s), so the front vehicle stays
    detected. Infinite without a same-direction front vehicle."""
    if front_index is None or front_oncoming:
        return math.inf
    return gap_follow_speed(front_gap, float(slot_speed[front_index]), config)


def required_deceleration(scene: Scene, leader: int | None, semi_axes: np.ndarray, config: PlannerConfig,
                          max_braking: float, jerk: float | None = None, a0: float = 0.0) -> float:
    """Braking [m/s^2] for the fallback: the configured rate, or what stops the closing on ``leader`` in time.

    The leader is the nearest vehicle ahead in the ego's lane or in the lane the fallback path
    steers to: after an aborted overtake (e.g. oncoming traffic, section II-B 3) the ego must drop
    back behind the overtaken vehicle before its path re-enters that lane. With closing speed
    ``c`` over the room ``d`` (to ``semi_axes[0] + 1`` m behind the leader's centre) the rate is
    ``c^2 / (2 d)``. Braking that ramps up at ``jerk`` from the current braking ``b0 = max(-a0, 0)``
    reaches the rate ``D`` after ``(D - b0) / jerk`` s and loses about ``c (D - b0) / (2 jerk)`` of
    the room, so it needs the smallest root of ``c D^2 - (c b0 + 2 d jerk) D + c^2 jerk = 0``
    (``max_braking`` when there is none). At most ``max_braking`` (the action bound).
    """
    decel = config.extensions.fallback_deceleration
    if leader is not None:
        closing = scene.ego_speed - scene.velocity[leader, 0]
        room = max(scene.position[leader, 0] - semi_axes[0] - 1.0, 0.5)
        if closing > 0.0:
            if jerk is None:
                need = closing**2 / (2.0 * room)
            else:
                b = closing * max(-a0, 0.0) + 2.0 * room * jerk
                disc = b * b - 4.0 * closing**3 * jerk
                need = (b - math.sqrt(disc)) / (2.0 * closing) if disc >= 0.0 else max_braking
            decel = max(decel, need)
    return float(min(decel, max_braking))


def slow_down_profile(path_xy: np.ndarray, scene: Scene, leader: int | None, v0: float, a0: float, v_end: float,
                      semi_axes: np.ndarray, position_sigma: float, config: PlannerConfig, max_braking: float
                      ) -> tuple[TimedTrajectory, bool]:
    """The SLOW-DOWN braking profile along ``path_xy`` and whether it is an emergency brake.

    Comfortable first: jerk-limited (``fallback_jerk``) at the rate the leader needs
    (:func:`required_deceleration`), at most ``comfort_deceleration``. Braking beyond comfort only
    when a collision is otherwise imminent: when that profile meets a same-direction vehicle ahead
    (the constant-velocity prediction, oriented footprints inflated by ``k_sigma`` x
    ``position_sigma``, :func:`planners.verification.oriented_plan_conflict`) and braking at once at
    the rate that stops the closing (up to ``max_braking``) meets it later or not at all; that
    profile is then the emergency brake (True). With ``fallback_jerk`` None the brake is at once, at
    the rate the leader needs (up to ``max_braking``), an emergency when beyond comfort."""
    ext = config.extensions
    jerk = ext.fallback_jerk
    need = required_deceleration(scene, leader, semi_axes, config, max_braking, jerk, a0)
    if jerk is None:
        return braking_trajectory(path_xy, v0, a0, need, v_end), need > ext.comfort_deceleration
    comfortable = braking_trajectory(path_xy, v0, a0, min(need, ext.comfort_deceleration), v_end, jerk)
    t_soft = braking_conflict(comfortable, scene, position_sigma, config)
    if not t_soft < EMERGENCY_HORIZON:  # no conflict, or one the next replans brake for comfortably
        return comfortable, False
    hard = braking_trajectory(path_xy, v0, a0, required_deceleration(scene, leader, semi_axes, config, max_braking),
                              v_end)
    return (hard, True) if braking_conflict(hard, scene, position_sigma, config) > t_soft else (comfortable, False)


def braking_conflict(traj: TimedTrajectory, scene: Scene, position_sigma: float, config: PlannerConfig) -> float:
    """Time [s] at which the braking profile ``traj`` first meets a same-direction vehicle ahead within
    ``FALLBACK_CHECK_HORIZON`` (constant-velocity prediction, oriented footprints inflated by
    ``k_sigma`` x ``position_sigma``, :func:`planners.verification.oriented_plan_conflict`); inf if never."""
    ahead = (scene.position[:, 0] > 0.0) & ~scene.oncoming
    if not ahead.any():
        return math.inf
    hit = oriented_plan_conflict(traj.head(FALLBACK_CHECK_HORIZON), scene.position[ahead], scene.velocity[ahead],
                                 position_sigma=position_sigma, k_sigma=config.vo.k_sigma)
    return math.inf if hit is None else hit[1]


def stop_action(scene: Scene, y_target: float, tracker: TrackerConfig) -> np.ndarray:
    """SYSTEM-STOP: brake hard to standstill, steering towards the lane centre ``y_target``."""
    lo, _ = tracker.acceleration_bounds
    steer_lo, steer_hi = tracker.steering_bounds
    y_err = scene.ego_lateral - y_target
    steer = float(np.clip(-0.1 * y_err - 1.0 * scene.ego_heading, steer_lo, steer_hi))
    return np.array([lo if scene.ego_speed > 0.0 else 0.0, steer])
