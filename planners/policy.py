"""The paper's planner as a scripted policy (Fig. 2 and Fig. 6): an SB3 ``predict`` adapter
around the RCS behaviour layer and the modular control's stages, on the env's observation only.

One control step (``predict``)::

    obs -> Scene (planners.scene) -> SituationAssessment -> BehaviourSpecialist -> DecisionBroker (Fig. 3)
        every ``replan_period``, the stages of the modular control:
          1 candidates     quintic Bezier candidates (III-A, eq. 1)           planners.primitives
          2 selection      SVM-RBF class of m candidates + widening tiers      planners.selector
          3 screening      velocity obstacle s_res (III-D, eqs. 2-5)           planners.screening
          4 time scaling   udot = exp(Q(u)) by SCP on OSQP (III-E, eqs. 6-15)  planners.time_scaling
          5 verification   the timed plan vs every predicted vehicle           planners.verification
          6 fallback       SLOW-DOWN braking / creep / SYSTEM-STOP             planners.fallback
          rules            the situation rules, each switchable                planners.rules
        every step: tracker -> [acceleration, steering]                        planners.tracker

Stages 1-4 run as one search over passing sides and widening tiers (:mod:`planners.search`).

Frames. Each replan works in a local road frame whose x origin is the ego position at that
replan (the observation gives only relative traffic positions); between replans the ego's x in
that frame is dead-reckoned with the env's own Euler step (speed and direction of travel of the
previous step), y and heading come from the observation.

Fallbacks never raise inside an episode: no admissible ``s`` or an infeasible time-scaling QP
gives a SLOW-DOWN braking profile along the lane (counted in ``fallbacks``); an imminent
collision with nothing admissible triggers SYSTEM-STOP (brake to standstill).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from overtake_env.features import DecodedObservation, FeatureLayout
from planners.behaviour import (
    Assessment,
    BrokerState,
    DecisionBroker,
    Event,
    Finding,
    Recommendation,
    abort_event,
    abort_is_safe,
    assess,
    recommend,
)
from planners.config import PlannerConfig, RulesConfig
from planners.fallback import braking_conflict, follow_speed, gap_follow_speed, slow_down_profile, stop_action
from planners.geometry import LANE_WIDTH, VEHICLE_LENGTH, ellipse_semi_axes, single_observation
from planners.perception import LateralFilter, position_estimate_std
from planners.primitives import OVERTAKE, CandidateSet, bicycle_course_curvature, prompt_lane_keeping
from planners.rules import (
    drop_back_speed,
    escape_lane,
    fallback_target,
    follower_speed,
    held_behind,
    hold_lane,
    start_blocked,
)
from planners.scene import Scene
from planners.search import CandidateEvaluation, SearchContext, evaluate_situation, overtaken_vehicle
from planners.selector import load_selector
from planners.time_scaling import stitched_start
from planners.timing import CandidateTiming
from planners.tracker import track
from planners.trajectory import EgoState, TimedTrajectory
from planners.velocity_obstacle import select_candidate

__all__ = ["CandidateEvaluation", "HeuristicPerturbationPlanner", "PaperPlanner", "Plan", "PlannerConfig"]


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
    emergency: bool = False  # a fallback braking beyond comfort (counted per step in emergency_steps)


class PaperPlanner:
    """The paper's planner (RCS + SVM-reduced Bezier primitives + VO + SCP time scaling) as a policy.

    ``PaperPlanner()`` plans for the default ``overtake-v0`` config; ``PaperPlanner(env)`` reads
    the road geometry, control frequency, action bounds and perception noise from the env's
    public ``config``. ``selector`` restricts the searched candidates (section III-B/C): by
    default (``"svm"``) the shipped SVM-RBF model (``model_path`` for another ``.npz``), which
    searches the predicted class of m candidates and widens to the neighbouring classes, then all
    N, while nothing is feasible (each step counted in ``widenings``); a plain callable
    ``(features, family) -> indices`` restricts without widening; ``None`` searches every
    candidate (:class:`HeuristicPerturbationPlanner`). ``rules`` overrides ``config.rules``: a
    preset (``"paper"``: the paper's method alone, ``"all"``), a dict of switches or a
    :class:`planners.config.RulesConfig`. ``predict`` has the SB3 shape and never raises inside
    an episode.
    """

    def __init__(self, env: Any = None, config: PlannerConfig | None = None, selector: Any = "svm",
                 model_path: Any = None, rules: str | Mapping[str, bool] | RulesConfig | None = None) -> None:
        from overtake_env.env import OvertakeEnv  # public config only; no simulator state is read

        env_config = OvertakeEnv.default_config() if env is None else dict(getattr(env, "unwrapped", env).config)
        obs_cfg = env_config["observation"]
        if str(obs_cfg.get("type", "")).lower() != "features":
            raise ValueError("PaperPlanner needs the default 'features' observation (config['observation']['type'])")
        action = env_config["action"]
        if str(action.get("type")).lower() not in ("continuous", "continuousaction") or action.get("normalized", False):
            raise ValueError(
                "PaperPlanner needs the physical continuous action (config['action'] = {'type': 'continuous'})"
            )
        config = PlannerConfig() if config is None else config
        if not isinstance(config, PlannerConfig):
            raise TypeError(f"config must be a PlannerConfig, got {type(config).__name__}")
        self.config = config if rules is None else config.with_rules(rules)
        self.lanes_count = int(env_config["lanes_count"])
        self.layout = FeatureLayout(
            n=obs_cfg.get("observed_vehicles", 6),
            max_distance=float(obs_cfg.get("max_distance", 150.0)),
            max_lateral=LANE_WIDTH * (self.lanes_count + 1),
        )
        self.dt = 1.0 / float(env_config["policy_frequency"])
        self.position_sigma = float(env_config["noise_position_std"])  # [m] of one observation
        # [m] std of the traffic positions the planner uses (x, y): the observation's, or the tracks' estimates'
        # (perception.filtered_positions); the collision geometry is inflated by k_sigma x it
        estimate_sigma = position_estimate_std(self.config.perception, self.dt, self.position_sigma,
                                               float(env_config["noise_velocity_std"]))
        self.footprint_sigma = float(np.max(estimate_sigma))  # isotropic: the oriented footprints' inflation
        self.semi_axes = ellipse_semi_axes(estimate_sigma, self.config.vo.k_sigma)
        self._observed_semi_axes = ellipse_semi_axes(self.position_sigma, self.config.vo.k_sigma)  # no tracks
        self.tracker_config = replace(
            self.config.tracker,
            control_period=self.dt,
            acceleration_bounds=tuple(env_config["acceleration_range"]),
            steering_bounds=tuple(env_config["steering_range"]),
        )
        self.selector = load_selector(
            selector, model_path, self.config.primitives, self.layout.n, self.layout.max_distance
        )
        self.broker = DecisionBroker()
        self.reset()

    # ------------------------------------------------------------------ episode state
    def reset(self) -> None:
        """Forget the episode: automaton back to SYSTEM-RUN/FOLLOW-LANE, counters to zero.

        The time scaler is rebuilt too: OSQP keeps factorisation state between solves that
        moves results at ~1e-9, enough to flip a decision late in an episode, so an episode's
        actions must not depend on the episodes the planner drove before (tested).
        """
        self.timing = CandidateTiming(self.config, self.semi_axes, self.position_sigma, self.dt, self.footprint_sigma)
        perception = self.config.perception
        self.lateral_filter = LateralFilter(perception, self.dt) if perception.lateral_filter else None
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
        self.stitched = 0  # replans started from the previous plan's state
        self.emergency_steps = 0  # steps braking beyond comfort: an emergency fallback or SYSTEM-STOP
        self.start: EgoState | None = None  # the last replan's start state (its frame)
        self.start_jerk: float | None = None
        self.last_info: dict[str, Any] = {}
        self.last_search: tuple[SearchContext, CandidateEvaluation] | None = None  # the last replan's search

    @property
    def time_scalings(self) -> int:
        """SCP solves (eqs. 8-15) of the episode."""
        return self.timing.solves

    # ------------------------------------------------------------------ SB3 interface
    def predict(
        self, observation: np.ndarray, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[np.ndarray, Any]:
        """Action [acceleration, steering] for one observation (SB3 ``predict`` shape; batch of one is accepted)."""
        start = time.perf_counter()
        obs, batched = single_observation(observation, self.layout.size, type(self).__name__)
        if episode_start is not None and bool(np.asarray(episode_start).reshape(-1)[0]):
            self.reset()
        action = self._step(self.layout.decode(obs), obs)
        self.last_action = action
        self.last_info["planning_time"] = time.perf_counter() - start
        out = action.astype(np.float32)
        return (out[None] if batched else out), state

    # ------------------------------------------------------------------ one control step
    def _step(self, d: DecodedObservation, obs: np.ndarray) -> np.ndarray:
        advance = self._dead_reckon(d)
        lateral = None if self.lateral_filter is None else self.lateral_filter.update(d, advance)  # Scene.lateral
        replanned = False
        if (
            self.plan is None
            or self.plan_time >= self.config.replan_period - 1e-9
            or self.plan_time >= self.plan.trajectory.duration
        ):
            self._replan(self._scene(d, obs, lateral))
            replanned = True
        if self.broker.state is BrokerState.STOP:
            scene = self._scene(d, obs, lateral)
            action = stop_action(scene, fallback_target(scene, self.home_lane, self.config), self.tracker_config)
            self.emergency_steps += int(scene.ego_speed > 0.0)
        else:
            self.emergency_steps += int(self.plan.emergency)
            action = track(
                self.plan.trajectory,
                self.plan_time,
                self.x,
                d.ego_lateral,
                d.ego_heading,
                d.ego_speed,
                self.tracker_config,
            )
        self.last_info.update(
            {
                "state": str(self.broker.state),
                "replanned": replanned,
                "fallbacks": self.fallbacks,
                "replans": self.replans,
                "widenings": self.widenings,
                "creeps": self.creeps,
                "stitched": self.stitched,
                "emergency_steps": self.emergency_steps,
                "time_scalings": self.time_scalings,
                "kept_plans": self.timing.kept,
                "budget_exhausted": self.timing.budget_exhausted,
                "plan_kind": None if self.plan is None else self.plan.kind,
            }
        )
        return np.asarray(action, dtype=np.float64)

    def _scene(self, d: DecodedObservation, obs: np.ndarray, lateral: np.ndarray | None = None) -> Scene:
        estimated = None
        if lateral is not None and self.config.perception.filtered_positions:
            estimated = self.lateral_filter.position
        return Scene.from_observation(d, self.lanes_count, self.layout.paper_features(obs), lateral, estimated)

    def _dead_reckon(self, d: DecodedObservation) -> float:
        """Advance the ego x of the plan frame with the env's Euler step of the last action; returns it [m]."""
        advance = 0.0
        if self.prev is not None:
            speed, heading, steering = self.prev
            course, _ = bicycle_course_curvature(heading, steering)
            advance = speed * math.cos(course) * self.dt
            self.x += advance
            self.plan_time += self.dt
        self.prev = (d.ego_speed, d.ego_heading, float(self.last_action[1]))
        return advance

    def _ego_state(self, scene: Scene) -> EgoState:
        """The measured ego state in the frame of a replan at this step (x = 0)."""
        course, curvature = bicycle_course_curvature(scene.ego_heading, float(self.last_action[1]))
        return EgoState(
            x=0.0,
            y=scene.ego_lateral,
            heading=course,
            speed=max(scene.ego_speed, 0.1),
            acceleration=float(self.last_action[0]),
            curvature=curvature,
        )

    def _start_state(self, scene: Scene, t_old: float, x_old: float) -> tuple[EgoState, float | None]:
        """Where a replan at this step starts (eq. 13 and its start-jerk extension): the previous
        plan's state at its time ``t_old`` when the ego tracks it within the stitching tolerances
        (position, speed, course)
        (:func:`planners.time_scaling.stitched_start`; ``x_old`` = the dead-reckoned ego x in that
        plan's frame), else the measured state with a free start jerk; in the new frame (x = 0 at the ego)."""
        ext, measured = self.config.extensions, self._ego_state(scene)
        if not ext.stitching or self.plan is None or self.broker.state is BrokerState.STOP:
            return measured, None
        start, jerk = stitched_start(self.plan.trajectory, t_old, replace(measured, x=x_old),
                                     ext.stitching_position_tolerance, ext.stitching_speed_tolerance)
        if jerk is None or abs(start.heading - measured.heading) > ext.stitching_heading_tolerance:
            return measured, None
        self.stitched += 1
        return replace(start, x=start.x - x_old, speed=max(start.speed, 0.1)), jerk

    def _context(
        self,
        scene: Scene,
        assessment: Assessment,
        home_lane: int,
        running_overtake: bool,
        timing: CandidateTiming,
        time_scale_unneeded: bool = False,
        start: EgoState | None = None,
        start_jerk: float | None = None,
        semi_axes: np.ndarray | None = None,
    ) -> SearchContext:
        return SearchContext(
            scene=scene,
            assessment=assessment,
            ego=self._ego_state(scene) if start is None else start,
            start_jerk=start_jerk,
            config=self.config,
            semi_axes=self.semi_axes if semi_axes is None else semi_axes,
            home_lane=home_lane,
            timing=timing,
            selector=self.selector,
            last_acceleration=float(self.last_action[0]),
            running_overtake=running_overtake,
            front_passed=self.front_passed,
            stopped=self.broker.state is BrokerState.STOP,
            time_scale_unneeded=time_scale_unneeded,
        )

    def _assess(self, scene: Scene) -> Assessment:
        """The Situation Assessment (II-B 1) of ``scene``, with rule held_behind where it is on."""
        cfg = self.config
        assessment = assess(scene.decoded, LANE_WIDTH, self.lanes_count, cfg.assessment)
        if cfg.rules.held_behind and held_behind(scene, assessment, cfg):
            findings = (assessment.findings - {Finding.CLEAR_VIEW}) | {Finding.FRONT_VEHICLE_DETECTED}
            # the distance it was detected within, so front_gap < following_distance holds as in assess
            follow = cfg.assessment.following_distance(cfg.desired_speed)
            assessment = replace(assessment, findings=findings, following_distance=follow)
        return assessment

    # ------------------------------------------------------------------ replanning (modular control)
    def _replan(self, scene: Scene) -> None:
        """One replan: the paper's pipeline (Fig. 2, Fig. 6) as numbered stages."""
        cfg = self.config
        self.replans += 1
        self.start, self.start_jerk = self._start_state(scene, self.plan_time, self.x)
        self.timing.new_replan(self.plan.trajectory if self.start_jerk is not None else None, self.plan_time, self.x)
        self.x, self.plan_time = 0.0, 0.0
        running = self.broker.state is BrokerState.RUN_OVERTAKE
        self.front_passed = self.front_passed and running
        # 0. Situation assessment (II-B 1); the home lane is the lane of the slow traffic, every manoeuvre returns to it
        assessment = self._assess(scene)
        if self.home_lane is None:
            self.home_lane = assessment.ego_lane
        # 1.-4. Candidates, selection with widening, VO screening, time scaling of the ranked admissible ones
        ctx = self._context(scene, assessment, self.home_lane, running, self.timing, start=self.start,
                            start_jerk=self.start_jerk)
        ev = self._search(ctx, self.pass_lane if running else None)
        self.last_search = (ctx, ev)
        self._record_selection(ctx)
        # Behaviour Specialist and Decision Broker (II-B 2, Fig. 3); rule start_blocked may hold a start
        blocked = cfg.rules.start_blocked and not running and start_blocked(scene, ev.pass_lane, cfg)
        state = self.broker.step(self._broker_event(ctx, ev.feasible and not blocked))
        if state is BrokerState.RUN_OVERTAKE:
            self.pass_lane = ev.pass_lane  # the side is kept for the manoeuvre (unless rule side_switch moves it)
        passed = scene.passed(ev.front, cfg.extensions.pass_margin)
        self.front_passed = state is BrokerState.RUN_OVERTAKE and passed
        # Choice of the candidate for the broker's state (lane keeping: FOLLOW-LANE, SLOW-DOWN, the return leg)
        family, s_res, searched, choice = self._choose(ev, state, passed, scene)
        # 4.-6. Time scaling and verification of the choice, else the SLOW-DOWN fallback
        self.plan = self._execute(family, choice, s_res, searched, scene, ev.nominal_speed, state, ev.profiles)

    def _search(self, ctx: SearchContext, pass_lane: int | None) -> CandidateEvaluation:
        """Stages 1-4 of this replan (:func:`planners.search.evaluate_situation`; a hook for timing it)."""
        return evaluate_situation(ctx, pass_lane)

    def _record_selection(self, ctx: SearchContext) -> None:
        self.widenings += ctx.widenings
        if ctx.levels:
            self.last_info["selector_label"] = ctx.label
            self.last_info["selector_level"] = ctx.level

    def _choose(
        self, ev: CandidateEvaluation, state: BrokerState, passed: bool, scene: Scene
    ) -> tuple[CandidateSet, np.ndarray, np.ndarray, int]:
        """The candidate to execute in ``state`` (family, its s_res, searched indices, index)."""
        cfg = self.config
        family, s_res, searched, v_nom = ev.family, ev.s_res, ev.searched, ev.nominal_speed
        overtaking_now = state is BrokerState.RUN_OVERTAKE
        choice = 0  # lane keeping: FOLLOW-LANE (s ~ 1), SLOW-DOWN (s < 1), the return leg of a finished pass
        if overtaking_now and not passed:
            overtaking = searched[family.kind[searched] == OVERTAKE]
            if ev.best_overtake is not None:
                choice = ev.best_overtake
            elif not s_res[0] >= cfg.overtake_min_scale:  # nothing admissible: the least bad overtaking candidate
                best = select_candidate(s_res[overtaking]) if len(overtaking) else None
                choice = int(overtaking[best]) if best is not None else 0
        if choice == 0 and overtaking_now and not passed and cfg.rules.drop_back:  # an aborted pass drops back
            s_res = s_res.copy()
            s_res[0] = min(s_res[0], drop_back_speed(scene, ev.front, cfg) / v_nom)
        if choice == 0 and state is BrokerState.RUN_SLOW_DOWN:  # follow the front vehicle at a distance
            s_res = s_res.copy()
            a = ev.assessment
            s_res[0] = min(
                s_res[0],
                follow_speed(a.front_index, a.front_oncoming, a.front_gap, scene.decoded.velocity, cfg) / v_nom,
            )
        if choice == 0 and overtaking_now and passed and not s_res[0] >= cfg.overtake_min_scale and cfg.rules.hold_lane:
            s_return = float(np.nan_to_num(s_res[0], nan=0.0))  # NaN: no admissible speed
            hold = hold_lane(scene, self.home_lane, self.start, s_return, v_nom, self.semi_axes, cfg)
            if hold is not None:
                family, s_res, searched = hold
        return family, s_res, searched, choice

    def _broker_event(self, ctx: SearchContext, feasible: bool) -> Event | Recommendation:
        """The event for the Decision Broker this cycle (Fig. 3)."""
        ext, scene, assessment = self.config.extensions, ctx.scene, ctx.assessment
        if self.broker.state is BrokerState.STOP:
            resume = scene.ego_speed < 0.5 and assessment.front_time_to_collision > ext.emergency_ttc
            return Event.RESUME if resume else Event.EMERGENCY
        if ctx.running_overtake:
            home_y = LANE_WIDTH * self.home_lane
            front = overtaken_vehicle(ctx, home_y, True)
            passed = scene.passed(front, ext.pass_margin)
            if passed and abs(scene.ego_lateral - home_y) < 0.5:
                return Event.OVERTAKE_COMPLETE
            if passed or feasible:
                return Event.OVERTAKE
            gap = math.inf if front is None else scene.position[front, 0] - VEHICLE_LENGTH
            closing = 0.0 if front is None else scene.ego_speed - scene.velocity[front, 0]
            in_home_lane = abs(scene.ego_lateral - home_y) < 1.0
            safe = abort_is_safe(gap, closing, max_deceleration=ext.fallback_deceleration, min_gap=ext.pass_margin)
            return abort_event(bool(in_home_lane or safe))
        if assessment.front_time_to_collision < ext.emergency_ttc and not feasible and assessment.front_gap < 2.0:
            return Event.EMERGENCY
        return recommend(assessment, feasible)

    # ------------------------------------------------------------------ stages 4-6 for the choice
    def _execute(
        self,
        family: CandidateSet,
        choice: int,
        s_res: np.ndarray,
        searched: np.ndarray,
        scene: Scene,
        v_nom: float,
        state: BrokerState,
        profiles: dict,
    ) -> Plan:
        """The executed plan: the chosen candidate's time-scaled profile (eqs. 8-15; reused from the
        search when it was time-scaled there), or the SLOW-DOWN braking fallback when it is infeasible."""
        s = float(s_res[choice])
        kind = "overtake" if family.kind[choice] == OVERTAKE else "lane-keep"
        cruise = self.config.desired_speed / v_nom  # v_nom is below the cruise speed after a second screening pass
        if state is BrokerState.RUN_FOLLOW_LANE and kind == "lane-keep" and s > cruise:  # NaN stays NaN
            s = cruise
        profile = profiles.get(int(choice)) if kind == "overtake" else None
        if profile is None:
            profile = self.timing.profile(family, int(choice), s * v_nom, scene, self.start, self.start_jerk)
        if profile is not None:
            traj, creep = profile
            self.creeps += int(creep)
            return Plan(traj, int(choice), kind, s, s_res, searched, family)
        self.fallbacks += 1
        traj, emergency = self._slow_down(scene, s, v_nom)
        return Plan(traj, -1, "fallback", math.nan, s_res, searched, family, emergency)

    def _slow_down(self, scene: Scene, s: float, v_nom: float) -> tuple[TimedTrajectory, bool]:
        """6. The SLOW-DOWN fallback: brake along a prompt lane keeping to the fallback lane, to the
        admissible speed but not below rule ``follower_speed``'s, at the rate the leader needs
        (:func:`planners.fallback.slow_down_profile`: comfortable, or an emergency brake, flagged True).
        Rule ``escape_lane``: instead of an emergency brake there, a brake into a free adjacent lane,
        to the speed that follows that lane's leader (no braking without one), when it meets no car
        ahead: comfortable where that lane allows, else an emergency brake too, flagged as one."""
        cfg = self.config
        v0 = max(self.start.speed, 0.1)
        y_target = fallback_target(scene, self.home_lane, cfg)
        lanes = scene.in_lane(scene.ego_lateral) | scene.in_lane(y_target)  # traffic in the lanes it drives through
        v_end = 0.0 if math.isnan(s) else min(s * v_nom, v0)
        traj, emergency = self._brake_towards(scene, y_target, lanes, v_end)
        if emergency and cfg.rules.escape_lane:
            for y_escape in escape_lane(scene, y_target, cfg):
                # braking for the escape lane's own traffic, checked against every car ahead
                there = scene.in_lane(y_escape)
                leader = scene.nearest_ahead(there)
                follow = math.inf if leader is None else gap_follow_speed(
                    float(scene.position[leader, 0]) - VEHICLE_LENGTH, float(scene.velocity[leader, 0]), cfg)
                escape, escape_emergency = self._brake_towards(scene, y_escape, there, min(follow, v0))
                if not math.isfinite(braking_conflict(escape, scene, self.footprint_sigma, cfg)):
                    return escape, escape_emergency
        return traj, emergency

    def _brake_towards(self, scene: Scene, y_target: float, lanes: np.ndarray,
                       v_end: float) -> tuple[TimedTrajectory, bool]:
        """The SLOW-DOWN braking profile along a prompt lane keeping to the lane centred at ``y_target``,
        to ``v_end`` but not below rule ``follower_speed``'s, for the nearest vehicle ahead among ``lanes`` (n,)."""
        cfg = self.config
        v0 = max(self.start.speed, 0.1)
        a0 = float(self.start.acceleration)
        leader = scene.nearest_ahead(lanes)
        if cfg.rules.follower_speed:
            v_end = max(v_end, follower_speed(scene, lanes, leader, cfg))
        path = prompt_lane_keeping(self.start, y_target, cfg.primitives).derivatives(self.timing.u_out, 0)[0][0]
        return slow_down_profile(path, scene, leader, v0, a0, v_end, self.semi_axes, self.footprint_sigma, cfg,
                                 -self.tracker_config.acceleration_bounds[0])

    # ------------------------------------------------------------------ inspection
    def evaluate_candidates(self, observation: np.ndarray) -> CandidateEvaluation:
        """Stages 1-4 without side effects (III-A to III-E): the candidate family for this
        observation, the searched subset, s_res of each and the optimal overtaking candidate.
        The home lane is the ego's current lane; no automaton state or counter is read or changed
        (the time scaling runs on a scratch solver)."""
        obs, _ = single_observation(observation, self.layout.size, type(self).__name__)
        scene = self._scene(self.layout.decode(obs), obs)
        assessment = self._assess(scene)
        # one observation, no tracks: the observed positions, with the observation's noise for the geometry
        timing = CandidateTiming(self.config, self._observed_semi_axes, self.position_sigma, self.dt)
        ctx = self._context(scene, assessment, assessment.ego_lane, False, timing, time_scale_unneeded=True,
                            semi_axes=self._observed_semi_axes)
        return evaluate_situation(ctx)


class HeuristicPerturbationPlanner(PaperPlanner):
    """The heuristic-perturbation baseline of Table I: the same planner searching all N candidates."""

    def __init__(
        self,
        env: Any = None,
        config: PlannerConfig | None = None,
        rules: str | Mapping[str, bool] | RulesConfig | None = None,
    ) -> None:
        super().__init__(env, config=config, selector=None, rules=rules)
