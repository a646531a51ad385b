"""Trajectory tracker: a timed trajectory -> the env action [acceleration, steering] (paper Fig. 2,
the "control generation" step after section III-E).

The paper hands the time-scaled trajectory to the vehicle's control interface (section II-C); in
highway-env that interface is the kinematic bicycle model of ``Vehicle.step``::

    beta = arctan(tan(delta) / 2)        # slip angle at the vehicle centre
    x' = v cos(psi + beta),  y' = v sin(psi + beta)
    psi' = v sin(beta) / (L / 2),  v' = a

so the tracked point is the vehicle centre, it moves along the course angle ``psi + beta`` and
drives a circle of curvature ``kappa = 2 sin(beta) / L`` for a fixed steering angle.

Control law (pure pursuit + speed feed-forward):

* Lateral: exact pure pursuit for this model. The reference is the **nearest point** on the path
  (projection of the ego centre onto the sampled polyline), and the target is the point
  ``L_d = max(lookahead_min, lookahead_gain * |v|)`` further along the path (the path is extended
  straight along its first/last heading beyond its ends). The steering is the one whose circle, tangent to the
  course ``psi + beta`` it produces, passes through the target; see :func:`pure_pursuit_steering`.
  The nearest point (not the time reference) is used for steering because a longitudinal lag
  must not turn into a lateral error: steering towards a time-indexed point that is ahead or
  behind schedule cuts or overshoots the corner.
* Longitudinal: by **time**. The trajectory is time-parameterised (section III-E, the velocity
  obstacle checked it *at those times*), so ``a = a_ref(t) + k_v (v_ref(t + t_lead) - v) + k_s (s_ref(t) - s)``
  with ``s`` the ego's arc-length position from the nearest-point projection and ``s_ref(t)`` the
  planned one; the station term keeps the ego on schedule, the speed term damps it. The speed
  target leads by half a simulation step (``speed_reference_lead``), which cancels the
  ``a dt^2 / 2`` per-step position lag of highway-env's explicit Euler update.

Before ``t[0]`` the timed reference is the first sample; past the last one it continues at the
final speed along the final heading (zero acceleration), so a finished trajectory degrades to
lane keeping at constant speed.
Both outputs are clipped to the action bounds of :class:`TrackerConfig`; unless ``allow_reverse``,
the acceleration is also kept >= ``-speed / control_period`` so braking ends at standstill. SI units, road frame
of :mod:`overtake_env.features`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from planners._config import FromDictMixin, check_number
from planners.trajectory import TimedTrajectory

__all__ = [
    "TrackerConfig",
    "TrackingReference",
    "curvature_to_steering",
    "path_arc_length",
    "project_onto_path",
    "point_along_path",
    "pure_pursuit_steering",
    "tracking_reference",
    "track",
]


@dataclass(frozen=True)
class TrackerConfig(FromDictMixin):
    """Gains and bounds of the pure-pursuit + speed feed-forward tracker (SI units); ``from_dict``
    rejects unknown keys."""

    lookahead_gain: float = 0.6  # [s] lookahead distance per unit speed
    lookahead_min: float = 6.0  # [m] lookahead at low speed; > 0 keeps the geometry defined
    speed_gain: float = 1.0  # [1/s] proportional speed-error gain k_v
    station_gain: float = 0.25  # [1/s^2] along-track position-error gain k_s (0 disables)
    vehicle_length: float = 5.0  # [m] highway-env Vehicle.LENGTH
    acceleration_bounds: tuple[float, float] = (-5.0, 5.0)  # [m/s^2] env action bounds
    steering_bounds: tuple[float, float] = (-0.5, 0.5)  # [rad] env action bounds
    control_period: float = 0.1  # [s] time one action is held (the env's 10 Hz policy frequency)
    # [s] the speed target is v_ref(t + lead): highway-env's explicit Euler step moves the car with
    # the speed at the *start* of the step, so holding v_ref(t + dt/2) covers exactly the planned
    # distance under constant acceleration. Use 0 for a plant integrated finely within the period.
    speed_reference_lead: float = 0.05
    allow_reverse: bool = False  # False: never brake below standstill within one control period

    def __post_init__(self) -> None:
        for name, inclusive in (("lookahead_gain", True), ("lookahead_min", False), ("speed_gain", True),
                                ("station_gain", True), ("vehicle_length", False), ("control_period", False),
                                ("speed_reference_lead", True)):
            check_number("TrackerConfig", name, getattr(self, name), 0.0, inclusive)
        if not isinstance(self.allow_reverse, (bool, np.bool_)):
            raise ValueError(f"TrackerConfig.allow_reverse must be True or False, got {self.allow_reverse!r}")
        for name in ("acceleration_bounds", "steering_bounds"):
            b = getattr(self, name)
            try:
                low, high = (float(v) for v in b)
            except (TypeError, ValueError):
                raise ValueError(f"TrackerConfig.{name} must be a pair (low, high), got {b!r}") from None
            if not (math.isfinite(low) and math.isfinite(high) and low < high):
                raise ValueError(f"TrackerConfig.{name} must be finite with low < high, got {b!r}")
            object.__setattr__(self, name, (low, high))
        # |delta| < pi/2 keeps tan(delta) finite in the model.
        if max(abs(v) for v in self.steering_bounds) >= math.pi / 2:
            raise ValueError(
                f"TrackerConfig.steering_bounds must lie inside (-pi/2, pi/2), got {self.steering_bounds!r}"
            )


@dataclass(frozen=True)
class TrackingReference:
    """What the tracker aims at for one ego state: nearest point, lookahead target, timed reference."""

    s_nearest: float  # [m] arc length of the ego's projection onto the path
    # [m] signed ego offset from the path: + on the side of the tangent's counter-clockwise
    # normal (+y for a path along +x)
    cross_track_error: float
    target: np.ndarray  # (2,) [m] pure-pursuit target point
    lookahead: float  # [m] lookahead distance L_d
    s_ref: float  # [m] planned arc length at time t
    v_ref: float  # [m/s] planned speed at time t + speed_reference_lead
    a_ref: float  # [m/s^2] planned acceleration at time t


def _finite_scalar(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        if not (isinstance(value, np.ndarray) and value.shape == () and np.issubdtype(value.dtype, np.number)):
            raise TypeError(f"{name} must be a real number, got {type(value).__name__}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return value


def _check_trajectory(trajectory: Any) -> None:
    if not isinstance(trajectory, TimedTrajectory):
        raise TypeError(f"trajectory must be a TimedTrajectory, got {type(trajectory).__name__}")
    for name in ("t", "x", "y", "heading", "v", "a", "yaw_rate"):
        if not np.isfinite(np.asarray(getattr(trajectory, name), dtype=float)).all():
            raise ValueError(f"trajectory.{name} contains non-finite values")


def curvature_to_steering(curvature: float | np.ndarray, vehicle_length: float = 5.0) -> np.ndarray:
    """Exact inverse of the model's circle: kappa = 2 sin(beta)/L -> beta -> delta = arctan(2 tan beta)."""
    # |kappa L / 2| > 1 is a circle tighter than any steering angle can drive; saturate.
    beta = np.arcsin(np.clip(np.asarray(curvature, dtype=float) * vehicle_length / 2.0, -1.0, 1.0))
    return np.arctan(2.0 * np.tan(beta))


