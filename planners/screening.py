"""Stage 3, screening (III-D, eqs. 2-5): the velocity obstacle over the candidates gives each its
resultant scale ``s_res``; the overtaking rule says which overtaking candidates are admissible.

Nominal timing. Every candidate is traversed at a nominal speed (the cruise speed, the paper's
``v_current``) and the VO is evaluated at every sample of that timing (lane keeping: at the
samples of its first ``lane_keep_preview`` seconds; replanning revisits the rest). Where the
nominal timing itself drives into a vehicle (e.g. the lane-keeping path behind a slower car),
later samples of that vehicle are meaningless under nominal timing; they are dropped, and the
cones of the samples before the conflict bound ``s`` (for a slower front car:
``s <= v_front / desired_speed``, i.e. follow it).

Geometry. The VO is affine-invariant, so positions and velocities are scaled by the ellipse
semi-axes (:func:`planners.geometry.ellipse_semi_axes`) and the disc test runs with ``R = 1``: an
exact ellipse test with the paper's closed-form circle maths.
"""

from __future__ import annotations

import numpy as np

from planners.config import PlannerConfig
from planners.primitives import LANE_KEEP, CandidateSet
from planners.velocity_obstacle import forbidden_intervals, predict_constant_velocity, resultant_scale

__all__ = ["candidate_scales", "overtake_admissible"]


def overtake_admissible(s_res: np.ndarray, nominal_speed: float | np.ndarray, front_speed: float | np.ndarray,
                        config: PlannerConfig, running_overtake: bool | np.ndarray = False) -> np.ndarray:
    """The overtaking rule on VO scales (III-D), shape of ``s_res`` ((N,) or (M, N) with (M,) speeds
    and running flags): ``s_res >= overtake_min_scale`` and ``s_res * v_nom >= v_front + gain``, gain
    ``min_passing_speed_gain`` to start a pass and ``running_passing_speed_gain`` to continue one
    (hysteresis); a NaN front speed means no vehicle to pass."""
    ext = config.extensions
    s = np.asarray(s_res, dtype=float)
    v_nom = np.asarray(nominal_speed, dtype=float)[..., None]
    v_front = np.asarray(front_speed, dtype=float)[..., None]
    running = np.asarray(running_overtake, dtype=bool)[..., None]
    gain = np.where(running, ext.running_passing_speed_gain, ext.min_passing_speed_gain)
    with np.errstate(invalid="ignore"):
        return (s >= config.overtake_min_scale) & (np.isnan(v_front) | (s * v_nom >= v_front + gain))


def candidate_scales(
    family: CandidateSet,
    traffic_position: np.ndarray,
    traffic_velocity: np.ndarray,
    semi_axes: np.ndarray,
    speed: float,
    config: PlannerConfig,
    preview_only: np.ndarray | None = None,
) -> np.ndarray:
    """s_res (N,) of every candidate against constant-velocity traffic (eqs. 2-5, section III-D).

    Samples the candidates at ``speed`` (nominal timing), predicts the traffic at the same
    times, scales both by the ellipse ``semi_axes`` (so R = 1), drops each vehicle's samples
    from its first nominal conflict on (see module docstring) and intersects the admissible
    scales over vehicles and samples. The lane-keeping candidate, and every candidate against
    the vehicles flagged in ``preview_only`` (n,), are judged on the samples of their first
    ``lane_keep_preview`` seconds only.
    """
    timing = family.nominal_timing(speed, config.vo_samples)
    if len(traffic_position) == 0:
        return np.ones(len(family))
    scale = 1.0 / semi_axes
    ego_p = timing.position * scale
    ego_v = timing.velocity * scale
    traffic = predict_constant_velocity(traffic_position, traffic_velocity, timing.t) * scale  # (N, n, K, 2)
    lo, hi = forbidden_intervals(ego_p, ego_v, traffic, traffic_velocity * scale, 1.0, config.vo.horizon)
    inside = np.hypot(*np.moveaxis(ego_p[:, None] - traffic, -1, 0)) < 1.0  # (N, n, K)
    later = np.cumsum(inside[..., 1:], axis=-1) > 0
    dropped = np.concatenate([np.zeros_like(inside[..., :1]), later], axis=-1)
    # Lane keeping is judged on its first lane_keep_preview seconds only: replanning revisits the
    # rest, and a slower car far ahead must not hold the ego at its speed from afar (it would
    # never come close enough for the Situation Assessment to detect it and overtake).
    preview = (family.kind == LANE_KEEP)[:, None, None]
    if preview_only is not None:
        preview = preview | np.asarray(preview_only, dtype=bool)[None, :, None]
    beyond = preview & (timing.t > config.extensions.lane_keep_preview)[:, None, :]
    dropped = dropped | beyond
    lo = np.where(dropped, np.inf, lo)
    hi = np.where(dropped, -np.inf, hi)
    return resultant_scale(lo, hi, config.vo.s_min, config.vo.s_max)
