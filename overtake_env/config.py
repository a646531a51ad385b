"""Validation of environment configuration dicts (highway-env style ``default_config()``).

Every key of an overtake environment's config has a rule here. :func:`validate_config`
raises ``ValueError`` naming the key and the allowed range or values on an unknown key or
a bad value, so a typo in ``gym.make(id, config={...})`` never passes silently.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

OBSERVATION_TYPES = {"features": "features", "kinematics": "kinematics"}
"""Accepted ``config["observation"]["type"]`` values (case-insensitive) -> canonical name."""
ACTION_TYPES = {
    "continuous": "continuous",
    "continuousaction": "continuous",
    "discrete_meta": "discrete_meta",
    "discretemetaaction": "discrete_meta",
}
"""Accepted ``config["action"]["type"]`` values (case-insensitive) -> canonical name."""
SCENARIO_KINDS = ("overtake", "slowdown", "dense", "twoway")


@dataclass(frozen=True)
class Rule:
    """One config key's rule: a check and the human-readable allowed range/values."""

    check: Callable[[Any], bool]
    allowed: str


def _number(lo: float = -math.inf, hi: float = math.inf, lo_open: bool = False) -> Rule:
    def check(v: Any) -> bool:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            return False
        return (v > lo if lo_open else v >= lo) and v <= hi

    left = "(" if lo_open else "["
    return Rule(check, f"a finite number in {left}{lo}, {hi}]")


def _integer(lo: int, hi: int) -> Rule:
    def check(v: Any) -> bool:
        return isinstance(v, int) and not isinstance(v, bool) and lo <= v <= hi

    return Rule(check, f"an integer in [{lo}, {hi}]")


def _range(lo: float, hi: float) -> Rule:
    def check(v: Any) -> bool:
        return (
            isinstance(v, (list, tuple))
            and len(v) == 2
            and all(_number(lo, hi).check(x) for x in v)
            and v[0] <= v[1]
        )

    return Rule(check, f"a pair [low, high] with {lo} <= low <= high <= {hi}")


def _boolean() -> Rule:
    return Rule(lambda v: isinstance(v, bool), "True or False")


def _choice(values: tuple) -> Rule:
    return Rule(lambda v: v in values, f"one of {list(values)}")


def _anything(description: str) -> Rule:
    return Rule(lambda v: True, description)


def _is_traffic_type(value: Any) -> bool:
    from overtake_env.road import vehicle_class  # imports highway-env: only when a config is checked

    if not isinstance(value, str):
        return False
    try:
        vehicle_class(value)
    except ValueError:
        return False
    return True


ENV_RULES: dict[str, Rule] = {
    # The scene
    "scenario": _choice(SCENARIO_KINDS),
    "lanes_count": _integer(2, 4),
    "vehicles_count": _integer(1, 6),
    "duration": _number(1.0, 600.0),
    "simulation_frequency": _integer(1, 100),
    "policy_frequency": _integer(1, 100),
    "ego_speed_range": _range(0.0, 40.0),
    "traffic_speed_range": _range(0.0, 40.0),
    "front_gap_range": _range(2.0, 200.0),
    "road_length": _number(100.0, 100000.0),
    # Perception uncertainty (Gaussian, std) on traffic positions [m] and velocities [m/s]
    "noise_position_std": _number(0.0, 10.0),
    "noise_velocity_std": _number(0.0, 10.0),
    # Episode end and reward
    "success_margin": _number(0.0, 100.0),
    "success_lateral_tolerance": _number(0.05, 2.0),
    "reference_speed": _number(0.0, 40.0, lo_open=True),
    "collision_reward": _number(-100.0, 0.0),
    "offroad_reward": _number(-100.0, 0.0),
    "success_reward": _number(0.0, 100.0),
    "comfort_weight": _number(0.0, 100.0),
    # Action details
    "acceleration_range": _range(-20.0, 20.0),
    "steering_range": _range(-1.5, 1.5),
    "target_speeds": Rule(
        lambda v: isinstance(v, (list, tuple))
        and len(v) >= 2
        and all(_number(0.0, 40.0).check(x) for x in v)
        and all(a < b for a, b in zip(v, v[1:], strict=False)),
        "a strictly increasing list of >= 2 speeds in [0, 40] m/s",
    ),
    # highway-env's own keys (rendering and engine), kept with their names
    "observation": _anything("a dict with 'type' in {'features', 'kinematics'}"),
    "action": _anything("a dict with 'type' in {'continuous', 'discrete_meta'}"),
    "screen_width": _integer(16, 8192),
    "screen_height": _integer(16, 8192),
    "centering_position": Rule(
        lambda v: isinstance(v, (list, tuple)) and len(v) == 2 and all(_number(0, 1).check(x) for x in v),
        "a pair of numbers in [0, 1]",
    ),
    "scaling": _number(0.1, 100.0),
    "show_trajectories": _boolean(),
    "render_agent": _boolean(),
    "offscreen_rendering": Rule(lambda v: v is None or isinstance(v, bool), "None, True or False"),
    "manual_control": _boolean(),
    "real_time_rendering": _boolean(),
    "neighbour_vehicles_connected_lanes": _boolean(),
    "other_vehicles_type": Rule(
        _is_traffic_type,
        "'constant' (constant-velocity traffic) or the import path of a highway-env IDMVehicle subclass, "
        "e.g. 'highway_env.vehicle.behavior.IDMVehicle' (IDM + MOBIL) or "
        "'overtake_env.road.LaneKeepingIDMVehicle' (IDM, no lane changes)",
    ),
}

