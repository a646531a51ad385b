"""Roads and traffic vehicles of the overtaking environments.

Two kinds of traffic (config key ``other_vehicles_type``):

* ``"constant"``: :class:`TrafficVehicle`, constant velocity in its lane (the paper's assumption),
  on an :class:`EgoRoad` that checks the ego against every vehicle and skips traffic pairs.
* a highway-env ``IDMVehicle`` subclass (IDM longitudinal control, MOBIL lane changes unless the
  class disables them, e.g. :class:`LaneKeepingIDMVehicle`), on a :class:`ReactiveRoad` that checks
  every pair of vehicles and finds IDM neighbours per lane instead of highway-env's scan of every
  vehicle through ``local_coordinates``.

Both roads record the ego's first collision (:class:`EgoCollision`) and count traffic-traffic
collisions. The roads assume :meth:`RoadNetwork.straight_road_network`: straight lanes along +x
from x = 0, lane ``i`` centred at ``y = 4 i``.
"""

from __future__ import annotations

import functools
import importlib
from dataclasses import dataclass

import numpy as np
from highway_env import utils
from highway_env.road.lane import AbstractLane, StraightLane
from highway_env.road.road import LaneIndex, Road, RoadNetwork
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.kinematics import Vehicle

from overtake_env.collisions import VehicleBox

EGO_COLOR = (50, 120, 255)
"""Rendering colours as in the paper's figures: ego blue, front vehicle green, others yellow."""
FRONT_COLOR = (50, 200, 0)
TRAFFIC_COLOR = (200, 200, 0)
CRASH_COLOR = (255, 60, 60)
CONSTANT = "constant"
"""The ``other_vehicles_type`` value of constant-velocity traffic."""
ON_LANE_MARGIN = 1.0
"""highway-env's ``Road.neighbour_vehicles`` counts a vehicle on a lane within half a width + 1 m."""


class PaintedVehicle:
    """Mixin: a fixed rendering colour (``paint``) that turns red once the vehicle has crashed."""

    paint: tuple[int, int, int] = TRAFFIC_COLOR

    @property
    def color(self) -> tuple[int, int, int]:
        return CRASH_COLOR if self.crashed else self.paint

    @color.setter
    def color(self, value: tuple[int, int, int]) -> None:
        """highway-env's ``create_from`` (trajectory history) copies the colour over."""
        self.paint = value


class TrafficVehicle(PaintedVehicle, Vehicle):
    """A traffic vehicle that keeps its lane, heading and speed (the paper's constant velocity)."""

    def step(self, dt: float) -> None:
        """Move at constant velocity; the lane never changes, so no lane look-up is needed."""
        self.position = self.position + self.velocity * dt
        if self.road is not None and self.road.record_history:
            self.history.appendleft(self.create_from(self))


class LaneKeepingIDMVehicle(IDMVehicle):
    """highway-env's IDMVehicle with MOBIL lane changes off: IDM car following in its own lane."""

    def __init__(self, *args, enable_lane_change: bool = False, **kwargs) -> None:
        super().__init__(*args, enable_lane_change=enable_lane_change, **kwargs)


@functools.lru_cache(maxsize=64)
def vehicle_class(path: str) -> type[IDMVehicle] | None:
    """The traffic class named by ``other_vehicles_type`` (None for ``"constant"``).

    ``path`` is a dotted import path ``"package.module.Class"`` of a highway-env ``IDMVehicle``
    subclass; raises ``ValueError`` if it cannot be imported or names anything else.
    """
    if path == CONSTANT:
        return None
    module_name, _, class_name = str(path).rpartition(".")
    try:
        cls = getattr(importlib.import_module(module_name), class_name)
    except (ImportError, AttributeError, ValueError, TypeError) as err:
        raise ValueError(f"cannot import {path!r} ({type(err).__name__}: {err})") from None
    if not (isinstance(cls, type) and issubclass(cls, IDMVehicle)):
        raise ValueError(f"{path!r} is {cls!r}, not a subclass of highway_env.vehicle.behavior.IDMVehicle")
    return cls


@functools.lru_cache(maxsize=64)
def painted(cls: type[Vehicle]) -> type[Vehicle]:
    """``cls`` with the env's rendering colours (:class:`PaintedVehicle`)."""
    return type(f"Painted{cls.__name__}", (PaintedVehicle, cls), {"__module__": __name__})


