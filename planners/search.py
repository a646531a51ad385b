"""Stages 1-4 of one replan as a search: candidates (III-A) towards each passing side, the
selector's tiers (III-B/C), screening by the velocity obstacle (III-D), and the time scaling of
the ranked admissible overtaking candidates (III-E) up to the first verified one.

Admissible and optimal (III-C, III-D). An overtaking candidate is *admissible* when its VO scale
passes the overtaking rule (:func:`planners.screening.overtake_admissible`); admissible
candidates are ranked by ``|s_res - 1|`` (the paper's "closest to 1", the least change of the
current state) and the optimum is the best-ranked one whose time scaling is feasible and whose
time-parameterised plan is collision-free. ``time_scale_all`` time-scales every admissible
candidate first, as the paper's heuristic perturbation does (its cost grows with N, Table I);
the default stops at the first feasible one in rank order, the same choice with fewer solves.

Passing side. Each adjacent lane of the home lane is tried, and the lanes two over when neither
holds a feasible pass (three or more lanes; the VO checks the whole path, the middle lane
included). A running pass keeps its side (rule ``side_switch`` may move it). Two nominal speeds:
when the best overtaking candidate at cruise speed is below ``overtake_min_scale``, the side is
evaluated again at the speed that pass could admit, so the passing leg's length matches it.

Front vehicle and platoon. The vehicle to pass is the nearest same-direction home-lane vehicle
ahead (or alongside while overtaking), extended along its platoon by rule ``platoon_end``. Home-
lane vehicles beyond the platoon are judged by the VO on the lane-keeping preview only: after
the return the ego follows them, as lane keeping does.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from planners.behaviour import Assessment
from planners.config import PlannerConfig
from planners.evaluation import CandidateEvaluation, Profile
from planners.geometry import LANE_WIDTH, VEHICLE_LENGTH
from planners.primitives import OVERTAKE, CandidateSet, candidate_family, partial_lane_change_scale
from planners.rules import platoon_end, side_switch
from planners.scene import Scene
from planners.screening import candidate_scales, overtake_admissible
from planners.selector import search_tiers
from planners.timing import CandidateTiming
from planners.trajectory import EgoState
from planners.velocity_obstacle import preference_order, select_candidate

__all__ = [
    "CandidateEvaluation",
    "SearchContext",
    "beyond_platoon",
    "evaluate_situation",
    "overtake_wanted",
    "out_leg_scale",
    "overtaken_vehicle",
    "pass_length",
]


@dataclass
class SearchContext:
    """Inputs of one replan's search, and what the search reports back (widening, selector label)."""

    scene: Scene
    assessment: Assessment
    ego: EgoState  # the replan's start: the measured state, or the previous plan's (stitching)
    config: PlannerConfig
    semi_axes: np.ndarray
    home_lane: int
    timing: CandidateTiming
    selector: Any  # a selector (planners.selector.search_tiers) or None: every candidate
    last_acceleration: float = 0.0  # the last commanded acceleration (a feature of the selector)
    start_jerk: float | None = None  # the start jerk of a stitched replan (None: free)
    running_overtake: bool = False
    front_passed: bool = False  # the running overtake has passed its vehicle (latched until it ends)
    stopped: bool = False  # the Decision Broker is in SYSTEM-STOP
    time_scale_unneeded: bool = False  # time-scale even where the decision does not depend on it
    level: int = 0  # widening tier searched
    levels: int = 0  # out: widening tiers of this replan's predictions (most of any call)
    label: int | None = None  # out: the selector's last predicted label
    widenings: int = 0  # out: widening steps taken


# ------------------------------------------------------------------ front vehicle and platoon

def overtaken_vehicle(ctx: SearchContext, home_y: float, include_alongside: bool) -> int | None:
    """Index of the vehicle to pass: the nearest same-direction vehicle in the home lane ahead
    (or alongside while overtaking), extended along the platoon it leads (rule ``platoon_end``).

    Once the running overtake has passed its vehicle (``front_passed``), the platoon starts at
    the nearest home-lane vehicle behind the ego instead, the one passed last (a lane keeps its
    order): the passed vehicle may drop far behind before the ego is back, and the next vehicle
    ahead must not then become a new one to pass, while a platoon seen to extend still is."""
    scene = ctx.scene
    pos = scene.position
    if len(pos) == 0:
        return None
    in_lane = scene.home_traffic(home_y)

    def end(first: int) -> int:
        return platoon_end(scene, first, in_lane, ctx.config) if ctx.config.rules.platoon_end else first

    if include_alongside and ctx.front_passed:
        behind = in_lane & (pos[:, 0] < 0.0)
        return end(int(np.argmax(np.where(behind, pos[:, 0], -np.inf)))) if behind.any() else None
    lo = -(VEHICLE_LENGTH + 15.0) if include_alongside else 0.0
    ok = in_lane & (pos[:, 0] > lo)
    if not ok.any():
        return None
    return end(int(np.argmin(np.where(ok, pos[:, 0], np.inf))))


