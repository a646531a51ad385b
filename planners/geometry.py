"""Shared road and vehicle geometry of the planners and the baselines, and the observation batch
helper of every policy's ``predict``.

Vehicle size and lane width are highway-env's (``Vehicle.LENGTH``/``WIDTH``,
``StraightLane.DEFAULT_WIDTH``), which the environments simulate. Collision geometry (III-D):
two road-aligned 5 m x 2 m rectangles collide when the centre offset lies in their 10 m x 4 m
Minkowski sum, enclosed by the ellipse with semi-axes ``L sqrt 2`` and ``W sqrt 2`` (plus
``k_sigma`` perception sigmas).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from highway_env.road.lane import StraightLane
from highway_env.vehicle.kinematics import Vehicle

__all__ = [
    "LANE_WIDTH",
    "VEHICLE_LENGTH",
    "VEHICLE_WIDTH",
    "ellipse_semi_axes",
    "in_lane",
    "inside_ellipse",
    "single_observation",
]

VEHICLE_LENGTH = float(Vehicle.LENGTH)
"""[m] length of every simulated vehicle (highway-env's ``Vehicle.LENGTH``)."""
VEHICLE_WIDTH = float(Vehicle.WIDTH)
"""[m] width of every simulated vehicle (highway-env's ``Vehicle.WIDTH``)."""
LANE_WIDTH = float(StraightLane.DEFAULT_WIDTH)
"""[m] lane width; lane ``i`` is centred at ``y = LANE_WIDTH * i``."""


def ellipse_semi_axes(position_sigma: float | np.ndarray, k_sigma: float) -> np.ndarray:
    """Semi-axes [m] of the ellipse enclosing the 10 m x 4 m Minkowski sum of two vehicles, inflated by
    ``k_sigma`` position sigmas (III-D): ``position_sigma`` [m] one std for both axes or (2,) per axis (x, y)."""
    sigma = np.asarray(position_sigma, dtype=float)
    if sigma.shape not in ((), (2,)) or not np.all(np.isfinite(sigma)) or np.any(sigma < 0.0):
        raise ValueError(f"position_sigma must be a finite std >= 0 [m] or two of them (x, y), got {position_sigma!r}")
    base = np.array([VEHICLE_LENGTH, VEHICLE_WIDTH]) * math.sqrt(2.0)
    return base + k_sigma * sigma


def inside_ellipse(dx: np.ndarray, dy: np.ndarray, semi_axes: np.ndarray) -> np.ndarray:
    """Whether the relative positions (``dx``, ``dy``) [m] (broadcast together) lie strictly inside
    the road-aligned ellipse with ``semi_axes`` [m]: the collision test of the planner's final
    trajectory check and of the Frenet baseline (its VO is the same test in scaled coordinates)."""
    return np.hypot(np.asarray(dx) / semi_axes[0], np.asarray(dy) / semi_axes[1]) < 1.0


def in_lane(position: np.ndarray, y: float) -> np.ndarray:
    """(n,) the vehicles at ``position`` (n, 2) whose centre lies in the lane centred at lateral ``y``."""
    return np.abs(position[:, 1] - y) < LANE_WIDTH / 2


def single_observation(obs: Any, size: int, owner: str = "policy") -> tuple[np.ndarray, bool]:
    """One observation (size,) from ``obs`` of shape (size,) or an SB3 batch of one (1, size), and
    whether it was batched; ``ValueError`` (naming ``owner``) on another shape or a NaN/inf value."""
    arr = np.asarray(obs, dtype=np.float64)
    batched = arr.shape == (1, size)
    if not batched and arr.shape != (size,):
        raise ValueError(f"{owner}.predict: observation must have shape ({size},) or (1, {size}) (a batch of one), "
                         f"got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{owner}.predict: the observation contains NaN or infinity")
    return (arr[0] if batched else arr), batched
