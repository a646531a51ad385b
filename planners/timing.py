"""Stages 4 and 5 for one candidate: its time-parameterised plan (the SCP time scaling of
eqs. 6-15, :class:`planners.time_scaling.TimeScaler`, or the creep start-up of rule ``creep``),
verified against the predicted traffic (:mod:`planners.verification`).

:class:`CandidateTiming` holds the only state of these stages: the OSQP-backed scaler (warm
started between solves; rebuilt per episode, see ``PaperPlanner.reset``) and the solve count.
"""

from __future__ import annotations

import math

import numpy as np

from planners.config import PlannerConfig
from planners.evaluation import Profile
from planners.fallback import braking_trajectory
from planners.perception import lateral_prediction_std, merge_threshold
from planners.primitives import OVERTAKE, CandidateSet
from planners.rules import creep_start
from planners.scene import Scene
from planners.time_scaling import TimeScaler, speed_guess
from planners.trajectory import EgoState, TimedTrajectory
from planners.verification import PLAN_CHECK_SHRINK, oriented_trajectory_collides, trajectory_collides

__all__ = ["BRAKING_GUESS_SHARE", "EASE_TOLERANCE", "SLOWING_GUESS_MARGIN", "CandidateTiming", "Profile"]

_Timed = tuple[TimedTrajectory, float, int, float]
"""A converged SCP plan of a replan (or the rest of one), the target speed it was solved for, its
candidate's kind and its age [s] (the time since it was solved; plan_reuse)."""

EASE_TOLERANCE = 0.05
"""[m/s^2] a start braking this much beyond ``ax_max`` is eased into eq. (14)'s bounds by a jerk-limited
profile (:meth:`CandidateTiming.profile`) instead of being projected onto them in one step."""


SLOWING_GUESS_MARGIN = 0.5
"""[m/s] a candidate time-scaled to a target this much below the start speed gets a braking initial guess
(:meth:`CandidateTiming._initial_speed`)."""
BRAKING_GUESS_SHARE = 0.75
"""That guess brakes at this share of ``ax_max`` and of ``jerk_max``: inside eq. (14) and the jerk bound by
more than the polynomial fit's error (at the full bounds the fitted guess violated them by 40 %)."""


