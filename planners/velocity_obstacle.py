"""Velocity obstacle of section III-D, eqs. (2)-(5): admissible velocity scale factors per candidate.

For one (candidate, traffic vehicle, sample) the ego is at ``p1`` with nominal velocity ``v1``
(the candidate traversed at the current speed), the traffic vehicle at ``p2`` with constant
velocity ``v2``, ``r = p1 - p2`` (eq. 3) and the relative velocity of the scaled ego is
``V(s) = s v1 - v2`` (eq. 4). With the safety radius ``R = R1 + R2`` a scale ``s`` is
*admissible* iff the straight-line relative motion from this sample, ``r(t) = r + V(s) t``,
keeps ``|r(t)| >= R`` for all ``t`` in ``[0, horizon]``. ``horizon = inf`` gives the paper's
forward collision cone (eqs. 2, 5); a finite horizon truncates it (closest approach after the
horizon is safe).

Eq. (5) as printed is garbled; the intended condition is eq. (2) with the square restored,
``d^2 = |r|^2 - (r.V)^2 / |V|^2 >= R^2``, i.e. ``F(s) = (|r|^2 - R^2)|V|^2 - (r.V)^2 >= 0``,
a quadratic ``a s^2 + b s + c`` (:func:`vo_coefficients`). ``F >= 0`` alone describes a
*double* cone (it also rejects receding velocities), so the intervals here use its exact
factorisation instead: with ``g = |r|^2 - R^2 >= 0`` and the 2-D cross product ``x``,

    |r|^2 F(V) = -M1(V) M2(V),   M1 = sqrt(g) (r x V) - R (r.V),   M2 = -sqrt(g) (r x V) - R (r.V),

and the forward cone is exactly ``{M1 > 0 and M2 > 0}`` (``M1 + M2 = -2R r.V > 0`` picks the
approaching nappe). Along the line ``V(s)`` each ``M`` is linear in ``s``, so the infinite-
horizon forbidden set is the intersection of two open half-lines; the paper's roots
``alpha_i, beta_i`` of eq. (5) are the two zeros ``M1(V(s)) = 0`` and ``M2(V(s)) = 0``.

Finite horizon. The truncated cone ``{V : |r + V t| < R for some t in (0, T]}`` is convex, so the
forbidden set is one open interval inside the infinite-horizon one. Its end points are where the
minimum distance over ``[0, T]`` is exactly ``R``: an end point of the cone interval whose
tangency time ``-r.V/|V|^2`` is ``<= T``, a root of ``|r + V(s) T|^2 = R^2`` (touching at the
horizon), or ``+-inf`` (``s -> +-inf`` inside the cone collides at once when ``v1 != 0``). All
such candidates lie in the closure of the forbidden set, so its end points are their min / max.

Conventions. Intervals are open (touching at distance exactly ``R`` is admissible). An empty
interval is returned as ``(lo, hi) = (+inf, -inf)``; "everything forbidden" as ``(-inf, +inf)``
(always the case when the ego already is inside, ``|r| < R``). No NaN is ever returned except
the documented ``s_res = NaN`` of :func:`resultant_scale` when no scale is admissible. Positions
[m], velocities [m/s], times [s], road frame of :mod:`overtake_env.features`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from numbers import Real

import numpy as np

__all__ = [
    "VelocityObstacleConfig",
    "vo_coefficients",
    "collision_interval",
    "predict_constant_velocity",
    "forbidden_intervals",
    "resultant_scale",
    "preference_order",
    "select_candidate",
    "inflated_radius",
    "scale_factors",
]


# --------------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------------


def _check_real(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (Real, np.integer, np.floating)):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__}")
    value = float(value)
    if math.isnan(value):
        raise ValueError(f"{name} must not be NaN")
    return value


@dataclass(frozen=True)
class VelocityObstacleConfig:
    """Parameters of the velocity-obstacle scaling of section III-D (eqs. 2-5).

    - ``s_min``, ``s_max``: range of the velocity scale factor ``s``, ``0 <= s_min < s_max < inf``
      (``s < 1`` decelerates, ``s > 1`` accelerates the nominal profile).
    - ``horizon`` [s]: look-ahead of the straight-line collision test from each sample,
      in (0, inf]; ``inf`` is the paper's untruncated collision cone.
    - ``k_sigma``: perception uncertainty bound, number of position standard deviations added to
      the safety radius (:func:`inflated_radius`), in [0, 10].
    """

    s_min: float = 0.0
    s_max: float = 1.5
    horizon: float = 3.0
    k_sigma: float = 2.0

    def __post_init__(self) -> None:
        values = {name: _check_real(f"VelocityObstacleConfig.{name}", getattr(self, name))
                  for name in ("s_min", "s_max", "horizon", "k_sigma")}
        if not 0.0 <= values["s_min"] < math.inf:
            raise ValueError(f"VelocityObstacleConfig.s_min must be in [0, s_max), got {self.s_min!r}")
        if not values["s_min"] < values["s_max"] < math.inf:
            raise ValueError(
                f"VelocityObstacleConfig.s_max must be in (s_min={values['s_min']}, inf), got {self.s_max!r}"
            )
        if not values["horizon"] > 0.0:
            raise ValueError(f"VelocityObstacleConfig.horizon must be in (0, inf] s, got {self.horizon!r}")
        if not 0.0 <= values["k_sigma"] <= 10.0:
            raise ValueError(f"VelocityObstacleConfig.k_sigma must be in [0, 10], got {self.k_sigma!r}")
        for name, value in values.items():
            object.__setattr__(self, name, value)


# --------------------------------------------------------------------------------------------
# Eq. (5) and the per-constraint forbidden interval
# --------------------------------------------------------------------------------------------


def _vectors(name: str, value: object) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim < 1 or arr.shape[-1] != 2:
        raise ValueError(f"{name} must have shape (..., 2), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite")
    return arr


def _radius(value: object) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if not np.isfinite(arr).all() or (arr < 0.0).any():
        raise ValueError("radius must be finite and >= 0 m")
    return arr


def _horizon(value: object) -> float:
    horizon = _check_real("horizon", value)
    if not horizon > 0.0:
        raise ValueError(f"horizon must be in (0, inf] s, got {value!r}")
    return horizon


def vo_coefficients(
    r: np.ndarray, v1: np.ndarray, v2: np.ndarray, R: float | np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Coefficients (a, b, c) of eq. (5) times |V|^2: (|r|^2-R^2)|s v1 - v2|^2 - (r.(s v1 - v2))^2."""
    r, v1, v2 = _vectors("r", r), _vectors("v1", v1), _vectors("v2", v2)
    R2 = np.square(_radius(R))
    # Lagrange's identity |r|^2|v|^2 - (r.v)^2 = (r x v)^2 avoids the cancellation of the
    # textbook form; the values are the same.
    c1 = r[..., 0] * v1[..., 1] - r[..., 1] * v1[..., 0]
    c2 = r[..., 0] * v2[..., 1] - r[..., 1] * v2[..., 0]
    a = c1 * c1 - R2 * (v1[..., 0] ** 2 + v1[..., 1] ** 2)
    b = -2.0 * c1 * c2 + 2.0 * R2 * (v1[..., 0] * v2[..., 0] + v1[..., 1] * v2[..., 1])
    c = c2 * c2 - R2 * (v2[..., 0] ** 2 + v2[..., 1] ** 2)
    return a, b, c


