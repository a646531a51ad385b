"""Tests of the per-episode metrics (benchmarks.metrics) against independent computations: scipy's
``savgol_filter`` called with nuPlan's parameters, analytic derivatives of polynomials, one crafted
trajectory per comfort bound, crafted collisions, and the closed-loop score's formula."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import savgol_filter

from benchmarks import metrics as M

DT = 0.1


def _time(n: int) -> np.ndarray:
    return DT * np.arange(n)


def _flags(lon: np.ndarray, lat: np.ndarray, heading: np.ndarray) -> dict[str, bool]:
    signals = M.comfort_signals(_time(len(lon)), lon, lat, heading)
    return M.comfort_metrics(signals)


# --------------------------------------------------------------------------- comfort signals

def test_comfort_signals_equal_scipy_savgol_with_nuplans_parameters() -> None:
    t = _time(60)
    lon = 1.5 * np.sin(0.8 * t) - 0.3 * t
    lat = 0.7 * np.cos(1.3 * t)
    heading = np.pi - 0.2 + 0.3 * t  # crosses +pi: the wrapped heading jumps by 2 pi, nuPlan unwraps it
    wrapped = (heading + np.pi) % (2 * np.pi) - np.pi
    got = M.comfort_signals(t, lon, lat, wrapped)
    lon_s = np.round(savgol_filter(lon, window_length=8, polyorder=2), 8)
    mag_s = np.round(savgol_filter(np.hypot(lon, lat), window_length=8, polyorder=2), 8)
    expected = {
        "lon_acc": lon_s,
        "lat_acc": savgol_filter(lat, window_length=8, polyorder=2),
        "lon_jerk": savgol_filter(lon_s, window_length=15, polyorder=2, deriv=1, delta=DT),
        "jerk": savgol_filter(mag_s, window_length=15, polyorder=2, deriv=1, delta=DT),
        "yaw_rate": savgol_filter(heading, window_length=5, polyorder=2, deriv=1, delta=DT),
        "yaw_acc": savgol_filter(heading, window_length=5, polyorder=3, deriv=2, delta=DT),
    }
    assert set(got) == set(M.COMFORT_BOUNDS)
    for name, want in expected.items():
        np.testing.assert_allclose(got[name], want, atol=1e-7, err_msg=name)


def test_comfort_signals_of_polynomials_are_their_analytic_derivatives() -> None:
    t = _time(40)
    heading = 0.05 * t**2 - 0.1 * t  # yaw rate 0.1 t - 0.1, yaw acceleration 0.1
    lon = np.full_like(t, -1.2)  # constant: smoothing keeps it, jerk 0
    got = M.comfort_signals(t, lon, np.zeros_like(t), heading)
    np.testing.assert_allclose(got["yaw_rate"], 0.1 * t - 0.1, atol=1e-7)
    np.testing.assert_allclose(got["yaw_acc"], 0.1, atol=1e-7)
    np.testing.assert_allclose(got["lon_acc"], -1.2, atol=1e-8)
    np.testing.assert_allclose(got["lon_jerk"], 0.0, atol=1e-7)
    np.testing.assert_allclose(got["jerk"], 0.0, atol=1e-7)


def test_nuplans_own_fixtures_give_nuplans_expected_time_series() -> None:
    # nuplan-devkit nuplan/planning/metrics/evaluation_metrics/common/test/json/: ego states sampled at
    # 1 s, and the expected time series (2 decimals) of EgoYawRateStatistics, EgoYawAccelerationStatistics
    # (ego_yaw_rate.json, ego_yaw_acceleration.json) and EgoLonJerkStatistics (ego_lon_jerk.json).
    heading = np.array([-1.534863576938717] * 4 + [1.534863576938717])
    t5 = np.arange(1.0, 6.0)
    signals = M.comfort_signals(t5, np.zeros(5), np.zeros(5), heading)
    np.testing.assert_allclose(signals["yaw_rate"], [-1.14, -0.26, 0.61, 1.49, 2.37], atol=0.005)
    np.testing.assert_allclose(signals["yaw_acc"], [-2.19, -0.66, 0.88, 2.41, 3.95], atol=0.005)
    lon = np.array([0.0, 1.0, 0.5, 1.0, 0.5, 0.7, 0.3, 1.0, 0.5, 1.0, 0.5, 0.7])
    signals = M.comfort_signals(np.arange(1.0, 13.0), lon, np.zeros(12), np.zeros(12))
    np.testing.assert_allclose(signals["lon_jerk"], [0.07, 0.06, 0.05, 0.04, 0.04, 0.03, 0.02, 0.01, -0.0, -0.01,
                                                     -0.02, -0.03], atol=0.005)


def test_approximate_derivatives_shrinks_the_window_to_short_series_like_nuplan() -> None:
    x = _time(4)
    y = x**2
    # window min(5, 4) = 4 > polyorder 2: exact for a quadratic
    np.testing.assert_allclose(M.approximate_derivatives(y, x), 2 * x, atol=1e-9)
    with pytest.raises(ValueError, match="poly_order"):
        M.approximate_derivatives(y[:2], x[:2])
    with pytest.raises(ValueError, match="increasing"):
        M.approximate_derivatives(y, x[::-1])
    # Too short for a filter (nuPlan raises): NaN, so the episode is not comfortable.
    short = M.comfort_signals(_time(2), [0.0, 0.0], [0.0, 0.0], [0.0, 0.0])
    assert np.isnan(short["yaw_acc"]).all() and not M.comfort_metrics(short)["comfortable"]


# --------------------------------------------------------------------------- each bound alone

def _only_failing(flags: dict[str, bool]) -> set[str]:
    return {k.removeprefix("comfort_") for k, v in flags.items() if k.startswith("comfort_") and not v}


@pytest.mark.parametrize("name", list(M.COMFORT_BOUNDS))
def test_each_bound_alone_makes_a_trajectory_uncomfortable(name: str) -> None:
    t = _time(80)
    zero = np.zeros_like(t)
    assert _flags(zero, zero, zero)["comfortable"]
    lon, lat, heading = zero, zero, zero
    if name == "lon_acc":
        lon = np.full_like(t, 2.5)  # above 2.40 m/s^2, constant: no jerk
    elif name == "lat_acc":
        lat = np.full_like(t, 5.0)  # above 4.89 m/s^2
    elif name == "yaw_rate":
        heading = 1.0 * t  # 1.0 rad/s > 0.95, no yaw acceleration
    elif name == "yaw_acc":
        heading = 0.1 * np.sin(5.0 * t)  # |yaw acc| up to 2.5 rad/s^2, |yaw rate| <= 0.5 rad/s
    elif name == "lon_jerk":
        lon = 2.0 * np.sin(3.0 * t)  # |lon jerk| up to 6 m/s^3 (4.13), |jerk| of |a| < 8.37
    elif name == "jerk":
        lat = 4.5 * np.sin(2.0 * t)  # |a| = |lat| has slope up to 9 m/s^3 (8.37); no longitudinal jerk
    flags = _flags(lon, lat, heading)
    assert _only_failing(flags) == {name} and not flags["comfortable"], flags


def test_lower_longitudinal_bound_and_strict_inequality() -> None:
    t = _time(30)
    zero = np.zeros_like(t)
    assert _only_failing(_flags(np.full_like(t, -4.1), zero, zero)) == {"lon_acc"}
    assert _flags(np.full_like(t, -4.0), zero, zero)["comfortable"]
    assert not M.within_bound(np.array([0.0, 2.40]), M.COMFORT_BOUNDS["lon_acc"])  # nuPlan: strictly inside
    assert not M.within_bound(np.array([0.0, math.nan]), (-1.0, 1.0))


# --------------------------------------------------------------------------- collisions, score

def _info(**kw: object) -> dict:
    base = {"acceleration": 0.0, "lateral_acceleration": 0.0, "speed": 10.0, "min_ttc": math.inf,
            "crashed": False, "offroad": False, "is_success": False, "time": 0.0, "progress": 0.0,
            "ego_state": np.array([0.0, 0.0, 0.0, 10.0])}
    return {**base, **kw}


def _episode(n: int, speed: float = 10.0, **last: object) -> list[dict]:
    infos = [_info(time=DT * (i + 1), progress=speed * DT * (i + 1), speed=speed) for i in range(n)]
    infos[-1].update(last)
    return infos


def test_crafted_collisions_classify_like_nuplan() -> None:
    collisions = pytest.importorskip("overtake_env.collisions")
    box = collisions.VehicleBox
    ego = box(x=0.0, y=0.0, heading=0.0, speed=10.0)
    rear_ender = box(x=-4.9, y=0.0, heading=0.0, speed=15.0)  # runs into the ego from behind
    assert not collisions.at_fault_collision(ego, rear_ender, ego_keeping_lane=True)
    cutting_in = box(x=1.0, y=2.0, heading=-0.3, speed=10.0)  # the ego changes lanes into a car beside it
    changing = box(x=0.0, y=0.5, heading=0.3, speed=10.0)
    assert collisions.at_fault_collision(changing, cutting_in, ego_keeping_lane=False)
    ahead = box(x=4.9, y=0.0, heading=0.0, speed=5.0)  # the ego runs into a slower car ahead
    assert collisions.at_fault_collision(ego, ahead, ego_keeping_lane=True)
    # The harness takes the env's classification per step: rear-ended -> gate open, cut-in -> score 0.
    rear = M.episode_metrics(_episode(20, crashed=True, at_fault_collision=False), [0.0] * 20, [0.0] * 20,
                             reference_speed=10.0)
    cut = M.episode_metrics(_episode(20, crashed=True, at_fault_collision=True), [0.0] * 20, [0.0] * 20,
                            reference_speed=10.0)
    assert rear["collision"] and not rear["at_fault_collision"] and rear["score"] > 0
    assert cut["collision"] and cut["at_fault_collision"] and cut["score"] == 0.0


def test_at_fault_collision_falls_back_to_crashed_without_the_env_key() -> None:
    assert M.at_fault_collision([{"crashed": False}, {"crashed": True}])
    assert not M.at_fault_collision([{"crashed": False}])
    assert not M.at_fault_collision([{"crashed": True, "at_fault_collision": False}])
    assert M.at_fault_collision([{"crashed": True, "at_fault_collision": False}, {"at_fault_collision": True}])


def test_score_is_nuplans_gated_weighted_average() -> None:
    parts = {"at_fault_collision": False, "offroad": False, "making_progress": True, "progress_ratio": 0.5,
             "ttc_within_bound": True, "speed_limit_compliance": 0.75, "comfortable": False}
    assert M.episode_score(parts) == pytest.approx((5 * 0.5 + 5 * 1 + 4 * 0.75 + 2 * 0) / 16)
    for gate, closed in (("at_fault_collision", True), ("offroad", True), ("making_progress", False)):
        assert M.episode_score({**parts, gate: closed}) == 0.0
    assert M.SCORE_WEIGHTS == {"progress_ratio": 5.0, "ttc_within_bound": 5.0, "speed_limit_compliance": 4.0,
                               "comfortable": 2.0}


def test_progress_ratio_and_speed_limit_compliance_formulas() -> None:
    assert M.progress_ratio(75.0, 10.0, 15.0) == pytest.approx(0.5)
    assert M.progress_ratio(300.0, 10.0, 15.0) == 1.0  # capped
    assert M.progress_ratio(0.0, 0.1, 15.0) == 1.0  # reference progress below 2 m: nuPlan scores 1
    assert math.isnan(M.progress_ratio(10.0, 1.0, None))
    speeds = np.array([30.0, 32.0, 34.0, 30.0])  # 0, 2, 4, 0 m/s over a 30 m/s limit
    assert M.speed_limit_compliance(speeds, DT, 0.3, 30.0) == pytest.approx(1 - 6 * DT / (2.23 * 0.3))
    assert M.speed_limit_compliance(speeds, DT, 0.3, 40.0) == 1.0
    assert M.speed_limit_compliance(np.full(4, 60.0), DT, 0.3, 30.0) == 0.0


def test_episode_metrics_outcome_parts_and_shape() -> None:
    infos = _episode(30, is_success=True)
    infos[5]["min_ttc"] = 0.5  # once below nuPlan's 0.95 s
    m = M.episode_metrics(infos, [0.1] * 30, [0.001] * 29 + [0.1], initial_info=_info(), reference_speed=10.0,
                          speed_limit=30.0)
    assert list(m) == list(M.METRIC_FIELDS)
    assert m["outcome"] == "success" and m["time_to_complete_s"] == pytest.approx(3.0) and m["min_ttc_s"] == 0.5
    assert not m["ttc_within_bound"] and m["comfortable"] and m["making_progress"]
    assert m["progress_ratio"] == pytest.approx(1.0) and m["speed_limit_compliance"] == 1.0
    assert m["score"] == pytest.approx((5 + 0 + 4 + 2) / 16)
    assert m["planning_time_median_s"] == 0.001 and m["steps"] == 30 and math.isnan(m["fallbacks"])
    stalled = M.episode_metrics(_episode(30, speed=0.1), [0.0] * 30, [0.0] * 30, reference_speed=10.0)
    assert not stalled["making_progress"] and stalled["score"] == 0.0 and stalled["outcome"] == "timeout"
    with pytest.raises(ValueError, match="one entry per step"):
        M.episode_metrics(infos, [0.0], [0.0])
    with pytest.raises(ValueError, match="at least one step"):
        M.episode_metrics([], [], [])
