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
from highway_env.road.road import RoadNetwork
from highway_env.vehicle.controller import MDPVehicle
from highway_env.vehicle.kinematics import Vehicle

from overtake_env.collisions import VehicleBox, at_fault_collision, in_one_lane
from overtake_env.config import validate_config
from overtake_env.features import FeatureLayout
from overtake_env.road import (
    CONSTANT,
    EGO_COLOR,
    FRONT_COLOR,
    EgoRoad,
    PaintedVehicle,
    ReactiveRoad,
    TrafficVehicle,
    axis_road_network,
    painted,
    vehicle_box,
    vehicle_class,
)
from overtake_env.scenario import MAX_VEHICLES, front_vehicle_index, generate_scenario, validate_scenario

LANE_WIDTH = StraightLane.DEFAULT_WIDTH
"""Lane width [m]; lane ``i`` is centred at ``y = LANE_WIDTH * i``."""
NUPLAN_JERK = 4.13
"""|longitudinal jerk| comfort bound used to normalise the comfort penalty [m/s^3] (nuPlan)."""
NUPLAN_LAT_ACC = 4.89
"""|lateral acceleration| comfort bound used to normalise the comfort penalty [m/s^2] (nuPlan)."""


class EgoVehicle(PaintedVehicle, Vehicle):
    """highway-env's kinematic bicycle, with brakes that stop the car instead of reversing it."""

    MIN_SPEED = 0.0
    paint = EGO_COLOR

    @property
    def target_speed(self) -> float:
        """The speed IDM/MOBIL traffic assumes the ego wants: its current speed (the policy's wish is unknown)."""
        return self.speed

    def step(self, dt: float) -> None:
        """Integrate the bicycle model (``Vehicle.step``) and clamp the speed at 0."""
        super().step(dt)
        self.speed = max(self.speed, 0.0)


class EgoMDPVehicle(PaintedVehicle, MDPVehicle):
    """highway-env's MDPVehicle (DiscreteMetaAction ego), painted as the ego."""

    paint = EGO_COLOR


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


def _check_one_way(spec: dict) -> None:
    """Reactive traffic drives the lanes' way: refuse a scenario with oncoming vehicles."""
    for i, v in enumerate(spec["vehicles"]):
        if v.get("oncoming", False):
            raise ValueError(
                f"scenario vehicles[{i}].oncoming = True is invalid with reactive traffic "
                f"(config['other_vehicles_type'] != {CONSTANT!r}): IDM/MOBIL vehicles follow the lanes' direction"
            )


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