def vehicle_box(vehicle: Vehicle, dt: float = 0.0) -> VehicleBox:
    """A vehicle's box, ``dt`` seconds ahead at constant velocity."""
    x, y = vehicle.position + vehicle.velocity * dt
    return VehicleBox(float(x), float(y), float(vehicle.heading), float(vehicle.speed),
                      float(vehicle.LENGTH), float(vehicle.WIDTH))


@dataclass(frozen=True)
class EgoCollision:
    """The ego's first collision: the traffic index hit and both boxes at contact."""

    index: int
    ego: VehicleBox
    other: VehicleBox


def find_ego_collision(vehicles: list[Vehicle], dt: float) -> EgoCollision:
    """The traffic vehicle a just-crashed ego (``vehicles[0]``) hit, with both boxes at contact.

    Contact is highway-env's polygon test: the boxes now if they intersect, else one frame ahead at
    constant velocity (its ``will_intersect``, which flags a crash a frame early); the nearest
    vehicle now if neither holds (an impact pushed them apart).
    """
    ego, traffic = vehicles[0], vehicles[1:]
    ahead = None
    for i, other in enumerate(traffic):
        intersecting, will_intersect, _ = utils.are_polygons_intersecting(
            ego.polygon(), other.polygon(), ego.velocity * dt, other.velocity * dt
        )
        if intersecting:
            return EgoCollision(i, vehicle_box(ego), vehicle_box(other))
        if will_intersect and ahead is None:
            ahead = i
    if ahead is not None:
        return EgoCollision(ahead, vehicle_box(ego, dt), vehicle_box(traffic[ahead], dt))
    nearest = min(range(len(traffic)), key=lambda i: float(((traffic[i].position - ego.position) ** 2).sum()))
    return EgoCollision(nearest, vehicle_box(ego), vehicle_box(traffic[nearest]))


class AxisLane(StraightLane):
    """A StraightLane along +x: ``local_coordinates`` without the two dot products (same numbers)."""

    def local_coordinates(self, position: np.ndarray) -> tuple[float, float]:
        return float(position[0] - self.start[0]), float(position[1] - self.start[1])


class AxisRoadNetwork(RoadNetwork):
    """One road "0" -> "1" of parallel :class:`AxisLane` lanes: the closest lane is the one with the
    nearest centre line (highway-env's ``distance_with_heading`` adds the same longitudinal and heading
    terms for every lane), found without a pass over every lane's geometry."""

    def __init__(self) -> None:
        super().__init__()
        self.lane_y: list[float] = []
        """Centre-line y of each lane of road "0" -> "1" (set by :func:`axis_road_network`)."""

    def get_closest_lane_index(self, position: np.ndarray, heading: float | None = None) -> LaneIndex:
        if not self.lane_y:
            return super().get_closest_lane_index(position, heading)
        y = float(position[1])
        offsets = [abs(y - lane_y) for lane_y in self.lane_y]
        return ("0", "1", offsets.index(min(offsets)))


def axis_road_network(lanes: int, length: float, speed_limit: float | None) -> AxisRoadNetwork:
    """highway-env's ``straight_road_network(lanes, length=length, speed_limit=speed_limit)`` built
    from :class:`AxisLane` lanes."""
    net = RoadNetwork.straight_road_network(lanes, length=length, speed_limit=speed_limit, net=AxisRoadNetwork())
    road = net.graph["0"]["1"]
    for i, lane in enumerate(road):
        if not np.array_equal(lane.direction, [1.0, 0.0]):
            raise ValueError(f"lane {i} does not run along +x: {lane.direction}")
        road[i] = AxisLane(lane.start, lane.end, lane.width, lane.line_types, lane.forbidden, lane.speed_limit,
                           lane.priority)
    net.lane_y = [float(lane.start[1]) for lane in road]
    return net


