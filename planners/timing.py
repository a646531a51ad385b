"""Stages 4 and 5 for one candidate: its time-parameterised plan (the SCP time scaling of
eqs. 6-15, :class:`planners.time_scaling.TimeScaler`, or the creep start-up of rule ``creep``),
verified against the predicted traffic (:mod:`planners.verification`).

:class:`CandidateTiming` holds the only state of these stages: the OSQP-backed scaler (warm
started between solves; rebuilt per episode, see ``PaperPlanner.reset``) and the solve count.
"""

from __future__ import annotations

import numpy as np

from planners.config import PlannerConfig
from planners.evaluation import Profile
from planners.fallback import braking_trajectory
from planners.primitives import CandidateSet
from planners.rules import creep_start
from planners.scene import Scene
from planners.time_scaling import TimeScaler
from planners.verification import PLAN_CHECK_SHRINK, trajectory_collides

__all__ = ["CandidateTiming", "Profile"]



class CandidateTiming:
    """Time-scales and verifies single candidates (stages 4-5); counts the SCP solves."""

    def __init__(self, config: PlannerConfig, semi_axes: np.ndarray) -> None:
        self.config = config
        self.scaler = TimeScaler(config.time_scaling, config.limits)
        self.check_axes = PLAN_CHECK_SHRINK * np.asarray(semi_axes)
        self.u_out = np.linspace(0.0, 1.0, config.trajectory_samples)
        self.solves = 0  # SCP solves (eqs. 8-15)

    def start_acceleration(self, last_acceleration: float) -> float:
        """a0 of eq. (13): the last commanded acceleration within the bounds of eq. (14)."""
        ax = self.config.limits.ax_max
        return float(np.clip(last_acceleration, -ax, ax))

    def profile(self, family: CandidateSet, j: int, v_target: float, scene: Scene, last_acceleration: float
                ) -> Profile | None:
        """Candidate ``j`` time-scaled to ``v_target`` (eqs. 8-15) from the ego's speed and
        acceleration, or the start-up creep profile near standstill (flag True): None when the SCP
        fails or the timed plan enters a traffic ellipse within ``plan_check_horizon``."""
        cfg = self.config
        horizon = cfg.extensions.plan_check_horizon
        v0 = max(scene.ego_speed, 0.1)
        a0 = self.start_acceleration(last_acceleration)
        if not v_target > 0.05:  # also NaN: nothing to time-scale
            return None
        if cfg.rules.creep and creep_start(scene.ego_speed, v0, v_target, cfg):
            path_xy = family.subset([j]).derivatives(self.u_out, 0)[0][0]
            traj = braking_trajectory(path_xy, v0, a0, cfg.extensions.creep_acceleration, v_target)
            if not trajectory_collides(traj, scene.position, scene.velocity, self.check_axes, horizon):
                return traj, True
        path = [a[0] for a in family.subset([j]).derivatives(self.scaler.u_grid, 3)]
        self.solves += 1
        result = self.scaler.solve(path, v0=v0, a0=a0, v_target=v_target)
        if not (result.success or result.feasible):
            return None
        out_path = [a[0] for a in family.subset([j]).derivatives(self.u_out, 2)]
        try:
            traj = result.trajectory(self.u_out, out_path)
        except ValueError:  # degenerate profile (e.g. udot underflow)
            return None
        if trajectory_collides(traj, scene.position, scene.velocity, self.check_axes, horizon):
            return None
        return traj, False
