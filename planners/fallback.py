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

__all__ = [
    "braking_trajectory",
    "follow_speed",
    "gap_follow_speed",
    "required_deceleration",
    "stop_action",
]


def braking_trajectory(path_xy: np.ndarray, v0: float, a0: float, deceleration: float, v_end: float) -> TimedTrajectory:
    """SLOW-DOWN fallback: brake along ``path_xy`` (k, 2) at ``deceleration`` from ``v0`` to ``v_end`` (or standstill);
    with ``v_end > v0`` it is the start-up profile instead: accelerate at ``deceleration`` up to ``v_end``."""
    seg = np.hypot(*np.diff(path_xy, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    v_end = max(v_end, 0.0)
    if v_end > v0:
        v = np.sqrt(np.minimum(v0**2 + 2.0 * deceleration * s, v_end**2))
    else:
        v = np.sqrt(np.maximum(v0**2 - 2.0 * deceleration * s, v_end**2))
    stopped = v < 1e-3
    v_mid = 0.5 * (v[1:] + v[:-1])
    dt = np.where(v_mid > 1e-3, seg / np.maximum(v_mid, 1e-3), 0.1)
    t = np.concatenate([[0.0], np.cumsum(dt)])
    a = np.where(np.abs(v - v_end) > 1e-6, np.sign(v_end - v0) * deceleration, 0.0)
    heading = np.unwrap(np.arctan2(*np.diff(path_xy, axis=0).T[::-1]))
    heading = np.concatenate([heading, heading[-1:]])
    keep = ~stopped | (np.arange(len(v)) == np.argmax(stopped))
    return TimedTrajectory(t=t[keep], x=path_xy[keep, 0], y=path_xy[keep, 1], heading=heading[keep],
                           v=v[keep], a=a[keep], yaw_rate=np.zeros(int(keep.sum())))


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
                          max_braking: float) -> float:
    """Braking [m/s^2] for the fallback: the configured rate, or what stops the closing on ``leader`` in time.

    The leader is the nearest vehicle ahead in the ego's lane or in the lane the fallback path
    steers to: after an aborted overtake (e.g. oncoming traffic, section II-B 3) the ego must drop
    back behind the overtaken vehicle before its path re-enters that lane. At most ``max_braking``
    (the action bound).
    """
    decel = config.extensions.fallback_deceleration
    if leader is not None:
        closing = scene.ego_speed - scene.velocity[leader, 0]
        room = scene.position[leader, 0] - semi_axes[0] - 1.0
        if closing > 0.0:
            decel = max(decel, closing**2 / (2.0 * max(room, 0.5)))
    return float(min(decel, max_braking))


def stop_action(scene: Scene, y_target: float, tracker: TrackerConfig) -> np.ndarray:
    """SYSTEM-STOP: brake hard to standstill, steering towards the lane centre ``y_target``."""
    lo, _ = tracker.acceleration_bounds
    steer_lo, steer_hi = tracker.steering_bounds
    y_err = scene.ego_lateral - y_target
    steer = float(np.clip(-0.1 * y_err - 1.0 * scene.ego_heading, steer_lo, steer_hi))
    return np.array([lo if scene.ego_speed > 0.0 else 0.0, steer])
