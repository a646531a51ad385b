"""Classical baseline policies for the leaderboard: constant speed, IDM + MOBIL, Frenet lattice.

Every baseline is **observation-only**: it decodes the feature vector with
:class:`overtake_env.features.FeatureLayout` and reads nothing but the env's public config
(lanes, control period, action bounds). Each exposes the SB3 shape
``predict(obs, state=None, episode_start=None, deterministic=True) -> (action, state)``,
``reset()`` (called by the runner at every episode start) and ``last_info``.

Frame (as in :mod:`overtake_env.features`): x along the road, y across it, lane ``i`` centred
at ``y = 4 i`` m, +y towards higher lane indices. Traffic is reconstructed from the observation:
``x`` relative to the ego, ``y`` absolute (ego lateral + relative lateral), the lane of each
vehicle is its nearest lane centre. Units SI.

* ``constant-speed`` (:class:`ConstantSpeedPolicy`): zero acceleration and highway-env's
  lane-keeping steering cascade: the floor of the leaderboard.
* ``idm-mobil`` (:class:`IDMMobilPolicy`): highway-env's ``IDMVehicle`` longitudinal (IDM,
  Treiber et al. 2000) and lateral (MOBIL, Kesting et al. 2007) decisions with its exact
  parameters, plus two additions documented at the class: a keep-home-lane bias (MOBIL's
  asymmetric rule) and an oncoming-traffic time-gap check.
* ``frenet`` (:class:`FrenetLatticePolicy`): Werling et al. 2010, "Optimal trajectory generation
  for dynamic street scenarios in a Frenet frame": quintic lateral and quartic longitudinal
  polynomials, cost-ranked and collision-checked against constant-velocity predictions.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.controller import ControlledVehicle

from overtake_env.features import FeatureLayout
from planners.policy import ellipse_semi_axes, inside_ellipse
from planners.velocity_obstacle import VelocityObstacleConfig

LANE_WIDTH = 4.0
"""highway-env ``StraightLane.DEFAULT_WIDTH`` [m]; lane ``i`` is centred at ``y = 4 i``."""
VEHICLE_LENGTH = 5.0
"""highway-env ``Vehicle.LENGTH`` [m]."""

__all__ = [
    "ConstantSpeedPolicy",
    "DrivingContext",
    "FrenetConfig",
    "FrenetLatticePolicy",
    "IDMMobilConfig",
    "IDMMobilPolicy",
    "IDMParameters",
    "LaneKeepingGains",
    "Scene",
    "check_candidates",
    "idm_acceleration",
    "idm_desired_gap",
    "jerk_cost",
    "lane_keeping_steering",
    "lane_neighbours",
    "lane_of",
    "mobil_decision",
    "oncoming_clear",
    "polynomial_states",
    "quartic_coefficients",
    "quintic_coefficients",
]


# --------------------------------------------------------------------------- env context

@dataclass(frozen=True)
class DrivingContext:
    """What a baseline may know about the env: observation layout, lane count, control period
    ``dt`` [s], physical action bounds, whether the action box is normalised to [-1, 1] and the
    perception noise ``position_sigma`` [m] (the env's ``noise_position_std``)."""

    layout: FeatureLayout
    lanes_count: int
    dt: float
    acceleration_range: tuple[float, float] = (-5.0, 5.0)
    steering_range: tuple[float, float] = (-0.5, 0.5)
    normalized: bool = False
    position_sigma: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.layout, FeatureLayout):
            raise TypeError(f"layout must be a FeatureLayout, got {type(self.layout).__name__}")
        if not isinstance(self.lanes_count, (int, np.integer)) or self.lanes_count < 1:
            raise ValueError(f"lanes_count must be an integer >= 1, got {self.lanes_count!r}")
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt must be finite and > 0, got {self.dt!r}")
        if not (math.isfinite(self.position_sigma) and self.position_sigma >= 0):
            raise ValueError(f"position_sigma must be finite and >= 0, got {self.position_sigma!r}")
        for name in ("acceleration_range", "steering_range"):
            low, high = (float(v) for v in getattr(self, name))
            if not (math.isfinite(low) and math.isfinite(high) and low < high):
                raise ValueError(f"{name} must be a finite pair (low, high) with low < high, got {getattr(self, name)!r}")
            object.__setattr__(self, name, (low, high))

    @classmethod
    def from_env(cls, env: Any) -> DrivingContext:
        """Read the public config of an overtake env (wrapped or not); features obs and continuous actions only."""
        base = getattr(env, "unwrapped", env)
        config = getattr(base, "config", None)
        if not isinstance(config, dict):
            raise TypeError(f"expected an overtake env with a config dict, got {type(env).__name__}")
        if config["observation"]["type"] != "features":
            raise ValueError(
                f"the baselines read the feature-vector observation; got observation type {config['observation']['type']!r}"
            )
        if config["action"]["type"] != "continuous":
            raise ValueError(
                f"the baselines drive the continuous action space; got action type {config['action']['type']!r}"
            )
        return cls(
            layout=base.feature_layout,
            lanes_count=int(config["lanes_count"]),
            dt=1.0 / float(config["policy_frequency"]),
            acceleration_range=tuple(config["acceleration_range"]),
            steering_range=tuple(config["steering_range"]),
            normalized=bool(config["action"].get("normalized", False)),
            position_sigma=float(config["noise_position_std"]),
        )

    def lane_centre(self, lane: int | np.ndarray) -> np.ndarray:
        """Lateral position of a lane centre [m]."""
        return LANE_WIDTH * np.asarray(lane, dtype=float)

    def clip(self, acceleration: float, steering: float) -> np.ndarray:
        """A physical command [m/s^2, rad] clipped to the action bounds (what the env will apply)."""
        lo = np.array([self.acceleration_range[0], self.steering_range[0]])
        hi = np.array([self.acceleration_range[1], self.steering_range[1]])
        return np.clip(np.array([acceleration, steering], dtype=float), lo, hi)

    def to_action(self, acceleration: float, steering: float) -> np.ndarray:
        """Clip a physical command to the bounds and express it in this env's action box (float32)."""
        a = self.clip(acceleration, steering)
        if self.normalized:
            lo = np.array([self.acceleration_range[0], self.steering_range[0]])
            hi = np.array([self.acceleration_range[1], self.steering_range[1]])
            a = 2.0 * (a - lo) / (hi - lo) - 1.0
        return a.astype(np.float32)


