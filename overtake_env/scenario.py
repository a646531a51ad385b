"""Scenario specs of the overtaking environments: random generation and validation.

A scenario is a plain dict, the format accepted by ``env.reset(options={"scenario": spec})``::

    {"ego": {"lane": int, "x": m, "speed": m/s},
     "vehicles": [{"lane": int, "x": m, "speed": m/s, "oncoming": bool (optional, False)}, ...]}

``lane`` is highway-env's lane index (lane ``i`` centred at ``y = 4 i`` m), ``x`` the position
of the vehicle centre along the road, ``speed`` >= 0. An ``oncoming`` vehicle drives towards
-x (two-way traffic). With constant-velocity traffic (the paper's) every vehicle keeps its
lane and speed for the whole episode; with reactive traffic ``speed`` is the start speed and the
IDM target speed (oncoming vehicles need constant traffic). The random generators draw only
from the ``numpy.random.Generator`` passed in, so the same seed gives the same scenario.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

VEHICLE_LENGTH = 5.0
"""highway-env's ``Vehicle.LENGTH`` [m]."""
EGO_START_X = 60.0
"""Ego start position along the road [m] (room behind it for traffic)."""
MAX_VEHICLES = 16
"""Most traffic vehicles a scenario may hold (``info["traffic"]`` has this many rows)."""
MIN_SAME_LANE_GAP = 12.0
"""Minimum centre distance between two vehicles generated in the same lane [m]."""
_SAFE_MARGIN = 2.0


def _vehicle(lane: int, x: float, speed: float, oncoming: bool = False) -> dict:
    return {"lane": int(lane), "x": float(x), "speed": float(speed), "oncoming": bool(oncoming)}


def _free(vehicles: list[dict], lane: int, x: float, gap: float = MIN_SAME_LANE_GAP) -> bool:
    return all(v["lane"] != lane or abs(v["x"] - x) >= gap for v in vehicles)


def _place(rng: np.random.Generator, vehicles: list[dict], lane: int, lo: float, hi: float,
           speed: float, oncoming: bool = False, tries: int = 20) -> None:
    """Append a vehicle at a uniform position in [lo, hi] of ``lane`` if a free spot is found."""
    for _ in range(tries):
        x = rng.uniform(lo, hi)
        if _free(vehicles, lane, x):
            vehicles.append(_vehicle(lane, x, speed, oncoming))
            return


def _ego_and_front(rng: np.random.Generator, config: dict, ego_lane: int,
                   gap_range: tuple[float, float] | None = None,
                   speed_range: tuple[float, float] | None = None) -> tuple[dict, dict]:
    ego = {"lane": ego_lane, "x": EGO_START_X, "speed": float(rng.uniform(*config["ego_speed_range"]))}
    gap = rng.uniform(*(gap_range or config["front_gap_range"]))
    front = _vehicle(ego_lane, EGO_START_X + VEHICLE_LENGTH + gap,
                     rng.uniform(*(speed_range or config["traffic_speed_range"])))
    return ego, front


def generate_overtake(rng: np.random.Generator, config: dict) -> dict:
    """overtake-v0: slow front vehicle in the ego lane, 0..vehicles_count-1 vehicles in the
    passing lane either beside/behind the ego or ahead of the front vehicle, where they cut the
    passing window short (those ahead drive at least as fast as the front vehicle, so the window
    narrows the choice of primitive but never closes)."""
    ego_lane = config["lanes_count"] - 1
    ego, front = _ego_and_front(rng, config, ego_lane)
    vehicles = [front]
    hi = config["traffic_speed_range"][1]
    for _ in range(rng.integers(0, config["vehicles_count"])):
        lane = ego_lane - 1
        if rng.uniform() < 0.5:
            speed = rng.uniform(*config["traffic_speed_range"])
            _place(rng, vehicles, lane, ego["x"] - 45.0, ego["x"] - 8.0, speed)
        else:
            speed = rng.uniform(min(front["speed"], hi), hi)
            _place(rng, vehicles, lane, front["x"] + 35.0, front["x"] + 110.0, speed)
    return {"ego": ego, "vehicles": vehicles}