class OvertakeEnv(AbstractEnv):
    """Overtake a slow vehicle on a straight multi-lane road (the paper's scenario, sections III-A, IV).

    ## Description
    The ego drives at 12-15 m/s behind a slow front vehicle (5-8 m/s) in its lane; traffic in the
    adjacent lane may cut the passing window short. All traffic drives at constant velocity
    (``other_vehicles_type="constant"``, the paper's assumption); ``overtake-reactive-v0`` is this
    scene with IDM traffic. The task is to pass the front vehicle and return to its lane without
    colliding. Simulated on highway-env (kinematic bicycle ego, polygon collision check), 10 Hz
    control by default.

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
    ``info["traffic"]``: shape (16, 5) = x, y, vx, vy, heading of each traffic vehicle in scenario
    order, zero-padded to a fixed 16 rows (so vector envs can stack infos), with
    ``info["traffic_present"]`` the (16,) mask of real rows (:func:`present_traffic` applies it).
    Empty slots: x = d = D, y = V = 0, presence 0.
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
    Truncated when the simulated time reaches ``duration``. Constant-velocity traffic is not
    checked against itself; reactive traffic is (every pair), and a traffic-traffic crash stops
    the two cars (highway-env) without ending the episode.

    Collision fields of every ``info`` (fixed shapes): ``collided_with`` (index of the traffic
    vehicle the ego hit, -1 if none), ``collision_dx``, ``collision_dy`` (its position minus the
    ego's at contact, road frame [m]; inf if none), ``ego_keeping_lane`` (the ego's footprint is
    inside one lane; at contact once it collided), ``at_fault_collision`` (nuPlan's rule,
    :func:`overtake_env.collisions.at_fault_collision`: being run into from behind, or while
    stopped, is not the ego's fault; a lateral hit is only while the ego straddles lanes) and
    ``traffic_collisions`` (traffic-traffic collisions so far, each pair once).

    ## Arguments
    ``gym.make("overtake-v0", config={...}, render_mode=None | "rgb_array" | "human")``; every
    config key is validated (``overtake_env.config``), also edits of ``env.unwrapped.config`` at
    the next reset: unknown keys or bad values raise ``ValueError``. ``other_vehicles_type``:
    ``"constant"`` or the import path of a highway-env ``IDMVehicle`` subclass (each traffic
    vehicle's IDM target speed is its scenario speed).

    ## Version History
    * v0: initial release. Later additions that leave every episode unchanged: the collision
      fields of ``info``, ``info["traffic"]`` padded to 16 rows with ``info["traffic_present"]``,
      ``other_vehicles_type`` (was ignored; now ``"constant"`` by default).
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
                "other_vehicles_type": CONSTANT,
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
        self.configure(None)  # re-validates edits made to env.unwrapped.config since the last reset
        return super().reset(seed=seed, options=options)

    def _reset(self) -> None:
        cfg = self.config
        if self._scenario_option is not None:
            spec = validate_scenario(self._scenario_option, cfg["lanes_count"], cfg["road_length"])
        else:
            spec = generate_scenario(cfg["scenario"], self.np_random, cfg)
        traffic_cls = vehicle_class(cfg["other_vehicles_type"])
        if traffic_cls is not None:
            _check_one_way(spec)
        self.scenario = spec
        if traffic_cls is None:
            road_cls = EgoRoad
            network = RoadNetwork.straight_road_network(cfg["lanes_count"], length=cfg["road_length"], speed_limit=30)
        else:  # no speed limit: IDM's target speed is the scenario speed
            road_cls, network = ReactiveRoad, axis_road_network(cfg["lanes_count"], cfg["road_length"], None)
        self.road = road_cls(network=network, np_random=self.np_random, record_history=cfg["show_trajectories"])
        lane_y = lambda lane: LANE_WIDTH * lane  # noqa: E731 (straight road: lane centre line)
        ego_cls = self.action_type.vehicle_class
        if self.config["action"]["type"] == "discrete_meta":
            ego_cls = functools.partial(EgoMDPVehicle, target_speeds=cfg["target_speeds"])
        ego_spec = spec["ego"]
        ego = ego_cls(self.road, [ego_spec["x"], lane_y(ego_spec["lane"])], 0.0, ego_spec["speed"])
        self.road.vehicles.append(ego)
        self.controlled_vehicles = [ego]
        for v in spec["vehicles"]:
            position = [v["x"], lane_y(v["lane"])]
            if traffic_cls is None:
                heading = math.pi if v.get("oncoming", False) else 0.0
                self.road.vehicles.append(TrafficVehicle(self.road, position, heading, v["speed"]))
            else:
                self.road.vehicles.append(
                    painted(traffic_cls)(self.road, position, heading=0.0, speed=v["speed"], target_speed=v["speed"])
                )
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
        truth = self.traffic_state()
        padded_traffic = np.zeros((MAX_VEHICLES, 5))
        padded_traffic[: len(truth)] = truth
        present = np.arange(MAX_VEHICLES) < len(truth)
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
            "front_distance": (
                math.inf if front is None else float(front.position[0] - ego.position[0] - Vehicle.LENGTH)
            ),
            "progress": float(ego.position[0] - self.scenario["ego"]["x"]),
            "time": float(self.time),
            "lane_index": int(round(ego.position[1] / LANE_WIDTH)),
            "ego_state": np.array([ego.position[0], ego.position[1], ego.heading, ego.speed]),
            "traffic": padded_traffic,
            "traffic_present": present,
            "rewards": self._rewards(action),
            **self._collision_info(),
        }

    def _ego_keeping_lane(self, box: VehicleBox) -> bool:
        return in_one_lane(box.y, box.heading, box.length, box.width, LANE_WIDTH, self.config["lanes_count"])

    def _collision_info(self) -> dict:
        """The fixed-shape collision fields of ``info`` (see the class docstring, Episode End)."""
        hit = self.road.ego_collision
        if hit is None:
            return {
                # inf, not nan: gymnasium's check_env compares infos with == (and nan != nan)
                "collided_with": -1, "collision_dx": math.inf, "collision_dy": math.inf,
                "ego_keeping_lane": self._ego_keeping_lane(vehicle_box(self.vehicle)),
                "at_fault_collision": False, "traffic_collisions": int(self.road.traffic_collisions),
            }
        keeping = self._ego_keeping_lane(hit.ego)
        return {
            "collided_with": int(hit.index),
            "collision_dx": hit.other.x - hit.ego.x, "collision_dy": hit.other.y - hit.ego.y,
            "ego_keeping_lane": keeping, "at_fault_collision": at_fault_collision(hit.ego, hit.other, keeping),
            "traffic_collisions": int(self.road.traffic_collisions),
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


class OvertakeReactiveEnv(OvertakeEnv):
    """The overtake-v0 scene with reactive traffic: IDM car following, no lane changes.

    ## Description
    The scenarios of ``overtake-v0`` (same seed, same scenario), but every traffic vehicle is
    highway-env's IDM driver (``other_vehicles_type="overtake_env.road.LaneKeepingIDMVehicle"``:
    ``IDMVehicle`` with MOBIL lane changes off) whose target speed is its scenario speed: it keeps
    that speed on a free lane and brakes for whatever is ahead of it in its lane, the ego
    included. A car behind a braking ego brakes too instead of running into it; a car in the
    passing lane brakes when the ego cuts in front of it. nuPlan's reactive closed loop, on the
    paper's scene.

    ## Observation Space
    As ``overtake-v0``: ``Box(5n+3,)`` float32, the paper's feature vector plus presence flags,
    ego lateral position and heading (see :class:`OvertakeEnv`).

    ## Action Space
    As ``overtake-v0``: ``Box([-5, -0.5], [5, 0.5])`` [m/s^2, rad], or the normalized /
    discrete_meta options.

    ## Reward
    As ``overtake-v0`` (progress, comfort, collision, offroad, success terms in ``info["rewards"]``).

    ## Starting State
    As ``overtake-v0`` (the same generator; an explicit ``reset(options={"scenario": spec})``
    replays a scene, whose ``speed`` entries become the IDM target speeds).

    ## Episode End
    As ``overtake-v0``. Every pair of vehicles is checked for collisions (highway-env's polygon
    test); a traffic-traffic crash is counted in ``info["traffic_collisions"]`` and does not end the
    episode. ``info["at_fault_collision"]`` classifies an ego collision by nuPlan's rule.

    ## Arguments
    ``gym.make("overtake-reactive-v0", config={...})``, every key of ``overtake-v0``.

    ## Version History
    * v0: initial release.
    """

    @classmethod
    def default_config(cls) -> dict:
        config = super().default_config()
        config.update({"other_vehicles_type": "overtake_env.road.LaneKeepingIDMVehicle"})
        return config


class OvertakeDenseReactiveEnv(OvertakeDenseEnv):
    """The overtake-dense-v0 scene with reactive traffic: IDM car following and MOBIL lane changes.

    ## Description
    The scenarios of ``overtake-dense-v0`` (3 lanes, up to 6 traffic vehicles; same seed, same
    scenario), but every traffic vehicle is highway-env's ``IDMVehicle``
    (``other_vehicles_type="highway_env.vehicle.behavior.IDMVehicle"``): IDM car following with its
    scenario speed as target speed, and MOBIL lane changes (politeness 0, a change when it gains
    0.2 m/s^2 and imposes no more than 2 m/s^2 of braking on the new follower; the ego is assumed
    to want its current speed). Traffic may overtake slow cars, and may change into the lane the
    ego is about to use.

    ## Observation Space
    As ``overtake-dense-v0``: ``Box(5n+3,)`` float32 (see :class:`OvertakeEnv`).

    ## Action Space
    As ``overtake-v0``: ``Box([-5, -0.5], [5, 0.5])`` [m/s^2, rad], or the normalized /
    discrete_meta options.

    ## Reward
    As ``overtake-v0`` (terms in ``info["rewards"]``).

    ## Starting State
    As ``overtake-dense-v0`` (the same generator), or an explicit scenario via
    ``reset(options={"scenario": spec})``.

    ## Episode End
    As ``overtake-v0``, 40 s. Every pair of vehicles is checked for collisions (highway-env's
    polygon test); a traffic-traffic crash is counted in ``info["traffic_collisions"]`` and does not
    end the episode. ``info["at_fault_collision"]`` classifies an ego collision by nuPlan's rule.

    ## Arguments
    ``gym.make("overtake-dense-reactive-v0", config={...})``, every key of ``overtake-v0``.

    ## Version History
    * v0: initial release.
    """

    @classmethod
    def default_config(cls) -> dict:
        config = super().default_config()
        config.update({"other_vehicles_type": "highway_env.vehicle.behavior.IDMVehicle"})
        return config


def present_traffic(info: dict) -> np.ndarray:
    """The rows of ``info["traffic"]`` that hold a vehicle, shape (m, 5): x, y, vx, vy, heading."""
    return info["traffic"][info["traffic_present"]]
