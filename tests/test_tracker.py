"""Closed-loop tests of planners.tracker on highway-env's own kinematic bicycle model.

``Vehicle(None, ...)`` works: ``Vehicle.on_state_update`` only touches the road ``if self.road``,
so the real ``Vehicle.step`` integrates the model with no road attached.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from highway_env.vehicle.kinematics import Vehicle

from planners.tracker import (
    TrackerConfig,
    curvature_to_steering,
    pure_pursuit_steering,
    track,
    tracking_reference,
)
from planners.trajectory import TimedTrajectory

DT = 0.1
LENGTH = 5.0


# ----------------------------------------------------------------------------- reference builders
def quintic_lane_change(
    v0: float, accel: float, y0: float = 4.0, dy: float = 4.0, length: float = 50.0, tail: float = 40.0
) -> tuple[TimedTrajectory, np.ndarray, np.ndarray]:
    """C2 lane change y(x) = y0 + dy (10 s^3 - 15 s^4 + 6 s^5), s = x / length, then a straight tail,
    timed by s(t) = v0 t + accel t^2 / 2 along its arc length. Also returns the dense path."""
    xd = np.linspace(0.0, length + tail, 20001)
    u = np.clip(xd / length, 0.0, 1.0)
    yd = y0 + dy * (10 * u**3 - 15 * u**4 + 6 * u**5)
    dydx = dy / length * (30 * u**2 - 60 * u**3 + 30 * u**4)
    d2ydx2 = dy / length**2 * (60 * u - 180 * u**2 + 120 * u**3)
    arc = np.concatenate(([0.0], np.cumsum(np.hypot(np.diff(xd), np.diff(yd)))))
    if accel == 0.0:
        duration = arc[-1] / v0
    else:
        v_end_sq = v0**2 + 2 * accel * arc[-1]
        duration = (math.sqrt(v_end_sq) - v0) / accel if v_end_sq > 0 else -v0 / accel
    t = np.arange(0.0, duration, 0.05)
    s = v0 * t + 0.5 * accel * t**2
    v = v0 + accel * t
    x = np.interp(s, arc, xd)
    y = np.interp(s, arc, yd)
    slope = np.interp(x, xd, dydx)
    curvature = np.interp(x, xd, d2ydx2 / (1 + dydx**2) ** 1.5)
    traj = TimedTrajectory(t, x, y, np.arctan(slope), v, np.full_like(t, accel), curvature * v)
    return traj, xd, yd


def straight(v0: float, accel: float = 0.0, y: float = 4.0, duration: float = 8.0) -> TimedTrajectory:
    t = np.arange(0.0, duration, 0.1)
    return TimedTrajectory(
        t, v0 * t + 0.5 * accel * t**2, np.full_like(t, y), np.zeros_like(t), v0 + accel * t,
        np.full_like(t, accel), np.zeros_like(t),
    )


def closed_loop(
    traj: TimedTrajectory,
    steps: int | None = None,
    start: tuple[float, float, float, float] | None = None,
    config: TrackerConfig | None = None,
) -> dict[str, np.ndarray]:
    """Drive highway-env's Vehicle with the tracker at 10 Hz; returns the logged states and actions."""
    x0, y0, h0, v0 = start if start is not None else (0.0, 4.0, 0.0, float(traj.v[0]))
    vehicle = Vehicle(None, [x0, y0], h0, v0)
    steps = steps if steps is not None else int(traj.duration / DT)
    log = np.empty((steps, 7))
    for k in range(steps):
        t = k * DT
        action = track(traj, t, vehicle.position[0], vehicle.position[1], vehicle.heading, vehicle.speed, config)
        assert action.shape == (2,)
        log[k] = (t, *vehicle.position, vehicle.heading, vehicle.speed, *action)
        vehicle.act({"acceleration": float(action[0]), "steering": float(action[1])})
        vehicle.step(DT)
    return dict(zip(("t", "x", "y", "heading", "speed", "accel", "steer"), log.T, strict=True))


def distance_to_curve(x: np.ndarray, y: np.ndarray, xd: np.ndarray, yd: np.ndarray) -> np.ndarray:
    """Brute-force distance from each point to a densely sampled curve (independent of the tracker)."""
    return np.min(np.hypot(x[:, None] - xd[None, ::2], y[:, None] - yd[None, ::2]), axis=1)


