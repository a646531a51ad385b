"""``constant-speed``: zero acceleration and highway-env's lane-keeping steering cascade, the floor
of the leaderboard."""

from __future__ import annotations

from typing import Any

import numpy as np

from benchmarks.baselines.common import (
    DrivingContext,
    LaneKeepingGains,
    checked_context,
    lane_keeping_steering,
    lane_of,
    single_observation,
)

__all__ = ["ConstantSpeedPolicy"]


class ConstantSpeedPolicy:
    """The floor: zero acceleration, steering from highway-env's lane-keeping cascade towards
    the centre of the lane the ego starts the episode in."""

    def __init__(self, context: DrivingContext, gains: LaneKeepingGains | None = None) -> None:
        self.context = checked_context(context)
        self.gains = gains or LaneKeepingGains()
        self.last_info: dict[str, Any] = {}
        self._lane: int | None = None

    def reset(self) -> None:
        """Forget the lane to keep (re-read at the next observation)."""
        self._lane = None

    def predict(self, obs: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """[0 m/s^2, lane-keeping steering]."""
        o, batched = single_observation(obs, self.context.layout.size)
        if episode_start is not None and np.any(episode_start):
            self.reset()
        d = self.context.layout.decode(o)
        if self._lane is None:
            self._lane = int(lane_of(d.ego_lateral, self.context.lanes_count))
        error = d.ego_lateral - float(self.context.lane_centre(self._lane))
        steer = lane_keeping_steering(error, d.ego_heading, d.ego_speed, self.gains)
        action = self.context.to_action(0.0, steer)
        self.last_info = {"planning_time": 0.0, "fallbacks": 0, "lane": self._lane}
        return (action[None] if batched else action), state