def generate_slowdown(rng: np.random.Generator, config: dict) -> dict:
    """overtake-slowdown-v0: the passing lane holds a vehicle beside the front vehicle that is
    2-4 m/s faster than it, so the pass is unsafe until that vehicle has pulled ahead (Fig. 8)."""
    ego_lane = config["lanes_count"] - 1
    lo, hi = config["traffic_speed_range"]
    ego, front = _ego_and_front(rng, config, ego_lane, speed_range=(lo, min(hi, lo + 2.0)))
    blocker = _vehicle(ego_lane - 1, front["x"] + rng.uniform(-10.0, 4.0),
                       front["speed"] + rng.uniform(2.0, 4.0))
    vehicles = [front, blocker]
    for _ in range(rng.integers(0, max(config["vehicles_count"] - 1, 1))):
        _place(rng, vehicles, ego_lane - 1, ego["x"] - 45.0, ego["x"] - 10.0,
               rng.uniform(lo, hi))
    return {"ego": ego, "vehicles": vehicles}


def generate_dense(rng: np.random.Generator, config: dict) -> dict:
    """overtake-dense-v0: a front vehicle plus up to vehicles_count-1 vehicles with random
    lanes, gaps and speeds on a multi-lane road."""
    lanes = config["lanes_count"]
    ego_lane = int(rng.integers(0, lanes)) if lanes > 2 else lanes - 1
    ego, front = _ego_and_front(rng, config, ego_lane)
    vehicles = [front]
    n_extra = int(rng.integers(max(config["vehicles_count"] - 3, 0), config["vehicles_count"]))
    for _ in range(n_extra):
        lane = int(rng.integers(0, lanes))
        lo = ego["x"] - 40.0
        if lane == ego_lane:  # keep the designated front vehicle the nearest one ahead
            lo = front["x"] + 25.0
        _place(rng, vehicles, lane, lo, front["x"] + 140.0, rng.uniform(*config["traffic_speed_range"]))
    return {"ego": ego, "vehicles": vehicles}


def generate_twoway(rng: np.random.Generator, config: dict) -> dict:
    """overtake-twoway-v0: the passing lane (lane 0) carries oncoming traffic."""
    ego_lane = config["lanes_count"] - 1
    ego, front = _ego_and_front(rng, config, ego_lane)
    vehicles = [front]
    for _ in range(rng.integers(1, config["vehicles_count"])):
        _place(rng, vehicles, 0, ego["x"] + 60.0, ego["x"] + 420.0,
               rng.uniform(*config["traffic_speed_range"]), oncoming=True)
    return {"ego": ego, "vehicles": vehicles}


GENERATORS = {
    "overtake": generate_overtake,
    "slowdown": generate_slowdown,
    "dense": generate_dense,
    "twoway": generate_twoway,
}


def prevent_traffic_collisions(vehicles: list[dict], duration: float) -> list[dict]:
    """Lower the speed of any vehicle that would catch up with the one ahead of it in its lane
    within ``duration`` (traffic keeps its lane, so this keeps traffic collision-free)."""
    out = [dict(v) for v in vehicles]
    groups: dict[tuple[int, bool], list[dict]] = {}
    for v in out:
        groups.setdefault((v["lane"], v["oncoming"]), []).append(v)
    for (_, oncoming), group in groups.items():
        sign = -1.0 if oncoming else 1.0
        group.sort(key=lambda v: sign * v["x"], reverse=True)  # leader first
        for leader, follower in zip(group, group[1:], strict=False):
            gap = abs(leader["x"] - follower["x"]) - VEHICLE_LENGTH - _SAFE_MARGIN
            follower["speed"] = float(min(follower["speed"], leader["speed"] + max(gap, 0.0) / duration))
    return out


def generate_scenario(kind: str, rng: np.random.Generator, config: dict) -> dict:
    """Draw a random scenario of the given kind (see :data:`GENERATORS`)."""
    if kind not in GENERATORS:
        raise ValueError(f"scenario kind {kind!r} is unknown; expected one of {sorted(GENERATORS)}")
    spec = GENERATORS[kind](rng, config)
    spec["vehicles"] = prevent_traffic_collisions(spec["vehicles"], config["duration"])
    return spec


