"""nuPlan's at-fault collision rule (overtake_env.collisions) against its definitions and brute force."""

from __future__ import annotations

import math

import numpy as np
import pytest
from highway_env import utils

from overtake_env.collisions import (
    CollisionType,
    VehicleBox,
    at_fault_collision,
    classify_collision,
    convex_shapes_touch,
    in_one_lane,
    is_at_fault,
    is_behind,
)

EGO = VehicleBox(x=100.0, y=4.0, heading=0.0, speed=10.0)


@pytest.mark.parametrize(("ego", "other", "kind"), [
    # ego stopped: whatever hits it, from any side (nuPlan checks this first)
    (VehicleBox(100, 4, 0, 0.0), VehicleBox(95.2, 4, 0, 8.0), CollisionType.STOPPED_EGO_COLLISION),
    (VehicleBox(100, 4, 0, 0.04), VehicleBox(104.8, 4, 0, 3.0), CollisionType.STOPPED_EGO_COLLISION),
    # the other stopped (checked before behind / front)
    (EGO, VehicleBox(104.8, 4, 0, 0.0), CollisionType.STOPPED_TRACK_COLLISION),
    (EGO, VehicleBox(95.2, 4, 0, 0.004), CollisionType.STOPPED_TRACK_COLLISION),
    # a car running into the ego from behind
    (EGO, VehicleBox(95.2, 4, 0, 14.0), CollisionType.ACTIVE_REAR_COLLISION),
    # the ego's front bumper into a slower car ahead, also slightly offset
    (EGO, VehicleBox(104.8, 4, 0, 6.0), CollisionType.ACTIVE_FRONT_COLLISION),
    (EGO, VehicleBox(104.8, 5.5, 0, 6.0), CollisionType.ACTIVE_FRONT_COLLISION),
    # side by side: lateral
    (EGO, VehicleBox(99.0, 5.9, 0, 10.0), CollisionType.ACTIVE_LATERAL_COLLISION),
    (EGO, VehicleBox(101.0, 5.9, 0, 10.0), CollisionType.ACTIVE_FRONT_COLLISION),  # its box reaches the bumper
])
def test_classify_collision_follows_nuplan_order(ego, other, kind):
    assert classify_collision(ego, other) == kind


def test_at_fault_rule():
    faults = {kind: (is_at_fault(kind, True), is_at_fault(kind, False)) for kind in CollisionType}
    assert faults == {
        CollisionType.STOPPED_EGO_COLLISION: (False, False),
        CollisionType.STOPPED_TRACK_COLLISION: (True, True),
        CollisionType.ACTIVE_FRONT_COLLISION: (True, True),
        CollisionType.ACTIVE_REAR_COLLISION: (False, False),  # run into from behind: never the ego's fault
        CollisionType.ACTIVE_LATERAL_COLLISION: (False, True),  # only while the ego straddles lanes
    }
    assert not at_fault_collision(EGO, VehicleBox(95.2, 4, 0, 14.0), ego_keeping_lane=True)
    assert at_fault_collision(EGO, VehicleBox(104.8, 4, 0, 6.0), ego_keeping_lane=True)


def test_is_behind_is_nuplans_150_degree_cone_from_the_rear_axle():
    rear_axle = (EGO.x - EGO.length / 2, EGO.y)
    for angle_deg in (149.0, 151.0, 180.0, 90.0, 0.0):
        a = math.radians(angle_deg)
        other = VehicleBox(rear_axle[0] + 3 * math.cos(a), rear_axle[1] + 3 * math.sin(a), 0.0, 5.0)
        assert is_behind(EGO, other) == (angle_deg > 150.0), angle_deg
    turned = VehicleBox(100, 4, math.pi / 2, 10.0)  # heading +y: "behind" is -y
    assert is_behind(turned, VehicleBox(100, -1.0, 0, 5.0)) and not is_behind(turned, VehicleBox(95, 4, 0, 5.0))


def _signed_distance(points, box):
    """Signed distance of points to a box (negative inside): the brute-force reference."""
    c, s = math.cos(box.heading), math.sin(box.heading)
    rel = points - [box.x, box.y]
    local = np.abs(np.stack([rel @ [c, s], rel @ [-s, c]], axis=1)) - [box.length / 2, box.width / 2]
    outside = np.linalg.norm(np.maximum(local, 0.0), axis=1)
    return outside + np.minimum(local.max(axis=1), 0.0)


def test_convex_shapes_touch_matches_highway_env_and_brute_force():
    rng = np.random.default_rng(0)
    checked_boxes = checked_segments = 0
    for _ in range(3000):
        a = VehicleBox(0.0, 0.0, rng.uniform(-math.pi, math.pi), 1.0)
        b = VehicleBox(*rng.uniform(-6, 6, 2), rng.uniform(-math.pi, math.pi), 1.0)
        hw, _, _ = utils.are_polygons_intersecting(np.vstack([a.corners(), a.corners()[:1]]),
                                                   np.vstack([b.corners(), b.corners()[:1]]), np.zeros(2), np.zeros(2))
        assert convex_shapes_touch(a.corners(), b.corners()) == hw
        checked_boxes += 1
        segment = a.front_bumper()
        samples = segment[0] + np.linspace(0, 1, 2001)[:, None] * (segment[1] - segment[0])
        d = _signed_distance(samples, b).min()
        if abs(d) > 2e-3:  # clear of grazing contact, where sampling cannot decide
            assert convex_shapes_touch(segment, b.corners()) == (d < 0)
            checked_segments += 1
    assert checked_boxes == 3000 and checked_segments > 2900


def test_in_one_lane_matches_the_corners():
    rng = np.random.default_rng(1)
    for _ in range(2000):
        y, heading = rng.uniform(-3, 11), rng.normal(0, 0.3)
        corners_y = VehicleBox(0.0, y, heading, 1.0).corners()[:, 1]
        lanes = np.floor((corners_y + 2.0) / 4.0)
        expected = bool(lanes.min() == lanes.max() and 0 <= lanes.min() < 3)
        assert in_one_lane(y, heading, 5.0, 2.0, 4.0, 3) == expected
