"""Configuration of the paper's planner, nested: the paper's parameters (N = P x Q, l, k, the
bounds, the replan period, the VO) at the top level, the parameters of this implementation's
extensions in :class:`ExtensionConfig`, and the switches of the situation rules
(:mod:`planners.rules`) in :class:`RulesConfig`.

``PlannerConfig.from_dict({"extensions": {"pass_margin": 6.0}, "rules": {"hold_lane": False}})``
builds one from nested dicts; an unknown key raises ``ValueError`` naming it and the allowed keys.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, is_dataclass, replace
from typing import Any

from planners._config import dataclass_from_dict
from planners.behaviour import AssessmentConfig
from planners.perception import PerceptionConfig
from planners.primitives import PrimitiveConfig
from planners.time_scaling import TimeScalingConfig, TimeScalingLimits
from planners.tracker import TrackerConfig
from planners.velocity_obstacle import VelocityObstacleConfig

__all__ = ["RULE_PRESETS", "VERIFICATION_MODES", "ExtensionConfig", "PlannerConfig", "RulesConfig"]


def _check_ranges(owner: object, ranges: tuple[tuple[str, float, float], ...]) -> None:
    """``ValueError`` naming the field unless each named field is a number in [lo, hi]."""
    for name, lo, hi in ranges:
        value = getattr(owner, name)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not lo <= value <= hi:
            raise ValueError(f"{type(owner).__name__}.{name} must be a number in [{lo}, {hi}], got {value!r}")


@dataclass(frozen=True)
class RulesConfig:
    """Switches of the situation rules of :mod:`planners.rules` (True = on); ``paper()`` = all off."""

    platoon_end: bool = True  # pass the whole home-lane platoon up to a return gap the ego fits
    hold_lane: bool = True  # defer a passed overtake's return while it would cross a lane or a car is alongside
    side_switch: bool = True  # a running pass crawling below cruise moves to a faster lane on its side
    start_blocked: bool = True  # do not start a pass while a car not slower than the ego is alongside on the way
    creep: bool = True  # a start-up from low speed uses a constant-acceleration profile
    follower_speed: bool = True  # the SLOW-DOWN fallback does not brake below a car close behind
    fallback_lane: bool = True  # the fallback steers one lane towards home, holding beside a car alongside
    drop_back: bool = True  # an aborted pass drops back behind the vehicle it was passing before merging back
    escape_lane: bool = True  # a fallback that would brake beyond comfort brakes into a free adjacent lane instead
    held_behind: bool = False  # opt-in: below cruise, a slower front vehicle is detected within the cruise-speed
    # following distance

    def __post_init__(self) -> None:
        for f in fields(self):
            if not isinstance(getattr(self, f.name), bool):
                raise TypeError(f"RulesConfig.{f.name} must be a bool, got {getattr(self, f.name)!r}")

    @classmethod
    def paper(cls) -> RulesConfig:
        """The paper's method alone: every situation rule off."""
        return cls(**{f.name: False for f in fields(cls)})

    @classmethod
    def coerce(cls, rules: str | Mapping[str, bool] | RulesConfig) -> RulesConfig:
        """A preset name (:data:`RULE_PRESETS`), a dict of switches (the rest at their defaults) or a RulesConfig."""
        if isinstance(rules, RulesConfig):
            return rules
        if isinstance(rules, str):
            if rules not in RULE_PRESETS:
                raise ValueError(f"rules must be one of {sorted(RULE_PRESETS)}, a dict of switches or a RulesConfig, "
                                 f"got {rules!r}")
            return RULE_PRESETS[rules]()
        return dataclass_from_dict(cls, rules)

    def active(self) -> tuple[str, ...]:
        """Names of the rules that are on."""
        return tuple(f.name for f in fields(self) if getattr(self, f.name))


RULE_PRESETS = {"paper": RulesConfig.paper, "all": RulesConfig}
"""Rule presets: ``paper`` = the paper's method alone, ``all`` = the default switches (every situation
rule but the opt-in ``held_behind``)."""

VERIFICATION_MODES = ("ellipse", "oriented")
"""Plan checks of :attr:`ExtensionConfig.verification` (:mod:`planners.verification`)."""


