"""Per-episode metrics of the benchmark harness in nuPlan's definitions: the six comfort metrics
and ``ego_is_comfortable``, at-fault collisions, time to collision within bound, progress against
the scenario's reference speed, speed-limit compliance and the closed-loop score.

Everything here is a pure function of an episode's per-step ``info`` dicts (plus the reference
speed and speed limit of the scenario), so it can be tested on crafted trajectories. The
definitions and their nuPlan sources are in ``docs/benchmark.md``.

Comfort (nuPlan ``nuplan/planning/metrics/utils/state_extractors.py`` and
``evaluation_metrics/common/ego_*.py``), over the ego states of the episode (the state after
``reset`` and after every control step, sampled at the control period):

* longitudinal / lateral acceleration: the ego-frame accelerations smoothed by
  ``savgol_filter(polyorder=2, window_length=min(8, n))`` (``extract_ego_acceleration``);
* longitudinal jerk / jerk magnitude: :func:`approximate_derivatives` (window ``min(15, n)``) of the
  smoothed longitudinal acceleration / acceleration magnitude (``extract_ego_jerk``);
* yaw rate / yaw acceleration: :func:`approximate_derivatives` (window 5) of the unwrapped heading,
  first derivative with polynomial order 2 / second derivative with order 3
  (``extract_ego_yaw_rate``, ``EgoYawAccelerationStatistics``);
* each rounded to 8 decimals and within its bound when every sample is strictly inside it
  (``WithinBoundMetricBase._compute_within_bound``); ``comfortable`` = all six within.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from scipy.signal import savgol_filter

COMFORT_BOUNDS: dict[str, tuple[float, float]] = {
    "lon_acc": (-4.05, 2.40),  # [m/s^2] min_lon_accel, max_lon_accel
    "lat_acc": (-4.89, 4.89),  # [m/s^2] max_abs_lat_accel
    "yaw_acc": (-1.93, 1.93),  # [rad/s^2] max_abs_yaw_accel
    "yaw_rate": (-0.95, 0.95),  # [rad/s] max_abs_yaw_rate
    "lon_jerk": (-4.13, 4.13),  # [m/s^3] max_abs_lon_jerk
    "jerk": (-8.37, 8.37),  # [m/s^3] max_abs_mag_jerk
}
"""nuPlan's ``ego_is_comfortable`` bounds (low, high) per comfort metric; within = strictly inside."""
COMFORT_UNITS = {"lon_acc": "mps2", "lat_acc": "mps2", "yaw_acc": "radps2", "yaw_rate": "radps",
                 "lon_jerk": "mps3", "jerk": "mps3"}
ACCELERATION_WINDOW = 8
"""``extract_ego_acceleration``'s smoothing window (nuPlan's default; even, as there)."""
JERK_WINDOW = 15
"""``extract_ego_jerk``'s differentiation window."""
DERIVATIVE_WINDOW = 5
"""``approximate_derivatives``' default window (the yaw rate and yaw acceleration use it)."""
ROUND_DECIMALS = 8
"""nuPlan rounds every extracted comfort signal to this many decimals."""

LEAST_MIN_TTC_S = 0.95
"""``time_to_collision_within_bound.least_min_ttc``: TTC must stay above this [s]."""
MIN_PROGRESS_RATIO = 0.2
"""``ego_is_making_progress.min_progress_threshold``: progress ratio a run must reach."""
SCORE_PROGRESS_THRESHOLD_M = 2.0
"""``ego_progress_along_expert_route.score_progress_threshold``: below this expert progress [m] the
progress score is 1."""
MAX_OVERSPEED_MPS = 2.23
"""``speed_limit_compliance.max_overspeed_value_threshold`` [m/s]."""
SCORE_WEIGHTS = {"progress_ratio": 5.0, "ttc_within_bound": 5.0, "speed_limit_compliance": 4.0, "comfortable": 2.0}
"""nuPlan's closed-loop weights (``closed_loop_reactive_agents_weighted_average``):
ego_progress_along_expert_route 5, time_to_collision_within_bound 5, speed_limit_compliance 4,
ego_is_comfortable 2."""
SCORE_GATES = ("no_at_fault_collision", "on_road", "making_progress")
"""The multiplier metrics of the score (nuPlan's no_ego_at_fault_collisions,
drivable_area_compliance, ego_is_making_progress)."""

