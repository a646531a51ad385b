"""``frenet``: Werling et al. 2010, "Optimal trajectory generation for dynamic street scenarios in
a Frenet frame": quintic lateral and quartic longitudinal polynomials, cost-ranked and
collision-checked against constant-velocity predictions with the paper planner's collision ellipse."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from benchmarks.baselines.common import (
    LANE_WIDTH,
    VEHICLE_LENGTH,
    DrivingContext,
    Scene,
    checked_context,
    single_observation,
)
from planners.geometry import ellipse_semi_axes, inside_ellipse
from planners.velocity_obstacle import VelocityObstacleConfig

__all__ = [
    "FrenetConfig",
    "FrenetLatticePolicy",
    "FrenetPlan",
    "check_candidates",
    "jerk_cost",
    "polynomial_states",
    "quartic_coefficients",
    "quintic_coefficients",
]


def quintic_coefficients(x0: Any, v0: Any, a0: Any, x1: Any, v1: Any, a1: Any, T: Any) -> np.ndarray:
    """Coefficients c0..c5 (last axis) of the quintic with x, x', x'' = (x0, v0, a0) at t = 0 and
    (x1, v1, a1) at t = T (Werling et al. 2010, lateral movement); inputs broadcast."""
    x0, v0, a0, x1, v1, a1, T = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (x0, v0, a0, x1, v1, a1, T)))
    if np.any(T <= 0):
        raise ValueError("quintic horizon T must be > 0")
    c0, c1, c2 = x0, v0, 0.5 * a0
    # Residuals of the end conditions after the known low-order terms; closed-form inverse of the
    # 3x3 system [[T^3, T^4, T^5], [3T^2, 4T^3, 5T^4], [6T, 12T^2, 20T^3]].
    dx = x1 - (c0 + c1 * T + c2 * T**2)
    dv = v1 - (c1 + 2 * c2 * T)
    da = a1 - 2 * c2
    c3 = (10 * dx - 4 * dv * T + 0.5 * da * T**2) / T**3
    c4 = (-15 * dx + 7 * dv * T - da * T**2) / T**4
    c5 = (6 * dx - 3 * dv * T + 0.5 * da * T**2) / T**5
    return np.stack([c0, c1, c2, c3, c4, c5], axis=-1)


def quartic_coefficients(x0: Any, v0: Any, a0: Any, v1: Any, a1: Any, T: Any) -> np.ndarray:
    """Coefficients c0..c5 (c5 = 0) of the quartic with (x0, v0, a0) at t = 0 and x' = v1,
    x'' = a1 at t = T, end position free (Werling et al. 2010, velocity keeping); inputs broadcast."""
    x0, v0, a0, v1, a1, T = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (x0, v0, a0, v1, a1, T)))
    if np.any(T <= 0):
        raise ValueError("quartic horizon T must be > 0")
    c0, c1, c2 = x0, v0, 0.5 * a0
    # Inverse of [[3T^2, 4T^3], [6T, 12T^2]] (determinant 12 T^4).
    dv = v1 - (c1 + 2 * c2 * T)
    da = a1 - 2 * c2
    c3 = (3 * dv - da * T) / (3 * T**2)
    c4 = (da * T - 2 * dv) / (4 * T**3)
    return np.stack([c0, c1, c2, c3, c4, np.zeros_like(c0)], axis=-1)


def polynomial_states(coeffs: np.ndarray, T: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Position, velocity, acceleration and jerk (axis -2, in that order) of degree-5 polynomials
    ``coeffs`` (..., 6) at times ``t`` (k,), continued after their end time ``T`` (...) at the
    end velocity with zero acceleration (the end acceleration of every Werling candidate is 0).
    Output shape (..., 4, k)."""
    c = np.moveaxis(np.asarray(coeffs, dtype=float), -1, 0)[..., None]  # (6, ..., 1)
    T = np.asarray(T, dtype=float)[..., None]  # (..., 1)
    t = np.asarray(t, dtype=float)
    tau = np.minimum(t, T)  # (..., k)
    # Horner's scheme for the polynomial and its first three derivatives.
    pos = ((((c[5] * tau + c[4]) * tau + c[3]) * tau + c[2]) * tau + c[1]) * tau + c[0]
    vel = (((5 * c[5] * tau + 4 * c[4]) * tau + 3 * c[3]) * tau + 2 * c[2]) * tau + c[1]
    acc = ((20 * c[5] * tau + 12 * c[4]) * tau + 6 * c[3]) * tau + 2 * c[2]
    jerk = (60 * c[5] * tau + 24 * c[4]) * tau + 6 * c[3]
    after = t > T
    pos = pos + np.where(after, (t - T) * vel, 0.0)
    acc = np.where(after, 0.0, acc)
    jerk = np.where(after, 0.0, jerk)
    return np.stack([pos, vel, acc, jerk], axis=-2)