def lane_of(y: float | np.ndarray, lanes_count: int) -> np.ndarray:
    """Nearest lane index of a lateral position (lane i centred at 4 i m), clipped to the road."""
    return np.clip(np.rint(np.asarray(y, dtype=float) / LANE_WIDTH), 0, lanes_count - 1).astype(int)


@dataclass(frozen=True)
class Scene:
    """Observed traffic reconstructed from the feature vector: x relative to the ego [m],
    y absolute [m], signed longitudinal velocity v [m/s] (< 0: oncoming) and lane, plus the ego's
    lateral position, heading and speed."""

    x: np.ndarray
    y: np.ndarray
    v: np.ndarray
    lane: np.ndarray
    ego_y: float
    ego_heading: float
    ego_speed: float
    ego_lane: int

    @classmethod
    def from_observation(cls, obs: np.ndarray, context: DrivingContext) -> Scene:
        """Decode an observation (present slots only)."""
        d = context.layout.decode(obs)
        present = d.present
        x = d.rel_position[present, 0]
        y = d.ego_lateral + d.rel_position[present, 1]
        return cls(
            x=x,
            y=y,
            v=d.velocity[present],
            lane=lane_of(y, context.lanes_count),
            ego_y=d.ego_lateral,
            ego_heading=d.ego_heading,
            ego_speed=max(d.ego_speed, 0.0),
            ego_lane=int(lane_of(d.ego_lateral, context.lanes_count)),
        )


def _single_observation(obs: Any, size: int) -> tuple[np.ndarray, bool]:
    """Accept one observation (size,) or an SB3-style batch of one (1, size)."""
    arr = np.asarray(obs, dtype=np.float64)
    if arr.shape == (1, size):
        return arr[0], True
    if arr.shape != (size,):
        raise ValueError(f"observation must have shape ({size},) or (1, {size}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("observation contains NaN or infinity")
    return arr, False


# --------------------------------------------------------------------------- lane keeping

@dataclass(frozen=True)
class LaneKeepingGains:
    """Time constants of highway-env's ``ControlledVehicle.steering_control`` cascade [s] and its
    heading-command limit [rad]. Defaults are highway-env's."""

    tau_lateral: float = ControlledVehicle.TAU_LATERAL
    tau_heading: float = ControlledVehicle.TAU_HEADING
    max_heading: float = math.pi / 4

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"LaneKeepingGains.{f.name} must be a finite number > 0, got {value!r}")


