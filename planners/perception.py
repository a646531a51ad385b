"""Traffic tracking across observations: the lateral motion one observation does not show.

The observation (section III-B) gives each vehicle's position and its velocity *along* the road,
with i.i.d. perception noise per step, and its slots are re-sorted by distance every step. A
vehicle changing lanes is therefore seen only as a lateral offset from its lane centre, one noisy
sample at a time. :class:`LateralFilter` associates the vehicles of consecutive observations
(gated nearest neighbour on the constant-velocity prediction, solved as an assignment) and runs
an alpha-beta filter on each one's lateral position, which gives a smoothed lateral position and
a lateral velocity per observed vehicle (:class:`planners.scene.Scene` ``lateral``).

Steady state of the alpha-beta filter for white position noise sigma (Kalata 1984): lateral
position noise ``sigma * sqrt((2 alpha^2 + 2 beta - 3 alpha beta) / (alpha (4 - 2 alpha - beta)))``,
lateral velocity noise ``sigma / dt * sqrt(2 beta^2 / (alpha (4 - 2 alpha - beta)))``; the defaults
(0.5, 0.2) give 0.65 sigma and 2.4 sigma / s at 10 Hz (tests/test_perception.py checks both).

Filtered positions (``PerceptionConfig.filtered_positions``, opt-in): the tracks' relative x is
filtered too, by an alpha filter on the prediction from the observed speed along the road
(``x_pred = x' + vx' dt - ego advance``, ``x'`` the last estimate and ``vx'`` the last observation's
speed, which is the one the simulator moved the car with), and the Scene's positions are the
tracks' estimates (x and the filtered y) instead of the raw observation (the Situation Assessment
and the selector's features still read the observation). Steady state for white position noise ``sigma``
and white speed noise ``sigma_v``: ``e = (1 - alpha_x)(e' + dt w) + alpha_x v`` gives the std
``sqrt(((1 - alpha_x)^2 dt^2 sigma_v^2 + alpha_x^2 sigma^2) / (alpha_x (2 - alpha_x)))``
(0.42 sigma at alpha_x = 0.3, sigma = 0.3 m, sigma_v = 0.1 m/s, 10 Hz); the planner then inflates
its collision geometry by ``k_sigma`` x these per-axis stds (:func:`position_estimate_std`),
not by the raw ``sigma`` of one observation. A limitation: that is the steady state; a track
that has just started (a vehicle newly observed, or back among the observed slots) starts from
its raw position, std ``sigma``, and needs a few updates to settle (x: 0.76, 0.61, 0.52, 0.47 sigma
after 1-4 of them at sigma 0.3), so its margin is smaller than ``k_sigma`` of its std meanwhile.
SI units, road frame of :mod:`overtake_env.features`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_discrete_lyapunov
from scipy.optimize import linear_sum_assignment

from overtake_env.features import DecodedObservation
from planners._config import FromDictMixin, check_number

__all__ = ["LateralFilter", "PerceptionConfig", "alpha_beta_noise_gains", "lateral_prediction_std", "merge_threshold",
           "position_estimate_std"]

_UNMATCHED = 1e6  # assignment cost of a pair outside the gate (never chosen over a pair inside it)


@dataclass(frozen=True)
class PerceptionConfig(FromDictMixin):
    """Settings of :class:`LateralFilter`; ``lateral_filter=False`` leaves the Scene without it."""

    lateral_filter: bool = True  # track the traffic across observations (Scene.lateral: filtered y, lateral speed)
    gate: float = 2.5  # [m] an observed vehicle continues a track predicted within this distance of it
    alpha: float = 0.5  # alpha-beta filter gain of the lateral position (in (0, 1]: a stable filter with beta)
    beta: float = 0.2  # ... and of the lateral velocity
    filtered_positions: bool = False  # opt-in: the Scene's traffic positions are the tracks' estimates (x
    # filtered too, y the filtered lateral position), and the collision geometry is inflated by their
    # std instead of the observation's (position_estimate_std); False: the observed positions
    longitudinal_alpha: float = 0.3  # alpha filter gain of the relative x (with filtered_positions), in (0, 1]

    def __post_init__(self) -> None:
        for flag in ("lateral_filter", "filtered_positions"):
            if not isinstance(getattr(self, flag), bool):
                raise TypeError(f"PerceptionConfig.{flag} must be a bool, got {getattr(self, flag)!r}")
        if self.filtered_positions and not self.lateral_filter:
            raise ValueError("PerceptionConfig.filtered_positions needs lateral_filter=True (the tracks it filters)")
        check_number("PerceptionConfig", "gate", self.gate, 0.0, inclusive=False)
        for name in ("alpha", "beta", "longitudinal_alpha"):
            value = getattr(self, name)
            check_number("PerceptionConfig", name, value, 0.0, inclusive=False)
            if value > 1.0:
                raise ValueError(f"PerceptionConfig.{name} must be in (0, 1], got {value!r}")


def alpha_beta_noise_gains(alpha: float, beta: float) -> tuple[float, float]:
    """Steady-state noise of an alpha-beta filter per unit white measurement noise: (position
    std / sigma, velocity std x dt / sigma) (Kalata 1984)."""
    d = alpha * (4.0 - 2.0 * alpha - beta)
    return float(np.sqrt((2 * alpha**2 + 2 * beta - 3 * alpha * beta) / d)), float(np.sqrt(2 * beta**2 / d))


def lateral_prediction_std(config: PerceptionConfig, dt: float, position_sigma: float, lookahead: float) -> float:
    """Std [m] of a track's lateral position predicted ``lookahead`` [s] ahead at its lateral
    velocity, ``y + lookahead * vy``, for white position noise ``position_sigma`` [m] at period
    ``dt`` [s]: the steady state of the alpha-beta filter, whose error ``e = (I - K H) F e' + K v``
    has the covariance ``P = A P A^T + sigma^2 K K^T`` (a discrete Lyapunov equation). Without the
    filter (``lateral_filter=False``) the prediction is the observed position: ``position_sigma``."""
    check_number("lateral_prediction_std", "dt", dt, 0.0, inclusive=False)
    check_number("lateral_prediction_std", "position_sigma", position_sigma, 0.0, inclusive=True)
    check_number("lateral_prediction_std", "lookahead", lookahead, 0.0, inclusive=True)
    if not config.lateral_filter:
        return float(position_sigma)
    gain = np.array([[config.alpha], [config.beta / dt]])
    transition = (np.eye(2) - gain @ np.array([[1.0, 0.0]])) @ np.array([[1.0, dt], [0.0, 1.0]])
    covariance = solve_discrete_lyapunov(transition, position_sigma**2 * (gain @ gain.T))
    row = np.array([1.0, lookahead])
    return float(np.sqrt(row @ covariance @ row))


def position_estimate_std(config: PerceptionConfig, dt: float, position_sigma: float,
                          velocity_sigma: float) -> np.ndarray:
    """(2,) steady-state std [m] of the traffic positions the planner uses, along x and y, for white
    observation noise ``position_sigma`` [m] (per axis) and ``velocity_sigma`` [m/s] (the speed
    along the road) at period ``dt`` [s]: with ``filtered_positions`` the tracks' alpha filter on x
    (module docstring) and the alpha-beta filter on y (:func:`alpha_beta_noise_gains`); else the
    observation's ``position_sigma`` on both axes."""
    check_number("position_estimate_std", "dt", dt, 0.0, inclusive=False)
    check_number("position_estimate_std", "position_sigma", position_sigma, 0.0, inclusive=True)
    check_number("position_estimate_std", "velocity_sigma", velocity_sigma, 0.0, inclusive=True)
    if not config.filtered_positions:
        return np.full(2, float(position_sigma))
    a = config.longitudinal_alpha
    x_var = ((1.0 - a) ** 2 * (dt * velocity_sigma) ** 2 + a**2 * position_sigma**2) / (a * (2.0 - a))
    y_gain, _ = alpha_beta_noise_gains(config.alpha, config.beta)
    return np.array([math.sqrt(x_var), y_gain * position_sigma])


