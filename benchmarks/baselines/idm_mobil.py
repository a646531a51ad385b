"""``idm-mobil``: highway-env's ``IDMVehicle`` longitudinal (IDM, Treiber et al. 2000) and lateral
(MOBIL, Kesting et al. 2007) decisions with its exact parameters, plus two additions documented at
:class:`IDMMobilPolicy`: a keep-home-lane bias (MOBIL's asymmetric rule) and an oncoming-traffic
time-gap check."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from highway_env.vehicle.behavior import IDMVehicle

from benchmarks.baselines.common import (
    VEHICLE_LENGTH,
    DrivingContext,
    LaneKeepingGains,
    Scene,
    checked_context,
    lane_keeping_steering,
    single_observation,
)

__all__ = [
    "IDMMobilConfig",
    "IDMMobilPolicy",
    "IDMParameters",
    "idm_acceleration",
    "idm_desired_gap",
    "lane_neighbours",
    "mobil_decision",
    "oncoming_clear",
]


@dataclass(frozen=True)
class IDMParameters:
    """highway-env ``IDMVehicle`` parameters, read from the class (IDM and MOBIL)."""

    acc_max: float = IDMVehicle.ACC_MAX
    comfort_acc_max: float = IDMVehicle.COMFORT_ACC_MAX
    comfort_acc_min: float = IDMVehicle.COMFORT_ACC_MIN
    distance_wanted: float = IDMVehicle.DISTANCE_WANTED  # centre-to-centre jam distance (includes LENGTH)
    time_wanted: float = IDMVehicle.TIME_WANTED
    delta: float = IDMVehicle.DELTA
    politeness: float = IDMVehicle.POLITENESS
    lane_change_min_acc_gain: float = IDMVehicle.LANE_CHANGE_MIN_ACC_GAIN
    lane_change_max_braking_imposed: float = IDMVehicle.LANE_CHANGE_MAX_BRAKING_IMPOSED
    lane_change_delay: float = IDMVehicle.LANE_CHANGE_DELAY


def idm_desired_gap(speed: np.ndarray | float, front_speed: np.ndarray | float,
                    p: IDMParameters = IDMParameters()) -> np.ndarray:
    """IDM desired gap s* = d0 + v T + v (v - v_front) / (2 sqrt(a b)) (IDMVehicle.desired_gap)."""
    v = np.asarray(speed, dtype=float)
    ab = -p.comfort_acc_max * p.comfort_acc_min
    return p.distance_wanted + v * p.time_wanted + v * (v - np.asarray(front_speed, dtype=float)) / (2 * np.sqrt(ab))


def idm_acceleration(speed: np.ndarray | float, target_speed: np.ndarray | float,
                     gap: np.ndarray | float = np.inf, front_speed: np.ndarray | float = 0.0,
                     p: IDMParameters = IDMParameters()) -> np.ndarray:
    """IDM acceleration a_max_c [1 - (v/v0)^delta - (s*/s)^2] (IDMVehicle.acceleration); ``gap``
    is the centre-to-centre distance along the lane, ``inf`` for no front vehicle."""
    v = np.maximum(np.asarray(speed, dtype=float), 0.0)
    v0 = np.asarray(target_speed, dtype=float)
    v0 = np.where(np.abs(v0) > 1e-2, np.abs(v0), 1e-2)  # utils.not_zero
    gap = np.asarray(gap, dtype=float)
    acc = p.comfort_acc_max * (1.0 - np.power(v / v0, p.delta))
    finite = np.isfinite(gap)
    safe_gap = np.where(finite, np.where(np.abs(gap) > 1e-2, gap, 1e-2), 1.0)
    interaction = p.comfort_acc_max * np.power(idm_desired_gap(v, front_speed, p) / safe_gap, 2)
    return acc - np.where(finite, interaction, 0.0)


def lane_neighbours(scene: Scene, lane: int, include_oncoming: bool = True) -> tuple[int | None, int | None]:
    """Indices of the preceding and following vehicle of the ego in ``lane`` (Road.neighbour_vehicles).

    Oncoming vehicles behind the ego drive away from it and are no followers, so they are skipped;
    ``include_oncoming=False`` also skips oncoming leaders.
    """
    in_lane = scene.lane == lane
    ahead = np.flatnonzero(in_lane & (scene.x > 0) & (include_oncoming | (scene.v >= 0)))
    behind = np.flatnonzero(in_lane & (scene.x < 0) & (scene.v >= 0))
    front = int(ahead[np.argmin(scene.x[ahead])]) if ahead.size else None
    rear = int(behind[np.argmax(scene.x[behind])]) if behind.size else None
    return front, rear


def _follower_acc(scene: Scene, follower: int | None, leader: int | str | None, p: IDMParameters) -> float:
    """IDM acceleration of a traffic vehicle behind ``leader`` (an index, "ego" or None); traffic
    keeps its speed, so its desired speed is its current one (free-road term 0)."""
    if follower is None:
        return 0.0  # IDMVehicle.acceleration(ego_vehicle=None) = 0
    v = scene.v[follower]
    if leader is None:
        return float(idm_acceleration(v, v, p=p))
    x_lead, v_lead = (0.0, scene.ego_speed) if leader == "ego" else (scene.x[leader], scene.v[leader])
    return float(idm_acceleration(v, v, x_lead - scene.x[follower], v_lead, p))


def _ego_acc(scene: Scene, target_speed: float, leader: int | None, p: IDMParameters) -> float:
    if leader is None:
        return float(idm_acceleration(scene.ego_speed, target_speed, p=p))
    return float(idm_acceleration(scene.ego_speed, target_speed, scene.x[leader], scene.v[leader], p))


def oncoming_clear(scene: Scene, lane: int, time_gap: float) -> bool:
    """True when no oncoming vehicle in ``lane`` ahead of (or beside) the ego would reach it
    within ``time_gap`` seconds at the current speeds (bumper gap / closing speed)."""
    mask = (scene.lane == lane) & (scene.v < 0) & (scene.x > -VEHICLE_LENGTH)
    if not mask.any():
        return True
    gap = np.maximum(scene.x[mask] - VEHICLE_LENGTH, 0.0)
    closing = scene.ego_speed - scene.v[mask]
    return bool(np.all(gap >= time_gap * closing))


def mobil_decision(scene: Scene, lane: int, target_speed: float, p: IDMParameters = IDMParameters(),
                   home_lane: int | None = None, home_bias: float = 0.0) -> tuple[bool, float]:
    """MOBIL (IDMVehicle.mobil, no route): safety criterion on the new follower's braking, then
    incentive self_pred_a - self_a + politeness * (followers' changes) + bias >= min gain.

    ``home_bias`` is MOBIL's asymmetric (keep-right) term generalised to a home lane: + bias for
    a change towards ``home_lane``, - bias for one away from it. Returns (accept, incentive).
    """
    new_preceding, new_following = lane_neighbours(scene, lane)
    new_following_a = _follower_acc(scene, new_following, new_preceding, p)
    new_following_pred_a = _follower_acc(scene, new_following, "ego", p)
    if new_following_pred_a < -p.lane_change_max_braking_imposed:
        return False, -math.inf
    old_preceding, old_following = lane_neighbours(scene, scene.ego_lane)
    self_pred_a = _ego_acc(scene, target_speed, new_preceding, p)
    self_a = _ego_acc(scene, target_speed, old_preceding, p)
    old_following_a = _follower_acc(scene, old_following, "ego", p)
    old_following_pred_a = _follower_acc(scene, old_following, old_preceding, p)
    gain = self_pred_a - self_a + p.politeness * (
        new_following_pred_a - new_following_a + old_following_pred_a - old_following_a
    )
    if home_lane is not None and home_bias:
        gain += home_bias * float(np.sign(abs(scene.ego_lane - home_lane) - abs(lane - home_lane)))
    return bool(gain >= p.lane_change_min_acc_gain), float(gain)


@dataclass(frozen=True)
class IDMMobilConfig:
    """IDM + MOBIL baseline settings.

    ``target_speed`` [m/s]: IDM desired speed. ``home_bias`` [m/s^2]: MOBIL asymmetric bias
    towards the lane the episode starts in (Kesting et al. 2007 use 0.3 m/s^2 for keep-right;
    highway-env's symmetric MOBIL has none, which would leave the ego in the passing lane for
    ever). ``oncoming_time_gap`` [s]: a lane is closed while an oncoming vehicle would reach the
    ego within this time (roughly the duration of a pass); ``escape_gap`` [m]: free bumper gap
    needed to merge back when escaping oncoming traffic. ``lane_keeping``: the steering cascade;
    the default time constants are 3x highway-env's (0.6 s / 0.2 s) so that a lane change stays
    within nuPlan's yaw-rate and lateral-acceleration bounds at 15 m/s.
    """

    target_speed: float = 15.0
    idm: IDMParameters = IDMParameters()
    home_bias: float = 0.3
    oncoming_time_gap: float = 8.0
    escape_gap: float = 3.0
    lane_keeping: LaneKeepingGains = LaneKeepingGains(tau_lateral=1.8, tau_heading=0.6, max_heading=0.15)

    def __post_init__(self) -> None:
        for name in ("target_speed", "home_bias", "oncoming_time_gap", "escape_gap"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"IDMMobilConfig.{name} must be a finite number >= 0, got {value!r}")


class IDMMobilPolicy:
    """highway-env's IDM + MOBIL driver on the observation, through the continuous action space.

    Per step: lateral decision every ``lane_change_delay`` s (MOBIL over the side lanes, as
    ``IDMVehicle.change_lane_policy``; the first decision is taken at the first step); steering
    by the lane-keeping cascade towards the target lane; acceleration = IDM w.r.t. the current
    lane's leader, and the min with the target lane's leader while changing lane
    (``IDMVehicle.act``), clipped to +-ACC_MAX and the action box.

    Oncoming traffic (additions; highway-env's IDM/MOBIL assume one-way traffic): a lane fails
    :func:`oncoming_clear` -> no change into it, and an ongoing change into it is reverted. When
    the ego's own (non-home) lane fails it, the ego *escapes*: it ignores the oncoming leader,
    follows the IDM leader of the side lane towards home (dropping back behind the vehicle it was
    passing, or speeding on if it is already ahead) and merges as soon as that lane is free
    within ``escape_gap`` of the ego and MOBIL's safety criterion holds.
    """

    def __init__(self, context: DrivingContext, config: IDMMobilConfig | None = None) -> None:
        self.context = checked_context(context)
        self.config = config or IDMMobilConfig()
        self.last_info: dict[str, Any] = {}
        self.reset()

    def reset(self) -> None:
        """Forget the home lane, the target lane, the escape state and the decision timer."""
        self.home_lane: int | None = None
        self.target_lane: int | None = None
        self.escape_lane: int | None = None
        self._origin_lane: int | None = None
        self._timer = self.config.idm.lane_change_delay

    def _merge_safe(self, scene: Scene, lane: int) -> bool:
        """Escape merge check: no vehicle of ``lane`` within ``escape_gap`` (bumper to bumper)
        and MOBIL's imposed-braking criterion on the new follower."""
        cfg, p = self.config, self.config.idm
        near = (scene.lane == lane) & (np.abs(scene.x) < VEHICLE_LENGTH + cfg.escape_gap)
        if near.any():
            return False
        new_preceding, new_following = lane_neighbours(scene, lane)
        return _follower_acc(scene, new_following, "ego", p) >= -p.lane_change_max_braking_imposed

    def _lateral_decision(self, scene: Scene) -> None:
        cfg, p = self.config, self.config.idm
        if scene.ego_lane != self.target_lane:  # a change is under way
            if not oncoming_clear(scene, self.target_lane, cfg.oncoming_time_gap):
                self.target_lane = self._origin_lane if self._origin_lane is not None else scene.ego_lane
            return
        if self.escape_lane is None and scene.ego_lane != self.home_lane and not oncoming_clear(
                scene, scene.ego_lane, cfg.oncoming_time_gap):
            self.escape_lane = scene.ego_lane + int(np.sign(self.home_lane - scene.ego_lane))
        if self.escape_lane is not None:
            if scene.ego_lane == self.escape_lane or oncoming_clear(scene, scene.ego_lane, cfg.oncoming_time_gap):
                self.escape_lane = None  # escaped, or the threat is gone
            elif self._merge_safe(scene, self.escape_lane):
                self._origin_lane, self.target_lane = scene.ego_lane, self.escape_lane
                return
            else:
                return
        self._timer += self.context.dt
        if self._timer < p.lane_change_delay:  # utils.do_every
            return
        self._timer = 0.0
        if scene.ego_speed < 1.0:
            return
        best, best_gain = None, -math.inf
        for lane in (scene.ego_lane - 1, scene.ego_lane + 1):
            if not 0 <= lane < self.context.lanes_count:
                continue
            if not oncoming_clear(scene, lane, cfg.oncoming_time_gap):
                continue
            accept, gain = mobil_decision(scene, lane, cfg.target_speed, p, self.home_lane, cfg.home_bias)
            if accept and gain > best_gain:
                best, best_gain = lane, gain
        if best is not None:
            self._origin_lane = scene.ego_lane
            self.target_lane = best

    def _acceleration(self, scene: Scene) -> float:
        """IDM w.r.t. the relevant leaders; oncoming leaders are ignored while escaping or
        returning towards home (braking for them does not help, clearing their lane does)."""
        cfg, p = self.config, self.config.idm
        if self.escape_lane is not None:
            front, _ = lane_neighbours(scene, self.escape_lane, include_oncoming=False)
            return _ego_acc(scene, cfg.target_speed, front, p)
        changing = scene.ego_lane != self.target_lane
        returning = changing and abs(self.target_lane - self.home_lane) < abs(scene.ego_lane - self.home_lane)
        front, _ = lane_neighbours(scene, scene.ego_lane, include_oncoming=not returning)
        acc = _ego_acc(scene, cfg.target_speed, front, p)
        if changing:
            target_front, _ = lane_neighbours(scene, self.target_lane, include_oncoming=not returning)
            acc = min(acc, _ego_acc(scene, cfg.target_speed, target_front, p))
        return acc

    def predict(self, obs: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """IDM acceleration and lane-keeping steering towards the MOBIL target lane."""
        o, batched = single_observation(obs, self.context.layout.size)
        if episode_start is not None and np.any(episode_start):
            self.reset()
        scene = Scene.from_observation(o, self.context)
        if self.home_lane is None:
            self.home_lane = self.target_lane = scene.ego_lane
        self._lateral_decision(scene)
        acc = float(np.clip(self._acceleration(scene), -self.config.idm.acc_max, self.config.idm.acc_max))
        error = scene.ego_y - float(self.context.lane_centre(self.target_lane))
        steer = lane_keeping_steering(error, scene.ego_heading, scene.ego_speed, self.config.lane_keeping)
        action = self.context.to_action(acc, steer)
        self.last_info = {"planning_time": 0.0, "fallbacks": 0, "target_lane": self.target_lane,
                          "home_lane": self.home_lane, "escaping": self.escape_lane is not None}
        return (action[None] if batched else action), state