def beyond_platoon(scene: Scene, front: int | None, home_y: float) -> np.ndarray:
    """(n,) the same-direction home-lane vehicles ahead of the overtaken platoon's last vehicle
    ``front``: the pass returns into the gap before them, after which the ego follows them as lane
    keeping does, so the VO judges them on the preview only (not on the return leg's nominal
    timing driving into them at cruise speed, which would hold every pass at their speed)."""
    if front is None or len(scene.position) == 0:
        return np.zeros(len(scene.position), dtype=bool)
    return scene.home_traffic(home_y) & (scene.position[:, 0] > scene.position[front, 0])


def pass_length(scene: Scene, front: int | None, v_nom: float, offset_to_pass_lane: float,
                config: PlannerConfig, out_scale: float | None = None) -> float:
    """Length [m] of the passing leg so the ego is ``pass_margin`` ahead of the overtaken vehicle before returning.

    The ego covers the lane change out (at least its shortest length, none once it is in the
    passing lane; with ``out_scale``, the shortest lane change out of
    ``extensions.partial_lane_change``: ``out_scale`` x the shortest length) plus the passing leg
    while gaining ``x_front + L + margin`` on the overtaken vehicle at the relative speed
    ``v_nom - v_front``; infinite when it is not slower.
    """
    lc_min = config.primitives.lane_change_length_range[0]
    if front is None:
        return 10.0
    closing = v_nom - scene.velocity[front, 0]
    if closing < 0.5:
        return math.inf
    gain = scene.position[front, 0] + VEHICLE_LENGTH + config.extensions.pass_margin
    out_leg = lc_min * min(abs(offset_to_pass_lane) / LANE_WIDTH, 1.0) if out_scale is None else lc_min * out_scale
    return float(max(v_nom * gain / closing - out_leg, 10.0))


def out_leg_scale(ctx: SearchContext, pass_lane: int) -> float | None:
    """Length fraction of the candidates' lane change out (``extensions.partial_lane_change``,
    :func:`planners.primitives.partial_lane_change_scale` from the ego's lateral state towards
    ``pass_lane``); None with the extension off (the paper's full lane changes, and
    :func:`pass_length`'s credit of the lateral share)."""
    ext = ctx.config.extensions
    if not ext.partial_lane_change:
        return None
    ego = ctx.ego
    return partial_lane_change_scale(ego.y - LANE_WIDTH * pass_lane, math.tan(ego.heading), ego.curvature,
                                     LANE_WIDTH, ctx.config.primitives, ext.min_lane_change_fraction)


def overtake_wanted(ctx: SearchContext, front: int | None) -> bool:
    """Whether this cycle's decision depends on overtake feasibility (Fig. 3): the Behaviour
    Specialist recommends OVERTAKE only with a same-direction front vehicle detected, and a
    running overtake needs a candidate until the overtaken vehicle ``front`` is passed. Otherwise
    the plan is lane keeping whatever the subset, so time-scaling overtaking candidates or
    widening the subset would be wasted work."""
    if ctx.stopped:
        return False
    if ctx.running_overtake:
        return not ctx.scene.passed(front, ctx.config.extensions.pass_margin)
    return bool(ctx.assessment.front_detected and not ctx.assessment.front_oncoming)


# ------------------------------------------------------------------ the search

def evaluate_situation(ctx: SearchContext, pass_lane: int | None = None) -> CandidateEvaluation:
    """The search of one replan (III-B to III-E): the selector's tier, widened (neighbouring classes,
    then all N, each step counted in ``ctx.widenings``) while nothing is feasible and the decision
    depends on it."""
    ctx.level, ctx.levels, ctx.widenings = 0, 0, 0
    ev = _evaluate_sides(ctx, pass_lane)
    while (not ev.feasible and ctx.level + 1 < ctx.levels and _widening_can_help(ctx, ev)
           and overtake_wanted(ctx, ev.front)):
        ctx.level += 1
        ctx.widenings += 1
        ev = _evaluate_sides(ctx, pass_lane)
    return ev


def _widening_can_help(ctx: SearchContext, ev: CandidateEvaluation) -> bool:
    """False when there is no vehicle to pass, or it is not slower than the cruise speed: every
    overtaking candidate is then rejected whatever the subset (:func:`pass_length`)."""
    if ev.front is None:
        return False
    return ctx.config.desired_speed - float(ctx.scene.velocity[ev.front, 0]) >= 0.5