COMFORT_FIELDS = tuple(f"comfort_{name}" for name in COMFORT_BOUNDS)
"""Per-metric within-bound columns."""
COMFORT_VALUE_FIELDS = (
    "min_lon_acc_mps2", "max_lon_acc_mps2", "max_abs_lat_acc_mps2", "max_abs_yaw_acc_radps2",
    "max_abs_yaw_rate_radps", "max_abs_lon_jerk_mps3", "max_abs_jerk_mps3",
)
"""Per-metric extreme values (NaN where the episode is too short for the filter)."""
METRIC_FIELDS = (
    "outcome", "success", "collision", "at_fault_collision", "offroad", "comfortable", *COMFORT_FIELDS,
    "ttc_within_bound", "making_progress", "score", "progress_ratio", "speed_limit_compliance",
    "time_to_complete_s", "mean_speed_mps", "progress_m", "min_ttc_s", *COMFORT_VALUE_FIELDS,
    "planning_time_median_s", "planning_time_p99_s", "fallbacks", "raw_jerk_steps", "emergency_steps", "steps",
    "return",
)
"""The columns :func:`episode_metrics` returns, in CSV order."""
BOOL_METRICS = ("success", "collision", "at_fault_collision", "offroad", "comfortable", *COMFORT_FIELDS,
                "ttc_within_bound", "making_progress")
"""Boolean metric columns (rates in the leaderboard)."""

__all__ = [
    "BOOL_METRICS",
    "COMFORT_BOUNDS",
    "METRIC_FIELDS",
    "SCORE_WEIGHTS",
    "approximate_derivatives",
    "at_fault_collision",
    "comfort_metrics",
    "comfort_signals",
    "episode_metrics",
    "episode_score",
    "progress_ratio",
    "raw_jerk_steps",
    "smoothed_acceleration",
    "speed_limit_compliance",
    "within_bound",
]


# --------------------------------------------------------------------------- comfort

def approximate_derivatives(y: np.ndarray, x: np.ndarray, window_length: int = DERIVATIVE_WINDOW,
                            poly_order: int = 2, deriv_order: int = 1) -> np.ndarray:
    """nuPlan's ``approximate_derivatives``: Savitzky-Golay derivative of ``y`` over equally spaced
    increasing ``x`` (window ``min(window_length, len(x))``, spacing = mean of ``diff(x)``)."""
    window = min(window_length, len(x))
    if not poly_order < window:
        raise ValueError(f"poly_order {poly_order} must be < the window {window} (series of {len(x)} samples)")
    dx = np.diff(np.asarray(x, dtype=float))
    if not (dx > 0).all():
        raise ValueError("x must be strictly increasing")
    return savgol_filter(np.asarray(y, dtype=float), window_length=window, polyorder=poly_order, deriv=deriv_order,
                         delta=float(dx.mean()))


def smoothed_acceleration(acceleration: np.ndarray, window_length: int = ACCELERATION_WINDOW,
                          poly_order: int = 2) -> np.ndarray:
    """nuPlan's ``extract_ego_acceleration`` smoothing: ``savgol_filter`` (window ``min(8, n)``),
    rounded to :data:`ROUND_DECIMALS`."""
    a = np.asarray(acceleration, dtype=float)
    window = min(window_length, len(a))
    if not poly_order < window:
        raise ValueError(f"poly_order {poly_order} must be < the window {window} (series of {len(a)} samples)")
    return np.round(savgol_filter(a, window_length=window, polyorder=poly_order), ROUND_DECIMALS)


def _or_nan(compute: Any, n: int) -> np.ndarray:
    """``compute()``, or NaN everywhere when the series is too short for its filter (nuPlan raises)."""
    try:
        return np.round(compute(), ROUND_DECIMALS)
    except ValueError:
        return np.full(n, math.nan)


def comfort_signals(time: np.ndarray, lon_acc: np.ndarray, lat_acc: np.ndarray,
                    heading: np.ndarray) -> dict[str, np.ndarray]:
    """The six comfort time series of :data:`COMFORT_BOUNDS` from the ego's sampled times [s],
    ego-frame accelerations [m/s^2] and heading [rad] (NaN where the series is too short)."""
    t = np.asarray(time, dtype=float)
    n = len(t)
    lon_raw, lat_raw = np.asarray(lon_acc, dtype=float), np.asarray(lat_acc, dtype=float)
    yaw = np.unwrap(np.asarray(heading, dtype=float))  # nuPlan's phase_unwrap
    lon = _or_nan(lambda: smoothed_acceleration(lon_raw), n)
    magnitude = _or_nan(lambda: smoothed_acceleration(np.hypot(lon_raw, lat_raw)), n)
    return {
        "lon_acc": lon,
        "lat_acc": _or_nan(lambda: smoothed_acceleration(lat_raw), n),
        "yaw_acc": _or_nan(lambda: approximate_derivatives(yaw, t, poly_order=3, deriv_order=2), n),
        "yaw_rate": _or_nan(lambda: approximate_derivatives(yaw, t, poly_order=2, deriv_order=1), n),
        "lon_jerk": _or_nan(lambda: approximate_derivatives(lon, t, window_length=JERK_WINDOW), n),
        "jerk": _or_nan(lambda: approximate_derivatives(magnitude, t, window_length=JERK_WINDOW), n),
    }


