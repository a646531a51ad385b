"""Tests of planners.verification's whole-plan oriented check (issue 19).

The reference is independent of the separating-axis test under test: a dense simulation (1 ms
steps) of the same prediction, with a brute-force convex polygon intersection (edge crossings +
vertex containment), itself checked against highway-env's ``utils.are_polygons_intersecting``
(the env's own collision test).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from highway_env import utils as hw_utils

from planners.geometry import VEHICLE_LENGTH, VEHICLE_WIDTH, ellipse_semi_axes
from planners.trajectory import TimedTrajectory
from planners.verification import (
    PLAN_CHECK_SHRINK,
    oriented_plan_conflict,
    oriented_trajectory_collides,
    trajectory_collides,
)

DENSE_STEP = 1e-3  # [s] of the reference simulation
N_SCENES = 2000


def corners(center: np.ndarray, heading: np.ndarray, length: float | np.ndarray, width: float | np.ndarray
            ) -> np.ndarray:
    """(..., 4, 2) corners of rectangles (counter-clockwise), as highway-env's Vehicle.polygon."""
    c, s = np.cos(heading), np.sin(heading)
    local = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])
    lx = local[:, 0] * np.asarray(length)[..., None]
    ly = local[:, 1] * np.asarray(width)[..., None]
    x = center[..., 0, None] + c[..., None] * lx - s[..., None] * ly
    y = center[..., 1, None] + s[..., None] * lx + c[..., None] * ly
    return np.stack([x, y], axis=-1)


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - (a[..., 1] - o[..., 1]) * (b[..., 0] - o[..., 0])


def _inside(p: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Point p (N, 2) in the closed counter-clockwise convex polygon poly (N, 4, 2)."""
    nxt = np.roll(poly, -1, axis=-2)
    return np.all(_cross(poly, nxt, p[:, None, :]) >= 0.0, axis=-1)


def polygons_intersect(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Brute force for convex quadrilaterals (N, 4, 2): some pair of edges crosses, or one contains the other."""
    a1, a2 = a, np.roll(a, -1, axis=-2)
    b1, b2 = b, np.roll(b, -1, axis=-2)
    p1, p2 = a1[:, :, None], a2[:, :, None]  # (N, 4, 1, 2)
    q1, q2 = b1[:, None], b2[:, None]  # (N, 1, 4, 2)
    d1, d2 = _cross(p1, p2, q1), _cross(p1, p2, q2)
    d3, d4 = _cross(q1, q2, p1), _cross(q1, q2, p2)
    crossing = np.any((d1 * d2 <= 0.0) & (d3 * d4 <= 0.0), axis=(1, 2))
    return crossing | _inside(a[:, 0], b) | _inside(b[:, 0], a)


def test_brute_force_polygon_test_agrees_with_highway_env() -> None:
    rng = np.random.default_rng(0)
    n = 400
    ca, cb = rng.uniform(-4, 4, (n, 2)), rng.uniform(-4, 4, (n, 2))
    ha, hb = rng.uniform(-np.pi, np.pi, n), rng.uniform(-np.pi, np.pi, n)
    a = corners(ca, ha, VEHICLE_LENGTH, VEHICLE_WIDTH)
    b = corners(cb, hb, VEHICLE_LENGTH + 0.6, VEHICLE_WIDTH + 0.6)
    ours = polygons_intersect(a, b)
    zero = np.zeros(2)
    env = [hw_utils.are_polygons_intersecting(np.vstack([a[i], a[i][:1]]), np.vstack([b[i], b[i][:1]]), zero, zero)[0]
           for i in range(n)]
    assert 0.2 < ours.mean() < 0.8
    np.testing.assert_array_equal(ours, env)


# --------------------------------------------------------------------------------------------
# Random scenes
# --------------------------------------------------------------------------------------------


def random_plan(rng: np.random.Generator) -> TimedTrajectory:
    """A lane change (or lane keeping) at a varying speed, sampled like the planner's plans."""
    duration = rng.uniform(2.0, 8.0)
    k = int(rng.integers(30, 121))
    t = np.linspace(0.0, duration, k)
    v0, acc = rng.uniform(3.0, 20.0), rng.uniform(-1.5, 1.5)
    v = np.maximum(v0 + acc * t, 0.5)
    x = np.concatenate(([0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))))
    lateral = rng.choice([0.0, 4.0, -4.0]) * (rng.uniform() < 0.7)
    tau = np.clip(t / duration * rng.uniform(1.0, 2.0), 0.0, 1.0)
    y = lateral * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
    heading = np.arctan2(np.gradient(y, t), np.gradient(x, t))
    zeros = np.zeros(k)
    return TimedTrajectory(t=t, x=x, y=y, heading=np.unwrap(heading), v=v, a=zeros, yaw_rate=zeros)