@dataclass(frozen=True)
class ExtensionConfig:
    """Parameters of what the paper leaves open (SI units): passing margins, SLOW-DOWN following,
    the fallback and SYSTEM-STOP thresholds, the previews of the VO and the verification."""

    pass_margin: float = 4.0  # [m] bumper gap ahead of the overtaken vehicle before returning to its lane
    min_passing_speed_gain: float = 2.5  # [m/s] an overtake must be driven this much faster than the overtaken vehicle
    running_passing_speed_gain: float = 1.0  # [m/s] the same margin for continuing a running overtake (hysteresis)
    side_switch_gain: float = 2.0  # [m/s] rule side_switch: this far below cruise, switch to a lane this much faster
    fallback_deceleration: float = 2.0  # [m/s^2] SLOW-DOWN braking profile when no plan is admissible
    emergency_ttc: float = 1.5  # [s] below this time to collision with nothing admissible: SYSTEM-STOP
    creep_speed: float = 3.0  # [m/s] rule creep: below this speed a start-up uses a constant-acceleration profile
    creep_acceleration: float = 1.5  # [m/s^2] acceleration of that start-up profile
    plan_check_horizon: float = 3.0  # [s] the time-scaled plan is checked against the traffic this far ahead
    follow_time_headway: float = 1.5  # [s] SLOW-DOWN follows the front vehicle at s0 + this x its speed (bumper gap)
    follow_relaxation: float = 2.0  # [s] a gap error closes at gap error / this (relative speed of the follow speed)
    lane_keep_preview: float = 4.0  # [s] the VO judges the lane-keeping candidate on its samples this far ahead
    slot_horizon: float = 20.0  # [s] rule platoon_end: a closing return gap must still be long enough when the ego
    # can be back in it (rules.return_time), judged at most this much later
    # Smooth replanning (the jerk bound itself is limits.jerk_max, the start-state projection
    # time_scaling.project_start_state; docs/planner.md, "Comfort").
    stitching: bool = True  # a replan starts from the previous plan's state at the current time (eq. 13 + start jerk)
    stitching_position_tolerance: float = 0.5  # [m] ... when the tracked position is this close to the plan's
    stitching_speed_tolerance: float = 0.5  # [m/s] ... and the tracked speed this close; else the measured state
    stitching_heading_tolerance: float = 0.2  # [rad] ... and the course this close (a plan from near standstill
    # may turn sharply along a path of a few cm)
    fallback_jerk: float | None = 2.0  # [m/s^3] SLOW-DOWN braking and the creep start-up change their acceleration
    # at most this fast (None: at once)
    comfort_deceleration: float = 3.5  # [m/s^2] braking beyond this (nuPlan's comfort bound is 4.05) is an emergency:
    # at once, jerk unlimited, counted in emergency_steps
    arc_length_parameter: bool = True  # time-scale a candidate over its normalised arc length, not the
    # primitives' u (the same curve; |X'| smooth across the joints, docs/speed.md)
    partial_lane_change: bool = True  # the candidates' lane change out is only as long as the rest of the lateral
    # move needs to be as gentle as a full one (planners.primitives.partial_lane_change_scale): a running pass
    # already in the passing lane then leaves it sooner; the passing leg counts it towards the gain
    min_lane_change_fraction: float = 0.3  # ... at least this fraction of the lane-change length
    speed_passes: int = 3  # screenings at the admissible speed after the one at cruise speed, while the best
    # pass is below overtake_min_scale (planners.search: the paper screens once; 1 = one such second pass)
    lane_keep_speed_passes: int = 0  # opt-in: bisection steps (one lane-keeping screening each) for the fastest
    # lane-keeping speed up to desired_speed admissible at its own nominal timing (planners.search); 0: off
    merge_offset: float | None = 1.0  # [m] a vehicle this far off its lane centre is changing lanes: the velocity
    # obstacle and the plan check also predict it at the lane centre it changes to (Scene.collision_traffic;
    # a lane change the prediction along the road does not show); None: off
    merge_lookahead: float = 0.3  # [s] with the lateral filter (PlannerConfig.perception), that offset is judged
    # this far ahead at the filtered lateral velocity
    arrival_offset: float | None = 0.5  # [m] with the lateral filter, a vehicle this far off the centre of the lane
    # it is in and moving towards it is also predicted at that centre (a lane change ending there, which the
    # merge offset no longer flags once the vehicle is in the lane); None: off (docs/planner.md)
    arrival_min_speed: float = 2.0  # [m/s] ... and moving towards it faster than this: still ending its change
    # (highway-env's lateral control closes on the centre at about offset / 0.6 s), not settling there or noise
    merge_noise_sigmas: float | None = 4.0  # the offset is at least this many std of that lateral prediction at
    # the env's perception noise (planners.perception.merge_threshold): noise alone then rarely makes a phantom
    # merger (at sigma 0.3 m: 1.53 m); None: merge_offset as given
    verification: str = "ellipse"  # "ellipse": trajectory_collides; "oriented": oriented_plan_conflict, whole plan
    # Plan keeping (an extension; docs/planner.md, "Plan keeping"): a stitched replan keeps the executing
    # SCP plan for a candidate that follows its path and target speed, instead of solving it again.
    plan_reuse: bool = False
    plan_reuse_path_tolerance: float = 1.0  # [m] the candidate's path within this (laterally) of the plan's rest
    plan_reuse_speed_tolerance: float = 0.3  # [m/s] the candidate's target speed within this of the plan's
    plan_reuse_horizon: float = 4.0  # [s] only while at least this much of the plan is left
    plan_reuse_max_age: float = 1.5  # [s] and at most this long after it was solved (then solved afresh)
    replan_admm_budget: int | None = 2000  # anytime bound of one replan: ADMM iterations of all its SCP solves;
    # once spent, the remaining candidates count as infeasible (counted in budget_exhausted); None: unbounded

    def __post_init__(self) -> None:
        for flag in ("stitching", "plan_reuse", "arc_length_parameter", "partial_lane_change"):
            if not isinstance(getattr(self, flag), bool):
                raise TypeError(f"ExtensionConfig.{flag} must be a bool, got {getattr(self, flag)!r}")
        if self.fallback_jerk is not None:
            _check_ranges(self, (("fallback_jerk", 0.1, 1000.0),))
        if self.merge_offset is not None:
            _check_ranges(self, (("merge_offset", 0.1, 2.0),))
        if self.arrival_offset is not None:
            _check_ranges(self, (("arrival_offset", 0.0, 2.0),))
        for name in ("speed_passes", "lane_keep_speed_passes"):
            passes = getattr(self, name)
            if isinstance(passes, bool) or not isinstance(passes, int) or not 0 <= passes <= 10:
                raise ValueError(f"ExtensionConfig.{name} must be an integer in [0, 10], got {passes!r}")
        if self.merge_noise_sigmas is not None:
            _check_ranges(self, (("merge_noise_sigmas", 0.5, 10.0),))
        budget = self.replan_admm_budget
        if budget is not None and (isinstance(budget, bool) or not isinstance(budget, int) or not 1 <= budget <= 10**7):
            raise ValueError(f"ExtensionConfig.replan_admm_budget must be None or an integer in [1, 10000000], "
                             f"got {budget!r}")
        if self.verification not in VERIFICATION_MODES:
            raise ValueError(f"ExtensionConfig.verification must be one of {VERIFICATION_MODES}, "
                             f"got {self.verification!r}")
        _check_ranges(
            self,
            (
                ("pass_margin", 0.0, 100.0),
                ("merge_lookahead", 0.0, 5.0),
                ("arrival_min_speed", 0.0, 20.0),
                ("min_lane_change_fraction", 0.05, 1.0),
                ("min_passing_speed_gain", 0.0, 40.0),
                ("running_passing_speed_gain", 0.0, 40.0),
                ("side_switch_gain", 0.0, 40.0),
                ("fallback_deceleration", 0.1, 20.0),
                ("comfort_deceleration", 0.1, 20.0),
                ("emergency_ttc", 0.0, 60.0),
                ("plan_check_horizon", 0.0, 60.0),
                ("lane_keep_preview", 0.0, 60.0),
                ("slot_horizon", 0.0, math.inf),
                ("stitching_position_tolerance", 0.0, 10.0),
                ("stitching_speed_tolerance", 0.0, 10.0),
                ("stitching_heading_tolerance", 0.0, math.pi),
                ("plan_reuse_path_tolerance", 0.0, 10.0),
                ("plan_reuse_speed_tolerance", 0.0, 10.0),
                ("plan_reuse_horizon", 0.0, 60.0),
                ("plan_reuse_max_age", 0.0, 60.0),
                ("follow_time_headway", 0.0, 10.0),
                ("follow_relaxation", 0.1, 60.0),
                ("creep_speed", 0.0, 10.0),
                ("creep_acceleration", 0.1, 10.0),
            ),
        )


