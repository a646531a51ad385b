"""Stage 5, verification: the time-parameterised plan against every predicted vehicle.

The chosen candidate's time-scaled trajectory (eqs. 6-15) is checked at its own sample times
against the constant-velocity prediction of every observed vehicle over ``plan_check_horizon``
seconds, with the VO's collision ellipse (:func:`planners.geometry.ellipse_semi_axes`) shrunk
by :data:`PLAN_CHECK_SHRINK` (:func:`trajectory_collides`, the planner's check today), or (opt-in,
issue 19) over the plan's whole duration with heading-aware oriented rectangles, the env's own
footprints, by the separating-axis test (:func:`oriented_plan_conflict`).
"""

from __future__ import annotations

import math

import numpy as np

from planners.geometry import VEHICLE_LENGTH, VEHICLE_WIDTH, inside_ellipse
from planners.trajectory import TimedTrajectory

__all__ = ["ORIENTED_CHECK_STEP", "PLAN_CHECK_SHRINK", "oriented_plan_conflict", "oriented_trajectory_collides",
           "trajectory_collides"]

PLAN_CHECK_SHRINK = 0.9
"""The final-trajectory check uses the VO ellipse shrunk by this factor: the VO keeps a 10 %
margin, so a plan that follows at the VO boundary is not flagged by rounding."""


def trajectory_collides(traj: TimedTrajectory, traffic_position: np.ndarray, traffic_velocity: np.ndarray,
                        semi_axes: np.ndarray, horizon: float) -> bool:
    """Whether the time-parameterised plan enters any traffic vehicle's ellipse within ``horizon`` s
    (constant-velocity prediction at the plan's own times): the check of the final trajectory."""
    if len(traffic_position) == 0:
        return False
    keep = traj.t <= horizon
    t = traj.t[keep]
    ego = np.stack([traj.x[keep], traj.y[keep]], axis=1)  # (k, 2)
    other = traffic_position[:, None, :] + t[None, :, None] * traffic_velocity[:, None, :]  # (n, k, 2)
    rel = ego[None] - other
    return bool(inside_ellipse(rel[..., 0], rel[..., 1], semi_axes).any())


ORIENTED_CHECK_STEP = 0.02
"""[s] default longest time step of :func:`oriented_plan_conflict`: at a relative speed of 30 m/s
(an oncoming car) the ego footprint grows by at most 0.3 m, at 5 m/s by 0.05 m (plus the rotation term)."""

_HALF = np.array([VEHICLE_LENGTH, VEHICLE_WIDTH]) / 2.0
_EGO_RADIUS = math.hypot(VEHICLE_LENGTH, VEHICLE_WIDTH) / 2.0  # farthest body point from the centre


def _check_times(traj: TimedTrajectory, max_step: float) -> np.ndarray:
    """Interval ends: the plan's sample times and a uniform grid of step <= ``max_step``, merged, so
    that every interval lies within one interval of the plan (where its poses are linear in t)."""
    if isinstance(max_step, bool) or not isinstance(max_step, (int, float)) or not (
            math.isfinite(max_step) and max_step > 0.0):
        raise ValueError(f"max_step must be a finite number > 0, got {max_step!r}")
    t0, t1 = float(traj.t[0]), float(traj.t[-1])
    n = max(int(math.ceil((t1 - t0) / max_step)), 1)
    return np.union1d(traj.t, np.linspace(t0, t1, n + 1))


def _reach(axis: np.ndarray, half_extents: tuple, directions: tuple) -> np.ndarray:
    """Half-width of the projection onto ``axis`` of rectangles with these half extents along these unit directions."""
    return sum(ext * np.abs(np.sum(e * axis, axis=-1)) for ext, e in zip(half_extents, directions, strict=True))