def _number(where: str, value: Any, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.number)) or not math.isfinite(value):
        raise ValueError(f"scenario {where} = {value!r} is invalid: expected a finite number in [{lo}, {hi}]")
    if not lo <= value <= hi:
        raise ValueError(f"scenario {where} = {value!r} is out of range: expected a number in [{lo}, {hi}]")
    return float(value)


def _lane(where: str, value: Any, lanes_count: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= value < lanes_count:
        raise ValueError(
            f"scenario {where} = {value!r} is invalid: expected an integer lane index in [0, {lanes_count - 1}]"
        )
    return int(value)


def _entry(where: str, entry: Any, lanes_count: int, road_length: float, allow_oncoming: bool) -> dict:
    if not isinstance(entry, dict):
        raise ValueError(f"scenario {where} must be a dict with keys lane, x, speed; got {entry!r}")
    allowed = {"lane", "x", "speed"} | ({"oncoming"} if allow_oncoming else set())
    unknown = set(entry) - allowed
    missing = {"lane", "x", "speed"} - set(entry)
    if unknown or missing:
        raise ValueError(
            f"scenario {where} has unknown keys {sorted(unknown)} / missing keys {sorted(missing)}; "
            f"expected keys {sorted(allowed)}"
        )
    out = {
        "lane": _lane(f"{where}.lane", entry["lane"], lanes_count),
        "x": _number(f"{where}.x", entry["x"], 0.0, road_length),
        "speed": _number(f"{where}.speed", entry["speed"], 0.0, 40.0),
    }
    if allow_oncoming:
        oncoming = entry.get("oncoming", False)
        if not isinstance(oncoming, (bool, np.bool_)):
            raise ValueError(f"scenario {where}.oncoming = {oncoming!r} is invalid: expected True or False")
        out["oncoming"] = bool(oncoming)
    return out


def validate_scenario(spec: Any, lanes_count: int, road_length: float) -> dict:
    """Return a normalised copy of an explicit scenario; raise ``ValueError`` on a malformed one."""
    if not isinstance(spec, dict) or set(spec) != {"ego", "vehicles"}:
        raise ValueError(f"scenario must be a dict with exactly the keys 'ego' and 'vehicles'; got {spec!r}")
    ego = _entry("ego", spec["ego"], lanes_count, road_length, allow_oncoming=False)
    if not isinstance(spec["vehicles"], (list, tuple)) or len(spec["vehicles"]) > MAX_VEHICLES:
        raise ValueError(f"scenario 'vehicles' must be a list of at most {MAX_VEHICLES} vehicle dicts")
    vehicles = [
        _entry(f"vehicles[{i}]", v, lanes_count, road_length, allow_oncoming=True)
        for i, v in enumerate(spec["vehicles"])
    ]
    everyone = [("ego", ego)] + [(f"vehicles[{i}]", v) for i, v in enumerate(vehicles)]
    for i, (name_a, a) in enumerate(everyone):
        for name_b, b in everyone[i + 1 :]:
            if a["lane"] == b["lane"] and abs(a["x"] - b["x"]) < VEHICLE_LENGTH:
                gap = abs(a["x"] - b["x"])
                raise ValueError(
                    f"scenario {name_a} and {name_b} overlap "
                    f"(same lane, centres {gap:.2f} m apart < {VEHICLE_LENGTH} m)"
                )
    return {"ego": ego, "vehicles": vehicles}


def front_vehicle_index(spec: dict) -> int | None:
    """Index of the nearest vehicle ahead of the ego in its lane, driving its way (None if none)."""
    ego = spec["ego"]
    ahead = [
        (v["x"] - ego["x"], i)
        for i, v in enumerate(spec["vehicles"])
        if v["lane"] == ego["lane"] and not v.get("oncoming", False) and v["x"] > ego["x"]
    ]
    return min(ahead)[1] if ahead else None