class EgoRoad(Road):
    """A road that checks collisions of the ego with every vehicle (O(n), highway-env's polygon
    test); constant-velocity traffic keeps lanes and never collides with itself, so traffic pairs
    are skipped."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.ego_collision: EgoCollision | None = None
        self.traffic_collisions = 0

    def step(self, dt: float) -> None:
        """Step every vehicle, then test ego-vs-traffic collisions."""
        for vehicle in self.vehicles:
            vehicle.step(dt)
        ego = self.vehicles[0]
        for other in self.vehicles[1:]:
            ego.handle_collisions(other, dt)
        self._note_ego_collision(dt)

    def _note_ego_collision(self, dt: float) -> None:
        if self.ego_collision is None and self.vehicles[0].crashed and len(self.vehicles) > 1:
            self.ego_collision = find_ego_collision(self.vehicles, dt)


def _collide(a: Vehicle, b: Vehicle, dt: float) -> bool:
    """highway-env's ``handle_collisions`` for two solid vehicles; returns whether they intersect."""
    intersecting, will_intersect, transition = a._is_colliding(b, dt)
    if will_intersect:
        a.impact = transition / 2
        b.impact = -transition / 2
    if intersecting:
        a.crashed = b.crashed = True
    return bool(intersecting)


class ReactiveRoad(EgoRoad):
    """A road of reactive (IDM/MOBIL) traffic: every pair of vehicles is checked for collisions
    (traffic-traffic crashes are counted in ``traffic_collisions``), and ``neighbour_vehicles``
    searches per-lane buckets built once per simulation frame."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._buckets: dict[int, list[tuple[float, Vehicle]]] | None = None
        self._collided: set[tuple[int, int]] = set()
        lanes = self.network.graph["0"]["1"]
        self._lane_y = [float(lane.start[1]) for lane in lanes]
        self._lane_length = float(lanes[0].length)

    def step(self, dt: float) -> None:
        """Step every vehicle, then test every pair for collisions (ego pairs first, as highway-env)."""
        for vehicle in self.vehicles:
            vehicle.step(dt)
        self._buckets = None
        ego, traffic = self.vehicles[0], self.vehicles[1:]
        for other in traffic:
            ego.handle_collisions(other, dt)
        xs = [float(v.position[0]) for v in traffic]
        for i, a in enumerate(traffic):
            for j in range(i + 1, len(traffic)):
                b = traffic[j]
                # highway-env's own spherical pre-check on |dx| <= distance: skips only pairs it skips
                if abs(xs[j] - xs[i]) > (a.diagonal + b.diagonal) / 2 + a.speed * dt:
                    continue
                if _collide(a, b, dt) and (i, j) not in self._collided:
                    self._collided.add((i, j))
                    self.traffic_collisions += 1
        self._note_ego_collision(dt)

    def _lane_buckets(self) -> dict[int, list[tuple[float, Vehicle]]]:
        """Per lane id, the vehicles on it (highway-env's ``on_lane`` with a 1 m margin) and their x."""
        if self._buckets is None:
            half = StraightLane.DEFAULT_WIDTH / 2 + ON_LANE_MARGIN
            lo, hi = -AbstractLane.VEHICLE_LENGTH, self._lane_length + AbstractLane.VEHICLE_LENGTH
            buckets: dict[int, list[tuple[float, Vehicle]]] = {i: [] for i in range(len(self._lane_y))}
            for v in self.vehicles:
                x, y = float(v.position[0]), float(v.position[1])
                if not lo <= x < hi:
                    continue
                for i, lane_y in enumerate(self._lane_y):
                    if abs(y - lane_y) <= half:
                        buckets[i].append((x, v))
            self._buckets = buckets
        return self._buckets

    def neighbour_vehicles(
        self, vehicle: Vehicle, lane_index: LaneIndex = None
    ) -> tuple[Vehicle | None, Vehicle | None]:
        """highway-env's ``Road.neighbour_vehicles`` (same result, ties included) from the lane buckets."""
        lane_index = lane_index or vehicle.lane_index
        if not lane_index:
            return None, None
        if self.objects or self.neighbour_vehicles_connected_lanes or lane_index[:2] != ("0", "1"):
            return super().neighbour_vehicles(vehicle, lane_index)
        s = float(vehicle.position[0])
        s_front = s_rear = None
        v_front = v_rear = None
        for s_v, v in self._lane_buckets()[lane_index[2]]:
            if v is vehicle:
                continue
            if s <= s_v and (s_front is None or s_v <= s_front):
                s_front, v_front = s_v, v
            if s_v < s and (s_rear is None or s_v > s_rear):
                s_rear, v_rear = s_v, v
        return v_front, v_rear
