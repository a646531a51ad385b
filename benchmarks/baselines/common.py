"""Shared by the baselines: what a baseline may know about the env, the traffic decoded from the
observation, and highway-env's lane-keeping steering cascade.

Frame (as in :mod:`overtake_env.features`): x along the road, y across it, lane ``i`` centred
at ``y = 4 i`` m, +y towards higher lane indices. Traffic is reconstructed from the observation:
``x`` relative to the ego, ``y`` absolute (ego lateral + relative lateral), the lane of each
vehicle is its nearest lane centre. Units SI.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from highway_env.vehicle.controller import ControlledVehicle

from overtake_env.features import FeatureLayout
from planners.geometry import (  # shared with the paper planner: highway-env's sizes, the predict batch helper
    LANE_WIDTH,
    VEHICLE_LENGTH,
    single_observation,
)

__all__ = [
    "LANE_WIDTH",
    "VEHICLE_LENGTH",
    "checked_context",
    "DrivingContext",
    "LaneKeepingGains",
    "Scene",
    "lane_keeping_steering",
    "lane_of",
    "single_observation",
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
                raise ValueError(
                    f"{name} must be a finite pair (low, high) with low < high, got {getattr(self, name)!r}")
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
                "the baselines read the feature-vector observation; "
                f"got observation type {config['observation']['type']!r}"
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


def checked_context(context: Any) -> DrivingContext:
    """``context`` itself when it is a :class:`DrivingContext`, else a TypeError naming its type."""
    if not isinstance(context, DrivingContext):
        raise TypeError(f"context must be a DrivingContext, got {type(context).__name__}")
    return context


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
