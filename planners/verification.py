"""Stage 5, verification: the time-parameterised plan against every predicted vehicle.

The chosen candidate's time-scaled trajectory (eqs. 6-15) is checked at its own sample times
against the constant-velocity prediction of every observed vehicle over ``plan_check_horizon``
seconds, with the VO's collision ellipse (:func:`planners.geometry.ellipse_semi_axes`) shrunk
by :data:`PLAN_CHECK_SHRINK`.
"""

from __future__ import annotations

import numpy as np

from planners.geometry import inside_ellipse
from planners.trajectory import TimedTrajectory

__all__ = ["PLAN_CHECK_SHRINK", "trajectory_collides"]

PLAN_CHECK_SHRINK = 0.9
"""The final-trajectory check uses the VO ellipse shrunk by this factor: the VO keeps a 10 %
margin, so a plan that follows at the VO boundary is not flagged by rounding."""


def trajectory_collides(traj: TimedTrajectory, traffic_position: np.ndarray, traffic_velocity: np.ndarray,
                        semi_axes: np.ndarray, horizon: float) -> bool:
    """Whether the time-parameterised plan enters any traffic vehicle's ellipse within ``horizon`` s
    (constant-velocity prediction at the plan's own times): the check of the final trajectory."""
    if len(traffic_position) == 0:
        return False
    keep = traj.t <= horizon
    t = traj.t[keep]
    ego = np.stack([traj.x[keep], traj.y[keep]], axis=1)  # (k, 2)
    other = traffic_position[:, None, :] + t[None, :, None] * traffic_velocity[:, None, :]  # (n, k, 2)
    rel = ego[None] - other
    return bool(inside_ellipse(rel[..., 0], rel[..., 1], semi_axes).any())
