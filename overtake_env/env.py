"""The overtaking environments: highway-env ``AbstractEnv`` subclasses for the paper's scenario."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces
from highway_env.envs.common.abstract import AbstractEnv
from highway_env.envs.common.action import ActionType, DiscreteMetaAction
from highway_env.envs.common.observation import ObservationType, observation_factory
from highway_env.road.lane import StraightLane
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.controller import MDPVehicle
from highway_env.vehicle.kinematics import Vehicle

from overtake_env.config import validate_config
from overtake_env.features import FeatureLayout
from overtake_env.scenario import front_vehicle_index, generate_scenario, validate_scenario

LANE_WIDTH = StraightLane.DEFAULT_WIDTH
"""Lane width [m]; lane ``i`` is centred at ``y = LANE_WIDTH * i``."""
NUPLAN_JERK = 4.13
"""|longitudinal jerk| comfort bound used to normalise the comfort penalty [m/s^3] (nuPlan)."""
NUPLAN_LAT_ACC = 4.89
"""|lateral acceleration| comfort bound used to normalise the comfort penalty [m/s^2] (nuPlan)."""


EGO_COLOR = (50, 120, 255)
"""Rendering colours as in the paper's figures: ego blue, front vehicle green, others red-ish."""
FRONT_COLOR = (50, 200, 0)
TRAFFIC_COLOR = (200, 200, 0)
CRASH_COLOR = (255, 60, 60)


class PaintedVehicle:
    """Mixin: a fixed rendering colour (``paint``) that turns red once the vehicle has crashed."""

    paint: tuple[int, int, int] = TRAFFIC_COLOR

    @property
    def color(self) -> tuple[int, int, int]:
        return CRASH_COLOR if self.crashed else self.paint


class TrafficVehicle(PaintedVehicle, Vehicle):
    """A traffic vehicle that keeps its lane, heading and speed (the paper's constant velocity)."""

    def step(self, dt: float) -> None:
        """Move at constant velocity; the lane never changes, so no lane look-up is needed."""
        self.position = self.position + self.velocity * dt
        if self.road is not None and self.road.record_history:
            self.history.appendleft(self.create_from(self))


class EgoVehicle(PaintedVehicle, Vehicle):
    """highway-env's kinematic bicycle, with brakes that stop the car instead of reversing it."""

    MIN_SPEED = 0.0
    paint = EGO_COLOR

    def step(self, dt: float) -> None:
        """Integrate the bicycle model (``Vehicle.step``) and clamp the speed at 0."""
        super().step(dt)
        self.speed = max(self.speed, 0.0)


class EgoMDPVehicle(PaintedVehicle, MDPVehicle):
    """highway-env's MDPVehicle (DiscreteMetaAction ego), painted as the ego."""

    paint = EGO_COLOR


class EgoRoad(Road):
    """A road that checks collisions of the ego with every vehicle (O(n), highway-env's polygon
    test); traffic keeps lanes and never collides with itself, so traffic pairs are skipped."""

    def step(self, dt: float) -> None:
        """Step every vehicle, then test ego-vs-traffic collisions."""
        for vehicle in self.vehicles:
            vehicle.step(dt)
        ego = self.vehicles[0]
        for other in self.vehicles[1:]:
            ego.handle_collisions(other, dt)