def merge_threshold(merge_offset: float | None, sigmas: float | None, prediction_std: float) -> float | None:
    """The lateral offset [m] from its lane centre beyond which a vehicle is taken to change lanes
    (:meth:`planners.scene.Scene.collision_traffic`): ``merge_offset``, raised to ``sigmas`` x the
    std of the lateral prediction (:func:`lateral_prediction_std`) so that perception noise alone
    rarely crosses it; None (no merge prediction) when ``merge_offset`` is None."""
    if merge_offset is None:
        return None
    return float(merge_offset) if sigmas is None else max(float(merge_offset), float(sigmas) * float(prediction_std))


class LateralFilter:
    """Tracks of the observed traffic: relative x (filtered with ``filtered_positions``), speed along
    the road, filtered lateral position and lateral velocity; :meth:`update` once per observation,
    :meth:`reset` per episode; :attr:`position` holds the last update's position estimates."""

    def __init__(self, config: PerceptionConfig, dt: float) -> None:
        if not isinstance(config, PerceptionConfig):
            raise TypeError(f"config must be a PerceptionConfig, got {type(config).__name__}")
        check_number("LateralFilter", "dt", dt, 0.0, inclusive=False)
        self.config, self.dt = config, float(dt)
        self.reset()

    def reset(self) -> None:
        """Forget every track."""
        self._x = np.zeros(0)  # relative x at the last observation [m]
        self._vx = np.zeros(0)  # speed along the road [m/s]
        self._y = np.zeros(0)  # filtered lateral position [m]
        self._vy = np.zeros(0)  # filtered lateral velocity [m/s]
        self.position = np.zeros((0, 2))  # (m, 2) the last update's relative x and filtered y [m] (slot order)

    def update(self, d: DecodedObservation, ego_advance: float) -> np.ndarray:
        """(m, 2) filtered lateral position [m] and lateral velocity [m/s] of the ``m`` present
        vehicles of ``d`` (slot order); ``ego_advance`` [m] = the ego's x travel since the last
        observation. A vehicle no track predicts within ``gate`` starts a track at rest laterally."""
        cfg, dt = self.config, self.dt
        x = d.rel_position[d.present, 0]
        y = d.rel_position[d.present, 1] + d.ego_lateral
        vx = d.velocity[d.present]
        y_f, vy_f = y.copy(), np.zeros(len(y))
        if len(self._x) and len(x):
            # Which track continues in which observed vehicle? (the constant-velocity prediction)
            x_pred = self._x + self._vx * dt - ego_advance
            y_pred = self._y + self._vy * dt
            cost = np.hypot(x_pred[:, None] - x[None, :], y_pred[:, None] - y[None, :])
            rows, cols = linear_sum_assignment(np.where(cost <= cfg.gate, cost, _UNMATCHED))
            kept = cost[rows, cols] <= cfg.gate
            rows, cols = rows[kept], cols[kept]
            residual = y[cols] - y_pred[rows]
            y_f[cols] = y_pred[rows] + cfg.alpha * residual
            vy_f[cols] = self._vy[rows] + cfg.beta / dt * residual
            if cfg.filtered_positions:
                x[cols] = x_pred[rows] + cfg.longitudinal_alpha * (x[cols] - x_pred[rows])
        self._x, self._vx, self._y, self._vy = x, vx, y_f, vy_f
        self.position = np.stack([x, y_f], axis=1)
        return np.stack([y_f, vy_f], axis=1)