@dataclass(frozen=True)
class PlannerConfig:
    """Settings of :class:`planners.policy.PaperPlanner` (SI units): the paper's parameters, then
    ``extensions`` and ``rules``; the component configs are validated by their own classes."""

    desired_speed: float = 15.0  # [m/s] cruise speed (the paper's v_current), the nominal speed of every candidate
    replan_period: float = 0.3  # [s] how often the modular control replans (tracking runs every step)
    vo_samples: int = 30  # K samples per candidate for the velocity obstacle (eqs. 2-5)
    trajectory_samples: int = 120  # samples of the time-parameterised output trajectory
    overtake_min_scale: float = 0.9  # OVERTAKE is feasible if some overtaking candidate has s_res >= this
    time_scale_all: bool = False  # time-scale every admissible candidate before choosing (the paper's search, Table I)
    primitives: PrimitiveConfig = field(default_factory=PrimitiveConfig)  # N = P x Q candidates (III-A)
    vo: VelocityObstacleConfig = field(
        default_factory=lambda: VelocityObstacleConfig(s_min=0.0, s_max=1.5, horizon=2.5)
    )
    time_scaling: TimeScalingConfig = field(
        default_factory=lambda: TimeScalingConfig(project_start_state=True)
    )  # l, SCP settings (III-E); a start state outside eqs. (14)/(15) is projected onto them
    limits: TimeScalingLimits = field(
        default_factory=lambda: TimeScalingLimits(v_max=20.0, ax_max=2.0, ay_max=2.5, alpha_max=1.0, jerk_max=2.0)
    )  # eq. (14) within nuPlan's comfort bounds, plus the jerk bound (an extension)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    assessment: AssessmentConfig = field(default_factory=AssessmentConfig)  # II-B 1)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)  # traffic tracking across observations
    extensions: ExtensionConfig = field(default_factory=ExtensionConfig)
    rules: RulesConfig = field(default_factory=RulesConfig)

    def __post_init__(self) -> None:
        _check_ranges(
            self, (("desired_speed", 0.5, 40.0), ("replan_period", 0.01, 10.0), ("overtake_min_scale", 0.0, 2.0))
        )
        if not isinstance(self.time_scale_all, bool):
            raise TypeError(f"PlannerConfig.time_scale_all must be a bool, got {self.time_scale_all!r}")
        for name, lo, hi in (("vo_samples", 2, 1000), ("trajectory_samples", 10, 10000)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise ValueError(f"PlannerConfig.{name} must be an integer in [{lo}, {hi}], got {value!r}")
        for name, cls in (("extensions", ExtensionConfig), ("rules", RulesConfig)):
            if not isinstance(getattr(self, name), cls):
                raise TypeError(
                    f"PlannerConfig.{name} must be a {cls.__name__}, got {type(getattr(self, name)).__name__}"
                )

    @classmethod
    def from_dict(cls, config: Mapping[str, Any]) -> PlannerConfig:
        """Build from a nested dict (component configs as dicts too); unknown keys raise ``ValueError``."""
        if not isinstance(config, Mapping):
            raise TypeError(f"PlannerConfig.from_dict needs a dict, got {type(config).__name__}")
        nested = {f.name: f for f in fields(cls)}
        unknown = set(config) - set(nested)
        if unknown:
            raise ValueError(f"unknown PlannerConfig key(s) {sorted(unknown)}; allowed: {sorted(nested)}")
        default = cls()
        values = {}
        for key, value in config.items():
            current = getattr(default, key)
            if is_dataclass(current) and isinstance(value, Mapping):
                value = dataclass_from_dict(type(current), {**_fields_of(current), **value})
            elif is_dataclass(current) and not isinstance(value, type(current)):
                raise TypeError(f"PlannerConfig.{key} must be a dict of {type(current).__name__} fields or a "
                                f"{type(current).__name__}, got {type(value).__name__}")
            values[key] = value
        return replace(default, **values)

    def with_rules(self, rules: str | Mapping[str, bool] | RulesConfig) -> PlannerConfig:
        """This config with the rule switches ``rules`` (see :meth:`RulesConfig.coerce`)."""
        return replace(self, rules=RulesConfig.coerce(rules))


def _fields_of(obj: Any) -> dict[str, Any]:
    """The init fields of a dataclass instance as a dict (shallow)."""
    return {f.name: getattr(obj, f.name) for f in fields(obj) if f.init}