def steering_reversals(steer: np.ndarray) -> int:
    """Number of sign changes of the steering increment (ignoring increments below 1e-4 rad)."""
    d = np.diff(steer)
    d = d[np.abs(d) > 1e-4]
    return int(np.sum(np.diff(np.sign(d)) != 0))


# ----------------------------------------------------------------------------- model inversion
def test_curvature_to_steering_inverts_highway_env_circle() -> None:
    # Drive highway-env's model at fixed steering, fit a circle to its positions (independent of
    # the formula), and check curvature_to_steering maps that curvature back to the steering.
    for delta in (-0.45, -0.2, -0.03, 0.05, 0.3, 0.5):
        vehicle = Vehicle(None, [0.0, 0.0], 0.3, 10.0)
        vehicle.act({"acceleration": 0.0, "steering": delta})
        pts = []
        for _ in range(3):
            for _ in range(300):
                vehicle.step(1e-3)
            pts.append(vehicle.position.copy())
        a, b, c = (np.linalg.norm(pts[i] - pts[j]) for i, j in ((1, 0), (2, 1), (2, 0)))
        cross = (pts[1] - pts[0])[0] * (pts[2] - pts[0])[1] - (pts[1] - pts[0])[1] * (pts[2] - pts[0])[0]
        kappa = 2.0 * cross / (a * b * c)  # signed Menger curvature
        assert float(curvature_to_steering(kappa, LENGTH)) == pytest.approx(delta, abs=2e-3)
    # The tolerance separates the exact inverse from the rear-axle formula arctan(kappa L), which
    # agrees to first order but is 0.015 rad off at delta = 0.5.
    kappa_max = 2.0 * math.sin(math.atan(0.5 * math.tan(0.5))) / LENGTH
    assert abs(math.atan(kappa_max * LENGTH) - 0.5) > 1e-2


def test_pure_pursuit_arc_passes_through_target() -> None:
    # Integrate the model finely with the returned steering: the centre must pass through the target.
    rng = np.random.default_rng(0)
    for _ in range(20):
        dist = rng.uniform(6.0, 20.0)
        bearing = rng.uniform(-0.6, 0.6)
        heading = rng.uniform(-1.0, 1.0)
        target = np.array([dist * math.cos(heading + bearing), dist * math.sin(heading + bearing)])
        delta = pure_pursuit_steering(0.0, 0.0, heading, target, LENGTH)
        vehicle = Vehicle(None, [0.0, 0.0], heading, 10.0)
        vehicle.act({"acceleration": 0.0, "steering": delta})
        best = np.inf
        for _ in range(4000):
            vehicle.step(1e-3)
            best = min(best, float(np.linalg.norm(vehicle.position - target)))
        assert best < 0.02, (dist, bearing, heading, delta, best)


def test_on_circle_tracker_commands_circle_steering() -> None:
    # Ego exactly on a circular path, yaw = tangent - beta_ss: the command is the circle's steering.
    radius, v = 60.0, 13.0
    kappa = 1.0 / radius
    theta = np.linspace(0.0, 1.2, 2001)
    t = theta * radius / v
    traj = TimedTrajectory(
        t, radius * np.sin(theta), radius * (1 - np.cos(theta)), theta, np.full_like(t, v),
        np.zeros_like(t), np.full_like(t, v * kappa),
    )
    beta_ss = math.asin(kappa * LENGTH / 2)
    th = 0.3
    action = track(traj, th * radius / v, radius * math.sin(th), radius * (1 - math.cos(th)), th - beta_ss, v)
    assert action[1] == pytest.approx(float(curvature_to_steering(kappa, LENGTH)), abs=1e-4)
    assert action[0] == pytest.approx(0.0, abs=1e-6)


# ----------------------------------------------------------------------------- closed loop
@pytest.mark.parametrize("v0", [12.0, 14.0, 15.0])
@pytest.mark.parametrize("dy", [4.0, -4.0])
def test_lane_change_closed_loop(v0: float, dy: float) -> None:
    traj, xd, yd = quintic_lane_change(v0, 0.0, dy=dy)
    log = closed_loop(traj)
    lateral = distance_to_curve(log["x"], log["y"], xd, yd)
    ref = traj.at(log["t"])
    assert lateral.max() < 0.3
    assert np.abs(log["y"][-1] - (4.0 + dy)) < 0.05  # settled in the target lane
    assert np.abs(log["speed"] - ref["v"]).max() < 0.05
    # No chatter: steering rate below 0.1 rad/s and only the reversals a lane change needs
    # (up, down through zero, back up: 2, plus at most a couple of small settling ones).
    assert np.abs(np.diff(log["steer"])).max() < 0.01
    assert steering_reversals(log["steer"]) <= 4
    assert np.abs(log["steer"]).max() < 0.1