class PhysicalContinuousAction(ActionType):
    """Continuous [acceleration m/s^2, steering rad] in physical units by default.

    With ``normalized=True`` the space is [-1, 1]^2, mapped linearly onto the physical ranges
    (what SB3 recommends for its continuous-action agents). Out-of-bounds values are clipped to
    the box; non-finite values or a wrong shape raise ``ValueError`` so a NaN never reaches the
    vehicle state.
    """

    def __init__(self, env: AbstractEnv, acceleration_range: tuple[float, float],
                 steering_range: tuple[float, float], normalized: bool = False, **kwargs: Any) -> None:
        super().__init__(env)
        self.physical_low = np.array([acceleration_range[0], steering_range[0]], dtype=np.float64)
        self.physical_high = np.array([acceleration_range[1], steering_range[1]], dtype=np.float64)
        self.normalized = normalized
        self.low = -np.ones(2) if normalized else self.physical_low
        self.high = np.ones(2) if normalized else self.physical_high
        self.last_action = np.zeros(2, dtype=np.float32)

    def space(self) -> spaces.Box:
        return spaces.Box(self.low.astype(np.float32), self.high.astype(np.float32), shape=(2,), dtype=np.float32)

    def to_physical(self, action: np.ndarray) -> np.ndarray:
        """Map a clipped action of this space to [acceleration m/s^2, steering rad]."""
        if not self.normalized:
            return action
        return self.physical_low + (action + 1.0) * 0.5 * (self.physical_high - self.physical_low)

    @property
    def vehicle_class(self) -> type:
        return EgoVehicle

    def clip(self, action: Any) -> np.ndarray:
        """Validate and clip an action to the box."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,):
            raise ValueError(f"action must have shape (2,) = [acceleration, steering], got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action {a.tolist()} contains NaN or infinity")
        return np.clip(a, self.low, self.high)

    def act(self, action: np.ndarray) -> None:
        a = self.to_physical(self.clip(action))
        self.controlled_vehicle.act({"acceleration": float(a[0]), "steering": float(a[1])})
        self.last_action = a.astype(np.float32)


class FeatureObservation(ObservationType):
    """The paper's feature vector (section III-B) plus presence flags and the ego's lateral
    offset and heading; layout in :mod:`overtake_env.features`."""

    def __init__(self, env: OvertakeEnv, layout: FeatureLayout) -> None:
        super().__init__(env)
        self.layout = layout

    def space(self) -> spaces.Box:
        low, high = self.layout.bounds()
        return spaces.Box(low, high, dtype=np.float32)

    def observe(self) -> np.ndarray:
        return self.env.feature_observation(self.layout)


@dataclass(frozen=True)
class StepKinematics:
    """Ego kinematics over the last control step, from the true states."""

    acceleration: float = 0.0
    jerk: float = 0.0
    yaw_rate: float = 0.0
    lateral_acceleration: float = 0.0
    progress: float = 0.0


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


class OvertakeEnv(AbstractEnv):
    """Overtake a slow vehicle on a straight multi-lane road (the paper's scenario, sections III-A, IV).

    ## Description
    The ego drives at 12-15 m/s behind a slow front vehicle (5-8 m/s) in its lane; traffic in the
    adjacent lane may cut the passing window short. All traffic drives at constant velocity. The
    task is to pass the front vehicle and return to its lane without colliding. Simulated on
    highway-env (kinematic bicycle ego, polygon collision check), 10 Hz control by default.

    ## Observation Space
    ``Box(5n+3,)`` float32, n = ``observation.observed_vehicles`` (6). Frame: x along the road,
    y across it (+y towards higher lane indices, i.e. to the ego's right), SI units.

    | index | meaning | min | max | unit |
    |---|---|---|---|---|
    | 2i, 2i+1 (i < n) | x_i, y_i: relative position of traffic vehicle i (nearest first) | -D, -16 | D, 16 | m |
    | 2n + i | d_i: distance to vehicle i | 0 | hypot(D, 16) | m |
    | 3n | V_0: ego speed | 0 | 40 | m/s |
    | 3n+1+i | V_i: longitudinal velocity of vehicle i (negative = oncoming) | -40 | 40 | m/s |
    | 4n+1+i | presence flag of slot i | 0 | 1 | - |
    | 5n+1 | ego lateral position (0 = centre of lane 0) | -16 | 16 | m |
    | 5n+2 | ego heading relative to the road | -pi | pi | rad |

    D = ``observation.max_distance`` (150 m). Traffic positions and velocities carry Gaussian
    perception noise (``noise_position_std``, ``noise_velocity_std``); the ground truth is in
    ``info["traffic"]``. Empty slots: x = d = D, y = V = 0, presence 0.
    With ``config={"observation": {"type": "kinematics"}}`` highway-env's Kinematics observation is used.

    ## Action Space
    ``Box([-5, -0.5], [5, 0.5])`` float32: longitudinal acceleration [m/s^2] and front-wheel
    steering angle [rad] (``acceleration_range``, ``steering_range``). Values outside the box are
    clipped; NaN/inf raise ``ValueError``. The ego cannot reverse (speed is clamped at 0).
    ``config={"action": {"type": "continuous", "normalized": True}}``: the same in ``[-1, 1]^2``,
    mapped linearly onto the physical ranges (the form SB3's continuous agents expect).
    ``config={"action": {"type": "discrete_meta"}}``: highway-env's DiscreteMetaAction
    (LANE_LEFT, IDLE, LANE_RIGHT, FASTER, SLOWER) over ``target_speeds``.

    ## Reward
    Per step, H = ``duration`` seconds:
    ``progress = dx / (reference_speed * H)`` (dx: true advance along the road in this step;
    driving a whole episode at ``reference_speed`` sums to 1; stopping earns 0, reversing is
    impossible), ``comfort = -comfort_weight * (min(|jerk|/4.13, 1) + min(|a_lat|/4.89, 1)) / (2 H f)``
    (f = policy frequency; weaving costs lateral acceleration and earns no progress),
    ``collision_reward`` (-2) on a crash, ``offroad_reward`` (-2) on leaving the road, and on success
    ``success_reward + (H - t) / H``: the bonus plus the progress the truncated remainder could
    have earned, so finishing early never loses reward. Terms are in ``info["rewards"]``.

    ## Starting State
    Random per seed (``np_random``): see :mod:`overtake_env.scenario`, or an explicit scenario via
    ``reset(options={"scenario": spec})``.

    ## Episode End
    Terminated on a collision of the ego with any vehicle (highway-env's polygon check), on leaving
    the road (ego centre outside the outer lane edges), or on success: the ego's centre is
    ``LENGTH + success_margin`` (5 + 10 m) ahead of the front vehicle's and the ego is within
    ``success_lateral_tolerance`` (1 m) of that vehicle's lane centre (``info["is_success"] = True``).
    Truncated when the simulated time reaches ``duration``.

    ## Arguments
    ``gym.make("overtake-v0", config={...}, render_mode=None | "rgb_array" | "human")``; every
    config key is validated (``overtake_env.config``): unknown keys or bad values raise ``ValueError``.

    ## Version History
    * v0: initial release.
    """

    @classmethod
    def default_config(cls) -> dict:
        config = super().default_config()
        config.update(
            {
                "observation": {"type": "features", "observed_vehicles": 6, "max_distance": 150.0},
                "action": {"type": "continuous"},
                "scenario": "overtake",
                "lanes_count": 2,
                "vehicles_count": 3,
                "duration": 30.0,
                "simulation_frequency": 10,
                "policy_frequency": 10,
                "ego_speed_range": [12.0, 15.0],
                "traffic_speed_range": [5.0, 8.0],
                "front_gap_range": [20.0, 40.0],
                "road_length": 2000.0,
                "noise_position_std": 0.1,
                "noise_velocity_std": 0.1,
                "success_margin": 10.0,
                "success_lateral_tolerance": 1.0,
                "reference_speed": 15.0,
                "collision_reward": -2.0,
                "offroad_reward": -2.0,
                "success_reward": 1.0,
                "comfort_weight": 0.5,
                "acceleration_range": [-5.0, 5.0],
                "steering_range": [-0.5, 0.5],
                "target_speeds": [4.0, 8.0, 12.0, 16.0, 20.0],
                "screen_width": 800,
                "screen_height": 200,
                "centering_position": [0.3, 0.5],
                "scaling": 5.0,
            }
        )
        return config

    def __init__(self, config: dict | None = None, render_mode: str | None = None) -> None:
        self._scenario_option: dict | None = None
        self.scenario: dict = {}
        self._kinematics = StepKinematics()
        super().__init__(config=config, render_mode=render_mode)

    # ------------------------------------------------------------------ configuration
    def configure(self, config: dict | None) -> None:
        """Merge ``config`` into the current config and validate the result (``ValueError`` on bad input)."""
        if config is not None and not isinstance(config, dict):
            raise TypeError(f"config must be a dict, got {type(config).__name__}")
        merged = validate_config({**self.config, **(config or {})})
        if merged["offscreen_rendering"] is None:
            merged["offscreen_rendering"] = self.render_mode != "human"
        self.config = merged

    def define_spaces(self) -> None:
        obs_cfg = self.config["observation"]
        if obs_cfg["type"] == "features":
            layout = FeatureLayout(
                n=obs_cfg["observed_vehicles"],
                max_distance=float(obs_cfg["max_distance"]),
                max_lateral=float(LANE_WIDTH * (self.config["lanes_count"] + 1)),
            )
            self.observation_type = FeatureObservation(self, layout)
        else:
            self.observation_type = observation_factory(self, obs_cfg)
        if self.config["action"]["type"] == "continuous":
            self.action_type = PhysicalContinuousAction(
                self, self.config["acceleration_range"], self.config["steering_range"],
                normalized=self.config["action"]["normalized"],
            )
        else:
            self.action_type = DiscreteMetaAction(self, target_speeds=self.config["target_speeds"])
        self.observation_space = self.observation_type.space()
        self.action_space = self.action_type.space()

    @property
    def feature_layout(self) -> FeatureLayout | None:
        """The observation layout when the feature observation is used (else ``None``)."""
        return getattr(self.observation_type, "layout", None)

    # ------------------------------------------------------------------ reset
    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[Any, dict]:
        """Reset to a random scenario of this variant, or ``options["scenario"]`` when given."""
        if options is not None:
            if not isinstance(options, dict):
                raise TypeError(f"options must be a dict, got {type(options).__name__}")
            unknown = set(options) - {"config", "scenario"}
            if unknown:
                raise ValueError(f"unknown reset option(s) {sorted(unknown)}; allowed: ['config', 'scenario']")
        self._scenario_option = (options or {}).get("scenario")
        return super().reset(seed=seed, options=options)

    def _reset(self) -> None:
        cfg = self.config
        if self._scenario_option is not None:
            spec = validate_scenario(self._scenario_option, cfg["lanes_count"], cfg["road_length"])
        else:
            spec = generate_scenario(cfg["scenario"], self.np_random, cfg)
        self.scenario = spec
        self.road = EgoRoad(
            network=RoadNetwork.straight_road_network(cfg["lanes_count"], length=cfg["road_length"], speed_limit=30),
            np_random=self.np_random,
            record_history=cfg["show_trajectories"],
        )
        lane_y = lambda lane: LANE_WIDTH * lane  # noqa: E731 (straight road: lane centre line)
        ego_cls = self.action_type.vehicle_class
        if self.config["action"]["type"] == "discrete_meta":
            ego_cls = functools.partial(EgoMDPVehicle, target_speeds=cfg["target_speeds"])
        ego_spec = spec["ego"]
        ego = ego_cls(self.road, [ego_spec["x"], lane_y(ego_spec["lane"])], 0.0, ego_spec["speed"])
        self.road.vehicles.append(ego)
        self.controlled_vehicles = [ego]
        for v in spec["vehicles"]:
            heading = math.pi if v.get("oncoming", False) else 0.0
            self.road.vehicles.append(TrafficVehicle(self.road, [v["x"], lane_y(v["lane"])], heading, v["speed"]))
        front = front_vehicle_index(spec)
        self.front_vehicle = None if front is None else self.road.vehicles[1 + front]
        if self.front_vehicle is not None:
            self.front_vehicle.paint = FRONT_COLOR
        self.front_lane_y = lane_y(ego_spec["lane"])
        self._kinematics = StepKinematics()

    # ------------------------------------------------------------------ step
    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        """Apply ``action`` for one control period (validated: NaN raises, out-of-box is clipped)."""
        if self.road is None or self.vehicle is None:
            raise RuntimeError("call reset() before step()")
        if isinstance(self.action_type, PhysicalContinuousAction):
            action = self.action_type.clip(action)
        else:
            action = self._discrete_action(action)
        ego = self.vehicle
        before = (ego.position[0], ego.speed, ego.heading, self._kinematics.acceleration)
        dt = 1.0 / self.config["policy_frequency"]
        self.time += dt
        self._simulate(action)
        acceleration = (ego.speed - before[1]) / dt
        yaw_rate = _wrap(ego.heading - before[2]) / dt
        self._kinematics = StepKinematics(
            acceleration=acceleration,
            jerk=(acceleration - before[3]) / dt,
            yaw_rate=yaw_rate,
            lateral_acceleration=ego.speed * yaw_rate,
            progress=ego.position[0] - before[0],
        )
        obs = self.observation_type.observe()
        reward = self._reward(action)
        terminated = self._is_terminated()
        truncated = self._is_truncated() and not terminated
        info = self._info(obs, action)
        if self.render_mode == "human":
            self.render()
        return obs, reward, bool(terminated), bool(truncated), info

    def _discrete_action(self, action: Any) -> int:
        """Validate a DiscreteMetaAction index (an integer in [0, n))."""
        a = np.asarray(action)
        if a.size != 1 or not np.issubdtype(a.dtype, np.integer) or not self.action_space.contains(int(a.reshape(()))):
            raise ValueError(f"action {action!r} is not an integer in [0, {self.action_space.n})")
        return int(a.reshape(()))

    # ------------------------------------------------------------------ observation
    def traffic_state(self) -> np.ndarray:
        """Ground-truth traffic states, shape (m, 5): x, y, vx, vy, heading."""
        traffic = self.road.vehicles[1:]
        if not traffic:
            return np.zeros((0, 5))
        return np.array([[v.position[0], v.position[1], *v.velocity, v.heading] for v in traffic])

    def feature_observation(self, layout: FeatureLayout) -> np.ndarray:
        """Encode the (noisy) feature vector of section III-B; noise is drawn from ``np_random``."""
        ego = self.vehicle
        truth = self.traffic_state()
        rel = truth[:, :2] - ego.position
        noise = self.np_random.normal(size=(len(truth), 3))
        rel_noisy = rel + self.config["noise_position_std"] * noise[:, :2]
        vx_noisy = truth[:, 2] + self.config["noise_velocity_std"] * noise[:, 2]
        visible = np.abs(rel[:, 0]) <= layout.max_distance
        order = np.argsort(np.hypot(rel[:, 0], rel[:, 1]), kind="stable")
        order = order[visible[order]]
        return layout.encode(rel_noisy[order], vx_noisy[order], ego.speed, ego.position[1], _wrap(ego.heading))

    # ------------------------------------------------------------------ episode end and metrics
    def _offroad(self) -> bool:
        y = self.vehicle.position[1]
        return not (-LANE_WIDTH / 2 <= y <= LANE_WIDTH * (self.config["lanes_count"] - 0.5))

    def _success(self) -> bool:
        front = self.front_vehicle
        if front is None or self.vehicle.crashed:
            return False
        ahead = self.vehicle.position[0] - front.position[0] >= Vehicle.LENGTH + self.config["success_margin"]
        in_lane = abs(self.vehicle.position[1] - self.front_lane_y) <= self.config["success_lateral_tolerance"]
        return bool(ahead and in_lane)

    def _min_ttc(self) -> float:
        """Time to collision with the vehicles whose lateral extent overlaps the ego's [s] (inf if none closes in)."""
        truth = self.traffic_state()
        if not len(truth):
            return math.inf
        ego = self.vehicle
        dx = truth[:, 0] - ego.position[0]
        overlap = np.abs(truth[:, 1] - ego.position[1]) < Vehicle.WIDTH
        closing = np.sign(dx) * (ego.velocity[0] - truth[:, 2])
        gap = np.abs(dx) - Vehicle.LENGTH
        valid = overlap & (closing > 1e-9)
        if not valid.any():
            return math.inf
        return float(np.min(np.maximum(gap[valid], 0.0) / closing[valid]))

    def _rewards(self, action: Any) -> dict[str, float]:
        cfg = self.config
        k = self._kinematics
        horizon = cfg["duration"]
        comfort = (min(abs(k.jerk) / NUPLAN_JERK, 1.0) + min(abs(k.lateral_acceleration) / NUPLAN_LAT_ACC, 1.0)) / 2
        success = self._success()
        return {
            "progress": k.progress / (cfg["reference_speed"] * horizon),
            "comfort": -cfg["comfort_weight"] * comfort / (horizon * cfg["policy_frequency"]),
            "collision": cfg["collision_reward"] * float(self.vehicle.crashed),
            "offroad": cfg["offroad_reward"] * float(self._offroad()),
            "success": (cfg["success_reward"] + max(horizon - self.time, 0.0) / horizon) * float(success),
        }

    def _reward(self, action: Any) -> float:
        return float(sum(self._rewards(action).values()))

    def _is_terminated(self) -> bool:
        return bool(self.vehicle.crashed or self._offroad() or self._success())

    def _is_truncated(self) -> bool:
        return bool(self.time >= self.config["duration"] - 1e-9)

    def _info(self, obs: Any, action: Any | None = None) -> dict:
        ego = self.vehicle
        k = self._kinematics
        front = self.front_vehicle
        return {
            "speed": float(ego.speed),
            "crashed": bool(ego.crashed),
            "offroad": self._offroad(),
            "is_success": self._success(),
            "acceleration": float(k.acceleration),
            "jerk": float(k.jerk),
            "lateral_acceleration": float(k.lateral_acceleration),
            "yaw_rate": float(k.yaw_rate),
            "min_ttc": self._min_ttc(),
            "front_distance": math.inf if front is None else float(front.position[0] - ego.position[0] - Vehicle.LENGTH),
            "progress": float(ego.position[0] - self.scenario["ego"]["x"]),
            "time": float(self.time),
            "lane_index": int(round(ego.position[1] / LANE_WIDTH)),
            "ego_state": np.array([ego.position[0], ego.position[1], ego.heading, ego.speed]),
            "traffic": self.traffic_state(),
            "rewards": self._rewards(action),
        }


class OvertakeSlowdownEnv(OvertakeEnv):
    """The passing lane is occupied beside the front vehicle, so overtaking is unsafe for part of
    the episode (paper Fig. 8): slow down and follow, then pass once the blocker has pulled ahead."""

    @classmethod
    def default_config(cls) -> dict:
        config = super().default_config()
        config.update({"scenario": "slowdown", "duration": 45.0, "vehicles_count": 3, "front_gap_range": [15.0, 30.0]})
        return config


class OvertakeDenseEnv(OvertakeEnv):
    """Three lanes and up to 6 traffic vehicles with random lanes, gaps and speeds."""

    @classmethod
    def default_config(cls) -> dict:
        config = super().default_config()
        config.update({"scenario": "dense", "lanes_count": 3, "vehicles_count": 6, "duration": 40.0})
        return config


class OvertakeTwoWayEnv(OvertakeEnv):
    """Two lanes; the passing lane (lane 0) carries oncoming traffic (a real overtaking risk)."""

    @classmethod
    def default_config(cls) -> dict:
        config = super().default_config()
        config.update({"scenario": "twoway", "vehicles_count": 3, "duration": 40.0})
        return config