def path_arc_length(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Cumulative arc length of the polyline through the samples (x_k, y_k), starting at 0."""
    return np.concatenate(([0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))))


def _direction(heading: float) -> np.ndarray:
    return np.array([math.cos(heading), math.sin(heading)])


def project_onto_path(
    trajectory: TimedTrajectory, s: np.ndarray, x: float, y: float
) -> tuple[float, float]:
    """Nearest point to (x, y) on the polyline extended straight at both ends: (arc length, signed offset).

    The extensions follow the first/last heading, so an ego behind the start gets s < 0 and one
    past the end s > s_end: the along-track error stays meaningful outside the planned span.
    """
    pts = np.stack([np.asarray(trajectory.x, dtype=float), np.asarray(trajectory.y, dtype=float)], axis=1)
    p = np.array([x, y])
    far = 1e6  # [m] "infinite" ray length
    # Segment starts a and ends b: backward ray, the k-1 polyline segments, forward ray.
    a = np.concatenate([pts[:1] - far * _direction(trajectory.heading[0]), pts], axis=0)
    b = np.concatenate([pts, pts[-1:] + far * _direction(trajectory.heading[-1])], axis=0)
    s_start = np.concatenate(([-far], s))
    seg = b - a
    seg_len2 = np.einsum("ij,ij->i", seg, seg)
    safe = np.where(seg_len2 > 0.0, seg_len2, 1.0)  # zero-length segments (a stop) project to their start
    lam = np.clip(np.einsum("ij,ij->i", p - a, seg) / safe, 0.0, 1.0)
    lam = np.where(seg_len2 > 0.0, lam, 0.0)
    foot = a + lam[:, None] * seg
    d2 = np.einsum("ij,ij->i", p - foot, p - foot)
    k = int(np.argmin(d2))
    seg_len = math.sqrt(seg_len2[k])
    s_near = float(s_start[k] + lam[k] * seg_len)
    tangent = seg[k] / seg_len if seg_len > 0.0 else _direction(trajectory.heading[k - 1])
    r = p - foot[k]
    return s_near, float(tangent[0] * r[1] - tangent[1] * r[0])


def point_along_path(trajectory: TimedTrajectory, s: np.ndarray, s_query: float) -> np.ndarray:
    """Point at arc length s_query on the polyline, extended straight along its end headings outside [0, s_end]."""
    s_end = float(s[-1])
    if s_query >= s_end:
        end = np.array([trajectory.x[-1], trajectory.y[-1]], dtype=float)
        return end + (s_query - s_end) * _direction(trajectory.heading[-1])
    if s_query < 0.0:
        start = np.array([trajectory.x[0], trajectory.y[0]], dtype=float)
        return start + s_query * _direction(trajectory.heading[0])
    return np.array([np.interp(s_query, s, trajectory.x), np.interp(s_query, s, trajectory.y)])


def pure_pursuit_steering(
    x: float, y: float, heading: float, target: np.ndarray, vehicle_length: float
) -> float:
    """Steering whose bicycle-model circle (tangent to psi + beta) passes through the target.

    With the target at distance L_d and bearing g from the heading psi, the circle through ego and
    target tangent to the course chi = psi + beta has curvature kappa = 2 sin(g - beta) / L_d, and the
    model drives kappa = 2 sin(beta) / L. Equating gives sin(beta) = r sin(g - beta), r = L / L_d, i.e.
    tan(beta) = r sin(g) / (1 + r cos(g)); then delta = arctan(2 tan(beta)).
    """
    dx, dy = float(target[0]) - x, float(target[1]) - y
    dist = math.hypot(dx, dy)
    if dist == 0.0:
        return 0.0
    g = math.atan2(dy, dx) - heading
    r = vehicle_length / dist
    beta = math.atan2(r * math.sin(g), 1.0 + r * math.cos(g))
    # |beta| >= pi/2 (target far behind a long car) has no forward-driving solution; saturate.
    beta = max(-math.pi / 2 + 1e-9, min(math.pi / 2 - 1e-9, beta))
    return math.atan(2.0 * math.tan(beta))


def _timed_reference(trajectory: TimedTrajectory, s: np.ndarray, t: float) -> tuple[float, float, float]:
    """Planned (arc length, speed, acceleration) at time t; past the end: constant final speed."""
    t_end = float(trajectory.t[-1])
    if t >= t_end:
        v_end = float(trajectory.v[-1])
        return float(s[-1]) + v_end * (t - t_end), v_end, 0.0
    ref = trajectory.at(t)
    return float(np.interp(t, trajectory.t, s)), float(ref["v"]), float(ref["a"])


def _validate(trajectory: Any, config: Any) -> TrackerConfig:
    _check_trajectory(trajectory)
    if config is None:
        return TrackerConfig()
    if not isinstance(config, TrackerConfig):
        raise TypeError(f"config must be a TrackerConfig, got {type(config).__name__}")
    return config


def _reference(
    trajectory: TimedTrajectory, t: float, x: float, y: float, speed: float, config: TrackerConfig
) -> TrackingReference:
    s = path_arc_length(np.asarray(trajectory.x, dtype=float), np.asarray(trajectory.y, dtype=float))
    s_near, offset = project_onto_path(trajectory, s, x, y)
    lookahead = max(config.lookahead_min, config.lookahead_gain * abs(speed))
    target = point_along_path(trajectory, s, s_near + lookahead)
    s_ref, _, a_ref = _timed_reference(trajectory, s, t)
    _, v_ref, _ = _timed_reference(trajectory, s, t + config.speed_reference_lead)
    return TrackingReference(s_near, offset, target, lookahead, s_ref, v_ref, a_ref)


def tracking_reference(
    trajectory: TimedTrajectory,
    t: float,
    x: float,
    y: float,
    speed: float,
    config: TrackerConfig | None = None,
) -> TrackingReference:
    """Nearest-point projection, pure-pursuit target and time-indexed (s, v, a) reference (Fig. 2 tracker)."""
    config = _validate(trajectory, config)
    t, x, y, speed = (_finite_scalar(n, v) for n, v in (("t", t), ("x", x), ("y", y), ("speed", speed)))
    return _reference(trajectory, t, x, y, speed, config)


def track(
    trajectory: TimedTrajectory,
    t: float,
    x: float,
    y: float,
    heading: float,
    speed: float,
    config: TrackerConfig | None = None,
) -> np.ndarray:
    """Env action [acceleration, steering] tracking ``trajectory`` at time ``t`` (Fig. 2 control generation).

    ``t`` is on the trajectory's own clock (``trajectory.t``); (x, y) is the ego centre, ``heading``
    its yaw psi and ``speed`` its speed, as highway-env's ``Vehicle`` reports them.
    """
    config = _validate(trajectory, config)
    t, x, y, heading, speed = (
        _finite_scalar(n, v) for n, v in (("t", t), ("x", x), ("y", y), ("heading", heading), ("speed", speed))
    )
    ref = _reference(trajectory, t, x, y, speed, config)
    accel = ref.a_ref + config.speed_gain * (ref.v_ref - speed) + config.station_gain * (ref.s_ref - ref.s_nearest)
    steer = pure_pursuit_steering(x, y, heading, ref.target, config.vehicle_length)
    a_low, a_high = config.acceleration_bounds
    if not config.allow_reverse:
        # Brake at most to standstill this period: stopping at the end of a plan (SYSTEM-STOP)
        # must not turn the station/speed feedback into reversing.
        a_low = min(max(a_low, -speed / config.control_period), a_high)
    steer_low, steer_high = config.steering_bounds
    return np.array([min(max(accel, a_low), a_high), min(max(steer, steer_low), steer_high)], dtype=float)