def oriented_plan_conflict(traj: TimedTrajectory, traffic_position: np.ndarray, traffic_velocity: np.ndarray, *,
                           position_sigma: float = 0.0, k_sigma: float = 0.0, traffic_heading: np.ndarray | None = None,
                           max_step: float = ORIENTED_CHECK_STEP) -> tuple[int, float] | None:
    """First (vehicle index, time [s]) at which the plan may overlap a predicted vehicle, or None:
    the time-parameterised plan over its whole duration against the constant-velocity prediction
    ``p + t v`` of every vehicle (``t`` on the plan's clock), both as the env's oriented
    ``VEHICLE_LENGTH`` x ``VEHICLE_WIDTH`` rectangles (ego heading from the plan; a vehicle's from
    ``traffic_heading`` or its velocity), each vehicle's inflated by ``k_sigma * position_sigma`` on
    every side; separating-axis test vectorised over vehicles x intervals.

    Between samples the plan is the linear interpolation of its poses (:meth:`TimedTrajectory.at`).
    No overlap between samples is missed: each interval of the check grid (plan samples plus a grid
    of step <= ``max_step``) is tested once, at its midpoint, with the ego rectangle grown by
    ``(|dp_rel| + r |dtheta|) / 2`` on every side, where ``dp_rel`` is the change of the ego
    position relative to the vehicle over the interval (both move linearly in it), ``dtheta`` the
    heading change and ``r`` the ego's half diagonal: a body point moves by at most that from the
    midpoint pose during the interval, so an overlap at any time in it is an overlap of the grown
    rectangle at the midpoint. ``max_step`` only trades conservatism (the growth) for work.
    """
    position = np.asarray(traffic_position, dtype=np.float64).reshape(-1, 2)
    velocity = np.asarray(traffic_velocity, dtype=np.float64).reshape(-1, 2)
    if position.shape != velocity.shape:
        raise ValueError(f"traffic_position and traffic_velocity must have the same shape (n, 2), got "
                         f"{position.shape} and {velocity.shape}")
    if not (np.isfinite(position).all() and np.isfinite(velocity).all()):
        raise ValueError("traffic_position and traffic_velocity must be finite")
    inflation = float(k_sigma) * float(position_sigma)
    if not (math.isfinite(inflation) and inflation >= 0.0):
        raise ValueError(f"k_sigma * position_sigma must be finite and >= 0, got {k_sigma!r} * {position_sigma!r}")
    if len(position) == 0:
        return None
    heading_b = np.arctan2(velocity[:, 1], velocity[:, 0]) if traffic_heading is None else (
        np.asarray(traffic_heading, dtype=np.float64).reshape(-1))
    if heading_b.shape != (len(position),):
        raise ValueError(f"traffic_heading must have shape ({len(position)},), got {heading_b.shape}")
    ends = _check_times(traj, max_step)
    ego_x = np.interp(ends, traj.t, traj.x)
    ego_y = np.interp(ends, traj.t, traj.y)
    theta = np.interp(ends, traj.t, traj.heading)
    h = np.diff(ends)  # (m,)
    mid = 0.5 * (ends[:-1] + ends[1:])
    ego_mid = np.stack([0.5 * (ego_x[:-1] + ego_x[1:]), 0.5 * (ego_y[:-1] + ego_y[1:])], axis=-1)  # (m, 2)
    dp_ego = np.stack([np.diff(ego_x), np.diff(ego_y)], axis=-1)  # (m, 2)
    dp_rel = dp_ego[None] - velocity[:, None, :] * h[None, :, None]  # (n, m, 2)
    grow = 0.5 * (np.hypot(dp_rel[..., 0], dp_rel[..., 1]) + _EGO_RADIUS * np.abs(np.diff(theta))[None])  # (n, m)
    d = position[:, None, :] + mid[None, :, None] * velocity[:, None, :] - ego_mid[None]  # (n, m, 2)
    # Only pairs whose circumscribed circles meet can overlap: the exact test runs on those.
    near = np.hypot(d[..., 0], d[..., 1]) <= _EGO_RADIUS * 2.0 + math.sqrt(2.0) * (grow + inflation)
    vehicle, interval = np.nonzero(near)  # row-major: sorted by vehicle, then interval
    if len(vehicle) == 0:
        return None
    d, grow = d[vehicle, interval], grow[vehicle, interval]  # (p, 2), (p,)
    theta_a = 0.5 * (theta[interval] + theta[interval + 1])
    ua = np.stack([np.cos(theta_a), np.sin(theta_a)], axis=-1)  # (p, 2)
    na = np.stack([-ua[:, 1], ua[:, 0]], axis=-1)
    ub = np.stack([np.cos(heading_b[vehicle]), np.sin(heading_b[vehicle])], axis=-1)
    nb = np.stack([-ub[:, 1], ub[:, 0]], axis=-1)
    extents = (_HALF[0] + grow, _HALF[1] + grow, _HALF[0] + inflation, _HALF[1] + inflation)
    directions = (ua, na, ub, nb)
    overlap = np.ones(len(vehicle), dtype=bool)
    for axis in directions:  # separating-axis theorem: the 4 edge normals of two rectangles
        overlap &= np.abs(np.sum(d * axis, axis=-1)) <= _reach(axis, extents, directions)
    if not overlap.any():
        return None
    first = np.flatnonzero(overlap)[np.argmin(interval[overlap])]
    return int(vehicle[first]), float(ends[interval[first]])


def oriented_trajectory_collides(traj: TimedTrajectory, traffic_position: np.ndarray, traffic_velocity: np.ndarray,
                                 position_sigma: float = 0.0, k_sigma: float = 0.0,
                                 horizon: float = math.inf) -> bool:
    """Whether :func:`oriented_plan_conflict` finds a possible overlap over the plan's whole duration
    (or its first ``horizon`` seconds, :meth:`TimedTrajectory.head`)."""
    return oriented_plan_conflict(traj.head(horizon), traffic_position, traffic_velocity,
                                  position_sigma=position_sigma, k_sigma=k_sigma) is not None