def lane_keeping_steering(
    lateral_error: float, heading: float, speed: float, gains: LaneKeepingGains = LaneKeepingGains(),
    vehicle_length: float = VEHICLE_LENGTH,
) -> float:
    """highway-env ``ControlledVehicle.steering_control`` on a straight lane: lateral error ->
    lateral-speed command -> heading reference -> heading-rate command -> bicycle steering."""
    v = max(abs(speed), 1e-2)  # utils.not_zero
    lateral_speed_command = -lateral_error / gains.tau_lateral
    heading_command = math.asin(max(-1.0, min(1.0, lateral_speed_command / v)))
    heading_ref = max(-gains.max_heading, min(gains.max_heading, heading_command))
    heading_rate_command = (heading_ref - heading) / gains.tau_heading
    # Vehicle.step: psi' = v sin(beta) / (L/2), beta = atan(tan(delta)/2).
    slip = math.asin(max(-1.0, min(1.0, vehicle_length / 2 / v * heading_rate_command)))
    return math.atan(2.0 * math.tan(slip))


# --------------------------------------------------------------------------- constant speed

class ConstantSpeedPolicy:
    """The floor: zero acceleration, steering from highway-env's lane-keeping cascade towards
    the centre of the lane the ego starts the episode in."""

    def __init__(self, context: DrivingContext, gains: LaneKeepingGains | None = None) -> None:
        if not isinstance(context, DrivingContext):
            raise TypeError(f"context must be a DrivingContext, got {type(context).__name__}")
        self.context = context
        self.gains = gains or LaneKeepingGains()
        self.last_info: dict[str, Any] = {}
        self._lane: int | None = None

    def reset(self) -> None:
        """Forget the lane to keep (re-read at the next observation)."""
        self._lane = None

    def predict(self, obs: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """[0 m/s^2, lane-keeping steering]."""
        o, batched = _single_observation(obs, self.context.layout.size)
        if episode_start is not None and np.any(episode_start):
            self.reset()
        d = self.context.layout.decode(o)
        if self._lane is None:
            self._lane = int(lane_of(d.ego_lateral, self.context.lanes_count))
        error = d.ego_lateral - float(self.context.lane_centre(self._lane))
        steer = lane_keeping_steering(error, d.ego_heading, d.ego_speed, self.gains)
        action = self.context.to_action(0.0, steer)
        self.last_info = {"planning_time": 0.0, "fallbacks": 0, "lane": self._lane}
        return (action[None] if batched else action), state


# --------------------------------------------------------------------------- IDM + MOBIL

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
        if not isinstance(context, DrivingContext):
            raise TypeError(f"context must be a DrivingContext, got {type(context).__name__}")
        self.context = context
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
        o, batched = _single_observation(obs, self.context.layout.size)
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


# --------------------------------------------------------------------------- Frenet lattice

def quintic_coefficients(x0: Any, v0: Any, a0: Any, x1: Any, v1: Any, a1: Any, T: Any) -> np.ndarray:
    """Coefficients c0..c5 (last axis) of the quintic with x, x', x'' = (x0, v0, a0) at t = 0 and
    (x1, v1, a1) at t = T (Werling et al. 2010, lateral movement); inputs broadcast."""
    x0, v0, a0, x1, v1, a1, T = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (x0, v0, a0, x1, v1, a1, T)))
    if np.any(T <= 0):
        raise ValueError("quintic horizon T must be > 0")
    c0, c1, c2 = x0, v0, 0.5 * a0
    # Residuals of the end conditions after the known low-order terms; closed-form inverse of the
    # 3x3 system [[T^3, T^4, T^5], [3T^2, 4T^3, 5T^4], [6T, 12T^2, 20T^3]].
    dx = x1 - (c0 + c1 * T + c2 * T**2)
    dv = v1 - (c1 + 2 * c2 * T)
    da = a1 - 2 * c2
    c3 = (10 * dx - 4 * dv * T + 0.5 * da * T**2) / T**3
    c4 = (-15 * dx + 7 * dv * T - da * T**2) / T**4
    c5 = (6 * dx - 3 * dv * T + 0.5 * da * T**2) / T**5
    return np.stack([c0, c1, c2, c3, c4, c5], axis=-1)


