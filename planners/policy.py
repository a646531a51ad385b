"""The paper's planner as a scripted policy (Fig. 2 and Fig. 6): RCS behaviour layer + Bezier
candidates + velocity obstacle + non-linear time scaling + tracker, on the env's observation only.

One control step (``predict``)::

    obs --decode--> SituationAssessment --> BehaviourSpecialist --> DecisionBroker (Fig. 3)
        every ``replan_period``: candidates (III-A) [-> selector subset (III-B/C)] -> velocity
        obstacle s_res (III-D) -> time scaling (III-E) of the admissible ones -> TimedTrajectory
        every step: tracker -> [acceleration, steering]

Search (III-C, III-D). An overtaking candidate is *admissible* when its VO scale passes the
overtaking rule (``s_res >= overtake_min_scale`` and fast enough to pass); admissible candidates
are ranked by ``|s_res - 1|`` (the paper's "closest to 1", i.e. least change of the current
state) and the optimum is the best-ranked one whose time scaling (eqs. 8-15) is feasible and
whose time-parameterised plan is collision-free. ``time_scale_all=True`` time-scales every
admissible candidate first, as the paper's heuristic perturbation does (its cost grows with N,
Table I); the default stops at the first feasible one in rank order, which is the same choice
with fewer SCP solves (tested).

Passing side and return gap. The overtaking candidates pass in one lane: each adjacent lane of
the home lane is tried, and the lanes two over when neither holds a feasible pass (three or
more lanes; the VO checks the whole path, the middle lane included). The pass returns into the
first home-lane gap after the overtaken vehicle that holds ``pass_margin`` plus the SLOW-DOWN
follow distance to the next vehicle, still after ``slot_horizon`` seconds when that gap closes;
a shorter gap makes the next vehicle part of the platoon to pass (:meth:`PaperPlanner._platoon_end`).
Home-lane vehicles beyond the platoon are judged by the VO on the lane-keeping preview only: after
the return the ego follows them, as lane keeping does.

Frames. Each replan works in a local road frame whose x origin is the ego position at that
replan (the observation gives only relative traffic positions); between replans the ego's x in
that frame is dead-reckoned with the env's own Euler step (speed and direction of travel of the
previous step), y and heading come from the observation.

Collision geometry. Vehicles are 5 m x 2 m rectangles aligned with the road; the Minkowski sum
of two is a 10 m x 4 m rectangle, enclosed by the ellipse with semi-axes ``5 sqrt 2`` and
``2 sqrt 2`` (plus ``k_sigma`` perception sigmas). The velocity obstacle (eqs. 2-5) is
affine-invariant, so positions and velocities are scaled by the semi-axes and the disc test
runs with ``R = 1``: an exact ellipse test with the paper's closed-form circle maths.

Nominal timing. Every candidate is traversed at the cruise speed ``desired_speed`` (the paper's
``v_current``; using the cruise speed lets the ego regain speed after a SLOW-DOWN) and the VO is
evaluated at every sample of that timing (lane keeping: at the samples of its first
``lane_keep_preview`` seconds; replanning revisits the rest). Where the nominal timing itself drives into a vehicle
(e.g. the lane-keeping path behind a slower car), later samples of that vehicle are meaningless
under nominal timing; they are dropped, and the cones of the samples before the conflict bound
``s`` (for a slower front car: ``s <= v_front / desired_speed``, i.e. follow it).

Fallbacks never raise inside an episode: no admissible ``s`` or an infeasible time-scaling QP
gives a SLOW-DOWN braking profile along the lane (counted in ``fallbacks``); an imminent
collision with nothing admissible triggers SYSTEM-STOP (brake to standstill).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Any, Callable

import numpy as np

from overtake_env.features import DecodedObservation, FeatureLayout
from planners.behaviour import (
    AssessmentConfig,
    BrokerState,
    DecisionBroker,
    Event,
    Recommendation,
    abort_event,
    abort_is_safe,
    assess,
    lane_index,
    recommend,
)
from planners.primitives import (
    LANE_KEEP,
    OVERTAKE,
    CandidateSet,
    PrimitiveConfig,
    bicycle_course_curvature,
    candidate_family,
    lane_keeping_candidate,
    prompt_return_reach,
)
from planners.time_scaling import TimeScaler, TimeScalingConfig, TimeScalingLimits
from planners.tracker import TrackerConfig, track
from planners.trajectory import EgoState, TimedTrajectory
from planners.velocity_obstacle import (
    VelocityObstacleConfig,
    forbidden_intervals,
    predict_constant_velocity,
    preference_order,
    resultant_scale,
    select_candidate,
)

VEHICLE_LENGTH = 5.0
VEHICLE_WIDTH = 2.0
LANE_WIDTH = 4.0
PLAN_CHECK_SHRINK = 0.9
"""The final-trajectory check uses the VO ellipse shrunk by this factor: the VO keeps a 10 %
margin, so a plan that follows at the VO boundary is not flagged by rounding."""

Selector = Callable[[np.ndarray, CandidateSet], np.ndarray | None]
"""A primitive selector (section III-B/C): (paper feature vector, candidate family) -> family
indices to search, or None for all. The lane-keeping candidate (index 0) is always kept."""


@dataclass(frozen=True)
class PlannerConfig:
    """Settings of :class:`PaperPlanner` (SI units); nested component configs are validated by their own classes."""

    desired_speed: float = 15.0  # [m/s] cruise speed, the nominal speed of every candidate
    replan_period: float = 0.3  # [s] how often the modular control replans (tracking runs every step)
    vo_samples: int = 30  # K samples per candidate for the velocity obstacle
    trajectory_samples: int = 120  # samples of the time-parameterised output trajectory
    overtake_min_scale: float = 0.9  # OVERTAKE is feasible if some overtaking candidate has s_res >= this
    pass_margin: float = 4.0  # [m] bumper gap ahead of the overtaken vehicle before returning to its lane
    min_passing_speed_gain: float = 2.5  # [m/s] an overtake must be driven this much faster than the overtaken vehicle
    running_passing_speed_gain: float = 1.0  # [m/s] the same margin for continuing a running overtake (hysteresis)
    side_switch_gain: float = 2.0  # [m/s] a running pass this far below cruise switches to a lane on its side this much faster
    fallback_deceleration: float = 3.0  # [m/s^2] SLOW-DOWN braking profile when no plan is admissible
    emergency_ttc: float = 1.5  # [s] below this time to collision with nothing admissible: SYSTEM-STOP
    creep_speed: float = 3.0  # [m/s] below this speed a start-up uses a constant-acceleration profile
    creep_acceleration: float = 1.5  # [m/s^2] acceleration of that start-up profile
    plan_check_horizon: float = 3.0  # [s] the time-scaled plan is checked against the traffic this far ahead
    follow_time_headway: float = 1.5  # [s] SLOW-DOWN follows the front vehicle at s0 + this x its speed (bumper gap)
    follow_relaxation: float = 2.0  # [s] a gap error closes at gap error / this (relative speed of the follow speed)
    lane_keep_preview: float = 4.0  # [s] the VO judges the lane-keeping candidate on its samples this far ahead
    slot_horizon: float = 20.0  # [s] a return gap that closes (next vehicle slower) must still be long enough this much later
    time_scale_all: bool = False  # time-scale every admissible candidate before choosing (the paper's search, Table I)
    primitives: PrimitiveConfig = field(default_factory=PrimitiveConfig)
    vo: VelocityObstacleConfig = field(default_factory=lambda: VelocityObstacleConfig(s_min=0.0, s_max=1.5, horizon=2.5))
    time_scaling: TimeScalingConfig = field(default_factory=TimeScalingConfig)
    limits: TimeScalingLimits = field(default_factory=lambda: TimeScalingLimits(v_max=20.0, ax_max=3.0, ay_max=2.5, alpha_max=1.0))
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    assessment: AssessmentConfig = field(default_factory=AssessmentConfig)

    def __post_init__(self) -> None:
        for name, lo, hi in (
            ("desired_speed", 0.5, 40.0), ("replan_period", 0.01, 10.0), ("overtake_min_scale", 0.0, 2.0),
            ("pass_margin", 0.0, 100.0), ("min_passing_speed_gain", 0.0, 40.0), ("running_passing_speed_gain", 0.0, 40.0),
            ("side_switch_gain", 0.0, 40.0), ("fallback_deceleration", 0.1, 20.0), ("emergency_ttc", 0.0, 60.0),
            ("plan_check_horizon", 0.0, 60.0), ("lane_keep_preview", 0.0, 60.0), ("slot_horizon", 0.0, math.inf),
            ("follow_time_headway", 0.0, 10.0), ("follow_relaxation", 0.1, 60.0), ("creep_speed", 0.0, 10.0),
            ("creep_acceleration", 0.1, 10.0),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not lo <= value <= hi:
                raise ValueError(f"PlannerConfig.{name} must be a number in [{lo}, {hi}], got {value!r}")
        if not isinstance(self.time_scale_all, bool):
            raise TypeError(f"PlannerConfig.time_scale_all must be a bool, got {self.time_scale_all!r}")
        for name, lo, hi in (("vo_samples", 2, 1000), ("trajectory_samples", 10, 10000)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise ValueError(f"PlannerConfig.{name} must be an integer in [{lo}, {hi}], got {value!r}")


@dataclass(frozen=True)
class Plan:
    """Outcome of one replan of the modular control."""

    trajectory: TimedTrajectory
    candidate: int  # family index executed (-1 for the fallback braking profile)
    kind: str  # "overtake", "lane-keep" or "fallback"
    scale: float  # s_res of the executed candidate (NaN for the fallback)
    s_res: np.ndarray  # (N,) of the searched family (NaN where not searched or not admissible)
    searched: np.ndarray  # family indices that went through the VO
    family: CandidateSet


@dataclass(frozen=True)
class CandidateEvaluation:
    """The modular control's view of one observation (sections III-A to III-D)."""

    family: CandidateSet  # lane keeping at index 0, then the N overtaking candidates
    searched: np.ndarray  # family indices that went through the velocity obstacle
    s_res: np.ndarray  # (len(family),) resultant scale, NaN where not searched / not admissible
    nominal_speed: float  # [m/s] speed of the nominal timing the s_res refer to
    best_overtake: int | None  # family index of the optimal feasible overtaking candidate
    front: int | None  # index (among present traffic) of the vehicle to overtake
    assessment: Any  # planners.behaviour.Assessment
    pass_lane: int = 0  # lane index the overtaking candidates pass in
    time_feasible: np.ndarray | None = None  # (len(family),) int8: 1/0 time scaling feasible or not, -1 not time-scaled
    profiles: dict[int, tuple[TimedTrajectory, bool]] = field(default_factory=dict)  # feasible ones: (plan, creep)

    @property
    def feasible(self) -> bool:
        """A collision-free overtaking candidate exists (the Behaviour Specialist's flag)."""
        return self.best_overtake is not None


