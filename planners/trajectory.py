"""Plain data types shared by the planner modules: the ego state and a timed trajectory.

Frame: the road frame of :mod:`overtake_env.features` (x along the road, y across it,
+y towards higher lane indices, heading from +x towards +y). SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class EgoState:
    """Ego state at planning time: position [m], heading [rad], speed [m/s],
    longitudinal acceleration [m/s^2] and path curvature [1/m]."""

    x: float
    y: float
    heading: float
    speed: float
    acceleration: float = 0.0
    curvature: float = 0.0


_STATE_FIELDS = ("x", "y", "heading", "v", "a", "yaw_rate")
"""The per-sample state arrays of :class:`TimedTrajectory`, besides ``t``."""


@dataclass(frozen=True)
class TimedTrajectory:
    """A time-parameterised trajectory sampled at increasing times ``t`` (all arrays shape (k,)).

    ``v`` is the speed along the path [m/s], ``a`` its time derivative [m/s^2] and
    ``yaw_rate`` the heading rate [rad/s].
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    v: np.ndarray
    a: np.ndarray
    yaw_rate: np.ndarray

    def __post_init__(self) -> None:
        k = len(self.t)
        for name in _STATE_FIELDS:
            if len(getattr(self, name)) != k:
                raise ValueError(f"TimedTrajectory.{name} has length {len(getattr(self, name))}, expected {k}")
        if k < 2 or np.any(np.diff(self.t) <= 0):
            raise ValueError("TimedTrajectory.t must have at least 2 strictly increasing samples")

    @property
    def duration(self) -> float:
        """Time from the first to the last sample [s]."""
        return float(self.t[-1] - self.t[0])

    def at(self, t: float | np.ndarray) -> dict[str, np.ndarray]:
        """Linearly interpolated state at time(s) ``t`` (clamped to the trajectory's span)."""
        lo, hi = self.t[0], self.t[-1]
        tt = min(max(t, lo), hi) if isinstance(t, float) else np.clip(t, lo, hi)
        return {name: np.interp(tt, self.t, getattr(self, name)) for name in _STATE_FIELDS}

    def head(self, horizon: float) -> TimedTrajectory:
        """The samples within ``horizon`` seconds of the start (at least the first two); ``self`` if all are.
        A NaN ``horizon`` raises ValueError (it would keep only two samples: a check over them misses the rest)."""
        if math.isnan(horizon):
            raise ValueError(f"TimedTrajectory.head: horizon must be a number of seconds or inf, got {horizon!r}")
        keep = self.t - self.t[0] <= horizon
        if keep.all():
            return self
        keep[:2] = True
        return TimedTrajectory(self.t[keep], *(getattr(self, name)[keep] for name in _STATE_FIELDS))

    def after(self, t: float, dx: float = 0.0) -> TimedTrajectory | None:
        """The rest of the trajectory from its time ``t`` on, re-timed to start at 0 and moved by
        ``dx`` along x (into a frame whose origin is ``dx`` further on): the state at ``t``
        (:meth:`at`) followed by the samples after it. None when less than one sample interval is
        left (``t`` at or past the last sample). A non-finite ``t`` or ``dx`` raises ValueError."""
        if not (math.isfinite(t) and math.isfinite(dx)):
            raise ValueError(f"TimedTrajectory.after: t and dx must be finite, got t={t!r}, dx={dx!r}")
        t = max(float(t), float(self.t[0]))
        later = self.t > t + 1e-9
        if not later.any():
            return None
        first = self.at(t)
        arrays = {name: np.concatenate(([float(first[name])], getattr(self, name)[later])) for name in _STATE_FIELDS}
        arrays["x"] = arrays["x"] - dx
        return TimedTrajectory(np.concatenate(([0.0], self.t[later] - t)), **arrays)