def quartic_coefficients(x0: Any, v0: Any, a0: Any, v1: Any, a1: Any, T: Any) -> np.ndarray:
    """Coefficients c0..c5 (c5 = 0) of the quartic with (x0, v0, a0) at t = 0 and x' = v1,
    x'' = a1 at t = T, end position free (Werling et al. 2010, velocity keeping); inputs broadcast."""
    x0, v0, a0, v1, a1, T = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (x0, v0, a0, v1, a1, T)))
    if np.any(T <= 0):
        raise ValueError("quartic horizon T must be > 0")
    c0, c1, c2 = x0, v0, 0.5 * a0
    # Inverse of [[3T^2, 4T^3], [6T, 12T^2]] (determinant 12 T^4).
    dv = v1 - (c1 + 2 * c2 * T)
    da = a1 - 2 * c2
    c3 = (3 * dv - da * T) / (3 * T**2)
    c4 = (da * T - 2 * dv) / (4 * T**3)
    return np.stack([c0, c1, c2, c3, c4, np.zeros_like(c0)], axis=-1)


def polynomial_states(coeffs: np.ndarray, T: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Position, velocity, acceleration and jerk (axis -2, in that order) of degree-5 polynomials
    ``coeffs`` (..., 6) at times ``t`` (k,), continued after their end time ``T`` (...) at the
    end velocity with zero acceleration (the end acceleration of every Werling candidate is 0).
    Output shape (..., 4, k)."""
    c = np.moveaxis(np.asarray(coeffs, dtype=float), -1, 0)[..., None]  # (6, ..., 1)
    T = np.asarray(T, dtype=float)[..., None]  # (..., 1)
    t = np.asarray(t, dtype=float)
    tau = np.minimum(t, T)  # (..., k)
    # Horner's scheme for the polynomial and its first three derivatives.
    pos = ((((c[5] * tau + c[4]) * tau + c[3]) * tau + c[2]) * tau + c[1]) * tau + c[0]
    vel = (((5 * c[5] * tau + 4 * c[4]) * tau + 3 * c[3]) * tau + 2 * c[2]) * tau + c[1]
    acc = ((20 * c[5] * tau + 12 * c[4]) * tau + 6 * c[3]) * tau + 2 * c[2]
    jerk = (60 * c[5] * tau + 24 * c[4]) * tau + 6 * c[3]
    after = t > T
    pos = pos + np.where(after, (t - T) * vel, 0.0)
    acc = np.where(after, 0.0, acc)
    jerk = np.where(after, 0.0, jerk)
    return np.stack([pos, vel, acc, jerk], axis=-2)


def jerk_cost(coeffs: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Squared-jerk integral J = int_0^T x'''(t)^2 dt of degree-5 polynomials, in closed form
    (Werling et al. 2010, the comfort term of the cost functional)."""
    c = np.asarray(coeffs, dtype=float)
    T = np.asarray(T, dtype=float)
    c3, c4, c5 = c[..., 3], c[..., 4], c[..., 5]
    # x''' = A + B t + C t^2 with A = 6 c3, B = 24 c4, C = 60 c5, integrated term by term.
    return (36 * c3**2 * T + 144 * c3 * c4 * T**2 + (192 * c4**2 + 240 * c3 * c5) * T**3
            + 720 * c4 * c5 * T**4 + 720 * c5**2 * T**5)


@dataclass(frozen=True)
class FrenetConfig:
    """Werling lattice settings (SI units). The road is straight, so the Frenet frame is the road
    frame: s = x (relative to the ego at planning time), d = y.

    Candidates: lateral quintics to every lane centre over ``lateral_horizons``, times
    longitudinal quartics to every speed in ``speed_grid`` (plus the observed speeds of the
    traffic, so following at a leader's speed is representable) over ``longitudinal_horizons``.

    Cost (Werling's functional): ``C = k_lat C_d + k_lon C_s`` with
    ``C_d = k_jerk J_d + k_time T_d + k_offset (d_1 - d_home)^2`` (d_home: centre of the lane the
    episode starts in, where success is judged) and
    ``C_s = k_jerk J_s + k_time T_s + k_speed (v_1 - target_speed)^2``; J the squared-jerk
    integral. Weights as in the common reference implementation (k_jerk = k_time = 0.1, others 1).

    Feasibility: 0 <= s' <= max_speed, s'' within the env's acceleration range,
    |d''| <= max_lateral_acceleration, |curvature| <= max_curvature (where s' > 1 m/s), ego centre
    at least ``road_margin`` inside the road edges. Comfort (preferred, dropped only when no
    comfortable candidate is collision-free): -max_deceleration <= s'' <= max_acceleration and
    |jerk s'''| <= max_jerk, just inside nuPlan's bounds (-4.05, 2.40 m/s^2, 4.13 m/s^3).
    Collision (hard): the paper planner's test, the ego centre inside the ellipse enclosing the
    10 x 4 m Minkowski sum of two vehicles, inflated by ``k_sigma`` perception sigmas
    (``planners.policy.ellipse_semi_axes``, the ellipse of its velocity obstacle), against
    constant-velocity predictions of the observed traffic, sampled every ``sample_dt`` over
    ``check_horizon`` (candidates continue at their end state after T). Headway (soft, an addition
    to Werling's velocity-keeping mode so that it follows at a distance): ``k_headway`` x the time
    integral of the squared shortfall of the gap below ``time_headway`` x (speed of the one
    behind) + the ellipse's longitudinal semi-axis (see
    :func:`check_candidates`). When no candidate is collision-free, the one whose first collision
    is latest is taken (a counted fallback).

    Replanning starts from the previous plan's state (Werling), re-initialised from the
    observation when the ego is more than ``reinit_lateral`` off the plan. Tracking:
    acceleration reaching the planned speed at the next step; steering by highway-env's lateral
    cascade with the plan as feed-forward and time constants ``tau_lateral``, ``tau_heading``
    (see ``FrenetLatticePolicy._command``). Replans every ``replan_every`` control steps.
    """

    target_speed: float = 15.0
    lateral_horizons: tuple[float, ...] = (3.0, 4.0, 5.0)
    longitudinal_horizons: tuple[float, ...] = (2.0, 4.0, 6.0)
    speed_grid: tuple[float, ...] = (0.0, 2.5, 5.0, 7.5, 10.0, 12.5, 15.0, 17.5, 20.0)
    check_horizon: float = 8.0
    sample_dt: float = 0.1
    k_jerk: float = 0.1
    k_time: float = 0.1
    k_offset: float = 1.0
    k_speed: float = 1.0
    k_lat: float = 1.0
    k_lon: float = 1.0
    max_speed: float = 25.0
    max_acceleration: float = 2.3
    max_deceleration: float = 4.0
    max_jerk: float = 4.0
    max_lateral_acceleration: float = 4.0
    max_curvature: float = 0.1
    road_margin: float = 0.5
    k_sigma: float = VelocityObstacleConfig.k_sigma
    time_headway: float = 1.0
    k_headway: float = 1.0
    tau_lateral: float = 1.0
    tau_heading: float = 0.3
    reinit_lateral: float = 0.5
    replan_every: int = 1

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name.endswith(("horizons", "grid")):
                arr = np.asarray(value, dtype=float)
                if arr.ndim != 1 or arr.size == 0 or not np.all(np.isfinite(arr)):
                    raise ValueError(f"FrenetConfig.{f.name} must be a non-empty sequence of finite numbers, got {value!r}")
                if f.name.endswith("horizons") and np.any(arr <= 0):
                    raise ValueError(f"FrenetConfig.{f.name} must be > 0, got {value!r}")
                object.__setattr__(self, f.name, tuple(float(v) for v in arr))
            elif f.name == "replan_every":
                if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                    raise ValueError(f"FrenetConfig.replan_every must be an integer >= 1, got {value!r}")
            elif not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value >= 0):
                raise ValueError(f"FrenetConfig.{f.name} must be a finite number >= 0, got {value!r}")
        for name in ("check_horizon", "sample_dt", "tau_lateral", "tau_heading", "max_speed", "max_curvature"):
            if getattr(self, name) <= 0:
                raise ValueError(f"FrenetConfig.{name} must be > 0, got {getattr(self, name)!r}")


