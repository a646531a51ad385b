"""Who is at fault in a collision: nuPlan's ``no_ego_at_fault_collisions`` rule, as pure functions.

nuPlan (``nuplan/planning/metrics/evaluation_metrics/common/no_ego_at_fault_collisions.py``,
``_get_collision_type`` and ``_classify_at_fault_collisions``) classifies an ego collision, in
this order of questions:

1. Is the ego stopped (speed <= 0.05 m/s)?                         STOPPED_EGO_COLLISION
2. Is the other vehicle stopped (speed <= 0.005 m/s)?              STOPPED_TRACK_COLLISION
3. Is the other vehicle behind the ego (the angle between the ego's heading and the vector from
   the ego's rear axle to the other's centre exceeds 150 degrees)?  ACTIVE_REAR_COLLISION
4. Does the ego's front bumper (the segment between its two front corners) touch the other's
   box?                                                             ACTIVE_FRONT_COLLISION
5. Otherwise                                                        ACTIVE_LATERAL_COLLISION

and counts as the ego's fault the front and stopped-track collisions, and the lateral ones while
the ego's footprint is not inside one lane (a lane change). A car running into the ego from
behind, or into a stopped ego, is never the ego's fault.

Frame: the road frame of :mod:`overtake_env.features` (x along the road, y across it, heading
from +x towards +y), SI units. highway-env's kinematic bicycle puts the rear axle ``LENGTH / 2``
behind the centre, which is the reference point used for question 3.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

STOPPED_EGO_SPEED = 5e-2
"""nuPlan's ``stopped_speed_threshold`` for the ego [m/s]."""
STOPPED_TRACK_SPEED = 5e-3
"""nuPlan's ``is_track_stopped`` threshold for the other vehicle [m/s]."""
BEHIND_ANGLE = math.radians(150.0)
"""nuPlan's ``is_agent_behind`` angle tolerance [rad]."""


class CollisionType(IntEnum):
    """nuPlan's collision types (same names and values as ``nuplan.planning.metrics.utils.collision_utils``)."""

    STOPPED_EGO_COLLISION = 0
    STOPPED_TRACK_COLLISION = 1
    ACTIVE_FRONT_COLLISION = 2
    ACTIVE_REAR_COLLISION = 3
    ACTIVE_LATERAL_COLLISION = 4


@dataclass(frozen=True)
class VehicleBox:
    """A vehicle's oriented box and speed: centre [m], heading [rad], speed [m/s], size [m]."""

    x: float
    y: float
    heading: float
    speed: float
    length: float = 5.0
    width: float = 2.0

    def corners(self) -> np.ndarray:
        """The four corners, shape (4, 2): rear-left, rear-right, front-right, front-left (+y is to the right)."""
        c, s = math.cos(self.heading), math.sin(self.heading)
        local = np.array([[-1, -1], [-1, 1], [1, 1], [1, -1]], dtype=float) * [self.length / 2, self.width / 2]
        return local @ np.array([[c, s], [-s, c]]) + [self.x, self.y]

    def front_bumper(self) -> np.ndarray:
        """The front bumper segment, shape (2, 2)."""
        return self.corners()[2:]


def _projections(points: np.ndarray, axis: np.ndarray) -> tuple[float, float]:
    p = points @ axis
    return float(p.min()), float(p.max())


def _edge_normals(points: np.ndarray) -> list[np.ndarray]:
    edges = np.roll(points, -1, axis=0) - points
    normals = [np.array([-e[1], e[0]]) for e in edges if np.hypot(*e) > 0]
    return [n / np.hypot(*n) for n in normals]


def convex_shapes_touch(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two convex point sets (polygons or segments, shape (k, 2)) intersect (separating axes)."""
    for axis in _edge_normals(a) + _edge_normals(b):
        lo_a, hi_a = _projections(a, axis)
        lo_b, hi_b = _projections(b, axis)
        if hi_a < lo_b or hi_b < lo_a:
            return False
    return True


def is_behind(ego: VehicleBox, other: VehicleBox, angle: float = BEHIND_ANGLE) -> bool:
    """nuPlan's ``is_agent_behind``: the other's centre seen from the ego's rear axle lies more than
    ``angle`` away from the ego's heading."""
    rear_x = ego.x - ego.length / 2 * math.cos(ego.heading)
    rear_y = ego.y - ego.length / 2 * math.sin(ego.heading)
    dx, dy = other.x - rear_x, other.y - rear_y
    norm = math.hypot(dx, dy)
    if norm == 0.0:
        return False
    cos_angle = (dx * math.cos(ego.heading) + dy * math.sin(ego.heading)) / norm
    return math.acos(max(-1.0, min(1.0, cos_angle))) > angle


def classify_collision(ego: VehicleBox, other: VehicleBox) -> CollisionType:
    """nuPlan's ``_get_collision_type`` for an ego collision with ``other`` (boxes at contact)."""
    if ego.speed <= STOPPED_EGO_SPEED:
        return CollisionType.STOPPED_EGO_COLLISION
    if other.speed <= STOPPED_TRACK_SPEED:
        return CollisionType.STOPPED_TRACK_COLLISION
    if is_behind(ego, other):
        return CollisionType.ACTIVE_REAR_COLLISION
    if convex_shapes_touch(ego.front_bumper(), other.corners()):
        return CollisionType.ACTIVE_FRONT_COLLISION
    return CollisionType.ACTIVE_LATERAL_COLLISION


def is_at_fault(kind: CollisionType, ego_keeping_lane: bool) -> bool:
    """nuPlan's ``_classify_at_fault_collisions``: front and stopped-track collisions, and lateral
    ones while the ego is not keeping one lane."""
    if kind in (CollisionType.ACTIVE_FRONT_COLLISION, CollisionType.STOPPED_TRACK_COLLISION):
        return True
    return kind == CollisionType.ACTIVE_LATERAL_COLLISION and not ego_keeping_lane


def at_fault_collision(ego: VehicleBox, other: VehicleBox, ego_keeping_lane: bool) -> bool:
    """Whether the ego is at fault in its collision with ``other`` (nuPlan's rule, see the module docstring)."""
    return is_at_fault(classify_collision(ego, other), ego_keeping_lane)


def in_one_lane(y: float, heading: float, length: float, width: float, lane_width: float, lanes_count: int) -> bool:
    """Whether a vehicle's footprint lies inside a single lane (lane ``i`` centred at ``y = lane_width * i``):
    nuPlan's "ego in one lane" condition on a straight multi-lane road."""
    half = abs(math.sin(heading)) * length / 2 + abs(math.cos(heading)) * width / 2
    lane = round(y / lane_width)
    if not 0 <= lane < lanes_count:
        return False
    centre = lane * lane_width
    return centre - lane_width / 2 <= y - half and y + half <= centre + lane_width / 2