def jerk_cost(coeffs: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Squared-jerk integral J = int_0^T x'''(t)^2 dt of degree-5 polynomials, in closed form
    (Werling et al. 2010, the comfort term of the cost functional)."""
    c = np.asarray(coeffs, dtype=float)
    T = np.asarray(T, dtype=float)
    c3, c4, c5 = c[..., 3], c[..., 4], c[..., 5]
    # x''' = A + B t + C t^2 with A = 6 c3, B = 24 c4, C = 60 c5, integrated term by term.
    return (36 * c3**2 * T + 144 * c3 * c4 * T**2 + (192 * c4**2 + 240 * c3 * c5) * T**3
            + 720 * c4 * c5 * T**4 + 720 * c5**2 * T**5)


@dataclass(frozen=True)
class FrenetConfig:
    """Werling lattice settings (SI units). The road is straight, so the Frenet frame is the road
    frame: s = x (relative to the ego at planning time), d = y.

    Candidates: lateral quintics to every lane centre over ``lateral_horizons``, times
    longitudinal quartics to every speed in ``speed_grid`` (plus the observed speeds of the
    traffic, so following at a leader's speed is representable) over ``longitudinal_horizons``.

    Cost (Werling's functional): ``C = k_lat C_d + k_lon C_s`` with
    ``C_d = k_jerk J_d + k_time T_d + k_offset (d_1 - d_home)^2`` (d_home: centre of the lane the
    episode starts in, where success is judged) and
    ``C_s = k_jerk J_s + k_time T_s + k_speed (v_1 - target_speed)^2``; J the squared-jerk
    integral. Weights as in the common reference implementation (k_jerk = k_time = 0.1, others 1).

    Feasibility: 0 <= s' <= max_speed, s'' within the env's acceleration range,
    |d''| <= max_lateral_acceleration, |curvature| <= max_curvature (where s' > 1 m/s), ego centre
    at least ``road_margin`` inside the road edges. Comfort (preferred, dropped only when no
    comfortable candidate is collision-free): -max_deceleration <= s'' <= max_acceleration and
    |jerk s'''| <= max_jerk, just inside nuPlan's bounds (-4.05, 2.40 m/s^2, 4.13 m/s^3).
    Collision (hard): the paper planner's test, the ego centre inside the ellipse enclosing the
    10 x 4 m Minkowski sum of two vehicles, inflated by ``k_sigma`` perception sigmas
    (``planners.geometry.ellipse_semi_axes``, the ellipse of its velocity obstacle), against
    constant-velocity predictions of the observed traffic, sampled every ``sample_dt`` over
    ``check_horizon`` (candidates continue at their end state after T). Headway (soft, an addition
    to Werling's velocity-keeping mode so that it follows at a distance): ``k_headway`` x the time
    integral of the squared shortfall of the gap below ``time_headway`` x (speed of the one
    behind) + the ellipse's longitudinal semi-axis (see
    :func:`check_candidates`). When no candidate is collision-free, the one whose first collision
    is latest is taken (a counted fallback).

    Replanning starts from the previous plan's state (Werling), re-initialised from the
    observation when the ego is more than ``reinit_lateral`` off the plan. Tracking:
    acceleration reaching the planned speed at the next step; steering by highway-env's lateral
    cascade with the plan as feed-forward and time constants ``tau_lateral``, ``tau_heading``
    (see ``FrenetLatticePolicy._command``). Replans every ``replan_every`` control steps.
    """

    target_speed: float = 15.0
    lateral_horizons: tuple[float, ...] = (3.0, 4.0, 5.0)
    longitudinal_horizons: tuple[float, ...] = (2.0, 4.0, 6.0)
    speed_grid: tuple[float, ...] = (0.0, 2.5, 5.0, 7.5, 10.0, 12.5, 15.0, 17.5, 20.0)
    check_horizon: float = 8.0
    sample_dt: float = 0.1
    k_jerk: float = 0.1
    k_time: float = 0.1
    k_offset: float = 1.0
    k_speed: float = 1.0
    k_lat: float = 1.0
    k_lon: float = 1.0
    max_speed: float = 25.0
    max_acceleration: float = 2.3
    max_deceleration: float = 4.0
    max_jerk: float = 4.0
    max_lateral_acceleration: float = 4.0
    max_curvature: float = 0.1
    road_margin: float = 0.5
    k_sigma: float = VelocityObstacleConfig.k_sigma
    time_headway: float = 1.0
    k_headway: float = 1.0
    tau_lateral: float = 1.0
    tau_heading: float = 0.3
    reinit_lateral: float = 0.5
    replan_every: int = 1

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name.endswith(("horizons", "grid")):
                arr = np.asarray(value, dtype=float)
                if arr.ndim != 1 or arr.size == 0 or not np.all(np.isfinite(arr)):
                    raise ValueError(
                        f"FrenetConfig.{f.name} must be a non-empty sequence of finite numbers, got {value!r}")
                if f.name.endswith("horizons") and np.any(arr <= 0):
                    raise ValueError(f"FrenetConfig.{f.name} must be > 0, got {value!r}")
                object.__setattr__(self, f.name, tuple(float(v) for v in arr))
            elif f.name == "replan_every":
                if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                    raise ValueError(f"FrenetConfig.replan_every must be an integer >= 1, got {value!r}")
            elif not (isinstance(value, (int, float)) and not isinstance(value, bool)
                      and math.isfinite(value) and value >= 0):
                raise ValueError(f"FrenetConfig.{f.name} must be a finite number >= 0, got {value!r}")
        for name in ("check_horizon", "sample_dt", "tau_lateral", "tau_heading", "max_speed", "max_curvature"):
            if getattr(self, name) <= 0:
                raise ValueError(f"FrenetConfig.{name} must be > 0, got {getattr(self, name)!r}")


@dataclass
class FrenetPlan:
    """The selected candidate: lateral and longitudinal coefficients, end times and its cost."""

    lat: np.ndarray
    lat_T: float
    lon: np.ndarray
    lon_T: float
    cost: float
    collision_free: bool
    n_candidates: int
    n_valid: int


def _candidate_sets(lat_targets: np.ndarray, speeds: np.ndarray, config: FrenetConfig,
                    d0: float, d_dot0: float, d_ddot0: float, v0: float, a0: float
                    ) -> dict[str, np.ndarray]:
    """Lateral (targets x horizons) and longitudinal (speeds x horizons) coefficient sets, with
    their end offsets ``d1``, end speeds ``v1`` and end times."""
    tgt, Td = np.meshgrid(lat_targets, np.asarray(config.lateral_horizons), indexing="ij")
    spd, Ts = np.meshgrid(speeds, np.asarray(config.longitudinal_horizons), indexing="ij")
    return {
        "lat": quintic_coefficients(d0, d_dot0, d_ddot0, tgt.ravel(), 0.0, 0.0, Td.ravel()),
        "lat_T": Td.ravel(), "d1": tgt.ravel(),
        "lon": quartic_coefficients(0.0, v0, a0, spd.ravel(), 0.0, Ts.ravel()),
        "lon_T": Ts.ravel(), "v1": spd.ravel(),
    }


def check_candidates(S: np.ndarray, D: np.ndarray, scene: Scene, t: np.ndarray, cfg: FrenetConfig,
                     semi_axes: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Collision check and headway cost of every (lateral i, longitudinal j) candidate against
    constant-velocity predictions of the observed traffic, vectorised over candidates x
    vehicles x time. ``S`` (ns, 4, k) and ``D`` (nl, 4, k) are :func:`polynomial_states` of the
    longitudinal and lateral sets at times ``t`` (k,), s relative to the ego at planning time.

    Returns (first_hit (nl, ns) [s], inf if none; colliding samples (nl, ns); headway cost
    (nl, ns) [m^2 s]). A collision: the ego centre inside a vehicle's collision ellipse
    (``semi_axes`` [m], :func:`planners.geometry.inside_ellipse`). Headway: wherever the two
    overlap laterally (|dy| < the lateral semi-axis), the squared shortfall of the centre gap
    below the longitudinal semi-axis + ``time_headway`` x (speed of the one behind), integrated
    over time.
    """
    nl, ns = D.shape[0], S.shape[0]
    if scene.x.size == 0:
        return np.full((nl, ns), np.inf), np.zeros((nl, ns), dtype=np.int64), np.zeros((nl, ns))
    xv = scene.x[:, None] + scene.v[:, None] * t  # (m, k)
    dx = xv[None] - S[:, None, 0]  # (ns, m, k): vehicle - ego
    dy = scene.y[None, :, None] - D[:, None, 0]  # (nl, m, k)
    lateral = np.abs(dy) < semi_axes[1]  # (nl, m, k)
    behind_speed = np.where(dx >= 0, S[:, None, 1], np.maximum(scene.v, 0.0)[None, :, None])  # (ns, m, k)
    shortfall = np.maximum(semi_axes[0] + cfg.time_headway * behind_speed - np.abs(dx), 0.0)
    hit = inside_ellipse(dx[None], dy[:, None], semi_axes).any(axis=2)  # (nl, ns, k)
    headway = np.einsum("imk,jmk->ij", lateral.astype(float), shortfall**2) * (t[1] - t[0] if t.size > 1 else 1.0)
    any_hit = hit.any(axis=-1)
    first_hit = np.where(any_hit, t[np.argmax(hit, axis=-1)], np.inf)
    return first_hit, hit.sum(axis=-1), headway


class FrenetLatticePolicy:
    """Werling-style Frenet lattice planner on the observation (see :class:`FrenetConfig`)."""

    def __init__(self, context: DrivingContext, config: FrenetConfig | None = None) -> None:
        self.context = checked_context(context)
        self.config = config or FrenetConfig()
        self.times = np.arange(0.0, self.config.check_horizon + 1e-9, self.config.sample_dt)
        self.semi_axes = ellipse_semi_axes(context.position_sigma, self.config.k_sigma)
        self.last_info: dict[str, Any] = {}
        self.reset()

    def reset(self) -> None:
        """Drop the previous plan, the home lane and the fallback count."""
        self.home_lane: int | None = None
        self.plan: FrenetPlan | None = None
        self.fallbacks = 0
        self._plan_age = 0  # control steps since the plan was made (the tracker's clock)
        self._last_acc = 0.0
        self._last_steer = 0.0

    # ------------------------------------------------------------------ planning
    def _start_state(self, scene: Scene) -> tuple[float, float, float, float, float]:
        """(d, d', d'', s', s'') the new plan starts from. As in Werling et al. the start is the
        previous plan's state at the current time (so successive plans are consistent and the
        tracking controller, not the replanning, removes tracking errors), re-initialised from
        the observation (d'' = 0, s'' = last command) when the ego is more than
        ``reinit_lateral`` off the plan or at the first step."""
        cfg = self.config
        v = scene.ego_speed
        beta = math.atan(0.5 * math.tan(self._last_steer))
        measured = (scene.ego_y, v * math.sin(scene.ego_heading + beta), 0.0, v, self._last_acc)
        if self.plan is None:
            return measured
        t = np.array([self.context.dt * self._plan_age])
        lat = polynomial_states(self.plan.lat, np.asarray(self.plan.lat_T), t)[:, 0]
        lon = polynomial_states(self.plan.lon, np.asarray(self.plan.lon_T), t)[:, 0]
        if abs(lat[0] - scene.ego_y) > cfg.reinit_lateral:
            return measured
        # The speed is tracked dead-beat (v' = a), so the measured speed is the plan's one.
        return float(lat[0]), float(lat[1]), float(lat[2]), v, float(lon[2])

    def plan_trajectory(self, scene: Scene) -> FrenetPlan:
        """Generate, check and rank the lattice; return the best candidate (Werling et al. 2010)."""
        cfg, ctx = self.config, self.context
        d0, d_dot0, d_ddot0, v0, a0 = self._start_state(scene)
        lat_targets = ctx.lane_centre(np.arange(ctx.lanes_count))
        observed = scene.v[scene.v > 0] if scene.v.size else np.zeros(0)
        speeds = np.unique(np.concatenate([np.asarray(cfg.speed_grid), observed, [cfg.target_speed]]))
        speeds = speeds[(speeds >= 0) & (speeds <= cfg.max_speed)]
        c = _candidate_sets(lat_targets, speeds, cfg, d0, d_dot0, d_ddot0, v0, a0)
        lat, lat_T, lon, lon_T = c["lat"], c["lat_T"], c["lon"], c["lon_T"]
        t = self.times
        D = polynomial_states(lat, lat_T, t)  # (nl, 4, k)
        S = polynomial_states(lon, lon_T, t)  # (ns, 4, k)
        home_d = float(ctx.lane_centre(self.home_lane))

        # Per-family feasibility, then the combined curvature check on the (nl, ns, k) grid.
        road_lo = -LANE_WIDTH / 2 + cfg.road_margin
        road_hi = LANE_WIDTH * (ctx.lanes_count - 0.5) - cfg.road_margin
        lat_ok = np.all(np.abs(D[:, 2]) <= cfg.max_lateral_acceleration + 1e-9, axis=-1)
        lat_ok &= np.all((D[:, 0] >= road_lo) & (D[:, 0] <= road_hi), axis=-1)
        lon_ok = np.all((S[:, 1] >= -1e-6) & (S[:, 1] <= cfg.max_speed), axis=-1)
        a_lo, a_hi = ctx.acceleration_range
        lon_ok &= np.all((S[:, 2] >= a_lo - 1e-9) & (S[:, 2] <= a_hi + 1e-9), axis=-1)
        lon_comfy = np.all((S[:, 2] >= -cfg.max_deceleration - 1e-9) & (S[:, 2] <= cfg.max_acceleration + 1e-9)
                           & (np.abs(S[:, 3]) <= cfg.max_jerk + 1e-9), axis=-1)
        s_dot, s_ddot = S[None, :, 1], S[None, :, 2]
        d_dot, d_ddot = D[:, None, 1], D[:, None, 2]
        speed2 = s_dot**2 + d_dot**2
        curvature = (s_dot * d_ddot - d_dot * s_ddot) / np.maximum(speed2, 1.0) ** 1.5
        curv_ok = np.all((np.abs(curvature) <= cfg.max_curvature) | (speed2 < 1.0), axis=-1)
        feasible = lat_ok[:, None] & lon_ok[None, :] & curv_ok  # (nl, ns)

        first_hit, hits, headway = check_candidates(S, D, scene, t, cfg, self.semi_axes)
        cost_lat = cfg.k_jerk * jerk_cost(lat, lat_T) + cfg.k_time * lat_T + cfg.k_offset * (c["d1"] - home_d) ** 2
        cost_lon = (cfg.k_jerk * jerk_cost(lon, lon_T) + cfg.k_time * lon_T
                    + cfg.k_speed * (c["v1"] - cfg.target_speed) ** 2)
        cost = cfg.k_lat * cost_lat[:, None] + cfg.k_lon * cost_lon[None, :] + cfg.k_headway * headway
        collision_free = np.isinf(first_hit)

        safe = feasible & collision_free
        valid = safe & lon_comfy[None, :]
        if not valid.any():
            valid = safe  # no comfortable way out: comfort bounds give way to safety
        if valid.any():
            flat = int(np.argmin(np.where(valid, cost, np.inf)))
        else:
            # Fallback: latest first collision (feasible ones first), then the fewest colliding
            # samples (so that, when every candidate starts in collision, braking wins), then cost.
            pool = feasible if feasible.any() else np.ones_like(feasible)
            latest = np.where(pool, first_hit, -np.inf)
            best = latest == latest.max()
            fewest = best & (hits == np.min(np.where(best, hits, np.iinfo(np.int64).max)))
            flat = int(np.argmin(np.where(fewest, cost, np.inf)))
        i, j = np.unravel_index(flat, cost.shape)
        return FrenetPlan(lat=lat[i], lat_T=float(lat_T[i]), lon=lon[j], lon_T=float(lon_T[j]),
                          cost=float(cost[i, j]), collision_free=bool(valid.any()),
                          n_candidates=int(cost.size), n_valid=int(valid.sum()))

    # ------------------------------------------------------------------ tracking
    def _command(self, scene: Scene) -> tuple[float, float]:
        """[acceleration, steering] that track the current plan from the observed state.

        Longitudinal: the acceleration that reaches the planned speed at the next step (v' = a
        exactly in the model). Lateral, highway-env's cascade with the plan as feed-forward:
        lateral-speed command d'_ref + (d_ref - y) / ``tau_lateral`` -> course reference
        asin(./v) -> heading-rate command chi_ref' + (chi_ref - psi) / ``tau_heading`` -> steering
        by the bicycle model (psi' = v sin(beta) / (L/2), delta = atan(2 tan beta)).
        """
        plan, dt, cfg = self.plan, self.context.dt, self.config
        t0 = dt * self._plan_age
        t = np.array([t0, t0 + dt])
        lat = polynomial_states(plan.lat, np.asarray(plan.lat_T), t)
        lon = polynomial_states(plan.lon, np.asarray(plan.lon_T), t)
        acc = (lon[1, 1] - scene.ego_speed) / dt
        v = max(scene.ego_speed, 1e-2)
        course_ff = np.arctan2(lat[1], np.maximum(lon[1], 1e-2))
        lateral_speed = lat[1, 0] + (lat[0, 0] - scene.ego_y) / cfg.tau_lateral
        course_ref = math.asin(max(-1.0, min(1.0, lateral_speed / v)))
        rate = (course_ff[1] - course_ff[0]) / dt + (course_ref - scene.ego_heading) / cfg.tau_heading
        beta = math.asin(max(-1.0, min(1.0, VEHICLE_LENGTH / 2 * rate / v)))
        steer = math.atan(2.0 * math.tan(beta))
        return float(acc), float(np.clip(steer, *self.context.steering_range))

    def predict(self, obs: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Replan (every ``replan_every`` steps) and track the best lattice candidate."""
        start = time.perf_counter()
        o, batched = single_observation(obs, self.context.layout.size)
        if episode_start is not None and np.any(episode_start):
            self.reset()
        scene = Scene.from_observation(o, self.context)
        if self.home_lane is None:
            self.home_lane = scene.ego_lane
        replanned = self.plan is None or self._plan_age >= self.config.replan_every
        if replanned:
            self.plan = self.plan_trajectory(scene)
            self._plan_age = 0
            if not self.plan.collision_free:
                self.fallbacks += 1
        # The applied (clipped) command is the state the next plan starts from.
        self._last_acc, self._last_steer = (float(v) for v in self.context.clip(*self._command(scene)))
        action = self.context.to_action(self._last_acc, self._last_steer)
        self._plan_age += 1
        self.last_info = {
            "planning_time": time.perf_counter() - start,
            "fallbacks": self.fallbacks,
            "replanned": replanned,
            "candidates": self.plan.n_candidates,
            "valid_candidates": self.plan.n_valid,
            "target_d": float(polynomial_states(self.plan.lat, np.asarray(self.plan.lat_T), np.array([1e9]))[0, 0]),
        }
        return (action[None] if batched else action), state