@dataclass
class FrenetPlan:
    """The selected candidate: lateral and longitudinal coefficients, end times and its cost."""

    lat: np.ndarray
    lat_T: float
    lon: np.ndarray
    lon_T: float
    cost: float
    collision_free: bool
    n_candidates: int
    n_valid: int


def _candidate_sets(lat_targets: np.ndarray, speeds: np.ndarray, config: FrenetConfig,
                    d0: float, d_dot0: float, d_ddot0: float, v0: float, a0: float
                    ) -> dict[str, np.ndarray]:
    """Lateral (targets x horizons) and longitudinal (speeds x horizons) coefficient sets, with
    their end offsets ``d1``, end speeds ``v1`` and end times."""
    tgt, Td = np.meshgrid(lat_targets, np.asarray(config.lateral_horizons), indexing="ij")
    spd, Ts = np.meshgrid(speeds, np.asarray(config.longitudinal_horizons), indexing="ij")
    return {
        "lat": quintic_coefficients(d0, d_dot0, d_ddot0, tgt.ravel(), 0.0, 0.0, Td.ravel()),
        "lat_T": Td.ravel(), "d1": tgt.ravel(),
        "lon": quartic_coefficients(0.0, v0, a0, spd.ravel(), 0.0, Ts.ravel()),
        "lon_T": Ts.ravel(), "v1": spd.ravel(),
    }