def _half_line(alpha: np.ndarray, beta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    # {s : alpha s > beta} as an open interval; alpha == 0 makes it all (beta < 0) or nothing.
    root = beta / alpha
    lo = np.where(alpha > 0, root, -np.inf)
    hi = np.where(alpha < 0, root, np.inf)
    nothing = (alpha == 0) & (beta >= 0)
    if nothing.any():
        lo[nothing], hi[nothing] = np.inf, -np.inf
    return lo, hi


def _interval(
    rx: np.ndarray,
    ry: np.ndarray,
    v1x: np.ndarray,
    v1y: np.ndarray,
    v2x: np.ndarray,
    v2y: np.ndarray,
    R: np.ndarray,
    horizon: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Forbidden open interval of s for broadcast component arrays (inputs already checked)."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        rv1, rv2 = rx * v1x + ry * v1y, rx * v2x + ry * v2y
        g = rx * rx + ry * ry - R * R
        sg = np.sqrt(np.maximum(g, 0.0))
        c1, c2 = sg * (rx * v1y - ry * v1x), sg * (rx * v2y - ry * v2x)
        d1, d2 = R * rv1, R * rv2
        # Forward cone {M1 > 0, M2 > 0}; along V(s), M(V(s)) = s M(v1) - M(v2).
        lo1, hi1 = _half_line(c1 - d1, c2 - d2)
        lo2, hi2 = _half_line(-c1 - d1, -c2 - d2)
        lo, hi = np.maximum(lo1, lo2), np.minimum(hi1, hi2)

        if math.isfinite(horizon):
            T = horizon

            def edge_within(e: np.ndarray) -> np.ndarray:
                # On a cone edge V = |V| d the tangent point is sqrt(g) along d, so the tangency
                # time is sqrt(g)/|V| <= T; unlike -r.V/|V|^2 this stays exact near the apex.
                # (Infinite e gives NaN/inf here; the caller masks those.)
                vx, vy = e * v1x - v2x, e * v1y - v2y
                return T * T * (vx * vx + vy * vy) >= g

            # An infinite end point is reached with t* -> 0 when v1 != 0. With v1 == 0 the line
            # is the single velocity -v2 (all of it in the cone or none): forbidden iff its
            # closest approach comes by T (-r.V <= T |V|^2) or it is inside at T.
            wx, wy = rx - T * v2x, ry - T * v2y
            infinite_ok = (v1x != 0) | (v1y != 0)
            if not infinite_ok.all():
                at_minus_v2 = (rv2 <= T * (v2x * v2x + v2y * v2y)) | (wx * wx + wy * wy < R * R)
                infinite_ok = infinite_ok | at_minus_v2
            lo_ok = np.where(np.isfinite(lo), edge_within(lo), infinite_ok)
            hi_ok = np.where(np.isfinite(hi), edge_within(hi), infinite_ok)
            # Touching at t = T: |w + s e| = R with e = T v1, w = r - T v2; the discriminant is
            # written as R^2 |e|^2 - (w x e)^2 to avoid cancellation.
            ex, ey = T * v1x, T * v1y
            aq = ex * ex + ey * ey
            disc = R * R * aq - np.square(wx * ey - wy * ex)
            real = (aq > 0) & (disc >= 0)
            sq = np.sqrt(np.maximum(disc, 0.0))
            bh = wx * ex + wy * ey
            t_lo = np.where(real, (-bh - sq) / aq, np.inf)
            t_hi = np.where(real, (sq - bh) / aq, -np.inf)
            # End points: min / max of the valid candidates, clamped into the cone interval
            # (the truncated set lies inside it; the clamp absorbs rounding).
            lo, hi = (
                np.where(lo_ok, lo, np.maximum(np.minimum(np.where(hi_ok, hi, np.inf), t_lo), lo)),
                np.where(hi_ok, hi, np.minimum(np.maximum(np.where(lo_ok, lo, -np.inf), t_hi), hi)),
            )

        empty = ~(lo < hi)
        lo, hi = np.where(empty, np.inf, lo), np.where(empty, -np.inf, hi)
        inside = g < 0
        if inside.any():
            lo, hi = np.where(inside, -np.inf, lo), np.where(inside, np.inf, hi)
        return lo, hi


def collision_interval(
    r: np.ndarray, v1: np.ndarray, v2: np.ndarray, R: float | np.ndarray, horizon: float = math.inf
) -> tuple[np.ndarray, np.ndarray]:
    """Open interval (lo, hi) of scale factors s for which r + (s v1 - v2) t enters |.| < R, eqs. (2)-(5)."""
    r, v1, v2 = _vectors("r", r), _vectors("v1", v1), _vectors("v2", v2)
    R = _radius(R)
    return _interval(r[..., 0], r[..., 1], v1[..., 0], v1[..., 1], v2[..., 0], v2[..., 1], R, _horizon(horizon))


# --------------------------------------------------------------------------------------------
# Batches: candidates x vehicles x samples
# --------------------------------------------------------------------------------------------


def predict_constant_velocity(position: np.ndarray, velocity: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Constant-velocity prediction p + v t of n traffic vehicles (section III-D): (n,K,2) or (N,n,K,2)."""
    position, velocity = _vectors("position", position), _vectors("velocity", velocity)
    if position.ndim != 2 or velocity.shape != position.shape:
        raise ValueError(f"position and velocity must both have shape (n, 2), got {position.shape}, {velocity.shape}")
    t = np.asarray(t, dtype=float)
    if t.ndim not in (1, 2) or not np.isfinite(t).all():
        raise ValueError(f"t must be finite with shape (K,) or (N, K), got {t.shape}")
    if t.ndim == 1:
        return position[:, None, :] + t[None, :, None] * velocity[:, None, :]
    return position[None, :, None, :] + t[:, None, :, None] * velocity[None, :, None, :]


def forbidden_intervals(
    ego_position: np.ndarray,
    ego_velocity: np.ndarray,
    traffic_position: np.ndarray,
    traffic_velocity: np.ndarray,
    radius: float | np.ndarray,
    horizon: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Forbidden open intervals (lo, hi), each (N, n, K), of eqs. (2)-(5) for every candidate/vehicle/sample.

    ``ego_position``, ``ego_velocity``: (N, K, 2), the candidates sampled at nominal times with
    the nominal velocity; ``traffic_position``: (n, K, 2) or (N, n, K, 2), the traffic predicted
    at the same times (:func:`predict_constant_velocity`); ``traffic_velocity``: (n, 2) or
    (n, K, 2); ``radius``: scalar or (n,), the safety radius R per vehicle (R = 0 never
    forbids anything, so an absent vehicle slot can be disabled that way). Empty interval:
    (+inf, -inf); everything forbidden: (-inf, +inf).
    """
    p1 = _vectors("ego_position", ego_position)
    v1 = _vectors("ego_velocity", ego_velocity)
    p2 = _vectors("traffic_position", traffic_position)
    v2 = _vectors("traffic_velocity", traffic_velocity)
    if p1.ndim != 3 or v1.shape != p1.shape:
        raise ValueError(f"ego_position and ego_velocity must both be (N, K, 2), got {p1.shape}, {v1.shape}")
    N, K = p1.shape[:2]
    if p2.ndim == 3 and p2.shape[1] == K:
        n = p2.shape[0]
        p2 = p2[None]
    elif p2.ndim == 4 and p2.shape[0] == N and p2.shape[2] == K:
        n = p2.shape[1]
    else:
        raise ValueError(f"traffic_position must be (n, {K}, 2) or ({N}, n, {K}, 2), got {p2.shape}")
    if v2.shape == (n, 2):
        v2 = v2[None, :, None, :]
    elif v2.shape == (n, K, 2):
        v2 = v2[None]
    else:
        raise ValueError(f"traffic_velocity must be ({n}, 2) or ({n}, {K}, 2), got {v2.shape}")
    R = _radius(radius)
    if R.ndim == 0:
        R = R.reshape(1, 1, 1)
    elif R.shape == (n,):
        R = R[None, :, None]
    else:
        raise ValueError(f"radius must be a scalar or shape ({n},), got {R.shape}")
    rx = p1[:, None, :, 0] - p2[..., 0]
    ry = p1[:, None, :, 1] - p2[..., 1]
    return _interval(rx, ry, v1[:, None, :, 0], v1[:, None, :, 1], v2[..., 0], v2[..., 1], R, _horizon(horizon))


def resultant_scale(lo: np.ndarray, hi: np.ndarray, s_min: float, s_max: float) -> np.ndarray:
    """Resultant scale s_res per candidate (section III-D): admissible s in [s_min, s_max] closest to 1.

    ``lo``, ``hi``: (N, ...) open forbidden intervals (any ``lo >= hi`` is empty); the admissible
    set of candidate j is [s_min, s_max] minus the union of its intervals. Ties in distance to 1
    go to the larger s; NaN where nothing is admissible.
    """
    s_min, s_max = _check_real("s_min", s_min), _check_real("s_max", s_max)
    if not (math.isfinite(s_min) and math.isfinite(s_max) and s_min <= s_max):
        raise ValueError(f"need finite s_min <= s_max, got s_min={s_min}, s_max={s_max}")
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    if lo.shape != hi.shape or lo.ndim < 1:
        raise ValueError(f"lo and hi must have the same shape (N, ...), got {lo.shape}, {hi.shape}")
    if np.isnan(lo).any() or np.isnan(hi).any():
        raise ValueError("lo and hi must not contain NaN")
    N = lo.shape[0]
    lo, hi = lo.reshape(N, -1), hi.reshape(N, -1)
    # Sort by lower end and merge with a running max of upper ends: the admissible gaps are
    # [max hi of the earlier intervals, lo of the next one] (intervals are open). An empty
    # interval needs no special case: its hi <= lo only hides points of the gap before it.
    order = np.argsort(lo, axis=1)
    lo_s = np.take_along_axis(lo, order, axis=1)
    cover = np.maximum.accumulate(np.take_along_axis(hi, order, axis=1), axis=1)
    edge = np.full((N, 1), np.inf)
    gap_lo = np.maximum(np.concatenate([-edge, cover], axis=1), s_min)
    gap_hi = np.minimum(np.concatenate([lo_s, edge], axis=1), s_max)
    ok = gap_lo <= gap_hi
    nearest = np.minimum(np.maximum(1.0, gap_lo), gap_hi)
    dist = np.where(ok, np.abs(nearest - 1.0), np.inf)
    best = dist.min(axis=1)
    s_res = np.where(ok & (dist == best[:, None]), nearest, -np.inf).max(axis=1)
    return np.where(np.isfinite(best), s_res, np.nan)


def preference_order(s_res: np.ndarray) -> np.ndarray:
    """Indices of the non-NaN entries of ``s_res`` from closest to 1 to farthest (section III-D:
    the trajectory whose scale is closest to 1 is preferred); ties keep the lower index."""
    s_res = np.asarray(s_res, dtype=float)
    if s_res.ndim != 1:
        raise ValueError(f"s_res must be 1-D (N,), got shape {s_res.shape}")
    dist = np.where(np.isnan(s_res), np.inf, np.abs(s_res - 1.0))
    order = np.argsort(dist, kind="stable")
    return order[np.isfinite(dist[order])]


def select_candidate(s_res: np.ndarray) -> int | None:
    """Index of the candidate whose s_res is closest to 1 (section III-D); None if all NaN; ties -> lowest."""
    order = preference_order(s_res)
    return int(order[0]) if order.size else None


def inflated_radius(
    r_ego: float, r_traffic: float | np.ndarray, position_sigma: float | np.ndarray, k_sigma: float = 2.0
) -> float | np.ndarray:
    """Safety radius R = R1 + R2 + k_sigma * sigma of section III-D, the bounded perception uncertainty.

    ``sigma`` [m] is the (isotropic) standard deviation of the traffic position estimate; the
    ego state is taken as known, so the uncertainty enters once. Broadcasts over vehicles.
    """
    k = _check_real("k_sigma", k_sigma)
    if not 0.0 <= k < math.inf:
        raise ValueError(f"k_sigma must be in [0, inf), got {k_sigma!r}")
    parts = {}
    for name, value in (("r_ego", r_ego), ("r_traffic", r_traffic), ("position_sigma", position_sigma)):
        arr = np.asarray(value, dtype=float)
        if not np.isfinite(arr).all() or (arr < 0.0).any():
            raise ValueError(f"{name} must be finite and >= 0 m")
        parts[name] = arr
    out = parts["r_ego"] + parts["r_traffic"] + k * parts["position_sigma"]
    return float(out) if out.ndim == 0 else out


def scale_factors(
    ego_position: np.ndarray,
    ego_velocity: np.ndarray,
    traffic_position: np.ndarray,
    traffic_velocity: np.ndarray,
    radius: float | np.ndarray,
    config: VelocityObstacleConfig = VelocityObstacleConfig(),
) -> np.ndarray:
    """s_res (N,) of every candidate: :func:`forbidden_intervals` then :func:`resultant_scale` (III-D)."""
    lo, hi = forbidden_intervals(ego_position, ego_velocity, traffic_position, traffic_velocity, radius, config.horizon)
    return resultant_scale(lo, hi, config.s_min, config.s_max)