FEATURES_RULES: dict[str, Rule] = {
    "type": _anything("'features'"),
    "observed_vehicles": _integer(1, 16),
    "max_distance": _number(10.0, 1000.0),
}
"""Keys of ``config["observation"]`` for the default feature-vector observation."""
KINEMATICS_FEATURES = ("presence", "x", "y", "vx", "vy", "heading", "cos_h", "sin_h", "cos_d", "sin_d",
                       "long_off", "lat_off", "ang_off")
"""Features highway-env's KinematicObservation can report (``Vehicle.to_dict``)."""
KINEMATICS_RULES: dict[str, Rule] = {
    "type": _anything("'kinematics'"),
    "features": Rule(
        lambda v: v is None
        or (isinstance(v, (list, tuple)) and len(v) > 0 and all(f in KINEMATICS_FEATURES for f in v)),
        f"None or a non-empty list of features among {list(KINEMATICS_FEATURES)}",
    ),
    "vehicles_count": _integer(1, 64),
    "features_range": Rule(
        lambda v: v is None
        or (isinstance(v, dict) and all(k in KINEMATICS_FEATURES and _range(-1e6, 1e6).check(r) for k, r in v.items())),
        "None or a dict feature -> [low, high]",
    ),
    "absolute": _boolean(),
    "order": _choice(("sorted", "shuffled")),
    "normalize": _boolean(),
    "clip": _boolean(),
    "see_behind": _boolean(),
    "observe_intentions": _boolean(),
    "include_obstacles": _boolean(),
}
"""Keys of ``config["observation"]`` for highway-env's Kinematics observation (its keyword arguments)."""


def _fail(key: str, value: Any, allowed: str) -> None:
    raise ValueError(f"config[{key!r}] = {value!r} is invalid: expected {allowed}")


def normalize_observation(obs_cfg: Any) -> dict:
    """Check ``config["observation"]`` and fill the defaults of its type."""
    if not isinstance(obs_cfg, dict) or "type" not in obs_cfg:
        _fail("observation", obs_cfg, ENV_RULES["observation"].allowed)
    kind = OBSERVATION_TYPES.get(str(obs_cfg["type"]).lower())
    if kind is None:
        _fail("observation.type", obs_cfg["type"], f"one of {sorted(OBSERVATION_TYPES)}")
    if kind == "kinematics":
        for key, value in obs_cfg.items():
            rule = KINEMATICS_RULES.get(key)
            if rule is None:
                _fail(f"observation.{key}", value, f"a key among {sorted(KINEMATICS_RULES)}")
            if not rule.check(value):
                _fail(f"observation.{key}", value, rule.allowed)
        return {**obs_cfg, "type": "Kinematics"}
    out = {"type": "features", "observed_vehicles": 6, "max_distance": 150.0}
    for key, value in obs_cfg.items():
        rule = FEATURES_RULES.get(key)
        if rule is None:
            _fail(f"observation.{key}", value, f"a key among {sorted(FEATURES_RULES)}")
        if key != "type" and not rule.check(value):
            _fail(f"observation.{key}", value, rule.allowed)
        if key != "type":
            out[key] = value
    return out


def normalize_action(action_cfg: Any) -> dict:
    """Check ``config["action"]``: ``type`` and, for continuous actions, ``normalized`` (bool:
    the box is [-1, 1]^2 mapped linearly onto the physical ranges, as SB3 recommends)."""
    if not isinstance(action_cfg, dict) or "type" not in action_cfg:
        _fail("action", action_cfg, ENV_RULES["action"].allowed)
    extra = set(action_cfg) - {"type", "normalized"}
    if extra:
        key = sorted(extra)[0]
        _fail(f"action.{key}", action_cfg[key], "only the keys 'type' and 'normalized' "
              "(set acceleration_range, steering_range, target_speeds at top level)")
    kind = ACTION_TYPES.get(str(action_cfg["type"]).lower())
    if kind is None:
        _fail("action.type", action_cfg["type"], "one of ['continuous', 'discrete_meta']")
    normalized = action_cfg.get("normalized", False)
    if not isinstance(normalized, bool) or (normalized and kind != "continuous"):
        _fail("action.normalized", normalized, "True or False (True only with type 'continuous')")
    return {"type": kind, "normalized": normalized}


def validate_config(config: dict) -> dict:
    """Return a validated copy of a full env config; raise ``ValueError`` naming the bad key."""
    out = dict(config)
    for key, value in config.items():
        rule = ENV_RULES.get(key)
        if rule is None:
            raise ValueError(
                f"unknown config key {key!r}; allowed keys: {sorted(ENV_RULES)}"
            )
        if not rule.check(value):
            _fail(key, value, rule.allowed)
    out["observation"] = normalize_observation(config["observation"])
    out["action"] = normalize_action(config["action"])
    if out["policy_frequency"] > out["simulation_frequency"]:
        _fail("policy_frequency", out["policy_frequency"],
              f"an integer <= simulation_frequency ({out['simulation_frequency']})")
    if out["scenario"] == "twoway" and out["other_vehicles_type"] != "constant":
        _fail("other_vehicles_type", out["other_vehicles_type"],
              "'constant' with scenario 'twoway' (reactive traffic follows the lanes' direction, "
              "it cannot be oncoming)")
    if out["simulation_frequency"] % out["policy_frequency"]:
        _fail("simulation_frequency", out["simulation_frequency"],
              f"a multiple of policy_frequency ({out['policy_frequency']})")
    return out
