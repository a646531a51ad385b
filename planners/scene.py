"""The Scene: what one replan knows about the road, built once from the observation (Fig. 2's
world model): the local road frame, the lanes, the traffic in it and pure queries over them.

Frame: x along the road with its origin at the ego (the observation gives only relative traffic
positions), y across the road, lane ``i`` centred at ``y = LANE_WIDTH * i`` (the env's frame).
Traffic moves along x at its observed speed (constant-velocity prediction, III-D).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from overtake_env.features import DecodedObservation
from planners.behaviour import is_oncoming, lane_index
from planners.geometry import LANE_WIDTH, VEHICLE_LENGTH, in_lane

__all__ = ["Scene"]


@dataclass(frozen=True, eq=False)
class Scene:
    """The traffic of one observation in the local road frame plus the ego's lane state."""

    position: np.ndarray  # (n, 2) [m] present vehicles: x relative to the ego, y on the road
    velocity: np.ndarray  # (n, 2) [m/s] along the road (x), 0 across
    ego_speed: float  # [m/s]
    ego_lateral: float  # [m] ego y on the road
    ego_heading: float  # [rad] relative to the road
    lanes_count: int
    decoded: DecodedObservation | None = None  # the observation it was built from (slot order, for the assessment)
    paper_features: np.ndarray | None = None  # the paper's 4n+1 feature vector (III-B), the selector's input
    lateral: np.ndarray | None = None  # (n, 2) filtered y [m] and lateral velocity [m/s] across observations
    # (planners.perception.LateralFilter); None: one observation only (no lateral velocity)

    @classmethod
    def from_observation(cls, d: DecodedObservation, lanes_count: int, paper_features: np.ndarray,
                         lateral: np.ndarray | None = None, estimated_position: np.ndarray | None = None) -> Scene:
        """The Scene of a decoded observation on a road of ``lanes_count`` lanes (``lateral``: the
        vehicles' filtered lateral state, :meth:`planners.perception.LateralFilter.update`;
        ``estimated_position``: (n, 2) the tracks' relative x and road y, used instead of the
        observed positions, :attr:`planners.perception.LateralFilter.position`)."""
        present = d.present
        position = d.rel_position[present] + np.array([0.0, d.ego_lateral])
        velocity = np.stack([d.velocity[present], np.zeros(int(present.sum()))], axis=1)
        for name, value in (("lateral", lateral), ("estimated_position", estimated_position)):
            if value is not None and np.shape(value) != position.shape:
                raise ValueError(f"{name} must have shape {position.shape}, got {np.shape(value)}")
        if estimated_position is not None:
            position = np.array(estimated_position, dtype=float)
        return cls(position, velocity, d.ego_speed, d.ego_lateral, d.ego_heading, int(lanes_count), d,
                   np.asarray(paper_features), lateral)

    @classmethod
    def from_traffic(cls, position: np.ndarray, velocity: np.ndarray, ego_lateral: float, ego_speed: float = 10.0,
                     ego_heading: float = 0.0, lanes_count: int = 3) -> Scene:
        """A Scene from traffic arrays in the road frame (``velocity`` (n,) along x, or (n, 2)), e.g. to ask a rule."""
        position = np.asarray(position, dtype=float).reshape(-1, 2)
        velocity = np.asarray(velocity, dtype=float)
        if velocity.ndim == 1:
            velocity = np.stack([velocity, np.zeros_like(velocity)], axis=1)
        if velocity.shape != position.shape:
            raise ValueError(f"velocity must have shape ({len(position)},) or {position.shape}, got {velocity.shape}")
        return cls(position, velocity, float(ego_speed), float(ego_lateral), float(ego_heading), int(lanes_count))

    @property
    def ego_lane(self) -> int:
        """Index of the lane the ego is in (nearest lane centre on the road)."""
        return int(np.clip(lane_index(self.ego_lateral, LANE_WIDTH), 0, self.lanes_count - 1))

    @staticmethod
    def lane_y(lane: int) -> float:
        """Centre [m] of lane ``lane``."""
        return LANE_WIDTH * float(lane)

    def on_road(self, lane: int) -> bool:
        """Whether ``lane`` is a lane of this road."""
        return 0 <= lane < self.lanes_count

    def in_lane(self, y: float) -> np.ndarray:
        """(n,) the vehicles whose centre lies in the lane centred at ``y``."""
        return in_lane(self.position, y)

    @property
    def oncoming(self) -> np.ndarray:
        """(n,) the vehicles driving towards -x (two-way traffic, :data:`planners.behaviour.ONCOMING_SPEED`);
        the others, stopped ones included, drive the ego's way."""
        return is_oncoming(self.velocity[:, 0])

    def home_traffic(self, home_y: float) -> np.ndarray:
        """(n,) the same-direction vehicles in the home lane (centred at ``home_y``)."""
        return self.in_lane(home_y) & ~self.oncoming

    def nearest_ahead(self, mask: np.ndarray) -> int | None:
        """Index of the nearest vehicle ahead of the ego (x > 0) among ``mask`` (n,), or None."""
        ahead = mask & (self.position[:, 0] > 0.0)
        return int(np.argmin(np.where(ahead, self.position[:, 0], np.inf))) if ahead.any() else None

    def alongside(self, lane: int, margin: float) -> np.ndarray:
        """(n,) the vehicles alongside the ego (centres within ``L + margin`` along x) in ``lane``."""
        return self.in_lane(LANE_WIDTH * lane) & (np.abs(self.position[:, 0]) < VEHICLE_LENGTH + margin)

    def collision_traffic(self, merge_offset: float | None, lookahead: float = 0.0, arrival_offset: float | None = None,
                          arrival_speed: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The traffic the collision checks predict: positions (m, 2), velocities (m, 2) and, per row, the
        index of the observed vehicle it comes from. With ``merge_offset`` [m] (``extensions.merge_offset``)
        every vehicle changing lanes is also predicted at the lane centre it is changing to, which the
        constant-velocity prediction along the road does not show. From one observation: a vehicle
        more than the offset off its lane centre, predicted at the neighbouring centre it is off
        towards. With :attr:`lateral`: a vehicle whose filtered position, now or ``lookahead`` [s]
        ahead at its lateral velocity (``extensions.merge_lookahead``), is more than the offset off
        the centre of its lane, predicted at the next lane centre in the direction it moves (its own
        lane's for a vehicle arriving in it); with ``arrival_offset`` [m] (``extensions.arrival_offset``)
        also a vehicle more than that off the centre of the lane it is in and moving towards it faster than
        ``arrival_speed`` [m/s] (``extensions.arrival_min_speed``), predicted at that centre (the end of a
        lane change: past the lane line it is no longer off by the merge offset, yet the prediction along
        the road would keep it where it is). None: the observed vehicles only."""
        n = len(self.position)
        index = np.arange(n)
        if merge_offset is None or n == 0:
            return self.position, self.velocity, index
        if self.lateral is None:
            lane = np.round(self.position[:, 1] / LANE_WIDTH)
            off = self.position[:, 1] - LANE_WIDTH * lane
            changing, target = np.abs(off) > merge_offset, lane + np.sign(off)
        else:
            y, vy = self.lateral[:, 0], self.lateral[:, 1]
            centre = LANE_WIDTH * np.round(y / LANE_WIDTH)
            off = y - centre
            changing = (np.abs(off) > merge_offset) | (np.abs(y + lookahead * vy - centre) > merge_offset)
            up = np.where(vy != 0.0, vy > 0.0, y > centre)  # a track without a lateral speed yet: the side it is off
            target = np.where(up, np.floor(y / LANE_WIDTH) + 1.0, np.ceil(y / LANE_WIDTH) - 1.0)
            if arrival_offset is not None:  # arriving in its lane: off its centre, moving towards it
                arriving = (np.abs(off) > arrival_offset) & (vy * off < 0.0) & (np.abs(vy) > arrival_speed)
                changing = changing | arriving
        merging = np.flatnonzero(changing & (target >= 0) & (target < self.lanes_count))
        if merging.size == 0:
            return self.position, self.velocity, index
        copies = self.position[merging].copy()
        copies[:, 1] = LANE_WIDTH * target[merging]
        return (np.concatenate([self.position, copies]), np.concatenate([self.velocity, self.velocity[merging]]),
                np.concatenate([index, merging]))

    def passed(self, vehicle: int | None, margin: float) -> bool:
        """Whether the ego is ``L + margin`` ahead of ``vehicle`` (True when there is none)."""
        return vehicle is None or float(self.position[vehicle, 0]) < -(VEHICLE_LENGTH + margin)