def overtake_admissible(s_res: np.ndarray, nominal_speed: float | np.ndarray, front_speed: float | np.ndarray,
                        config: PlannerConfig, running_overtake: bool | np.ndarray = False) -> np.ndarray:
    """The overtaking rule on VO scales (III-D), shape of ``s_res`` ((N,) or (M, N) with (M,) speeds
    and running flags): ``s_res >= overtake_min_scale`` and ``s_res * v_nom >= v_front + gain``, gain
    ``min_passing_speed_gain`` to start a pass and ``running_passing_speed_gain`` to continue one
    (hysteresis); a NaN front speed means no vehicle to pass."""
    s = np.asarray(s_res, dtype=float)
    v_nom = np.asarray(nominal_speed, dtype=float)[..., None]
    v_front = np.asarray(front_speed, dtype=float)[..., None]
    running = np.asarray(running_overtake, dtype=bool)[..., None]
    gain = np.where(running, config.running_passing_speed_gain, config.min_passing_speed_gain)
    with np.errstate(invalid="ignore"):
        return (s >= config.overtake_min_scale) & (np.isnan(v_front) | (s * v_nom >= v_front + gain))


def _in_lane(pos: np.ndarray, y: float) -> np.ndarray:
    """(n,) the vehicles at ``pos`` (n, 2) whose centre lies in the lane around lateral ``y``."""
    return np.abs(pos[:, 1] - y) < LANE_WIDTH / 2


def _home_traffic(pos: np.ndarray, vel: np.ndarray, home_y: float) -> np.ndarray:
    """(n,) the same-direction vehicles in the home lane (centred at ``home_y``)."""
    return _in_lane(pos, home_y) & (vel[:, 0] >= 0.0)


def _nearest_ahead(pos: np.ndarray, mask: np.ndarray) -> int | None:
    """Index of the nearest vehicle ahead of the ego (x > 0) among ``mask`` (n,), or None."""
    ahead = mask & (pos[:, 0] > 0.0)
    return int(np.argmin(np.where(ahead, pos[:, 0], np.inf))) if ahead.any() else None


def ellipse_semi_axes(position_sigma: float, k_sigma: float) -> np.ndarray:
    """Semi-axes [m] of the ellipse enclosing the 10 m x 4 m Minkowski sum of two vehicles, inflated by k sigma (III-D)."""
    base = np.array([VEHICLE_LENGTH, VEHICLE_WIDTH]) * math.sqrt(2.0)
    return base + k_sigma * position_sigma


def candidate_scales(
    family: CandidateSet,
    traffic_position: np.ndarray,
    traffic_velocity: np.ndarray,
    semi_axes: np.ndarray,
    speed: float,
    config: PlannerConfig,
    preview_only: np.ndarray | None = None,
) -> np.ndarray:
    """s_res (N,) of every candidate against constant-velocity traffic (eqs. 2-5, section III-D).

    Samples the candidates at ``speed`` (nominal timing), predicts the traffic at the same
    times, scales both by the ellipse ``semi_axes`` (so R = 1), drops each vehicle's samples
    from its first nominal conflict on (see module docstring) and intersects the admissible
    scales over vehicles and samples. The lane-keeping candidate, and every candidate against
    the vehicles flagged in ``preview_only`` (n,), are judged on the samples of their first
    ``lane_keep_preview`` seconds only.
    """
    timing = family.nominal_timing(speed, config.vo_samples)
    if len(traffic_position) == 0:
        return np.ones(len(family))
    scale = 1.0 / semi_axes
    ego_p = timing.position * scale
    ego_v = timing.velocity * scale
    traffic = predict_constant_velocity(traffic_position, traffic_velocity, timing.t) * scale  # (N, n, K, 2)
    lo, hi = forbidden_intervals(ego_p, ego_v, traffic, traffic_velocity * scale, 1.0, config.vo.horizon)
    inside = np.hypot(*np.moveaxis(ego_p[:, None] - traffic, -1, 0)) < 1.0  # (N, n, K)
    later = np.cumsum(inside[..., 1:], axis=-1) > 0
    dropped = np.concatenate([np.zeros_like(inside[..., :1]), later], axis=-1)
    # Lane keeping is judged on its first lane_keep_preview seconds only: replanning revisits the
    # rest, and a slower car far ahead must not hold the ego at its speed from afar (it would
    # never come close enough for the Situation Assessment to detect it and overtake).
    preview = (family.kind == LANE_KEEP)[:, None, None]
    if preview_only is not None:
        preview = preview | np.asarray(preview_only, dtype=bool)[None, :, None]
    beyond = preview & (timing.t > config.lane_keep_preview)[:, None, :]
    dropped = dropped | beyond
    lo = np.where(dropped, np.inf, lo)
    hi = np.where(dropped, -np.inf, hi)
    return resultant_scale(lo, hi, config.vo.s_min, config.vo.s_max)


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