def check_candidates(S: np.ndarray, D: np.ndarray, scene: Scene, t: np.ndarray, cfg: FrenetConfig,
                     semi_axes: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Collision check and headway cost of every (lateral i, longitudinal j) candidate against
    constant-velocity predictions of the observed traffic, vectorised over candidates x
    vehicles x time. ``S`` (ns, 4, k) and ``D`` (nl, 4, k) are :func:`polynomial_states` of the
    longitudinal and lateral sets at times ``t`` (k,), s relative to the ego at planning time.

    Returns (first_hit (nl, ns) [s], inf if none; colliding samples (nl, ns); headway cost
    (nl, ns) [m^2 s]). A collision: the ego centre inside a vehicle's collision ellipse
    (``semi_axes`` [m], :func:`planners.policy.inside_ellipse`). Headway: wherever the two
    overlap laterally (|dy| < the lateral semi-axis), the squared shortfall of the centre gap
    below the longitudinal semi-axis + ``time_headway`` x (speed of the one behind), integrated
    over time.
    """
    nl, ns = D.shape[0], S.shape[0]
    if scene.x.size == 0:
        return np.full((nl, ns), np.inf), np.zeros((nl, ns), dtype=np.int64), np.zeros((nl, ns))
    xv = scene.x[:, None] + scene.v[:, None] * t  # (m, k)
    dx = xv[None] - S[:, None, 0]  # (ns, m, k): vehicle - ego
    dy = scene.y[None, :, None] - D[:, None, 0]  # (nl, m, k)
    lateral = np.abs(dy) < semi_axes[1]  # (nl, m, k)
    behind_speed = np.where(dx >= 0, S[:, None, 1], np.maximum(scene.v, 0.0)[None, :, None])  # (ns, m, k)
    shortfall = np.maximum(semi_axes[0] + cfg.time_headway * behind_speed - np.abs(dx), 0.0)
    hit = inside_ellipse(dx[None], dy[:, None], semi_axes).any(axis=2)  # (nl, ns, k)
    headway = np.einsum("imk,jmk->ij", lateral.astype(float), shortfall**2) * (t[1] - t[0] if t.size > 1 else 1.0)
    any_hit = hit.any(axis=-1)
    first_hit = np.where(any_hit, t[np.argmax(hit, axis=-1)], np.inf)
    return first_hit, hit.sum(axis=-1), headway


class FrenetLatticePolicy:
    """Werling-style Frenet lattice planner on the observation (see :class:`FrenetConfig`)."""

    def __init__(self, context: DrivingContext, config: FrenetConfig | None = None) -> None:
        if not isinstance(context, DrivingContext):
            raise TypeError(f"context must be a DrivingContext, got {type(context).__name__}")
        self.context = context
        self.config = config or FrenetConfig()
        self.times = np.arange(0.0, self.config.check_horizon + 1e-9, self.config.sample_dt)
        self.semi_axes = ellipse_semi_axes(context.position_sigma, self.config.k_sigma)
        self.last_info: dict[str, Any] = {}
        self.reset()

    def reset(self) -> None:
        """Drop the previous plan, the home lane and the fallback count."""
        self.home_lane: int | None = None
        self.plan: FrenetPlan | None = None
        self.fallbacks = 0
        self._plan_age = 0  # control steps since the plan was made (the tracker's clock)
        self._last_acc = 0.0
        self._last_steer = 0.0

    # ------------------------------------------------------------------ planning
    def _start_state(self, scene: Scene) -> tuple[float, float, float, float, float]:
        """(d, d', d'', s', s'') the new plan starts from. As in Werling et al. the start is the
        previous plan's state at the current time (so successive plans are consistent and the
        tracking controller, not the replanning, removes tracking errors), re-initialised from
        the observation (d'' = 0, s'' = last command) when the ego is more than
        ``reinit_lateral`` off the plan or at the first step."""
        cfg = self.config
        v = scene.ego_speed
        beta = math.atan(0.5 * math.tan(self._last_steer))
        measured = (scene.ego_y, v * math.sin(scene.ego_heading + beta), 0.0, v, self._last_acc)
        if self.plan is None:
            return measured
        t = np.array([self.context.dt * self._plan_age])
        lat = polynomial_states(self.plan.lat, np.asarray(self.plan.lat_T), t)[:, 0]
        lon = polynomial_states(self.plan.lon, np.asarray(self.plan.lon_T), t)[:, 0]
        if abs(lat[0] - scene.ego_y) > cfg.reinit_lateral:
            return measured
        # The speed is tracked dead-beat (v' = a), so the measured speed is the plan's one.
        return float(lat[0]), float(lat[1]), float(lat[2]), v, float(lon[2])

    def plan_trajectory(self, scene: Scene) -> FrenetPlan:
        """Generate, check and rank the lattice; return the best candidate (Werling et al. 2010)."""
        cfg, ctx = self.config, self.context
        d0, d_dot0, d_ddot0, v0, a0 = self._start_state(scene)
        lat_targets = ctx.lane_centre(np.arange(ctx.lanes_count))
        observed = scene.v[scene.v > 0] if scene.v.size else np.zeros(0)
        speeds = np.unique(np.concatenate([np.asarray(cfg.speed_grid), observed, [cfg.target_speed]]))
        speeds = speeds[(speeds >= 0) & (speeds <= cfg.max_speed)]
        c = _candidate_sets(lat_targets, speeds, cfg, d0, d_dot0, d_ddot0, v0, a0)
        lat, lat_T, lon, lon_T = c["lat"], c["lat_T"], c["lon"], c["lon_T"]
        t = self.times
        D = polynomial_states(lat, lat_T, t)  # (nl, 4, k)
        S = polynomial_states(lon, lon_T, t)  # (ns, 4, k)
        home_d = float(ctx.lane_centre(self.home_lane))

        # Per-family feasibility, then the combined curvature check on the (nl, ns, k) grid.
        road_lo = -LANE_WIDTH / 2 + cfg.road_margin
        road_hi = LANE_WIDTH * (ctx.lanes_count - 0.5) - cfg.road_margin
        lat_ok = np.all(np.abs(D[:, 2]) <= cfg.max_lateral_acceleration + 1e-9, axis=-1)
        lat_ok &= np.all((D[:, 0] >= road_lo) & (D[:, 0] <= road_hi), axis=-1)
        lon_ok = np.all((S[:, 1] >= -1e-6) & (S[:, 1] <= cfg.max_speed), axis=-1)
        a_lo, a_hi = ctx.acceleration_range
        lon_ok &= np.all((S[:, 2] >= a_lo - 1e-9) & (S[:, 2] <= a_hi + 1e-9), axis=-1)
        lon_comfy = np.all((S[:, 2] >= -cfg.max_deceleration - 1e-9) & (S[:, 2] <= cfg.max_acceleration + 1e-9)
                           & (np.abs(S[:, 3]) <= cfg.max_jerk + 1e-9), axis=-1)
        s_dot, s_ddot = S[None, :, 1], S[None, :, 2]
        d_dot, d_ddot = D[:, None, 1], D[:, None, 2]
        speed2 = s_dot**2 + d_dot**2
        curvature = (s_dot * d_ddot - d_dot * s_ddot) / np.maximum(speed2, 1.0) ** 1.5
        curv_ok = np.all((np.abs(curvature) <= cfg.max_curvature) | (speed2 < 1.0), axis=-1)
        feasible = lat_ok[:, None] & lon_ok[None, :] & curv_ok  # (nl, ns)

        first_hit, hits, headway = check_candidates(S, D, scene, t, cfg, self.semi_axes)
        cost_lat = cfg.k_jerk * jerk_cost(lat, lat_T) + cfg.k_time * lat_T + cfg.k_offset * (c["d1"] - home_d) ** 2
        cost_lon = (cfg.k_jerk * jerk_cost(lon, lon_T) + cfg.k_time * lon_T
                    + cfg.k_speed * (c["v1"] - cfg.target_speed) ** 2)
        cost = cfg.k_lat * cost_lat[:, None] + cfg.k_lon * cost_lon[None, :] + cfg.k_headway * headway
        collision_free = np.isinf(first_hit)

        safe = feasible & collision_free
        valid = safe & lon_comfy[None, :]
        if not valid.any():
            valid = safe  # no comfortable way out: comfort bounds give way to safety
        if valid.any():
            flat = int(np.argmin(np.where(valid, cost, np.inf)))
        else:
            # Fallback: latest first collision (feasible ones first), then the fewest colliding
            # samples (so that, when every candidate starts in collision, braking wins), then cost.
            pool = feasible if feasible.any() else np.ones_like(feasible)
            latest = np.where(pool, first_hit, -np.inf)
            best = latest == latest.max()
            fewest = best & (hits == np.min(np.where(best, hits, np.iinfo(np.int64).max)))
            flat = int(np.argmin(np.where(fewest, cost, np.inf)))
        i, j = np.unravel_index(flat, cost.shape)
        return FrenetPlan(lat=lat[i], lat_T=float(lat_T[i]), lon=lon[j], lon_T=float(lon_T[j]),
                          cost=float(cost[i, j]), collision_free=bool(valid.any()),
                          n_candidates=int(cost.size), n_valid=int(valid.sum()))

    # ------------------------------------------------------------------ tracking
    def _command(self, scene: Scene) -> tuple[float, float]:
        """[acceleration, steering] that track the current plan from the observed state.

        Longitudinal: the acceleration that reaches the planned speed at the next step (v' = a
        exactly in the model). Lateral, highway-env's cascade with the plan as feed-forward:
        lateral-speed command d'_ref + (d_ref - y) / ``tau_lateral`` -> course reference
        asin(./v) -> heading-rate command chi_ref' + (chi_ref - psi) / ``tau_heading`` -> steering
        by the bicycle model (psi' = v sin(beta) / (L/2), delta = atan(2 tan beta)).
        """
        plan, dt, cfg = self.plan, self.context.dt, self.config
        t0 = dt * self._plan_age
        t = np.array([t0, t0 + dt])
        lat = polynomial_states(plan.lat, np.asarray(plan.lat_T), t)
        lon = polynomial_states(plan.lon, np.asarray(plan.lon_T), t)
        acc = (lon[1, 1] - scene.ego_speed) / dt
        v = max(scene.ego_speed, 1e-2)
        course_ff = np.arctan2(lat[1], np.maximum(lon[1], 1e-2))
        lateral_speed = lat[1, 0] + (lat[0, 0] - scene.ego_y) / cfg.tau_lateral
        course_ref = math.asin(max(-1.0, min(1.0, lateral_speed / v)))
        rate = (course_ff[1] - course_ff[0]) / dt + (course_ref - scene.ego_heading) / cfg.tau_heading
        beta = math.asin(max(-1.0, min(1.0, VEHICLE_LENGTH / 2 * rate / v)))
        steer = math.atan(2.0 * math.tan(beta))
        return float(acc), float(np.clip(steer, *self.context.steering_range))

    def predict(self, obs: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Replan (every ``replan_every`` steps) and track the best lattice candidate."""
        start = time.perf_counter()
        o, batched = _single_observation(obs, self.context.layout.size)
        if episode_start is not None and np.any(episode_start):
            self.reset()
        scene = Scene.from_observation(o, self.context)
        if self.home_lane is None:
            self.home_lane = scene.ego_lane
        replanned = self.plan is None or self._plan_age >= self.config.replan_every
        if replanned:
            self.plan = self.plan_trajectory(scene)
            self._plan_age = 0
            if not self.plan.collision_free:
                self.fallbacks += 1
        # The applied (clipped) command is the state the next plan starts from.
        self._last_acc, self._last_steer = (float(v) for v in self.context.clip(*self._command(scene)))
        action = self.context.to_action(self._last_acc, self._last_steer)
        self._plan_age += 1
        self.last_info = {
            "planning_time": time.perf_counter() - start,
            "fallbacks": self.fallbacks,
            "replanned": replanned,
            "candidates": self.plan.n_candidates,
            "valid_candidates": self.plan.n_valid,
            "target_d": float(polynomial_states(self.plan.lat, np.asarray(self.plan.lat_T), np.array([1e9]))[0, 0]),
        }
        return (action[None] if batched else action), state