def within_bound(values: np.ndarray, bounds: tuple[float, float]) -> bool:
    """nuPlan's within-bound status: every value strictly inside (low, high) (NaN is not)."""
    v = np.asarray(values, dtype=float)
    return bool(np.all((v > bounds[0]) & (v < bounds[1])))


def _max_abs(values: np.ndarray) -> float:
    return float(np.max(np.abs(values))) if len(values) else math.nan


def comfort_metrics(signals: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """Per-metric within-bound flags, extreme values and ``comfortable`` (all six within)."""
    flags = {f"comfort_{name}": within_bound(signals[name], bounds) for name, bounds in COMFORT_BOUNDS.items()}
    lon = signals["lon_acc"]
    return {
        "comfortable": all(flags.values()),
        **flags,
        "min_lon_acc_mps2": float(np.min(lon)) if len(lon) else math.nan,
        "max_lon_acc_mps2": float(np.max(lon)) if len(lon) else math.nan,
        "max_abs_lat_acc_mps2": _max_abs(signals["lat_acc"]),
        "max_abs_yaw_acc_radps2": _max_abs(signals["yaw_acc"]),
        "max_abs_yaw_rate_radps": _max_abs(signals["yaw_rate"]),
        "max_abs_lon_jerk_mps3": _max_abs(signals["lon_jerk"]),
        "max_abs_jerk_mps3": _max_abs(signals["jerk"]),
    }


# --------------------------------------------------------------------------- safety, progress, score

def at_fault_collision(infos: Sequence[Mapping[str, Any]]) -> bool:
    """Whether any step's info says ``at_fault_collision`` (the env's nuPlan classification); an env
    whose infos lack the key counts every collision (``crashed``) as at fault."""
    if any("at_fault_collision" in i for i in infos):
        return any(bool(i.get("at_fault_collision", False)) for i in infos)
    return any(bool(i["crashed"]) for i in infos)


def progress_ratio(progress_m: float, duration_s: float, reference_speed: float | None) -> float:
    """nuPlan's ``ego_progress_along_expert_route`` score: progress over the reference progress
    (``reference_speed`` x episode duration), capped at 1; 1 when the reference progress is below
    :data:`SCORE_PROGRESS_THRESHOLD_M`; NaN without a reference speed."""
    if reference_speed is None or not math.isfinite(reference_speed):
        return math.nan
    reference = reference_speed * duration_s
    if reference < SCORE_PROGRESS_THRESHOLD_M:
        return 1.0
    return float(min(max(progress_m / reference, 0.0), 1.0))


def speed_limit_compliance(speeds: np.ndarray, dt: float, duration_s: float, speed_limit: float | None) -> float:
    """nuPlan's ``speed_limit_compliance`` score: ``max(0, 1 - sum(overspeed) dt / (2.23 m/s x duration))``
    (1 without a speed limit or for a zero duration)."""
    if speed_limit is None or not math.isfinite(speed_limit) or duration_s <= 0:
        return 1.0
    over = np.clip(np.asarray(speeds, dtype=float) - speed_limit, 0.0, None)
    return float(max(0.0, 1.0 - over.sum() * dt / (MAX_OVERSPEED_MPS * duration_s)))


def episode_score(parts: Mapping[str, Any]) -> float:
    """nuPlan's closed-loop score of one episode: the product of the gates (no at-fault collision,
    on the road, making progress) times the :data:`SCORE_WEIGHTS` average of progress ratio, TTC
    within bound, speed-limit compliance and comfort."""
    gates = (not parts["at_fault_collision"]) and (not parts["offroad"]) and bool(parts["making_progress"])
    weighted = sum(w * float(parts[k]) for k, w in SCORE_WEIGHTS.items()) / sum(SCORE_WEIGHTS.values())
    return float(weighted) if gates else 0.0


def _states(infos: Sequence[Mapping[str, Any]], initial_info: Mapping[str, Any] | None) -> list[Mapping[str, Any]]:
    """The infos of every sampled ego state: the reset state (when given) and each step's."""
    return ([initial_info] if initial_info is not None else []) + list(infos)


def raw_jerk_steps(time: np.ndarray, acceleration: np.ndarray, emergency: np.ndarray | None = None,
                   bound: float = COMFORT_BOUNDS["lon_jerk"][1]) -> int:
    """Steps whose raw (unfiltered) jerk ``|a_k - a_(k-1)| / (t_k - t_(k-1))`` exceeds ``bound``
    [m/s^3] (nuPlan's longitudinal jerk bound), not counting the steps flagged in ``emergency``
    ((len(time) - 1,) bools, one per step; e.g. a policy's emergency braking)."""
    time, acceleration = np.asarray(time, dtype=float), np.asarray(acceleration, dtype=float)
    if len(time) < 2:
        return 0
    over = np.abs(np.diff(acceleration)) > bound * np.diff(time)
    if emergency is not None:
        over &= ~np.asarray(emergency, dtype=bool)
    return int(over.sum())


def episode_metrics(infos: Sequence[Mapping[str, Any]], rewards: Sequence[float], planning_times: Sequence[float],
                    fallbacks: float = math.nan, initial_info: Mapping[str, Any] | None = None,
                    reference_speed: float | None = None, speed_limit: float | None = None,
                    emergency: Sequence[bool] | None = None) -> dict[str, Any]:
    """Metrics of one episode (:data:`METRIC_FIELDS`) from its per-step infos, rewards and predict()
    wall times; ``initial_info`` (the reset info) adds the start state to the comfort series.
    ``emergency`` (one bool per step, from a policy that reports it) marks the emergency-braking
    steps: counted in ``emergency_steps`` (NaN without) and left out of ``raw_jerk_steps``."""
    if not infos:
        raise ValueError("an episode needs at least one step")
    if not (len(infos) == len(rewards) == len(planning_times)):
        raise ValueError(f"infos ({len(infos)}), rewards ({len(rewards)}) and planning_times "
                         f"({len(planning_times)}) must have one entry per step")
    states = _states(infos, initial_info)
    time = np.array([float(i["time"]) for i in states])
    heading = np.array([float(np.asarray(i["ego_state"])[2]) for i in states])
    signals = comfort_signals(time, [i["acceleration"] for i in states], [i["lateral_acceleration"] for i in states],
                              heading)
    flags = None if emergency is None else np.asarray(emergency, dtype=bool)
    if flags is not None and flags.shape != (len(infos),):
        raise ValueError(f"emergency must have one flag per step ({len(infos)}), got shape {flags.shape}")
    acceleration = np.array([float(i["acceleration"]) for i in states])
    step_flags = None if flags is None else flags[len(flags) - (len(states) - 1):]
    last = infos[-1]
    success = bool(last["is_success"])
    collision = any(bool(i["crashed"]) for i in infos)
    offroad = bool(last["offroad"])
    at_fault = at_fault_collision(infos)
    duration = float(time[-1] - time[0]) if len(time) > 1 else float(last["time"])
    speeds = np.array([float(i["speed"]) for i in states])
    min_ttc = float(min(float(i["min_ttc"]) for i in infos))
    ratio = progress_ratio(float(last["progress"]), duration, reference_speed)
    parts = {
        "at_fault_collision": at_fault,
        "offroad": offroad,
        "making_progress": bool(ratio >= MIN_PROGRESS_RATIO),
        "progress_ratio": ratio,
        "ttc_within_bound": bool(min_ttc > LEAST_MIN_TTC_S and not at_fault),
        "speed_limit_compliance": speed_limit_compliance(speeds, duration / max(len(speeds) - 1, 1), duration,
                                                         speed_limit),
        **comfort_metrics(signals),
    }
    times = np.asarray(planning_times, dtype=float)
    row = {
        "outcome": "collision" if collision else "offroad" if offroad else "success" if success else "timeout",
        "success": success,
        "collision": collision,
        **parts,
        "score": episode_score(parts) if math.isfinite(ratio) else math.nan,
        "time_to_complete_s": float(last["time"]) if success else math.nan,
        "mean_speed_mps": float(np.mean([i["speed"] for i in infos])),
        "progress_m": float(last["progress"]),
        "min_ttc_s": min_ttc,
        "planning_time_median_s": float(np.median(times)),
        "planning_time_p99_s": float(np.percentile(times, 99)),
        "fallbacks": float(fallbacks),
        "raw_jerk_steps": raw_jerk_steps(time, acceleration, step_flags),
        "emergency_steps": math.nan if flags is None else int(flags.sum()),
        "steps": len(infos),
        "return": float(np.sum(rewards)),
    }
    return {k: row[k] for k in METRIC_FIELDS}