def _evaluate_sides(ctx: SearchContext, pass_lane: int | None) -> CandidateEvaluation:
    """Evaluate towards ``pass_lane`` (a running pass; rule ``side_switch``), or each adjacent lane
    (left first) and, when neither holds a feasible pass, the lanes two over; keep the best side."""
    home = ctx.home_lane
    if pass_lane is not None:
        ev = _best_side(ctx, [pass_lane])
        if not ctx.config.rules.side_switch:
            return ev
        return side_switch(ev, home, pass_lane, lambda lanes: _best_side(ctx, lanes), ctx.config)
    best = _best_side(ctx, [home - 1, home + 1])
    if best is not None and not best.feasible and overtake_wanted(ctx, best.front):
        far = _best_side(ctx, [home - 2, home + 2])
        if far is not None and far.feasible:
            best = far
    return best


def _best_side(ctx: SearchContext, lanes: list[int]) -> CandidateEvaluation | None:
    """The best evaluation over the passing ``lanes`` on the road (feasible first, then s_res closest to 1)."""
    best: CandidateEvaluation | None = None
    for lane in (lane for lane in lanes if ctx.scene.on_road(lane)):
        ev = _evaluate_side(ctx, lane)
        if (
            best is None
            or (ev.feasible and not best.feasible)
            or (
                ev.feasible
                and best.feasible
                and abs(ev.s_res[ev.best_overtake] - 1.0) < abs(best.s_res[best.best_overtake] - 1.0)
            )
        ):
            best = ev
    return best


def _evaluate_side(ctx: SearchContext, pass_lane: int) -> CandidateEvaluation:
    """Candidates towards ``pass_lane`` at cruise speed, again at the admissible speed when the best
    pass is below ``overtake_min_scale``; the ranked admissible ones time-scaled."""
    cfg, scene = ctx.config, ctx.scene
    home_y = LANE_WIDTH * ctx.home_lane
    front = overtaken_vehicle(ctx, home_y, include_alongside=ctx.running_overtake)
    offset = scene.ego_lateral - LANE_WIDTH * pass_lane
    v_nom = cfg.desired_speed
    family, searched, s_res = _screen(ctx, front, home_y, pass_lane, offset, v_nom)
    if cfg.extensions.lane_keep_speed_passes:
        s_res[0] = _lane_keep_speed(ctx, family, front, home_y, float(s_res[0]) * v_nom) / v_nom
    overtaking = searched[family.kind[searched] == OVERTAKE]
    best = select_candidate(s_res[overtaking]) if len(overtaking) else None
    for _ in range(cfg.extensions.speed_passes):
        if best is None or s_res[overtaking[best]] >= cfg.overtake_min_scale:
            break
        # Another pass at the speed the last pass could admit: the nominal timing (and the
        # passing-leg length) then matches the speed the overtake would really be driven at.
        last = (family, searched, s_res, v_nom)
        keep_speed = s_res[0] * v_nom  # lane keeping keeps its cruise-speed verdict
        v_nom = float(max(s_res[overtaking[best]] * v_nom, 0.5))
        family, searched, s_res = _screen(ctx, front, home_y, pass_lane, offset, v_nom)
        s_res[0] = keep_speed / v_nom
        if not np.isfinite(s_res[family.kind == OVERTAKE]).any():  # nothing at that speed: keep the last pass
            family, searched, s_res, v_nom = last
            break
        overtaking = searched[family.kind[searched] == OVERTAKE]
        best = select_candidate(s_res[overtaking]) if len(overtaking) else None
    v_front = math.nan if front is None else float(scene.velocity[front, 0])
    admissible = overtaking[overtake_admissible(s_res[overtaking], v_nom, v_front, cfg, ctx.running_overtake)]
    ranking = admissible[preference_order(s_res[admissible])]
    if not (ctx.time_scale_unneeded or overtake_wanted(ctx, front)):
        ranking = ranking[:0]  # the decision does not depend on it: no SCP solve (time_feasible stays -1)
    time_feasible, profiles, best_overtake = _time_scale_ranked(ctx, family, ranking, s_res, v_nom)
    return CandidateEvaluation(family, searched, s_res, v_nom, best_overtake, front, ctx.assessment, pass_lane,
                               time_feasible, profiles)