def test_speed_ramp_closed_loop() -> None:
    traj = straight(12.0, accel=1.5, duration=6.0)
    log = closed_loop(traj)
    ref = traj.at(log["t"])
    assert np.abs(log["speed"] - ref["v"]).max() < 0.1
    assert log["speed"][-1] > 12.0 + 1.5 * 5.5  # actually accelerated ~1.5 m/s^2
    assert np.abs(log["x"] - ref["x"]).max() < 0.1  # on schedule
    # Without the half-step speed lead the explicit Euler update lags a dt^2 / 2 per step.
    no_lead = closed_loop(traj, config=TrackerConfig(speed_reference_lead=0.0))
    assert np.abs(no_lead["x"] - ref["x"]).max() > 0.2
    assert np.abs(log["y"] - 4.0).max() < 1e-9
    assert np.abs(log["steer"]).max() < 1e-9
    assert np.mean(log["accel"][5:]) == pytest.approx(1.5, abs=0.1)


def test_lane_change_with_deceleration_closed_loop() -> None:
    traj, xd, yd = quintic_lane_change(15.0, -1.5, dy=4.0)
    log = closed_loop(traj)
    lateral = distance_to_curve(log["x"], log["y"], xd, yd)
    ref = traj.at(log["t"])
    assert lateral.max() < 0.3
    assert np.abs(log["speed"] - ref["v"]).max() < 0.15
    assert np.hypot(log["x"] - ref["x"], log["y"] - ref["y"]).max() < 0.2
    assert np.abs(np.diff(log["steer"])).max() < 0.01
    assert steering_reversals(log["steer"]) <= 4


def test_recovers_from_lateral_and_heading_offset() -> None:
    traj = straight(14.0, y=5.0)
    log = closed_loop(traj, steps=60, start=(0.0, 4.0, -0.05, 14.0))
    assert log["steer"][0] > 0.0  # path is on the +y side: steer towards +y
    assert np.abs(log["y"][-10:] - 5.0).max() < 0.02
    assert (log["y"] - 5.0).max() < 0.15  # small overshoot
    assert np.abs(np.diff(log["steer"])).max() < 0.05


def test_station_term_catches_up_when_behind_schedule() -> None:
    traj = straight(14.0, duration=10.0)
    log = closed_loop(traj, steps=90, start=(-3.0, 4.0, 0.0, 14.0))
    assert log["accel"][0] > 0.5  # same speed, behind: accelerate
    assert abs(log["x"][-1] - traj.at(log["t"][-1])["x"]) < 0.3


def test_past_the_end_continues_straight_at_final_speed() -> None:
    traj, _, _ = quintic_lane_change(14.0, 0.0, dy=4.0, tail=5.0)
    t_end = float(traj.t[-1])
    x_end, y_end = float(traj.x[-1]), float(traj.y[-1])
    ref = tracking_reference(traj, t_end + 2.0, x_end + 28.0, y_end, 14.0)
    assert ref.s_ref == pytest.approx(ref.s_nearest, abs=1e-2)
    assert ref.v_ref == pytest.approx(14.0, abs=1e-2) and ref.a_ref == 0.0
    action = track(traj, t_end + 2.0, x_end + 28.0, y_end, 0.0, 14.0)
    assert np.allclose(action, 0.0, atol=2e-3)


def test_stop_trajectory_brakes_to_standstill_without_reversing() -> None:
    # Brake at 3 m/s^2 to a stop, then hold (repeated samples: zero-length segments).
    t = np.arange(0.0, 10.0, 0.1)
    t_stop = 14.0 / 3.0
    s = np.where(t < t_stop, 14.0 * t - 1.5 * t**2, 14.0 * t_stop - 1.5 * t_stop**2)
    traj = TimedTrajectory(
        t, s, np.full_like(t, 4.0), np.zeros_like(t), np.maximum(14.0 - 3.0 * t, 0.0),
        np.where(t < t_stop, -3.0, 0.0), np.zeros_like(t),
    )
    log = closed_loop(traj, steps=120)
    assert np.all(np.isfinite(log["accel"])) and np.all(np.isfinite(log["steer"]))
    assert log["speed"].min() >= -1e-9
    assert abs(log["speed"][-1]) < 1e-6 and abs(log["x"][-1] - s[-1]) < 0.3
    reverse = closed_loop(traj, steps=120, config=TrackerConfig(allow_reverse=True))
    assert reverse["speed"].min() < 0.0  # the guard is what prevents it