def random_traffic(rng: np.random.Generator, plan: TimedTrajectory) -> tuple[np.ndarray, np.ndarray]:
    """1-3 vehicles, each placed near the ego at a random time of the plan (many near misses)."""
    n = int(rng.integers(1, 4))
    t_meet = rng.uniform(plan.t[0], plan.t[-1], n)
    ego_at = np.stack([np.interp(t_meet, plan.t, plan.x), np.interp(t_meet, plan.t, plan.y)], axis=1)
    offset = np.stack([rng.uniform(-16.0, 16.0, n), rng.uniform(-6.0, 6.0, n)], axis=1)
    speed = np.where(rng.uniform(size=n) < 0.2, -rng.uniform(5.0, 25.0, n), rng.uniform(0.0, 25.0, n))
    velocity = np.stack([speed, rng.normal(0.0, 0.4, n)], axis=1)
    return ego_at + offset - t_meet[:, None] * velocity, velocity


def dense_overlap(plan: TimedTrajectory, position: np.ndarray, velocity: np.ndarray, inflation: float) -> bool:
    """Exact-prediction reference: 1 ms steps, plan poses linearly interpolated, brute-force polygons."""
    t = np.arange(plan.t[0], plan.t[-1], DENSE_STEP)
    t = np.append(t, plan.t[-1])
    ego = np.stack([np.interp(t, plan.t, plan.x), np.interp(t, plan.t, plan.y)], axis=-1)  # (m, 2)
    heading = np.interp(t, plan.t, plan.heading)
    other = position[:, None, :] + t[None, :, None] * velocity[:, None, :]  # (n, m, 2)
    reach = math.hypot(VEHICLE_LENGTH, VEHICLE_WIDTH) + math.sqrt(2.0) * inflation
    near = np.argwhere(np.hypot(*np.moveaxis(other - ego[None], -1, 0)) <= reach)  # circumscribed circles meet
    if len(near) == 0:
        return False
    i, j = near[:, 0], near[:, 1]
    a = corners(ego[j], heading[j], VEHICLE_LENGTH, VEHICLE_WIDTH)
    hb = np.arctan2(velocity[i, 1], velocity[i, 0])
    b = corners(other[i, j], hb, VEHICLE_LENGTH + 2 * inflation, VEHICLE_WIDTH + 2 * inflation)
    return bool(polygons_intersect(a, b).any())


def test_no_verified_plan_collides_under_dense_simulation() -> None:
    """2000 random scenes: every plan the check verifies is overlap-free under the dense reference;
    the check is not vacuous (it verifies many scenes and flags mostly real overlaps), and the
    scenes are hard enough that today's road-aligned ellipse at the plan's samples, over the same
    whole duration, lets overlapping plans through."""
    rng = np.random.default_rng(19)
    verified = flagged = flagged_real = ellipse_missed = 0
    for _ in range(N_SCENES):
        plan = random_plan(rng)
        position, velocity = random_traffic(rng, plan)
        sigma, k_sigma = rng.uniform(0.0, 0.3), float(rng.choice([0.0, 1.0, 2.0]))
        conflict = oriented_plan_conflict(plan, position, velocity, position_sigma=sigma, k_sigma=k_sigma)
        real = dense_overlap(plan, position, velocity, sigma * k_sigma)
        axes = PLAN_CHECK_SHRINK * ellipse_semi_axes(sigma, k_sigma)
        ellipse_missed += real and not trajectory_collides(plan, position, velocity, axes, horizon=math.inf)
        if conflict is None:
            verified += 1
            assert not real, (plan, position, velocity, sigma, k_sigma)
        else:
            flagged += 1
            flagged_real += real
    print(f"verified {verified}, flagged {flagged}, of which overlapping in the dense reference {flagged_real}; "
          f"overlaps the ellipse check misses {ellipse_missed}")
    assert verified >= 0.3 * N_SCENES and flagged >= 0.3 * N_SCENES, (verified, flagged)
    assert ellipse_missed >= 10
    assert flagged_real >= 0.9 * flagged, (flagged_real, flagged)


# --------------------------------------------------------------------------------------------
# Crafted cases
# --------------------------------------------------------------------------------------------


def still_plan(heading: float, duration: float = 0.2) -> TimedTrajectory:
    """The ego at the origin with a fixed heading (a rotated body), for a short time."""
    t = np.array([0.0, duration])
    z = np.zeros(2)
    return TimedTrajectory(t=t, x=z, y=z, heading=np.full(2, heading), v=z, a=z, yaw_rate=z)


@pytest.mark.parametrize("heading, dx, dy", [(0.2, 3.0, 2.4), (0.2, 4.5, 2.3), (0.3, 0.0, 2.6), (-0.3, 0.0, -2.6),
                                             (0.45, -1.0, 2.7), (-0.35, 4.5, -2.6)])