def inside_ellipse(dx: np.ndarray, dy: np.ndarray, semi_axes: np.ndarray) -> np.ndarray:
    """Whether the relative positions (``dx``, ``dy``) [m] (broadcast together) lie strictly inside
    the road-aligned ellipse with ``semi_axes`` [m]: the collision test of the planner's final
    trajectory check and of the Frenet baseline (its VO is the same test in scaled coordinates)."""
    return np.hypot(np.asarray(dx) / semi_axes[0], np.asarray(dy) / semi_axes[1]) < 1.0


def braking_trajectory(path_xy: np.ndarray, v0: float, a0: float, deceleration: float, v_end: float) -> TimedTrajectory:
    """SLOW-DOWN fallback: brake along ``path_xy`` (k, 2) at ``deceleration`` from ``v0`` to ``v_end`` (or standstill);
    with ``v_end > v0`` it is the start-up profile instead: accelerate at ``deceleration`` up to ``v_end``."""
    seg = np.hypot(*np.diff(path_xy, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    v_end = max(v_end, 0.0)
    if v_end > v0:
        v = np.sqrt(np.minimum(v0**2 + 2.0 * deceleration * s, v_end**2))
    else:
        v = np.sqrt(np.maximum(v0**2 - 2.0 * deceleration * s, v_end**2))
    stopped = v < 1e-3
    v_mid = 0.5 * (v[1:] + v[:-1])
    dt = np.where(v_mid > 1e-3, seg / np.maximum(v_mid, 1e-3), 0.1)
    t = np.concatenate([[0.0], np.cumsum(dt)])
    a = np.where(np.abs(v - v_end) > 1e-6, np.sign(v_end - v0) * deceleration, 0.0)
    heading = np.unwrap(np.arctan2(*np.diff(path_xy, axis=0).T[::-1]))
    heading = np.concatenate([heading, heading[-1:]])
    keep = ~stopped | (np.arange(len(v)) == np.argmax(stopped))
    return TimedTrajectory(t=t[keep], x=path_xy[keep, 0], y=path_xy[keep, 1], heading=heading[keep],
                           v=v[keep], a=a[keep], yaw_rate=np.zeros(int(keep.sum())))


class PaperPlanner:
    """The paper's planner (RCS + SVM-reduced Bezier primitives + VO + SCP time scaling) as a policy.

    ``PaperPlanner()`` plans for the default ``overtake-v0`` config; ``PaperPlanner(env)`` reads
    the road geometry, control frequency, action bounds and perception noise from the env's
    public ``config``. ``selector`` restricts the searched candidates (section III-B/C): by
    default (``"svm"``) the shipped SVM-RBF model (``model_path`` for another one), which searches
    the predicted class of m candidates and widens to the neighbouring classes, then all N, while
    nothing is feasible (each step counted in ``widenings``); any other
    :class:`planners.selector.SvmPrimitiveSelector` widens the same way; a plain callable
    (:data:`Selector`) restricts without widening; ``None`` searches every candidate
    (:class:`HeuristicPerturbationPlanner`). ``predict`` has the SB3 shape and never raises
    inside an episode.
    """

    time_scale_unneeded = False
    """Time-scale the admissible overtaking candidates even when this cycle's decision does not
    depend on them (:meth:`_overtake_wanted`), as :meth:`evaluate_candidates` does. A skipped
    cycle counts as "no feasible overtake"; the only decision that reads it then is the
    SYSTEM-STOP guard with an oncoming front vehicle closer than 2 m (the safe side)."""

    def __init__(self, env: Any = None, config: PlannerConfig | None = None, selector: Selector | str | None = "svm",
                 model_path: Any = None) -> None:
        from overtake_env.env import OvertakeEnv  # public config only; no simulator state is read

        env_config = OvertakeEnv.default_config() if env is None else dict(getattr(env, "unwrapped", env).config)
        obs_cfg = env_config["observation"]
        if str(obs_cfg.get("type", "")).lower() != "features":
            raise ValueError("PaperPlanner needs the default 'features' observation (config['observation']['type'])")
        if str(env_config["action"].get("type")).lower() not in ("continuous", "continuousaction") or env_config["action"].get("normalized", False):
            raise ValueError("PaperPlanner needs the physical continuous action (config['action'] = {'type': 'continuous'})")
        self.config = config or PlannerConfig()
        if not isinstance(self.config, PlannerConfig):
            raise TypeError(f"config must be a PlannerConfig, got {type(self.config).__name__}")
        self.lanes_count = int(env_config["lanes_count"])
        self.layout = FeatureLayout(n=obs_cfg.get("observed_vehicles", 6), max_distance=float(obs_cfg.get("max_distance", 150.0)),
                                    max_lateral=LANE_WIDTH * (self.lanes_count + 1))
        self.dt = 1.0 / float(env_config["policy_frequency"])
        self.semi_axes = ellipse_semi_axes(float(env_config["noise_position_std"]), self.config.vo.k_sigma)
        tracker = replace(self.config.tracker, control_period=self.dt,
                          acceleration_bounds=tuple(env_config["acceleration_range"]),
                          steering_bounds=tuple(env_config["steering_range"]))
        self.tracker_config = tracker
        self.selector = self._make_selector(selector, model_path)
        self._u_out = np.linspace(0.0, 1.0, self.config.trajectory_samples)
        self.broker = DecisionBroker()
        self.reset()

    def _make_selector(self, selector: Selector | str | None, model_path: Any) -> Selector | None:
        """The search restriction of III-B/C: ``"svm"`` loads the (shipped) model checked against this planner."""
        from planners.selector import SvmPrimitiveSelector  # selector.py builds on this module

        if isinstance(selector, str):
            if selector != "svm":
                raise ValueError(f"selector must be 'svm', a selector callable or None, got {selector!r}")
            try:
                selector = SvmPrimitiveSelector.load(model_path, primitives=self.config.primitives,
                                                     observed_vehicles=self.layout.n, max_distance=self.layout.max_distance)
            except ValueError as exc:
                raise ValueError(f"{exc} (selector=None searches all N candidates)") from exc
        elif model_path is not None:
            raise ValueError("model_path is only used with selector='svm'")
        if selector is not None and not callable(selector):
            raise TypeError(f"selector must be callable (features, family) -> indices, got {type(selector).__name__}")
        if isinstance(selector, SvmPrimitiveSelector) and (selector.layout.P, selector.layout.Q) != (
                self.config.primitives.P, self.config.primitives.Q):
            raise ValueError(f"selector layout P x Q = {selector.layout.P} x {selector.layout.Q} does not match the "
                             f"planner's {self.config.primitives.P} x {self.config.primitives.Q} (selector=None searches all)")
        return selector

    # ------------------------------------------------------------------ episode state
    def reset(self) -> None:
        """Forget the episode: automaton back to SYSTEM-RUN/FOLLOW-LANE, counters to zero.

        The time scaler is rebuilt too: OSQP keeps factorisation state between solves that
        moves results at ~1e-9, enough to flip a decision late in an episode, so an episode's
        actions must not depend on the episodes the planner drove before (tested).
        """
        self.scaler = TimeScaler(self.config.time_scaling, self.config.limits)
        self.broker.reset()
        self.plan: Plan | None = None
        self.plan_time = 0.0
        self.x = 0.0  # ego x in the frame of the current plan (dead-reckoned)
        self.prev: tuple[float, float, float] | None = None  # speed, heading, steering of the last step
        self.last_action = np.zeros(2)
        self.home_lane: int | None = None
        self.pass_lane: int | None = None
        self.front_passed = False  # the running overtake has passed its vehicle (latched until it ends)
        self.fallbacks = 0
        self.replans = 0
        self.widenings = 0
        self.creeps = 0
        self.time_scalings = 0  # SCP solves (eqs. 8-15) of the episode
        self.last_info: dict[str, Any] = {}

    # ------------------------------------------------------------------ SB3 interface
    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Action [acceleration, steering] for one observation (SB3 ``predict`` shape; batch of one is accepted)."""
        start = time.perf_counter()
        obs = np.asarray(observation, dtype=np.float64)
        batched = obs.ndim == 2
        if batched:
            if obs.shape[0] != 1:
                raise ValueError(f"PaperPlanner.predict takes one observation (or a batch of one), got shape {obs.shape}")
            obs = obs[0]
        if episode_start is not None and bool(np.asarray(episode_start).reshape(-1)[0]):
            self.reset()
        decoded = self.layout.decode(obs)
        action = self._step(decoded, obs)
        self.last_action = action
        self.last_info["planning_time"] = time.perf_counter() - start
        out = action.astype(np.float32)
        return (out[None] if batched else out), state

    # ------------------------------------------------------------------ one control step
    def _step(self, d: DecodedObservation, obs: np.ndarray) -> np.ndarray:
        self._dead_reckon(d)
        t_plan = self.plan_time
        replanned = False
        if self.plan is None or t_plan >= self.config.replan_period - 1e-9 or t_plan >= self.plan.trajectory.duration:
            self._replan(d, obs)
            replanned = True
        if self.broker.state is BrokerState.STOP:
            action = self._stop_action(d)
        else:
            action = track(self.plan.trajectory, self.plan_time, self.x, d.ego_lateral, d.ego_heading,
                           d.ego_speed, self.tracker_config)
        self.last_info.update({
            "state": str(self.broker.state),
            "replanned": replanned,
            "fallbacks": self.fallbacks,
            "replans": self.replans,
            "widenings": self.widenings,
            "creeps": self.creeps,
            "time_scalings": self.time_scalings,
            "plan_kind": None if self.plan is None else self.plan.kind,
        })
        return np.asarray(action, dtype=np.float64)

    def _dead_reckon(self, d: DecodedObservation) -> None:
        """Advance the ego x of the plan frame with the env's Euler step of the last action."""
        if self.prev is not None:
            speed, heading, steering = self.prev
            course, _ = bicycle_course_curvature(heading, steering)
            self.x += speed * math.cos(course) * self.dt
            self.plan_time += self.dt
        self.prev = (d.ego_speed, d.ego_heading, float(self.last_action[1]))

    def _ego_state(self, d: DecodedObservation) -> EgoState:
        course, curvature = bicycle_course_curvature(d.ego_heading, float(self.last_action[1]))
        return EgoState(x=0.0, y=d.ego_lateral, heading=course, speed=max(d.ego_speed, 0.1),
                        acceleration=float(self.last_action[0]), curvature=curvature)

    def _traffic(self, d: DecodedObservation) -> tuple[np.ndarray, np.ndarray]:
        present = d.present
        pos = d.rel_position[present] + np.array([0.0, d.ego_lateral])
        vel = np.stack([d.velocity[present], np.zeros(int(present.sum()))], axis=1)
        return pos, vel

    # ------------------------------------------------------------------ replanning (modular control)
    def _replan(self, d: DecodedObservation, obs: np.ndarray) -> None:
        self.replans += 1
        self.x, self.plan_time = 0.0, 0.0
        running_overtake = self.broker.state is BrokerState.RUN_OVERTAKE
        self.front_passed = self.front_passed and running_overtake
        if self.home_lane is None:  # the lane of the slow traffic; every manoeuvre returns to it
            self.home_lane = assess(d, LANE_WIDTH, self.lanes_count, self.config.assessment).ego_lane
        ev = self._evaluate_situation(d, obs, self.home_lane, running_overtake,
                                      self.pass_lane if running_overtake else None)
        pos, vel = self._traffic(d)
        home_y = LANE_WIDTH * self.home_lane
        feasible = ev.feasible and (running_overtake or not self._start_blocked(ev.pass_lane, pos, vel, d))
        event = self._broker_event(ev.assessment, feasible, running_overtake, pos, vel, home_y, d)
        state = self.broker.step(event)
        if state is BrokerState.RUN_OVERTAKE:
            self.pass_lane = ev.pass_lane  # the side is kept for the manoeuvre (unless too slow: _evaluate_sides)
        passed = self._passed(ev.front, pos)
        self.front_passed = state is BrokerState.RUN_OVERTAKE and passed
        family, s_res, searched, v_nom = ev.family, ev.s_res, ev.searched, ev.nominal_speed
        if state is BrokerState.RUN_OVERTAKE and not passed:
            overtaking = searched[family.kind[searched] == OVERTAKE]
            if ev.best_overtake is not None:
                choice = ev.best_overtake
            elif s_res[0] >= self.config.overtake_min_scale:  # nothing to pass with, but back in lane is free
                choice = 0
            else:  # nothing admissible at the overtaking threshold: the least bad overtaking candidate, or return
                choice = self._any(overtaking, s_res)
        else:  # (the return leg of a finished pass is lane keeping towards the home lane too)
            choice = 0  # lane keeping: FOLLOW-LANE (s ~ 1) or SLOW-DOWN (s < 1)
        if choice == 0 and state is BrokerState.RUN_SLOW_DOWN:  # follow the front vehicle at a distance
            s_res = s_res.copy()
            s_res[0] = min(s_res[0], self._follow_speed(ev.assessment, d) / v_nom)
        if choice == 0 and state is BrokerState.RUN_OVERTAKE and passed and not s_res[0] >= self.config.overtake_min_scale:
            hold = self._hold_lane(d, pos, vel, v_nom, float(np.nan_to_num(s_res[0], nan=0.0)))  # NaN: no admissible speed
            if hold is not None:
                family, s_res, searched = hold
        self.plan = self._time_scale(family, choice, s_res, searched, d, v_nom, state, pos, vel, ev.profiles)

    def _follow_speed(self, assessment: Any, d: DecodedObservation) -> float:
        """SLOW-DOWN's speed cap [m/s] (II-B 2), "follow the front vehicle"): the front vehicle's
        speed plus the gap error to ``s0 + follow_time_headway * v_front`` over ``follow_relaxation``.
        The VO alone would let the ego close in to its ellipse, too close to pull out and overtake
        later; this gap lies inside the Situation Assessment's detection distance (time headway
        3 s), so the front vehicle stays detected. Infinite without a same-direction front vehicle."""
        k = assessment.front_index
        if k is None or assessment.front_oncoming:
            return math.inf
        return self._gap_follow_speed(assessment.front_gap, float(d.velocity[k]))

    def _gap_follow_speed(self, gap: float, v_front: float) -> float:
        """Speed [m/s] that follows a vehicle at bumper gap ``gap`` [m]: ``v_front`` plus the gap error
        to ``s0 + follow_time_headway * v_front`` over ``follow_relaxation``, never negative."""
        v_front = max(v_front, 0.0)
        target = self.config.assessment.standstill_distance + self.config.follow_time_headway * v_front
        return max(v_front + (gap - target) / self.config.follow_relaxation, 0.0)

    def evaluate_candidates(self, observation: np.ndarray) -> CandidateEvaluation:
        """Modular control without side effects (III-A to III-D): the candidate family for this
        observation, the searched subset, s_res of each and the optimal overtaking candidate.
        The home lane is the ego's current lane; no automaton state is read or changed (the time
        scaling runs on a scratch solver and the episode counters are restored)."""
        obs = np.asarray(observation, dtype=np.float64)
        d = self.layout.decode(obs)
        lane = assess(d, LANE_WIDTH, self.lanes_count, self.config.assessment).ego_lane
        saved = self.scaler, self.time_scalings, self.widenings, dict(self.last_info), self.time_scale_unneeded
        self.scaler = TimeScaler(self.config.time_scaling, self.config.limits)
        self.time_scale_unneeded = True
        try:
            return self._evaluate_situation(d, obs, lane, running_overtake=False)
        finally:
            self.scaler, self.time_scalings, self.widenings, self.last_info, self.time_scale_unneeded = saved

    def _evaluate_situation(self, d: DecodedObservation, obs: np.ndarray, home_lane: int,
                            running_overtake: bool, pass_lane: int | None = None) -> CandidateEvaluation:
        """The search of one replan (III-B to III-E): the selector's subset, widened (a widening
        selector: neighbouring classes, then all N, each step counted) while nothing is feasible
        and the decision depends on it."""
        selector = self.selector
        if not hasattr(selector, "widen_to"):
            return self._evaluate_sides(d, obs, home_lane, running_overtake, pass_lane)
        selector.begin(acceleration=float(self.last_action[0]))
        ev = self._evaluate_sides(d, obs, home_lane, running_overtake, pass_lane)
        while (not ev.feasible and selector.level + 1 < selector.levels
               and self._widening_can_help(ev, d) and self._overtake_wanted(ev.front, ev.assessment, d, running_overtake)):
            selector.widen_to(selector.level + 1)
            self.widenings += 1
            ev = self._evaluate_sides(d, obs, home_lane, running_overtake, pass_lane)
        self.last_info["selector_label"] = selector.label
        self.last_info["selector_level"] = selector.level
        return ev

    def _widening_can_help(self, ev: CandidateEvaluation, d: DecodedObservation) -> bool:
        """False when there is no vehicle to pass, or it is not slower than the cruise speed: the
        planner then rejects every overtaking candidate or keeps its lane whatever the subset
        (:meth:`_pass_length`, :meth:`_replan`)."""
        if ev.front is None:
            return False
        v_front = float(np.asarray(d.velocity)[np.asarray(d.present)][ev.front])
        return self.config.desired_speed - v_front >= 0.5

    def _overtake_wanted(self, front: int | None, assessment: Any, d: DecodedObservation, running_overtake: bool) -> bool:
        """Whether this cycle's decision depends on overtake feasibility (Fig. 3): the Behaviour
        Specialist recommends OVERTAKE only with a same-direction front vehicle detected, and a
        running overtake needs a candidate until the overtaken vehicle ``front`` is passed.
        Otherwise the plan is lane keeping whatever the subset, so time-scaling overtaking
        candidates or widening the subset would be wasted work."""
        if self.broker.state is BrokerState.STOP:
            return False
        if running_overtake:
            return not self._passed(front, np.asarray(d.rel_position)[np.asarray(d.present)])
        return bool(assessment.front_detected and not assessment.front_oncoming)

    def _evaluate_sides(self, d: DecodedObservation, obs: np.ndarray, home_lane: int,
                        running_overtake: bool, pass_lane: int | None = None) -> CandidateEvaluation:
        """Evaluate the candidates towards ``pass_lane``, or each adjacent lane (left first) and, when
        neither holds a feasible pass, the lanes two over (a pass across a blocked adjacent lane on
        three or more lanes); keep the best side. A running pass keeps its side unless it is driven
        more than ``side_switch_gain`` below cruise speed and a lane on the same side of the home
        lane is feasible that much faster (a pass crawling behind a passing-lane car held the ego
        there for 27 s while the lane two over was free: dense 10014, SVM planner)."""
        if pass_lane is not None:
            ev = self._best_side(d, obs, home_lane, [pass_lane], running_overtake)
            gain = self.config.side_switch_gain
            if ev is None or not ev.feasible or self._pass_speed(ev) >= self.config.desired_speed - gain:
                return ev
            side = int(np.sign(pass_lane - home_lane))  # never across the home lane and the vehicle being passed
            others = [home_lane + side * k for k in (1, 2) if home_lane + side * k != pass_lane]
            alt = self._best_side(d, obs, home_lane, others, running_overtake)
            faster = alt is not None and alt.feasible and self._pass_speed(alt) >= self._pass_speed(ev) + gain
            return alt if faster else ev
        best = self._best_side(d, obs, home_lane, [home_lane - 1, home_lane + 1], running_overtake)
        if best is not None and not best.feasible and self._overtake_wanted(best.front, best.assessment, d, running_overtake):
            far = self._best_side(d, obs, home_lane, [home_lane - 2, home_lane + 2], running_overtake)
            if far is not None and far.feasible:
                best = far
        return best

    @staticmethod
    def _pass_speed(ev: CandidateEvaluation) -> float:
        """Speed [m/s] the best feasible overtaking candidate of ``ev`` is driven at (s_res x nominal speed)."""
        return float(ev.s_res[ev.best_overtake] * ev.nominal_speed) if ev.best_overtake is not None else 0.0

    def _best_side(self, d: DecodedObservation, obs: np.ndarray, home_lane: int, lanes: list[int],
                   running_overtake: bool) -> CandidateEvaluation | None:
        """The best evaluation over the passing ``lanes`` on the road (feasible first, then s_res closest to 1)."""
        best: CandidateEvaluation | None = None
        for lane in (lane for lane in lanes if 0 <= lane < self.lanes_count):
            ev = self._evaluate_side(d, obs, home_lane, lane, running_overtake)
            if best is None or (ev.feasible and not best.feasible) or (
                ev.feasible and best.feasible
                and abs(ev.s_res[ev.best_overtake] - 1.0) < abs(best.s_res[best.best_overtake] - 1.0)
            ):
                best = ev
        return best

    def _evaluate_side(self, d: DecodedObservation, obs: np.ndarray, home_lane: int, pass_lane: int,
                       running_overtake: bool) -> CandidateEvaluation:
        cfg = self.config
        assessment = assess(d, LANE_WIDTH, self.lanes_count, cfg.assessment)
        ego = self._ego_state(d)
        pos, vel = self._traffic(d)
        home_y = LANE_WIDTH * home_lane
        front = self._overtaken_vehicle(pos, vel, home_y, include_alongside=running_overtake)
        pass_offset = d.ego_lateral - LANE_WIDTH * pass_lane
        v_nom = cfg.desired_speed
        family, searched, s_res = self._evaluate(ego, obs, pos, vel, front, home_y, pass_lane, pass_offset, v_nom, running_overtake)
        overtaking = searched[family.kind[searched] == OVERTAKE]
        best = select_candidate(s_res[overtaking]) if len(overtaking) else None
        if best is not None and s_res[overtaking[best]] < cfg.overtake_min_scale:
            # Second pass at the speed the first pass could admit: the nominal timing (and the
            # passing-leg length) then matches the speed the overtake would really be driven at.
            first = (family, searched, s_res, v_nom)
            keep_speed = s_res[0] * v_nom  # lane keeping keeps its cruise-speed verdict
            v_nom = float(max(s_res[overtaking[best]] * v_nom, 0.5))
            family, searched, s_res = self._evaluate(ego, obs, pos, vel, front, home_y, pass_lane, pass_offset, v_nom, running_overtake)
            s_res[0] = keep_speed / v_nom
            if not np.isfinite(s_res[family.kind == OVERTAKE]).any():  # nothing at that speed: keep pass 1
                family, searched, s_res, v_nom = first
        overtaking = searched[family.kind[searched] == OVERTAKE]
        v_front = math.nan if front is None else float(vel[front, 0])
        admissible = overtaking[overtake_admissible(s_res[overtaking], v_nom, v_front, cfg, running_overtake)]
        ranking = admissible[preference_order(s_res[admissible])]
        if not (self.time_scale_unneeded or self._overtake_wanted(front, assessment, d, running_overtake)):
            ranking = ranking[:0]  # the decision does not depend on it: no SCP solve (time_feasible stays -1)
        time_feasible, profiles, best_overtake = self._time_scale_ranked(family, ranking, s_res, v_nom, d, pos, vel)
        return CandidateEvaluation(
            family=family, searched=searched, s_res=s_res, nominal_speed=v_nom, best_overtake=best_overtake,
            front=front, assessment=assessment, pass_lane=pass_lane, time_feasible=time_feasible, profiles=profiles,
        )

    def _time_scale_ranked(self, family: CandidateSet, ranking: np.ndarray, s_res: np.ndarray, v_nom: float,
                           d: DecodedObservation, pos: np.ndarray, vel: np.ndarray
                           ) -> tuple[np.ndarray, dict[int, tuple[TimedTrajectory, bool]], int | None]:
        """Time-scale the ranked admissible candidates (III-C, III-E): all of them with
        ``time_scale_all`` (the paper's search), else up to the first feasible one. Returns the
        per-candidate status (1 feasible, 0 not, -1 not time-scaled), the feasible profiles and the
        best-ranked feasible index (None if none)."""
        status = np.full(len(family), -1, dtype=np.int8)
        profiles: dict[int, tuple[TimedTrajectory, bool]] = {}
        best: int | None = None
        for j in ranking:
            profile = self._profile(family, int(j), float(s_res[j]) * v_nom, d, pos, vel)
            status[j] = profile is not None
            if profile is not None:
                profiles[int(j)] = profile
                best = int(j) if best is None else best
                if not self.config.time_scale_all:
                    break
        return status, profiles, best

    def _evaluate(self, ego: EgoState, obs: np.ndarray, pos: np.ndarray, vel: np.ndarray, front: int | None,
                  home_y: float, pass_lane: int, pass_offset: float, v_nom: float, running_overtake: bool
                  ) -> tuple[CandidateSet, np.ndarray, np.ndarray]:
        """Candidate family at nominal speed ``v_nom`` (III-A), the searched subset (III-B/C) and its s_res (III-D).

        Outside a running overtake lane keeping returns to the home lane promptly (an aborted
        pass must not leave the ego between lanes); during one it merges back gently (along a
        third of its length), so it drops behind a vehicle still alongside.
        """
        pass_length = self._pass_length(front, pos, vel, v_nom, pass_offset)
        family = candidate_family(ego, home_y, LANE_WIDTH * pass_lane, min(pass_length, 1000.0), self.config.primitives,
                                  prompt_return=not running_overtake)
        searched = self._searched(obs, family)
        s_res = np.full(len(family), np.nan)
        s_res[searched] = candidate_scales(family.subset(searched), pos, vel, self.semi_axes, v_nom, self.config,
                                           preview_only=self._beyond_platoon(front, pos, vel, home_y))
        if not math.isfinite(pass_length):  # the front vehicle is not slower: nothing to overtake
            s_res[family.kind == OVERTAKE] = np.nan
        return family, searched, s_res

    def _searched(self, obs: np.ndarray, family: CandidateSet) -> np.ndarray:
        """Family indices to evaluate: the selector's subset (plus lane keeping) or all."""
        everything = np.arange(len(family))
        if self.selector is None:
            return everything
        try:
            chosen = self.selector(self.layout.paper_features(obs), family)
        except Exception:  # a broken selector must not end the episode: search everything
            chosen = None
        if chosen is None:
            return everything
        chosen = np.unique(np.concatenate([[0], np.asarray(chosen, dtype=int)]))
        return chosen[(chosen >= 0) & (chosen < len(family))]

    @staticmethod
    def _any(indices: np.ndarray, s_res: np.ndarray) -> int:
        best = select_candidate(s_res[indices]) if len(indices) else None
        return int(indices[best]) if best is not None else 0

    def _overtaken_vehicle(self, pos: np.ndarray, vel: np.ndarray, home_y: float, include_alongside: bool) -> int | None:
        """Index of the vehicle to pass: the nearest same-direction vehicle in the home lane ahead
        (or alongside while overtaking), extended along the platoon it leads (:meth:`_platoon_end`).

        Once the running overtake has passed its vehicle (:attr:`front_passed`), the platoon starts
        at the nearest home-lane vehicle behind the ego instead, the one passed last (a lane keeps
        its order): the passed vehicle may drop more than 20 m behind before the ego is back, and
        the next vehicle ahead must not then become a new one to pass (dense 10048, 10098), while
        a platoon seen to extend (a closing return gap that came into view) still is passed on."""
        if len(pos) == 0:
            return None
        in_lane = _home_traffic(pos, vel, home_y)
        if include_alongside and self.front_passed:
            behind = in_lane & (pos[:, 0] < 0.0)
            return self._platoon_end(int(np.argmax(np.where(behind, pos[:, 0], -np.inf))), pos, vel, in_lane) if behind.any() else None
        lo = -(VEHICLE_LENGTH + 15.0) if include_alongside else 0.0
        ok = in_lane & (pos[:, 0] > lo)
        if not ok.any():
            return None
        return self._platoon_end(int(np.argmin(np.where(ok, pos[:, 0], np.inf))), pos, vel, in_lane)

    @staticmethod
    def _beyond_platoon(front: int | None, pos: np.ndarray, vel: np.ndarray, home_y: float) -> np.ndarray:
        """(n,) the same-direction home-lane vehicles ahead of the overtaken platoon's last vehicle
        ``front``. The pass returns into the gap before them (:meth:`_platoon_end` checked it
        holds the following distance), after which the ego follows them as lane keeping does: the
        VO judges them on the preview only, not on the nominal timing of the return leg driving
        into them at cruise speed (which held every pass behind a slow platoon at their speed)."""
        if front is None or len(pos) == 0:
            return np.zeros(len(pos), dtype=bool)
        return _home_traffic(pos, vel, home_y) & (pos[:, 0] > pos[front, 0])

    def _platoon_end(self, first: int, pos: np.ndarray, vel: np.ndarray, in_lane: np.ndarray) -> int:
        """The last vehicle of the home-lane platoon starting at ``first``: the ego may return to the
        home lane only into a gap it fits, ``pass_margin`` ahead of the vehicle just passed and
        the SLOW-DOWN follow distance (``s0 + follow_time_headway * v``) behind the next one; when
        that next one is slower the gap closes, and it must still hold that ``slot_horizon``
        seconds later (an infinite horizon: no closing gap is a return gap). A shorter gap is no
        place to return to (the ego would have to brake below the passed vehicle's speed and be
        run into from behind), so that next vehicle is passed too."""
        cfg = self.config.assessment
        last = first
        while True:
            nxt = in_lane & (pos[:, 0] > pos[last, 0])
            if not nxt.any():
                return last
            k = int(np.argmin(np.where(nxt, pos[:, 0], np.inf)))
            slot = VEHICLE_LENGTH + self.config.pass_margin + cfg.standstill_distance + self.config.follow_time_headway * max(vel[k, 0], 0.0)
            closing = max(vel[last, 0] - vel[k, 0], 0.0)
            shrink = closing * self.config.slot_horizon if closing > 0.0 else 0.0
            if pos[k, 0] - pos[last, 0] - VEHICLE_LENGTH - shrink >= slot + VEHICLE_LENGTH:
                return last
            last = k

    def _passed(self, front: int | None, pos: np.ndarray) -> bool:
        """Whether the running overtake has passed its vehicle ``front`` (the end of the overtaken
        platoon, :meth:`_overtaken_vehicle`): it is ``L + pass_margin`` behind, or there is none."""
        return front is None or float(pos[front, 0]) < -(VEHICLE_LENGTH + self.config.pass_margin)

    def _pass_length(self, front: int | None, pos: np.ndarray, vel: np.ndarray, v_nom: float, offset_to_pass_lane: float) -> float:
        """Length [m] of the passing leg so the ego is ``pass_margin`` ahead of the overtaken vehicle before returning.

        The ego covers the lane change out (at least its shortest length, none once it is in
        the passing lane) plus the passing leg while gaining ``x_front + L + margin`` on the
        overtaken vehicle at the relative speed ``v_nom - v_front``.
        """
        lc_min = self.config.primitives.lane_change_length_range[0]
        if front is None:
            return 10.0
        closing = v_nom - vel[front, 0]
        if closing < 0.5:
            return math.inf
        gain = pos[front, 0] + VEHICLE_LENGTH + self.config.pass_margin
        out_leg = lc_min * min(abs(offset_to_pass_lane) / LANE_WIDTH, 1.0)
        return float(max(v_nom * gain / closing - out_leg, 10.0))

    def _broker_event(self, assessment: Any, feasible: bool, running_overtake: bool, pos: np.ndarray,
                      vel: np.ndarray, home_y: float, d: DecodedObservation) -> Event | Recommendation:
        """The event for the Decision Broker this cycle (Fig. 3)."""
        if self.broker.state is BrokerState.STOP:
            return Event.RESUME if d.ego_speed < 0.5 and assessment.front_time_to_collision > self.config.emergency_ttc else Event.EMERGENCY
        if running_overtake:
            front = self._overtaken_vehicle(pos, vel, home_y, True)
            passed = self._passed(front, pos)
            if passed and abs(d.ego_lateral - home_y) < 0.5:
                return Event.OVERTAKE_COMPLETE
            if passed:
                return Event.OVERTAKE
            if not feasible:
                gap = math.inf if front is None else pos[front, 0] - VEHICLE_LENGTH
                closing = 0.0 if front is None else d.ego_speed - vel[front, 0]
                in_home_lane = abs(d.ego_lateral - home_y) < 1.0
                safe = abort_is_safe(gap, closing, max_deceleration=self.config.fallback_deceleration, min_gap=self.config.pass_margin)
                return abort_event(bool(in_home_lane or safe))
            return Event.OVERTAKE
        if assessment.front_time_to_collision < self.config.emergency_ttc and not feasible and assessment.front_gap < 2.0:
            return Event.EMERGENCY
        return recommend(assessment, feasible)

    # ------------------------------------------------------------------ time scaling (III-E)
    def _profile(self, family: CandidateSet, j: int, v_target: float, d: DecodedObservation,
                 pos: np.ndarray, vel: np.ndarray) -> tuple[TimedTrajectory, bool] | None:
        """Candidate ``j`` time-scaled to ``v_target`` (eqs. 8-15) from the ego's speed and
        acceleration, or the start-up creep profile near standstill (flag True): None when the SCP
        fails or the timed plan enters a traffic ellipse within ``plan_check_horizon``."""
        v0 = max(d.ego_speed, 0.1)
        a0 = float(np.clip(self.last_action[0], -self.config.limits.ax_max, self.config.limits.ax_max))
        check = PLAN_CHECK_SHRINK * self.semi_axes
        if not v_target > 0.05:  # also NaN: nothing to time-scale
            return None
        if v_target > v0 + 0.5 and d.ego_speed < self.config.creep_speed:
            # Start-up from low speed: near standstill udot = exp(Q(u)) cannot fit, and up to a few
            # m/s the large log-speed rise makes the SCP's smoothness tie-breaker outweigh eq. (11)
            # (a 1.4 -> 7.6 m/s start-up crept at 1.2-1.5 m/s for 4 s). A constant-acceleration
            # profile along the candidate instead, counted as a creep when executed.
            path_xy = family.subset([j]).derivatives(self._u_out, 0)[0][0]
            traj = braking_trajectory(path_xy, v0, a0, self.config.creep_acceleration, v_target)
            if not trajectory_collides(traj, pos, vel, check, self.config.plan_check_horizon):
                return traj, True
        path = [a[0] for a in family.subset([j]).derivatives(self.scaler.u_grid, 3)]
        self.time_scalings += 1
        result = self.scaler.solve(path, v0=v0, a0=a0, v_target=v_target)
        if not (result.success or result.feasible):
            return None
        out_path = [a[0] for a in family.subset([j]).derivatives(self._u_out, 2)]
        try:
            traj = result.trajectory(self._u_out, out_path)
        except ValueError:  # degenerate profile (e.g. udot underflow)
            return None
        if trajectory_collides(traj, pos, vel, check, self.config.plan_check_horizon):
            return None
        return traj, False

    def _time_scale(self, family: CandidateSet, choice: int, s_res: np.ndarray, searched: np.ndarray,
                    d: DecodedObservation, v_nom: float, state: BrokerState, pos: np.ndarray, vel: np.ndarray,
                    profiles: dict[int, tuple[TimedTrajectory, bool]] | None = None) -> Plan:
        """The executed plan: the chosen candidate's time-scaled profile (eqs. 8-15; reused from the
        search when it was time-scaled there), or the SLOW-DOWN braking fallback when it is infeasible."""
        s = float(s_res[choice])
        kind = "overtake" if family.kind[choice] == OVERTAKE else "lane-keep"
        v0 = max(d.ego_speed, 0.1)
        a0 = float(np.clip(self.last_action[0], -self.config.limits.ax_max, self.config.limits.ax_max))
        if state is BrokerState.RUN_FOLLOW_LANE and kind == "lane-keep" and not (s < 1.0):
            s = 1.0 if not math.isnan(s) else s
        profile = (profiles or {}).get(int(choice)) if kind == "overtake" else None
        if profile is None:
            profile = self._profile(family, int(choice), s * v_nom, d, pos, vel)
        if profile is not None:
            traj, creep = profile
            self.creeps += int(creep)
            return Plan(traj, int(choice), kind, s, s_res, searched, family)
        self.fallbacks += 1
        y_target = self._fallback_lane_y(d, pos)
        lanes = _in_lane(pos, d.ego_lateral) | _in_lane(pos, y_target)  # traffic in the lanes it drives through
        leader = _nearest_ahead(pos, lanes)
        v_end = 0.0 if math.isnan(s) else min(s * v_nom, v0)
        v_end = max(v_end, self._follower_speed(pos, vel, lanes, leader))
        decel = self._required_deceleration(d, pos, vel, leader)
        traj = braking_trajectory(self._fallback_path(d, y_target), v0, a0, decel, v_end)
        return Plan(traj, -1, "fallback", math.nan, s_res, searched, family)

    def _hold_lane(self, d: DecodedObservation, pos: np.ndarray, vel: np.ndarray, v_nom: float, s_return: float
                   ) -> tuple[CandidateSet, np.ndarray, np.ndarray] | None:
        """The return leg of a passed overtake, deferred. When the return to the home lane (s_res
        ``s_return``) is held below ``overtake_min_scale`` while it must cross a lane (a pass two
        lanes over) or a vehicle is alongside in the next lane towards home (:meth:`_fallback_lane_y`
        holds the ego's lane), lane keeping in the ego's own lane (:meth:`_prompt_lane_keeping`) is
        taken if its s_res (eqs. 2-5) beats the return's by 0.1: returned as a one-candidate
        family, its s_res and searched indices; else None. Matching the speed of a car in the lane
        to cross held the ego beside it until the time-out (dense 10067, 10098); driving on lets
        it pass that car and return behind it at a later replan. One lane from home with nobody
        alongside the return goes ahead (it follows the home-lane traffic as lane keeping does:
        holding there kept the ego out of its lane behind a slow car far ahead, dense 10033)."""
        lane = self._lane_here(d)
        here = LANE_WIDTH * lane
        crossing = abs(lane - self.home_lane) >= 2
        if lane == self.home_lane or not (crossing or self._fallback_lane_y(d, pos) == here):
            return None  # only across a lane or while a vehicle alongside blocks the next lane towards home
        hold = self._prompt_lane_keeping(d, here)
        s_hold = np.minimum(candidate_scales(hold, pos, vel, self.semi_axes, v_nom, self.config), 1.0)  # at most cruise
        return None if not s_hold[0] >= s_return + 0.1 else (hold, s_hold, np.zeros(1, dtype=int))

    def _lane_here(self, d: DecodedObservation) -> int:
        """Index of the lane the ego is in (nearest lane centre on the road)."""
        return int(np.clip(lane_index(d.ego_lateral, LANE_WIDTH), 0, self.lanes_count - 1))

    def _prompt_lane_keeping(self, d: DecodedObservation, y_target: float) -> CandidateSet:
        """A lane-keeping candidate (:func:`planners.primitives.lane_keeping_candidate`) that reaches the
        lane centre ``y_target`` within :func:`planners.primitives.prompt_return_reach`."""
        ego = self._ego_state(d)
        return lane_keeping_candidate(ego, y_target, 3.0 * prompt_return_reach(ego.speed, self.config.primitives))

    def _fallback_path(self, d: DecodedObservation, y_target: float) -> np.ndarray:
        """(k, 2) path of the SLOW-DOWN fallback: a prompt lane keeping (:meth:`_prompt_lane_keeping`)
        to the lane centre ``y_target`` (:meth:`_fallback_lane_y`), so the heading of an aborted
        lane change does not carry the ego on into the next lane (a gentle merge over 50+ m
        drifted into a car alongside there: dense 10095)."""
        return self._prompt_lane_keeping(d, y_target).derivatives(self._u_out, 0)[0][0]

    def _fallback_lane_y(self, d: DecodedObservation, pos: np.ndarray) -> float:
        """Lane centre [m] the fallback steers to: one lane from the ego's towards the home lane
        (it never crosses a lane it has not checked, e.g. after a pass two lanes over), or the
        centre of the ego's own lane while a vehicle is alongside (within ``L + pass_margin``) in
        that next lane (it brakes behind it first). Part-way into a lane with a vehicle alongside
        there, it goes back to the lane it overlaps too, unless a vehicle is alongside there as well
        (holding the nearest lane centre at y = 5.8 m finished an aborted lane change into a car
        alongside: dense 10095)."""
        here = self._lane_here(d)
        home = here if self.home_lane is None else self.home_lane
        target = here + int(np.sign(home - here))
        if target != here and self._alongside(pos, target).any():
            target = here
        offset = d.ego_lateral - LANE_WIDTH * here
        came_from = here + int(np.sign(offset))
        part_way = abs(offset) > 0.5 and 0 <= came_from < self.lanes_count
        if target == here and part_way and self._alongside(pos, here).any() and not self._alongside(pos, came_from).any():
            target = came_from
        return LANE_WIDTH * float(target)

    def _alongside(self, pos: np.ndarray, lane: int) -> np.ndarray:
        """(n,) the vehicles alongside the ego (within ``L + pass_margin``) in ``lane``."""
        return _in_lane(pos, LANE_WIDTH * lane) & (np.abs(pos[:, 0]) < VEHICLE_LENGTH + self.config.pass_margin)

    def _start_blocked(self, pass_lane: int | None, pos: np.ndarray, vel: np.ndarray, d: DecodedObservation) -> bool:
        """Whether an overtake towards ``pass_lane`` must not start yet although a candidate is
        feasible: a vehicle is alongside (:meth:`_alongside`) in a lane the ego would enter (up to
        and including the passing lane) and the ego is not ``min_passing_speed_gain`` faster than
        it. Such a start is feasible only along a profile that out-accelerates that car before
        the path crosses its lane; a replan 0.3 s later (the ego slower than planned) finds it
        infeasible and aborts, and the alternation drifted the ego towards that car (dense 10029,
        10032, 10075: time-outs beside a car in the passing lane; 10095: the abort's fallback braked
        in front of it)."""
        if pass_lane is None:
            return False
        here = self._lane_here(d)
        step = int(np.sign(pass_lane - here))
        entered = range(here + step, pass_lane + step, step) if step else ()
        not_slower = vel[:, 0] > d.ego_speed - self.config.min_passing_speed_gain
        return any(bool((self._alongside(pos, lane) & not_slower).any()) for lane in entered)

    def _follower_speed(self, pos: np.ndarray, vel: np.ndarray, lanes: np.ndarray, leader: int | None) -> float:
        """Least speed of the fallback: that of a vehicle close behind in the lanes it drives
        through (``lanes``, (n,)) (constant-velocity traffic cannot brake, so a slower ego is run
        into from behind).

        Below that speed the fallback speeds up to it, but never faster than the nearest
        vehicle ahead in those lanes (``leader``) allows (its speed, or more while the gap to it is longer
        than the follow distance, :meth:`_gap_follow_speed`): a squeeze between the two is not
        resolved by ramming the front one, and a leader far ahead does not make the ego brake in
        front of the faster car behind (dense 20080: run into from behind, the leader 45 m ahead).
        """
        behind = lanes & (pos[:, 0] < 0.0) & (pos[:, 0] > -30.0)
        if not behind.any():
            return 0.0
        v_min = float(vel[behind, 0].max())
        if leader is not None:
            v_leader = float(vel[leader, 0])
            room = self._gap_follow_speed(float(pos[leader, 0]) - VEHICLE_LENGTH, v_leader) if v_leader >= 0.0 else 0.0
            v_min = min(v_min, max(v_leader, room, 0.0))  # an oncoming leader allows nothing
        return float(v_min)

    def _required_deceleration(self, d: DecodedObservation, pos: np.ndarray, vel: np.ndarray, leader: int | None) -> float:
        """Braking [m/s^2] for the fallback: the configured rate, or what stops the closing on the vehicle ahead in time.

        The vehicle ahead (``leader``) is the nearest one in the ego's lane or in the lane the fallback path
        steers to (:meth:`_fallback_lane_y`): after an aborted overtake (e.g. oncoming traffic, section II-B 3)
        the ego must drop back behind the overtaken vehicle before its path re-enters that lane.
        """
        decel = self.config.fallback_deceleration
        if leader is not None:
            closing = d.ego_speed - vel[leader, 0]
            room = pos[leader, 0] - self.semi_axes[0] - 1.0
            if closing > 0.0:
                decel = max(decel, closing**2 / (2.0 * max(room, 0.5)))
        return float(min(decel, -self.tracker_config.acceleration_bounds[0]))

    def _stop_action(self, d: DecodedObservation) -> np.ndarray:
        """SYSTEM-STOP: brake hard to standstill, steering to the fallback's lane (:meth:`_fallback_lane_y`)."""
        lo, hi = self.tracker_config.acceleration_bounds
        steer_lo, steer_hi = self.tracker_config.steering_bounds
        y_err = d.ego_lateral - self._fallback_lane_y(d, self._traffic(d)[0])  # never across an unchecked lane
        steer = float(np.clip(-0.1 * y_err - 1.0 * d.ego_heading, steer_lo, steer_hi))
        return np.array([lo if d.ego_speed > 0.0 else 0.0, steer])


class HeuristicPerturbationPlanner(PaperPlanner):
    """The heuristic-perturbation baseline of Table I: the same planner searching all N candidates."""

    def __init__(self, env: Any = None, config: PlannerConfig | None = None) -> None:
        super().__init__(env, config=config, selector=None)