class CandidateTiming:
    """Time-scales and verifies single candidates (stages 4-5); counts the SCP solves."""

    def __init__(self, config: PlannerConfig, semi_axes: np.ndarray, position_sigma: float = 0.0,
                 dt: float | None = None, footprint_sigma: float | None = None) -> None:
        self.config = config
        self.position_sigma = float(position_sigma)  # [m] perception noise of the observed traffic positions
        # [m] std of the positions the plan check uses (the oriented footprints' inflation, k_sigma x it):
        # the observation's, or the tracks' estimates' (perception.filtered_positions)
        self.footprint_sigma = self.position_sigma if footprint_sigma is None else float(footprint_sigma)
        ext = config.extensions
        noise = lateral_prediction_std(config.perception, config.tracker.control_period if dt is None else dt,
                                       self.position_sigma, ext.merge_lookahead)
        self.merge_offset = merge_threshold(ext.merge_offset, ext.merge_noise_sigmas, noise)  # [m] or None
        self.scaler = TimeScaler(config.time_scaling, config.limits)
        self.check_axes = PLAN_CHECK_SHRINK * np.asarray(semi_axes)
        self.u_out = np.linspace(0.0, 1.0, config.trajectory_samples)
        self.solves = 0  # SCP solves (eqs. 8-15)
        self.budget_exhausted = 0  # replans whose ADMM budget ran out before the search ended
        self.kept = 0  # candidates given the executing plan's rest instead of an SCP solve (plan_reuse)
        self.admm_left: int | None = None
        self.guess: tuple[np.ndarray, np.ndarray] | None = None  # the SCP's initial speed guess of this replan
        self.keepable: _Timed | None = None  # the executing plan's rest (plan_reuse)
        self._timed: list[_Timed] = []  # this replan's converged SCP plans and kept rests
        self._single: dict[tuple[int, int], tuple[CandidateSet, CandidateSet]] = {}  # this replan's one-candidate sets
        self.new_replan()

    def new_replan(self, previous: TimedTrajectory | None = None, t: float = 0.0, dx: float = 0.0) -> None:
        """Start a replan: its ADMM budget (``replan_admm_budget``) is whole again. The paper's search
        (``time_scale_all``, Table I's heuristic perturbation) time-scales every admissible
        candidate, so it has none. ``previous``: the plan this replan is stitched to at its time
        ``t`` (:func:`planners.time_scaling.stitched_start`), ``dx`` the x of the new frame's origin
        in its frame; its speed over arc length from there
        (:func:`planners.time_scaling.speed_guess`) is every SCP solve's initial guess in this replan
        (the solver keeps the constant-speed guess where that one is better), None: no guess. With
        ``plan_reuse``, if ``previous`` is an SCP plan of the last replan, its rest from ``t`` (in the
        new frame) is kept for :meth:`profile` while at least ``plan_reuse_horizon`` of it is left and
        it was solved at most ``plan_reuse_max_age`` ago; only converged solves are kept (a capped
        iterate is feasible but may be far from the optimum)."""
        cfg, ext = self.config, self.config.extensions
        self.admm_left = None if cfg.time_scale_all else ext.replan_admm_budget
        self._exhausted = False
        self.guess = None if previous is None else speed_guess(previous, t)
        self.keepable = None
        if ext.plan_reuse and previous is not None:
            timed = next((entry for entry in self._timed if entry[0] is previous), None)
            rest = None if timed is None or timed[3] + t > ext.plan_reuse_max_age else previous.after(t, dx)
            if rest is not None and rest.duration >= ext.plan_reuse_horizon:
                self.keepable = (rest, timed[1], timed[2], timed[3] + t)
        self._timed = []
        self._single = {}

    def start_acceleration(self, last_acceleration: float) -> float:
        """a0 of eq. (13): the last commanded acceleration within the bounds of eq. (14)."""
        ax = self.config.limits.ax_max
        return float(min(max(last_acceleration, -ax), ax))

    def profile(self, family: CandidateSet, j: int, v_target: float, scene: Scene, start: EgoState,
                start_jerk: float | None = None) -> Profile | None:
        """Candidate ``j`` time-scaled to ``v_target`` (eqs. 8-15) from the replan's ``start`` state
        (speed and acceleration of eq. 13; ``start_jerk`` its extension, see
        :func:`planners.time_scaling.stitched_start`), or the start-up creep profile near
        standstill (flag True): None when the SCP fails or the timed plan fails verification
        (:meth:`verified`)."""
        cfg = self.config
        v0 = max(start.speed, 0.1)
        a0 = self.start_acceleration(start.acceleration)
        whole = bool(family.kind[j] == OVERTAKE)
        if not v_target > 0.05:  # also NaN: nothing to time-scale
            return None
        if start.acceleration < -cfg.limits.ax_max - EASE_TOLERANCE and cfg.extensions.fallback_jerk is not None:
            # Braking harder than eq. (14) admits (a fallback at up to comfort_deceleration): easing the
            # acceleration into the bounds at the fallback's jerk, not by a step to -ax_max.
            traj = braking_trajectory(self._path_xy(family, j), v0, float(start.acceleration), cfg.limits.ax_max,
                                      v_target, cfg.extensions.fallback_jerk)
            return (traj, False) if self.verified(traj, scene, whole) else None
        if cfg.rules.creep and creep_start(scene.ego_speed, v0, v_target, cfg):
            traj = braking_trajectory(self._path_xy(family, j), v0, a0, cfg.extensions.creep_acceleration, v_target,
                                      cfg.extensions.fallback_jerk)
            if self.verified(traj, scene, whole):
                return traj, True
        kept = self._kept_plan(family, j, v_target)
        if kept is not None and self.verified(kept[0], scene, whole):
            self.kept += 1
            self._timed.append(kept)
            return kept[0], False
        if self.admm_left is not None and self.admm_left <= 0:  # anytime bound: this replan's budget is spent
            self.budget_exhausted += int(not self._exhausted)
            self._exhausted = True
            return None
        self.solves += 1  # a solve stopped by its start check (status start_infeasible) counts as one
        start_path = self.path_derivatives(family, j, self.scaler.u_grid[:1], 3)
        if self.scaler.start_infeasibility(start_path, v0=v0, a0=a0, start_jerk=start_jerk):
            return None  # the solve's own check at u0, without sampling the path or the guess
        path = self.path_derivatives(family, j, self.scaler.u_grid, 3)
        budget = None if self.admm_left is None else min(self.admm_left, self.scaler.config.admm_budget)
        result = self.scaler.solve(path, v0=v0, a0=a0, v_target=v_target, start_jerk=start_jerk, admm_budget=budget,
                                    initial_speed=self._initial_speed(family, j, v0, a0, v_target))
        if self.admm_left is not None:
            self.admm_left -= result.admm_iterations
        if not (result.success or result.feasible):
            return None
        out_path = self.path_derivatives(family, j, self.u_out, 2)
        try:
            traj = result.trajectory(self.u_out, out_path)
        except ValueError:  # degenerate profile (e.g. udot underflow)
            return None
        if not self.verified(traj, scene, whole):
            return None
        if result.success and self.config.extensions.plan_reuse:  # a converged plan (not a capped iterate)
            # may be kept by the next replans
            self._timed.append((traj, v_target, int(family.kind[j]), 0.0))
        return traj, False

    def _initial_speed(self, family: CandidateSet, j: int, v0: float, a0: float,
                       v_target: float) -> tuple[np.ndarray, np.ndarray] | None:
        """The SCP's initial speed guess for candidate ``j``: from a start more than ``SLOWING_GUESS_MARGIN``
        above ``v_target`` (e.g. after a velocity-obstacle scale s < 1) a jerk-limited brake down to
        ``v_target`` along the candidate (:data:`BRAKING_GUESS_SHARE`); else the replan's guess
        (:attr:`guess`, the stitched plan's speed). The solver still keeps the constant-speed guess where
        that one is better. From the constant-speed start the Fig. 9 plan's inexact first QPs found no step
        that decreased the merit, and the capped iterate kept the start speed for the whole plan,
        faster than the velocity obstacle had admitted."""
        if v0 <= v_target + SLOWING_GUESS_MARGIN:
            return self.guess
        lim = self.config.limits
        jerk = None if lim.jerk_max is None else BRAKING_GUESS_SHARE * lim.jerk_max
        brake = braking_trajectory(self._path_xy(family, j), v0, min(a0, 0.0), BRAKING_GUESS_SHARE * lim.ax_max,
                                   v_target, jerk)
        return speed_guess(brake, 0.0)

    def _kept_plan(self, family: CandidateSet, j: int, v_target: float) -> _Timed | None:
        """:attr:`keepable` (the executing plan's rest) if candidate ``j`` follows it: a candidate of the
        same kind (lane keeping or overtaking), ``v_target`` within ``plan_reuse_speed_tolerance`` of
        the plan's, and its path within ``plan_reuse_path_tolerance`` laterally of the plan's rest
        where both run (the path of a replan stitched to the plan starts where the rest does); else None."""
        if self.keepable is None:
            return None
        ext = self.config.extensions
        rest, target, kind, _ = self.keepable
        if kind != family.kind[j] or not abs(v_target - target) <= ext.plan_reuse_speed_tolerance:
            return None
        path = self._path_xy(family, j)
        if not np.all(np.diff(path[:, 0]) > 0.0):
            return None
        both = (rest.x >= path[0, 0]) & (rest.x <= path[-1, 0])
        if not both.any():
            return None
        offset = np.abs(np.interp(rest.x[both], path[:, 0], path[:, 1]) - rest.y[both])
        return self.keepable if float(offset.max()) <= ext.plan_reuse_path_tolerance else None

    def path_derivatives(self, family: CandidateSet, j: int, u: np.ndarray, max_order: int) -> list[np.ndarray]:
        """Candidate ``j``'s path ``[X, X', ...]`` (each (k, 2)) at the time scaling's path parameter ``u``: the
        normalised arc length with ``extensions.arc_length_parameter`` (:meth:`CandidateSet.arc_length_derivatives`),
        else the primitives' own ``u`` (the paper's)."""
        one = self._one(family, j)
        if self.config.extensions.arc_length_parameter:
            return [a[0] for a in one.arc_length_derivatives(u, max_order)]
        return [a[0] for a in one.derivatives(u, max_order)]

    def _path_xy(self, family: CandidateSet, j: int) -> np.ndarray:
        """Candidate ``j``'s path points (k, 2) at the output samples ``u_out``."""
        return self._one(family, j).derivatives(self.u_out, 0)[0][0]

    def _one(self, family: CandidateSet, j: int) -> CandidateSet:
        """Candidate ``j`` of ``family`` alone, built once per replan (its arc-length table and
        coefficients are then computed once for all its samplings)."""
        key = (id(family), int(j))  # the entry holds the family, so no other object gets its id meanwhile
        if key not in self._single:
            self._single[key] = (family, family.subset([j]))
        return self._single[key][1]

    def collision_traffic(self, scene: Scene) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The traffic the velocity obstacle and the plan check predict (:meth:`planners.scene.Scene.collision_traffic`
        with the merge prediction's noise-aware threshold :attr:`merge_offset`)."""
        ext = self.config.extensions
        return scene.collision_traffic(self.merge_offset, ext.merge_lookahead, ext.arrival_offset,
                                       ext.arrival_min_speed)

    def verified(self, traj: TimedTrajectory, scene: Scene, whole: bool = True) -> bool:
        """Stage 5: the timed plan against the constant-velocity prediction of every observed vehicle
        (:attr:`planners.config.ExtensionConfig.verification`): the shrunk VO ellipse over
        ``plan_check_horizon`` ("ellipse"), or the env's oriented footprints inflated by
        ``k_sigma`` x the perception noise ("oriented") over the plan's whole duration (``whole``:
        an overtaking plan) or over ``plan_check_horizon`` (lane keeping, which the VO judges on
        its preview only and every replan revisits)."""
        ext = self.config.extensions
        position, velocity, _ = self.collision_traffic(scene)
        if ext.verification == "oriented":
            horizon = math.inf if whole else ext.plan_check_horizon
            return not oriented_trajectory_collides(traj, position, velocity, self.footprint_sigma,
                                                    self.config.vo.k_sigma, horizon)
        return not trajectory_collides(traj, position, velocity, self.check_axes, ext.plan_check_horizon)