def test_actions_are_clipped_to_bounds() -> None:
    traj = straight(14.0)
    config = TrackerConfig(acceleration_bounds=(-3.0, 2.0), steering_bounds=(-0.2, 0.3))
    assert track(traj, 1.0, 14.0, 4.0, 0.0, 0.0, config)[0] == 2.0  # far too slow
    assert track(traj, 1.0, 14.0, 4.0, 0.0, 40.0, config)[0] == -3.0  # far too fast
    assert track(traj, 1.0, 14.0, 4.0, -1.4, 14.0, config)[1] == 0.3  # path far to the left of heading
    assert track(traj, 1.0, 14.0, 4.0, 1.4, 14.0, config)[1] == -0.2
    default = track(traj, 1.0, 14.0, 4.0, 1.4, 14.0)
    assert default[1] == -0.5


def test_cross_track_sign() -> None:
    traj = straight(14.0, y=4.0)
    assert tracking_reference(traj, 0.0, 10.0, 5.0, 14.0).cross_track_error == pytest.approx(1.0)
    assert tracking_reference(traj, 0.0, 10.0, 3.5, 14.0).cross_track_error == pytest.approx(-0.5)


# ----------------------------------------------------------------------------- bad input
def test_bad_inputs() -> None:
    traj = straight(14.0)
    with pytest.raises(TypeError, match="trajectory"):
        track({"t": [0, 1]}, 0.0, 0.0, 0.0, 0.0, 14.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="x must be finite"):
        track(traj, 0.0, float("nan"), 0.0, 0.0, 14.0)
    with pytest.raises(ValueError, match="speed"):
        track(traj, 0.0, 0.0, 0.0, 0.0, float("inf"))
    with pytest.raises(TypeError, match="heading"):
        track(traj, 0.0, 0.0, 0.0, "north", 14.0)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="config"):
        track(traj, 0.0, 0.0, 0.0, 0.0, 14.0, {"speed_gain": 1.0})  # type: ignore[arg-type]
    y_nan = np.where(traj.t > 1, np.nan, traj.y)
    bad = TimedTrajectory(traj.t, traj.x, y_nan, traj.heading, traj.v, traj.a, traj.yaw_rate)
    with pytest.raises(ValueError, match="trajectory.y"):
        track(bad, 0.0, 0.0, 4.0, 0.0, 14.0)


@pytest.mark.parametrize(
    "kwargs, key",
    [
        ({"lookahead_min": 0.0}, "lookahead_min"),
        ({"lookahead_gain": -0.1}, "lookahead_gain"),
        ({"speed_gain": float("nan")}, "speed_gain"),
        ({"station_gain": -1.0}, "station_gain"),
        ({"vehicle_length": 0.0}, "vehicle_length"),
        ({"acceleration_bounds": (5.0, -5.0)}, "acceleration_bounds"),
        ({"steering_bounds": (-2.0, 2.0)}, "steering_bounds"),
        ({"steering_bounds": (0.1,)}, "steering_bounds"),
        ({"speed_gain": True}, "speed_gain"),
        ({"control_period": 0.0}, "control_period"),
        ({"speed_reference_lead": -0.05}, "speed_reference_lead"),
        ({"allow_reverse": "no"}, "allow_reverse"),
    ],
)
def test_config_validation(kwargs: dict, key: str) -> None:
    with pytest.raises(ValueError, match=key):
        TrackerConfig(**kwargs)


def test_config_from_dict() -> None:
    assert TrackerConfig.from_dict({"speed_gain": 2.0}).speed_gain == 2.0
    with pytest.raises(ValueError, match=r"unknown TrackerConfig key\(s\) \['lookahed_gain'\]; allowed: \['acc"):
        TrackerConfig.from_dict({"lookahed_gain": 1.0})
    with pytest.raises(ValueError, match="TrackerConfig.speed_gain must be a finite number"):
        TrackerConfig.from_dict({"speed_gain": -1.0})
    with pytest.raises(TypeError, match="needs a dict"):
        TrackerConfig.from_dict([("speed_gain", 2.0)])  # type: ignore[arg-type]