def _lane_keep_speed(ctx: SearchContext, family: CandidateSet, front: int | None, home_y: float,
                     speed: float) -> float:
    """Extension ``lane_keep_speed_passes``: the lane keeping's speed [m/s] above the cruise-speed
    verdict ``speed``, by bisection up to ``desired_speed`` on "admissible (s >= 1) at its own nominal
    timing", one screening per pass. The VO judges each sample at the candidate's nominal timing
    (eqs. 2-5), so at cruise speed a slow car far ahead is judged from samples that reach it within the
    preview, and the verdict (about that car's speed) holds the ego back far behind it, too far for the
    car to be a detected front vehicle to pass. NaN (nothing admissible) stays NaN."""
    cfg = ctx.config
    lo, hi = speed, cfg.desired_speed
    if not lo < hi - 0.1:  # also NaN
        return speed
    lane_keep = family.subset([0])
    position, velocity, preview_only = _screening_traffic(ctx, front, home_y)
    for _ in range(cfg.extensions.lane_keep_speed_passes):
        mid = 0.5 * (lo + hi)
        s = candidate_scales(lane_keep, position, velocity, ctx.semi_axes, mid, cfg, preview_only=preview_only)[0]
        if s >= 1.0:
            lo = mid
        else:
            hi = mid
    return lo


def _time_scale_ranked(
    ctx: SearchContext, family: CandidateSet, ranking: np.ndarray, s_res: np.ndarray, v_nom: float
) -> tuple[np.ndarray, dict[int, Profile], int | None]:
    """Time-scale the ranked admissible candidates (III-C, III-E): all of them with
    ``time_scale_all`` (the paper's search), else up to the first feasible one. Returns the
    per-candidate status (1 feasible, 0 not, -1 not time-scaled), the feasible profiles and the
    best-ranked feasible index (None if none)."""
    status = np.full(len(family), -1, dtype=np.int8)
    profiles: dict[int, Profile] = {}
    best: int | None = None
    for j in ranking:
        profile = ctx.timing.profile(family, int(j), float(s_res[j]) * v_nom, ctx.scene, ctx.ego, ctx.start_jerk)
        status[j] = profile is not None
        if profile is not None:
            profiles[int(j)] = profile
            best = int(j) if best is None else best
            if not ctx.config.time_scale_all:
                break
    return status, profiles, best


def _screen(
    ctx: SearchContext, front: int | None, home_y: float, pass_lane: int, pass_offset: float, v_nom: float
) -> tuple[CandidateSet, np.ndarray, np.ndarray]:
    """Candidate family at nominal speed ``v_nom`` (stage 1), the searched subset (stage 2) and its s_res (stage 3).

    Outside a running overtake lane keeping returns to the home lane promptly (an aborted pass
    must not leave the ego between lanes); during one it merges back gently (along a third of its
    length), so it drops behind a vehicle still alongside.
    """
    scene, cfg = ctx.scene, ctx.config
    out_scale = out_leg_scale(ctx, pass_lane)
    length = pass_length(scene, front, v_nom, pass_offset, cfg, out_scale)
    family = candidate_family(
        ctx.ego,
        home_y,
        LANE_WIDTH * pass_lane,
        min(length, 1000.0),
        cfg.primitives,
        prompt_return=not ctx.running_overtake,
        out_leg_scale=1.0 if out_scale is None else out_scale,
    )
    searched = _searched(ctx, family)
    s_res = np.full(len(family), np.nan)
    position, velocity, preview_only = _screening_traffic(ctx, front, home_y)
    s_res[searched] = candidate_scales(
        family.subset(searched), position, velocity, ctx.semi_axes, v_nom, cfg, preview_only=preview_only
    )
    if not math.isfinite(length):  # the front vehicle is not slower: nothing to overtake
        s_res[family.kind == OVERTAKE] = np.nan
    return family, searched, s_res


def _screening_traffic(ctx: SearchContext, front: int | None, home_y: float
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The traffic the VO screens against (positions, velocities: the scene's collision traffic) and, per
    row, whether it is judged on the lane-keeping preview only (home-lane vehicles beyond the platoon)."""
    position, velocity, source = ctx.timing.collision_traffic(ctx.scene)
    return position, velocity, beyond_platoon(ctx.scene, front, home_y)[source]


def _searched(ctx: SearchContext, family: CandidateSet) -> np.ndarray:
    """Family indices to evaluate: the selector's tier at ``ctx.level`` (plus lane keeping) or all."""
    everything = np.arange(len(family))
    if ctx.selector is None:
        return everything
    try:
        label, tiers = search_tiers(ctx.selector, ctx.scene.paper_features, family, ctx.last_acceleration)
    except Exception:  # a broken selector must not end the episode: search everything
        return everything
    if tiers is None:
        return everything
    if label is not None:
        ctx.label = label
        ctx.levels = max(ctx.levels, len(tiers))
    chosen = np.unique(np.concatenate([[0], np.asarray(tiers[min(ctx.level, len(tiers) - 1)], dtype=int)]))
    return chosen[(chosen >= 0) & (chosen < len(family))]


SelectorFn = Callable[[np.ndarray, CandidateSet], np.ndarray | None]
"""A plain selector callable: (paper feature vector, family) -> family indices to search, or None."""