def test_rotated_overlaps_missed_by_the_road_aligned_ellipse_are_flagged(heading: float, dx: float, dy: float
                                                                         ) -> None:
    plan = still_plan(heading)
    position = np.array([[dx, dy]])
    velocity = np.array([[1e-9, 0.0]])  # a standing car, heading along the road
    axes = PLAN_CHECK_SHRINK * ellipse_semi_axes(0.0, 0.0)  # the planner's check today
    assert not trajectory_collides(plan, position, velocity, axes, horizon=3.0)
    a = corners(np.zeros((1, 2)), np.array([heading]), VEHICLE_LENGTH, VEHICLE_WIDTH)
    b = corners(position, np.zeros(1), VEHICLE_LENGTH, VEHICLE_WIDTH)
    assert polygons_intersect(a, b)[0]  # the bodies do overlap
    assert oriented_plan_conflict(plan, position, velocity) == (0, 0.0)
    assert oriented_trajectory_collides(plan, position, velocity)


def test_conflict_time_and_vehicle_of_a_rear_end_approach() -> None:
    """Ego at 10 m/s towards a standing car 30 m ahead (second in the list): bumpers meet at t = 2.5 s."""
    t = np.linspace(0.0, 4.0, 41)
    z = np.zeros_like(t)
    plan = TimedTrajectory(t=t, x=10.0 * t, y=z, heading=z, v=np.full_like(t, 10.0), a=z, yaw_rate=z)
    position = np.array([[0.0, 8.0], [30.0, 0.0]])
    velocity = np.zeros((2, 2))
    vehicle, when = oriented_plan_conflict(plan, position, velocity)
    assert vehicle == 1 and 2.5 - 0.03 <= when <= 2.5
    vehicle, when = oriented_plan_conflict(plan, position, velocity, position_sigma=0.5, k_sigma=2.0)
    assert vehicle == 1 and 2.4 - 0.03 <= when <= 2.4  # 1 m earlier: the car grown by k sigma = 1 m
    short = TimedTrajectory(t=t[:20], x=plan.x[:20], y=z[:20], heading=z[:20], v=plan.v[:20], a=z[:20],
                            yaw_rate=z[:20])
    assert oriented_plan_conflict(short, position, velocity) is None  # the plan ends at 1.9 s, 6 m short
    assert oriented_plan_conflict(plan, np.zeros((0, 2)), np.zeros((0, 2))) is None


def test_bad_inputs_raise_value_error() -> None:
    plan = still_plan(0.0)
    ok = np.array([[10.0, 0.0]])
    for kwargs, match in [(dict(traffic_velocity=np.zeros((2, 2))), "same shape"),
                          (dict(traffic_position=np.array([[np.nan, 0.0]])), "finite"),
                          (dict(position_sigma=-1.0, k_sigma=2.0), "k_sigma"),
                          (dict(max_step=0.0), "max_step"),
                          (dict(traffic_heading=np.zeros(3)), "traffic_heading")]:
        args = {"traffic_position": ok, "traffic_velocity": np.zeros((1, 2)), **kwargs}
        with pytest.raises(ValueError, match=match):
            oriented_plan_conflict(plan, args.pop("traffic_position"), args.pop("traffic_velocity"), **args)


def test_planner_config_smoothness_switches() -> None:
    from planners.config import ExtensionConfig, PlannerConfig

    default = PlannerConfig()  # the comfort defaults: stitching, the jerk bound, the start-state projection
    assert default.extensions.stitching is True and default.limits.jerk_max is not None
    assert default.time_scaling.project_start_state is True and default.limits.ax_max <= 2.4  # nuPlan's bound
    off = PlannerConfig.from_dict({"extensions": {"verification": "ellipse", "stitching": False},
                                   "limits": {"jerk_max": None}, "time_scaling": {"project_start_state": False}})
    assert (off.extensions.stitching, off.limits.jerk_max, off.time_scaling.project_start_state) == (False, None, False)
    on = PlannerConfig.from_dict({"extensions": {"verification": "oriented"}, "limits": {"jerk_max": 4.0}})
    assert (on.extensions.verification, on.extensions.stitching, on.limits.jerk_max) == ("oriented", True, 4.0)
    with pytest.raises(ValueError, match="verification"):
        ExtensionConfig(verification="box")
    with pytest.raises(TypeError, match="stitching"):
        ExtensionConfig(stitching=1)
    with pytest.raises(ValueError, match="stitching_position_tolerance"):
        ExtensionConfig(stitching_position_tolerance=-0.1)


def test_trajectory_head_keeps_the_samples_within_the_horizon() -> None:
    t = np.linspace(0.0, 5.0, 11)
    traj = TimedTrajectory(t, t * 10.0, 0 * t, 0 * t, 10.0 + 0 * t, 0 * t, 0 * t)
    head = traj.head(2.0)
    assert head.t.tolist() == t[:5].tolist() and head.x.tolist() == (t[:5] * 10.0).tolist()
    assert traj.head(10.0) is traj
    assert traj.head(0.0).t.tolist() == t[:2].tolist()  # at least two samples
    with pytest.raises(ValueError, match="horizon"):
        traj.head(math.nan)
