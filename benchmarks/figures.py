"""Reproduction of the paper's figures (Fig. 1, 7, 8, 9, 10) and one episode video per env id.

``python -m benchmarks.figures --out results/figures`` (or ``overtake-bench reproduce`` once the
harness wires :func:`main`) writes, on the fixed explicit scenarios below (ego 12-15 m/s, traffic
5-8 m/s, as in section IV):

* ``fig7_overtake.png``: overtaking a slow front vehicle (green) while a side vehicle (red) drives
  just ahead of it in the passing lane: (a) positions at T0..T4 with the perception uncertainty
  drawn as the inflated extents ``(L + 2 k sigma) x (W + 2 k sigma)`` (``sigma`` =
  ``noise_position_std`` = :data:`FIGURE_SIGMA`, ``k`` = the velocity obstacle's ``k_sigma``),
  (b) ego speed and acceleration, (c) ego yaw rate, all as executed in the env (10 Hz).
* ``fig8_slowdown.png``: the passing lane is blocked beside the front vehicle: SLOW-DOWN, follow,
  then pass once the blocker has pulled ahead: positions at T0..T4, speed and acceleration.
* ``fig9_velocity_scaling.png``: the first plan of the Fig. 7 scenario executed by the tracker
  (no replanning) (a) with its velocity-obstacle scale ``s`` (collision-free) and (b) at ``s = 1``,
  i.e. the same path time-scaled to the cruise speed (collides; the collision is circled).
* ``fig10_velocity_profiles.png``: the two velocity profiles of Fig. 9 (black ``s = 1``, blue
  scaled), as planned by the time scaling (eqs. 8-15) and as driven.
* ``fig1_candidates.png``: the candidate family of that first plan (black), the class the
  selector (section III-B) picks (blue; without a trained selector model the class of the selected
  candidate, labelled so), the selected trajectory (red).
* ``video_<env id>.mp4``: one planner episode per env id (``render_mode="rgb_array"``, 10 fps,
  H.264), the current plan drawn in red on every frame (:data:`VIDEO_SCENARIOS`: the Fig. 7 and
  Fig. 8 episodes, the dense variant's own scenario for the seed, a two-way pass that waits for an
  oncoming vehicle).
* ``figures.json``: every number quoted in the figures (scale factors, collision time, continuity
  jumps, outcomes), with the command that produced it.

The planner is ``planners.PaperPlanner`` (the SVM-selector planner) when its model
``planners/data/svm_selector.npz`` is installed and loads, else ``planners.PaperPlanner``
searching all N candidates; ``figures.json`` and the Fig. 1 title say which. PNGs are written with
a fixed DPI and without the Software tag and the MP4s with bit-exact encoder flags, so a rerun of
the same code is byte-identical and a diff shows a real change.

Frames. Plans live in the planner's local frame whose x origin is the ego x at the replan; they are
moved to road coordinates with the *true* ego x at that replan (this harness may read the
simulator; the planner never does). Road frame: x along the road, y across it, lane ``i`` centred
at ``y = 4 i`` m, +y towards higher lane indices; plots put lane 0 at the top as the env's
renderer does. SI units throughout.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = REPO_ROOT / "results" / "figures"
SELECTOR_PATH = REPO_ROOT / "planners" / "data" / "svm_selector.npz"
COMMAND = "python -m benchmarks.figures --out results/figures"

FIGURE_SIGMA = 0.3
"""Perception sigma [m] (env ``noise_position_std``) of the figures: visible inflated extents."""
FIGURE_SEED = 0
"""Env seed of every figure episode (the perception noise draws)."""
DPI = 120
"""Fixed resolution of every PNG."""
DT = 0.1
"""Control period of the envs [s] (10 Hz)."""
LENGTH, WIDTH, LANE_WIDTH = 5.0, 2.0, 4.0
"""highway-env vehicle length and width, lane width [m]."""
DEFAULT_CLASS_SIZE = 10
"""m of section III-B used for the fallback class of Fig. 1 (one lateral offset x all Q lengths)."""

CONTINUITY_TOLERANCE = {"speed_mps": 0.5, "acceleration_mps2": 0.413, "yaw_rate_radps": 0.15}
"""Figs. 7 and 8 continuity claim: max |change| between consecutive 0.1 s control steps of the executed
speed [m/s], acceleration [m/s^2] (i.e. |jerk| <= 4.13 m/s^3, nuPlan's longitudinal jerk bound) and
yaw rate [rad/s] (|yaw acceleration| <= 1.5 rad/s^2), emergency-braking steps left out."""

EGO_BLUE, FRONT_GREEN, SIDE_RED = "#1f4fd8", "#2ca02c", "#d62728"
PLAN_COLOR = (220, 30, 30)
"""RGB of the planned trajectory drawn on the video frames."""

OVERTAKE_SCENARIO: dict = {
    "ego": {"lane": 1, "x": 60.0, "speed": 14.0},
    "vehicles": [{"lane": 1, "x": 95.0, "speed": 5.0}, {"lane": 0, "x": 100.0, "speed": 7.0}],
}
"""Fig. 7/9/10/1: ego 14 m/s, front vehicle 35 m ahead at 5 m/s, side vehicle in the passing lane
5 m ahead of the front vehicle at 7 m/s (an s = 1 pass runs into it). Before the comfort bounds the
ego started at 13 m/s with the side vehicle 10 m ahead at 8 m/s; the jerk-limited s = 1 profile no
longer reaches that one."""
SLOWDOWN_SCENARIO: dict = {
    "ego": {"lane": 1, "x": 60.0, "speed": 14.0},
    "vehicles": [{"lane": 1, "x": 85.0, "speed": 5.0}, {"lane": 0, "x": 100.0, "speed": 6.5}],
}
"""Fig. 8: front vehicle 20 m ahead at 5 m/s, a blocker in the passing lane 15 m ahead of it at
6.5 m/s: overtaking is infeasible until the blocker has pulled ahead."""
TWOWAY_SCENARIO: dict = {
    "ego": {"lane": 1, "x": 60.0, "speed": 14.0},
    "vehicles": [{"lane": 1, "x": 90.0, "speed": 5.0}, {"lane": 0, "x": 180.0, "speed": 7.0, "oncoming": True}],
}
"""Video of overtake-twoway-v0: an oncoming vehicle 120 m ahead in the passing lane; the pass has to wait for it."""
VIDEO_SCENARIOS: dict[str, dict | None] = {
    "overtake-v0": OVERTAKE_SCENARIO,
    "overtake-slowdown-v0": SLOWDOWN_SCENARIO,
    "overtake-dense-v0": None,  # the variant's own random scenario for FIGURE_SEED
    "overtake-twoway-v0": TWOWAY_SCENARIO,
}
"""The episode of each video (sigma FIGURE_SIGMA, seed FIGURE_SEED): overtake-v0 and
overtake-slowdown-v0 replay the Fig. 7 and Fig. 8 episodes."""
VIDEO_MAX_TIME = 45.0
"""Videos stop at this episode time [s] (the longest env duration; 10 fps, so at most 451 frames)."""

__all__ = [
    "CONTINUITY_TOLERANCE",
    "EpisodeRecord",
    "ScalingComparison",
    "continuity_jumps",
    "main",
    "make_planner",
    "plain_planner",
    "resolve_planner",
    "record_episode",
    "replay_trajectory",
    "reproduce",
    "road_to_pixels",
    "scaling_comparison",
    "snapshot_indices",
    "write_video",
]


# --------------------------------------------------------------------------------------------
# Episode data
# --------------------------------------------------------------------------------------------


@dataclass
class EpisodeRecord:
    """One env episode at 10 Hz: ground truth before every step and the control-step signals.

    ``scenario`` is the spec the env ran (explicit or drawn from the seed). ``t``, ``ego`` (x, y, yaw,
    speed), ``traffic`` (x, y, vx, vy, heading) have K + 1 rows (state at ``t_k``, the last one after the
    final step); ``acceleration`` and ``yaw_rate`` (K,) are the env's finite differences over step k
    (held on ``[t_k, t_k+1)``); ``states`` (K,) the automaton state at step k; ``plans`` the replans as
    (step k, true ego x at t_k, Plan); ``planned`` the reference the tracker followed at step k (``v``
    [m/s], ``a`` [m/s^2], ``yaw_rate`` [rad/s] of the current plan).
    """

    env_id: str
    scenario: dict | None
    t: np.ndarray
    ego: np.ndarray
    traffic: np.ndarray
    acceleration: np.ndarray
    yaw_rate: np.ndarray
    states: list[str]
    plans: list[tuple[int, float, Any]]
    crashed: bool
    success: bool
    planned: dict[str, np.ndarray] = field(default_factory=dict)  # (K,) plan reference v, a, yaw_rate at t_k
    emergency: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))  # (K,) emergency-braking steps
    collided_with: int | None = None  # traffic index hit (None if no collision)
    frames: list[np.ndarray] = field(default_factory=list, repr=False)

    @property
    def collision_time(self) -> float:
        """Episode time of the collision [s] (NaN if none)."""
        return float(self.t[-1]) if self.crashed else math.nan

    @property
    def duration(self) -> float:
        """Simulated time [s]."""
        return float(self.t[-1])


PlannerFactory = Callable[[Any], Any]
"""env -> planner (``PaperPlanner`` with its SVM selector, or ``HeuristicPerturbationPlanner``)."""


def plain_planner(env: Any) -> Any:
    """The paper's pipeline searching all N candidates (no learned selector)."""
    from planners import HeuristicPerturbationPlanner

    return HeuristicPerturbationPlanner(env)


def resolve_planner(use_selector: bool = True, model_path: Path = SELECTOR_PATH) -> tuple[PlannerFactory, str]:
    """The planner the figures use and a note saying which: the SVM-selector planner of section
    III-B/C (``planners.PaperPlanner``) when its model is installed, else
    :func:`plain_planner`."""
    if not use_selector:
        return plain_planner, "selector disabled: all N candidates searched"
    if not Path(model_path).is_file():
        return plain_planner, f"no selector model at planners/data/{Path(model_path).name}: all N candidates searched"
    try:
        from planners import PaperPlanner

        def factory(env: Any) -> Any:
            """PaperPlanner with the SVM selector model (sections III-B/C)."""
            return PaperPlanner(env, model_path=model_path)

        factory(None)  # load once here so a broken or mismatched model is reported, not raised mid-figure
    except (ImportError, OSError, ValueError, KeyError, TypeError) as exc:
        return plain_planner, f"selector model unusable ({type(exc).__name__}: {exc}): all N candidates searched"
    return factory, f"SVM selector planners/data/{Path(model_path).name}"


def make_planner(env: Any, factory: PlannerFactory | None = None) -> Any:
    """A planner for ``env`` from ``factory`` (default :func:`plain_planner`)."""
    return (factory or plain_planner)(env)


def _make_env(env_id: str, sigma: float | None, render: bool, duration: float | None = None) -> Any:
    import gymnasium as gym

    import overtake_env  # noqa: F401  (registers the ids)

    config: dict = {}
    if sigma is not None:
        config["noise_position_std"] = float(sigma)
    if duration is not None:
        config["duration"] = float(duration)
    return gym.make(env_id, config=config, render_mode="rgb_array" if render else None)


class _Recorder:
    """Accumulates the per-step arrays of an :class:`EpisodeRecord`."""

    def __init__(self, info: dict) -> None:
        from overtake_env.env import present_traffic

        self.t, self.ego, self.traffic = [0.0], [info["ego_state"].copy()], [present_traffic(info)]
        self.acc: list[float] = []
        self.yaw: list[float] = []
        self.states: list[str] = []
        self.plans: list[tuple[int, float, Any]] = []
        self.planned: dict[str, list[float]] = {"v": [], "a": [], "yaw_rate": []}
        self.emergency: list[bool] = []

    def reference(self, trajectory: Any, t: float) -> None:
        """Store the plan's reference (v, a, yaw rate) the tracker follows at plan time ``t``."""
        ref = trajectory.at(t)
        for name in self.planned:
            self.planned[name].append(float(ref[name]))

    def step(self, info: dict) -> None:
        """Store the ground truth and the step signals after one env step."""
        self.t.append(float(info["time"]))
        self.ego.append(info["ego_state"].copy())
        from overtake_env.env import present_traffic

        self.traffic.append(present_traffic(info))
        self.acc.append(float(info["acceleration"]))
        self.yaw.append(float(info["yaw_rate"]))

    def record(self, env_id: str, info: dict, env: Any, frames: list) -> EpisodeRecord:
        """The finished :class:`EpisodeRecord` (``info``: the last step's)."""
        crashed = bool(info["crashed"])
        return EpisodeRecord(
            env_id=env_id,
            scenario=env.unwrapped.scenario,
            t=np.array(self.t),
            ego=np.array(self.ego),
            traffic=np.array(self.traffic),
            acceleration=np.array(self.acc),
            yaw_rate=np.array(self.yaw),
            states=self.states,
            plans=self.plans,
            crashed=crashed,
            planned={k: np.array(v) for k, v in self.planned.items()},
            emergency=np.array(self.emergency, dtype=bool),
            success=bool(info["is_success"]),
            collided_with=int(info["collided_with"]) if crashed and info["collided_with"] >= 0 else None,
            frames=frames,
        )


def record_episode(
    env_id: str,
    scenario: dict | None,
    *,
    sigma: float | None = FIGURE_SIGMA,
    seed: int = FIGURE_SEED,
    factory: PlannerFactory | None = None,
    max_time: float | None = None,
    render: bool = False,
) -> EpisodeRecord:
    """Run one closed-loop PaperPlanner episode and record it (frames with the plan drawn if ``render``)."""
    env = _make_env(env_id, sigma, render)
    try:
        planner = make_planner(env, factory)
        obs, info = env.reset(seed=seed, options=None if scenario is None else {"scenario": scenario})
        planner.reset()
        rec, frames = _Recorder(info), []
        k = 0
        while True:
            action, _ = planner.predict(obs, deterministic=True)
            if planner.last_info.get("replanned"):
                rec.plans.append((k, float(info["ego_state"][0]), planner.plan))
            rec.states.append(str(planner.last_info.get("state")))
            emergencies = int(planner.last_info.get("emergency_steps", 0))
            rec.emergency.append(emergencies > sum(rec.emergency))
            rec.reference(planner.plan.trajectory, planner.plan_time)
            if render:
                frames.append(_frame_with_plan(env, rec.plans[-1], rec.states[-1], float(info["time"])))
            obs, _, terminated, truncated, info = env.step(action)
            rec.step(info)
            k += 1
            if terminated or truncated or (max_time is not None and info["time"] >= max_time - 1e-9):
                break
        if render:
            frames.append(_frame_with_plan(env, rec.plans[-1], rec.states[-1], float(info["time"])))
        return rec.record(env_id, info, env, frames)
    finally:
        env.close()


def replay_trajectory(
    env_id: str,
    scenario: dict,
    trajectory: Any,
    *,
    sigma: float | None = FIGURE_SIGMA,
    seed: int = FIGURE_SEED,
    duration: float | None = None,
) -> EpisodeRecord:
    """Execute one fixed plan (local frame, x origin = ego start) with the planner's tracker, no replanning.

    Runs for ``duration`` (default: the trajectory's) or until the env terminates; the tracker
    reads the true ego state (the figure's "what this plan does when driven" experiment).
    """
    from planners.tracker import track

    env = _make_env(env_id, sigma, render=False, duration=max(duration or trajectory.duration, 1.0) + 1.0)
    try:
        tracker_config = make_planner(env).tracker_config
        obs, info = env.reset(seed=seed, options={"scenario": scenario})
        x0 = float(info["ego_state"][0])
        rec = _Recorder(info)
        horizon = trajectory.duration if duration is None else duration
        k = 0
        while k * DT < horizon - 1e-9:
            x, y, yaw, speed = (float(v) for v in info["ego_state"])
            action = track(trajectory, k * DT, x - x0, y, yaw, speed, tracker_config)
            rec.states.append("replay")
            rec.reference(trajectory, k * DT)
            obs, _, terminated, truncated, info = env.step(action)
            rec.step(info)
            k += 1
            if terminated or truncated:
                break
        rec.plans.append((0, x0, None))
        return rec.record(env_id, info, env, [])
    finally:
        env.close()


# --------------------------------------------------------------------------------------------
# Velocity scaling (section III-D/E): the chosen plan at its scale s and at s = 1
# --------------------------------------------------------------------------------------------


@dataclass
class ScalingComparison:
    """The first plan of a scenario at its velocity-obstacle scale and at ``s = 1`` (Fig. 9, 10).

    ``s`` is the effective scale relative to the cruise speed, ``v_target / desired_speed``
    (the planner's two-pass VO: ``plan.scale * nominal_speed / desired_speed``).
    """

    scenario: dict
    plan: Any
    candidate: int
    s: float
    s_pass: float  # plan.scale (s_res of the second VO pass at nominal_speed)
    nominal_speed: float  # [m/s]
    desired_speed: float  # [m/s]
    v0: float  # [m/s] ego speed at T0
    scaled: Any  # TimedTrajectory, v_target = s * desired_speed
    unscaled: Any  # TimedTrajectory, v_target = desired_speed (s = 1)
    unscaled_status: str
    scaled_run: EpisodeRecord
    unscaled_run: EpisodeRecord
    predicted_class: np.ndarray | None = None  # family indices of the SVM-predicted class (None: no selector)
    selector_label: int | None = None  # the SVM's label (the layout's none label = "no overtake")


def unscaled_trajectory(planner: Any, plan: Any, v0: float, a0: float = 0.0) -> tuple[Any, str]:
    """The plan's path time-scaled to the cruise speed, ``v_target = 1 * desired_speed`` (eqs. 8-15)."""
    timing = planner.timing
    path = timing.path_derivatives(plan.family, plan.candidate, timing.scaler.u_grid, 3)
    result = timing.scaler.solve(path, v0=v0, a0=a0, v_target=planner.config.desired_speed)
    if not (result.success or result.feasible):
        raise RuntimeError(f"time scaling of the unscaled (s = 1) profile failed: {result.status}: {result.reason}")
    u_out = np.linspace(0.0, 1.0, planner.config.trajectory_samples)
    return result.trajectory(u_out, timing.path_derivatives(plan.family, plan.candidate, u_out, 2)), result.status


def scaling_comparison(
    scenario: dict = OVERTAKE_SCENARIO,
    env_id: str = "overtake-v0",
    *,
    sigma: float = FIGURE_SIGMA,
    seed: int = FIGURE_SEED,
    factory: PlannerFactory | None = None,
) -> ScalingComparison:
    """Plan once at T0, then drive that plan with the tracker at its scale ``s`` and at ``s = 1``."""
    env = _make_env(env_id, sigma, render=False)
    try:
        planner = make_planner(env, factory)
        obs, info = env.reset(seed=seed, options={"scenario": scenario})
        planner.reset()
        evaluation = planner.evaluate_candidates(obs)
        planner.predict(obs, deterministic=True)
        plan = planner.plan
        if plan.kind != "overtake":
            raise RuntimeError(f"the T0 plan of the Fig. 9 scenario is {plan.kind!r}, expected an overtaking candidate")
        v0 = float(info["ego_state"][3])
        predicted, label = _predicted_class(planner)
        unscaled, status = unscaled_trajectory(planner, plan, v0)
        nominal, desired = float(evaluation.nominal_speed), float(planner.config.desired_speed)
    finally:
        env.close()
    scaled_run = replay_trajectory(env_id, scenario, plan.trajectory, sigma=sigma, seed=seed)
    unscaled_run = replay_trajectory(env_id, scenario, unscaled, sigma=sigma, seed=seed)
    return ScalingComparison(
        scenario=scenario,
        plan=plan,
        candidate=int(plan.candidate),
        s=float(plan.scale) * nominal / desired,
        s_pass=float(plan.scale),
        nominal_speed=nominal,
        desired_speed=desired,
        v0=v0,
        scaled=plan.trajectory,
        unscaled=unscaled,
        unscaled_status=status,
        scaled_run=scaled_run,
        unscaled_run=unscaled_run,
        predicted_class=predicted,
        selector_label=label,
    )


def _predicted_class(planner: Any) -> tuple[np.ndarray | None, int | None]:
    """Family indices of the class the SVM selector predicted at the last replan (tier 0, III-B)."""
    layout = getattr(getattr(planner, "selector", None), "layout", None)
    label = planner.last_info.get("selector_label")
    if layout is None or label is None:
        return None, None
    if int(label) == int(layout.none_label):
        return np.array([], dtype=int), int(label)
    return np.asarray(layout.members(int(label)), dtype=int) + 1, int(label)


# --------------------------------------------------------------------------------------------
# Derived quantities
# --------------------------------------------------------------------------------------------


def snapshot_indices(t: np.ndarray, count: int = 5, t_end: float | None = None) -> np.ndarray:
    """Indices of ``count`` snapshot times T0..T(count-1) evenly spread over [t0, t_end] (increasing)."""
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or len(t) < 2:
        raise ValueError(f"t must be a 1-D array of at least 2 times, got shape {t.shape}")
    if isinstance(count, bool) or not isinstance(count, int) or not 2 <= count <= len(t):
        raise ValueError(f"count must be an integer in [2, {len(t)}], got {count!r}")
    end = t[-1] if t_end is None else min(float(t_end), t[-1])
    idx = np.searchsorted(t, np.linspace(t[0], end, count) - 1e-9)
    return np.minimum(idx, len(t) - 1)


def continuity_jumps(record: EpisodeRecord) -> dict[str, float]:
    """Max |change| between consecutive 10 Hz control steps of speed [m/s], acceleration [m/s^2]
    and yaw rate [rad/s] (the Figs. 7-8 (b, c) continuity claim); the rest state before the first
    step (a = yaw rate = 0) is included, a change into or out of an emergency-braking step
    (``record.emergency``, counted by the planner) is not."""
    acc = np.concatenate([[0.0], record.acceleration])
    yaw = np.concatenate([[0.0], record.yaw_rate])
    flags = np.zeros(len(record.acceleration), dtype=bool)
    flags[: len(record.emergency)] = record.emergency
    keep = ~(flags | np.concatenate([[False], flags[:-1]]))  # change k: from step k-1 to step k

    def biggest(values: np.ndarray) -> float:
        return float(np.max(np.abs(np.diff(values))[keep], initial=0.0))

    return {"speed_mps": biggest(record.ego[:, 3]), "acceleration_mps2": biggest(acc), "yaw_rate_radps": biggest(yaw)}


def min_bumper_gap(record: EpisodeRecord) -> float:
    """Smallest distance [m] between the ego's and any traffic vehicle's road-aligned 5 m x 2 m boxes."""
    if record.traffic.shape[1] == 0:
        return math.inf
    d = np.abs(record.traffic[:, :, :2] - record.ego[:, None, :2])
    gap = np.maximum(d - np.array([LENGTH, WIDTH]), 0.0)
    return float(np.min(np.hypot(gap[..., 0], gap[..., 1])))


def state_intervals(record: EpisodeRecord) -> list[tuple[str, float, float]]:
    """Runs of equal automaton state as (state, t_start, t_end) [s]."""
    out: list[tuple[str, float, float]] = []
    for k, state in enumerate(record.states):
        if out and out[-1][0] == state:
            out[-1] = (state, out[-1][1], float(record.t[k + 1]))
        else:
            out.append((state, float(record.t[k]), float(record.t[k + 1])))
    return out


# --------------------------------------------------------------------------------------------
# Drawing
# --------------------------------------------------------------------------------------------


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")  # headless and deterministic
    import matplotlib.pyplot as plt

    return plt


_RC = {
    "font.size": 9,
    "axes.titlesize": 10,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "figure.dpi": DPI,
    "savefig.dpi": DPI,
    "path.simplify": False,
}


def _save(fig: Any, path: Path) -> Path:
    """PNG at the fixed DPI without the (version-carrying) Software tag, so reruns diff cleanly."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, metadata={"Software": None})
    _pyplot().close(fig)
    return path


def _draw_road(ax: Any, lanes: int, x_range: tuple[float, float]) -> None:
    """Lane edges (solid) and lane separators (dashed); lane 0 at the top as in the renderer."""
    lo, hi = x_range
    ax.axhspan(-LANE_WIDTH / 2, LANE_WIDTH * (lanes - 0.5), color="0.93", zorder=0)
    for i in range(lanes + 1):
        y = LANE_WIDTH * (i - 0.5)
        edge = i in (0, lanes)
        ax.plot(
            [lo, hi],
            [y, y],
            color="0.3" if edge else "0.55",
            lw=1.2 if edge else 0.8,
            ls="-" if edge else (0, (6, 6)),
            zorder=1,
        )
    ax.set_xlim(lo, hi)
    ax.set_ylim(LANE_WIDTH * (lanes - 0.5) + 2.6, -LANE_WIDTH / 2 - 2.6)  # inverted: lane 0 on top
    ax.set_xlabel("x along the road [m]")
    ax.set_ylabel("y across [m]\n(lane 0 on top)")


def _box(ax: Any, x: float, y: float, heading: float, length: float, width: float, **style: Any) -> None:
    from matplotlib.patches import Rectangle
    from matplotlib.transforms import Affine2D

    patch = Rectangle((x - length / 2, y - width / 2), length, width, **style)
    patch.set_transform(Affine2D().rotate_around(x, y, heading) + ax.transData)
    ax.add_patch(patch)


def _draw_vehicle(ax: Any, state: np.ndarray, color: str, label: str | None, inflate: float, label_side: float) -> None:
    """A 5 m x 2 m vehicle; traffic also gets its inflated extent (+ ``inflate`` m on every side)."""
    x, y, heading = float(state[0]), float(state[1]), float(state[2])
    if inflate > 0.0:
        _box(
            ax,
            x,
            y,
            heading,
            LENGTH + 2 * inflate,
            WIDTH + 2 * inflate,
            facecolor=color,
            alpha=0.18,
            edgecolor=color,
            lw=0.8,
            ls="--",
            zorder=2,
        )
    _box(ax, x, y, heading, LENGTH, WIDTH, facecolor=color, edgecolor="black", lw=0.6, alpha=0.9, zorder=3)
    if label:
        ax.text(
            x,
            y + label_side * (WIDTH / 2 + inflate + 0.9),
            label,
            color=color,
            ha="center",
            va="center",
            fontsize=8,
            fontweight="bold",
            zorder=4,
        )


def _traffic_colors(record: EpisodeRecord) -> list[str]:
    """Front vehicle (nearest ahead in the ego lane at T0) green, every other vehicle red."""
    from overtake_env.scenario import front_vehicle_index

    front = front_vehicle_index(record.scenario) if record.scenario else None
    return [FRONT_GREEN if i == front else SIDE_RED for i in range(record.traffic.shape[1])]


def _traffic_heading(row: np.ndarray) -> float:
    # oncoming traffic has heading pi; the drawn box is symmetric, so draw it at 0
    return 0.0 if abs(math.cos(float(row[4]))) > 0.5 else float(row[4])


def _draw_snapshots(
    ax: Any,
    record: EpisodeRecord,
    idx: np.ndarray,
    inflate: float,
    lanes: int,
    x_range: tuple[float, float] | None = None,
    path_until: int | None = None,
) -> None:
    """Road, driven paths and every vehicle at the snapshot steps ``idx`` labelled T0, T1, ..."""
    end = len(record.t) if path_until is None else path_until + 1
    xs = np.concatenate([record.ego[idx, 0], record.traffic[idx, :, 0].ravel()])
    if x_range is None:
        x_range = (float(xs.min()) - 8.0, float(xs.max()) + 8.0)
    _draw_road(ax, lanes, x_range)
    colors = _traffic_colors(record)
    ax.plot(record.ego[:end, 0], record.ego[:end, 1], color=EGO_BLUE, lw=1.0, zorder=2)
    for j, color in enumerate(colors):
        ax.plot(record.traffic[:end, j, 0], record.traffic[:end, j, 1], color=color, lw=0.8, alpha=0.6, zorder=2)
    centre = LANE_WIDTH * (lanes - 1) / 2
    for n, k in enumerate(idx):
        label = f"T{n}"
        # ego labels face the road centre, traffic labels the road edge, so they never share a spot
        ego_side = 1.0 if record.ego[k, 1] <= centre else -1.0
        _draw_vehicle(ax, record.ego[k, :3], EGO_BLUE, label, 0.0, ego_side)
        for j, color in enumerate(colors):
            row = record.traffic[k, j]
            side = -1.0 if row[1] <= centre else 1.0
            _draw_vehicle(ax, np.array([row[0], row[1], _traffic_heading(row)]), color, label, inflate, side)


def _legend_handles(inflate: float, sigma: float, k_sigma: float, extra: Sequence[Any] = ()) -> list[Any]:
    from matplotlib.patches import Patch

    return [
        Patch(facecolor=EGO_BLUE, edgecolor="black", label="autonomous vehicle"),
        Patch(facecolor=FRONT_GREEN, edgecolor="black", label="front vehicle"),
        Patch(facecolor=SIDE_RED, edgecolor="black", label="side vehicle"),
        Patch(
            facecolor="0.6",
            alpha=0.3,
            edgecolor="0.3",
            ls="--",
            label=f"uncertainty: extent + {k_sigma:g}$\\sigma$ = {inflate:.2f} m ($\\sigma$ = {sigma:g} m)",
        ),
        *extra,
    ]


def _shade_states(ax: Any, record: EpisodeRecord) -> list[Any]:
    """Shade SLOW-DOWN / OVERTAKE / STOP periods; returns legend handles."""
    from matplotlib.patches import Patch

    colors = {"SLOW-DOWN": "#f5c57a", "OVERTAKE": "#b9e3b0", "STOP": "#f2a0a0"}
    used: dict[str, Any] = {}
    for state, t0, t1 in state_intervals(record):
        key = next((c for c in colors if state.endswith(c)), None)
        if key is None:
            continue
        ax.axvspan(t0, t1, color=colors[key], alpha=0.35, lw=0, zorder=0)
        used.setdefault(key, Patch(color=colors[key], alpha=0.35, label=f"state {key}"))
    return list(used.values())


def _mark_times(ax: Any, times: np.ndarray) -> None:
    for n, t in enumerate(times):
        ax.axvline(t, color="0.4", lw=0.6, ls=":", zorder=1)
        ax.text(t, 1.0, f"T{n}", transform=ax.get_xaxis_transform(), ha="center", va="bottom", fontsize=7, color="0.3")


def _plot_speed_acceleration(ax: Any, record: EpisodeRecord, snap_t: np.ndarray, title: str) -> None:
    """Speed (blue) and acceleration (green) as executed, with the time-scaled plan's reference dashed."""
    shade = _shade_states(ax, record)
    t_step = record.t[:-1]
    lv = ax.plot(record.t, record.ego[:, 3], color=EGO_BLUE, lw=1.6, label="speed (executed)")
    lvp = ax.plot(t_step, record.planned["v"], color=EGO_BLUE, lw=0.9, ls="--", label="speed (plan)")
    ax.set_ylabel("speed [m/s]", color=EGO_BLUE)
    ax.set_xlabel("time [s]")
    ax2 = ax.twinx()
    la = ax2.step(t_step, record.acceleration, where="post", color=FRONT_GREEN, lw=1.3, label="acceleration (executed)")
    lap = ax2.plot(t_step, record.planned["a"], color=FRONT_GREEN, lw=0.9, ls="--", label="acceleration (plan)")
    ax2.set_ylabel("acceleration [m/s$^2$]", color=FRONT_GREEN)
    ax2.axhline(0.0, color=FRONT_GREEN, lw=0.4, alpha=0.5)
    _mark_times(ax, snap_t)
    ax.set_xlim(record.t[0], record.t[-1])
    ax.legend(
        handles=[*lv, *lvp, *la, *lap, *shade], loc="upper left", bbox_to_anchor=(0.0, -0.2), ncol=5, framealpha=0.9
    )
    ax.set_title(title)


# --------------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------------


def _k_sigma() -> float:
    from planners import PlannerConfig

    return float(PlannerConfig().vo.k_sigma)


def _jump_text(j: dict[str, float]) -> str:
    return (
        f"max change per 0.1 s step: speed {j['speed_mps']:.2f} m/s, acceleration "
        f"{j['acceleration_mps2']:.2f} m/s$^2$, yaw rate {j['yaw_rate_radps']:.3f} rad/s"
    )


def plot_fig7(record: EpisodeRecord, path: Path, sigma: float = FIGURE_SIGMA) -> dict[str, Any]:
    """Fig. 7: overtaking with a side vehicle: (a) positions at T0..T4, (b) speed/acceleration, (c) yaw rate."""
    plt = _pyplot()
    k_sigma = _k_sigma()
    inflate = k_sigma * sigma
    idx = snapshot_indices(record.t, 5)
    jumps = continuity_jumps(record)
    with plt.rc_context(_RC):
        fig, axes = plt.subplots(3, 1, figsize=(10, 9.2), gridspec_kw={"height_ratios": [1.25, 1, 0.8]})
        _draw_snapshots(axes[0], record, idx, inflate, lanes=2)
        axes[0].legend(
            handles=_legend_handles(inflate, sigma, k_sigma),
            loc="upper left",
            ncol=4,
            bbox_to_anchor=(0.0, -0.28),
            framealpha=0.9,
        )
        outcome = "collision" if record.crashed else ("overtake completed" if record.success else "time out")
        axes[0].set_title(
            f"(a) {record.env_id}: positions at T0..T4 = "
            + ", ".join(f"{record.t[k]:.1f}" for k in idx)
            + f" s ({outcome})"
        )
        _plot_speed_acceleration(
            axes[1], record, record.t[idx], "(b) velocity (blue) and acceleration (green) of the autonomous vehicle"
        )
        ax = axes[2]
        _shade_states(ax, record)
        ax.step(record.t[:-1], record.yaw_rate, where="post", color=EGO_BLUE, lw=1.3, label="yaw rate (executed)")
        ax.plot(record.t[:-1], record.planned["yaw_rate"], color="black", lw=0.9, ls="--", label="yaw rate (plan)")
        ax.axhline(0.0, color="0.5", lw=0.4)
        _mark_times(ax, record.t[idx])
        ax.set_xlim(record.t[0], record.t[-1])
        ax.set_xlabel("time [s]")
        ax.set_ylabel("yaw rate [rad/s]")
        ax.legend(loc="upper left", bbox_to_anchor=(0.0, -0.25), ncol=2, framealpha=0.9)
        ax.set_title("(c) angular velocity; " + _jump_text(jumps))
        fig.tight_layout()
        _save(fig, path)
    return {
        "snapshot_times_s": [round(float(record.t[k]), 2) for k in idx],
        "continuity_max_jump": _round(jumps),
        "success": record.success,
        "collision": record.crashed,
        "duration_s": round(record.duration, 2),
        "min_bumper_gap_m": round(min_bumper_gap(record), 3),
        "sigma_m": sigma,
        "k_sigma": k_sigma,
        "inflation_m": round(inflate, 3),
        "states": sorted(set(record.states)),
        "scenario": record.scenario,
    }


def plot_fig8(record: EpisodeRecord, path: Path, sigma: float = FIGURE_SIGMA) -> dict[str, Any]:
    """Fig. 8: slow-down scenario: (a) positions at T0..T4, (b) speed and acceleration."""
    plt = _pyplot()
    k_sigma = _k_sigma()
    inflate = k_sigma * sigma
    idx = snapshot_indices(record.t, 5)
    slow = [(s, a, b) for s, a, b in state_intervals(record) if s.endswith("SLOW-DOWN")]
    slow_time = sum(b - a for _, a, b in slow)
    front = _front_index(record)
    v_front = float(record.traffic[0, front, 2]) if front is not None else math.nan
    with plt.rc_context(_RC):
        fig, axes = plt.subplots(2, 1, figsize=(10, 6.6), gridspec_kw={"height_ratios": [1.25, 1]})
        _draw_snapshots(axes[0], record, idx, inflate, lanes=2)
        axes[0].legend(
            handles=_legend_handles(inflate, sigma, k_sigma),
            loc="upper left",
            ncol=4,
            bbox_to_anchor=(0.0, -0.28),
            framealpha=0.9,
        )
        outcome = (
            "collision" if record.crashed else ("overtake completed" if record.success else "no collision, time out")
        )
        axes[0].set_title(
            f"(a) {record.env_id}: positions at T0..T4 = "
            + ", ".join(f"{record.t[k]:.1f}" for k in idx)
            + f" s ({outcome})"
        )
        _plot_speed_acceleration(
            axes[1],
            record,
            record.t[idx],
            f"(b) velocity and acceleration: SLOW-DOWN for {slow_time:.1f} s, "
            f"min speed {record.ego[:, 3].min():.2f} m/s (front vehicle {v_front:.1f} m/s)",
        )
        fig.tight_layout()
        _save(fig, path)
    return {
        "snapshot_times_s": [round(float(record.t[k]), 2) for k in idx],
        "slow_down_s": round(slow_time, 2),
        "first_slow_down_s": round(slow[0][1], 2) if slow else None,
        "first_overtake_s": next((round(a, 2) for s, a, _ in state_intervals(record) if s.endswith("OVERTAKE")), None),
        "min_speed_mps": round(float(record.ego[:, 3].min()), 3),
        "front_speed_mps": v_front,
        "success": record.success,
        "collision": record.crashed,
        "duration_s": round(record.duration, 2),
        "min_bumper_gap_m": round(min_bumper_gap(record), 3),
        "continuity_max_jump": _round(continuity_jumps(record)),
        "states": sorted(set(record.states)),
        "scenario": record.scenario,
    }


def _front_index(record: EpisodeRecord) -> int | None:
    from overtake_env.scenario import front_vehicle_index

    return front_vehicle_index(record.scenario) if record.scenario else None


def _plan_path(plan: Any, x0: float, samples: int = 200) -> np.ndarray:
    """The executed candidate's path (k, 2) in road coordinates."""
    xy = plan.family.subset([plan.candidate]).derivatives(np.linspace(0.0, 1.0, samples), 0)[0][0]
    return xy + np.array([x0, 0.0])


def plot_fig9(comp: ScalingComparison, path: Path, sigma: float = FIGURE_SIGMA) -> dict[str, Any]:
    """Fig. 9: the T0 plan driven (a) with velocity scaling s (collision-free), (b) at s = 1 (collision, circled)."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Ellipse

    plt = _pyplot()
    k_sigma = _k_sigma()
    inflate = k_sigma * sigma
    un, sc = comp.unscaled_run, comp.scaled_run
    t_c = un.collision_time
    t_end = t_c if math.isfinite(t_c) else un.duration
    x0 = float(comp.scenario["ego"]["x"])
    path_xy = _plan_path(comp.plan, x0)
    idx_un = snapshot_indices(un.t, 4)
    idx_sc = snapshot_indices(sc.t, 4, t_end=t_end)
    xs = np.concatenate(
        [un.ego[idx_un, 0], sc.ego[idx_sc, 0], un.traffic[idx_un, :, 0].ravel(), sc.traffic[idx_sc, :, 0].ravel()]
    )
    x_range = (float(xs.min()) - 8.0, float(xs.max()) + 8.0)
    with plt.rc_context(_RC):
        fig, axes = plt.subplots(2, 1, figsize=(10, 6.8))
        for ax, run, idx, title in (
            (
                axes[0],
                sc,
                idx_sc,
                f"(a) with velocity scaling: s = {comp.s:.3f} (v_target = {comp.s * comp.desired_speed:.2f} m/s): "
                + (
                    "collision"
                    if sc.crashed
                    else f"no collision (min gap {min_bumper_gap(sc):.2f} m in {sc.duration:.1f} s"
                    + (", overtake completed)" if sc.success else ")")
                ),
            ),
            (
                axes[1],
                un,
                idx_un,
                f"(b) without velocity scaling: s = 1 (v_target = {comp.desired_speed:.1f} m/s): "
                + (f"collision at t = {t_c:.1f} s" if un.crashed else "no collision"),
            ),
        ):
            ax.plot(path_xy[:, 0], path_xy[:, 1], color="0.25", lw=0.9, ls=(0, (4, 3)), zorder=2)
            k_last = int(idx[-1])
            _draw_snapshots(ax, run, idx, inflate, lanes=2, x_range=x_range, path_until=k_last)
            ax.set_title(
                title + "\nT0..T3 = " + ", ".join(f"{run.t[k]:.1f}" for k in idx) + " s; the T0 plan "
                "driven by the tracker without replanning"
            )
        extra = [
            Line2D([], [], color="0.25", lw=0.9, ls=(0, (4, 3)), label=f"planned path (candidate {comp.candidate})")
        ]
        if un.crashed and un.collided_with is not None:
            e = un.ego[-1, :2]
            o = un.traffic[-1, un.collided_with, :2]
            centre = 0.5 * (e + o)
            axes[1].add_patch(
                Ellipse(
                    tuple(centre),
                    width=abs(e[0] - o[0]) + LENGTH + 4.0,
                    height=abs(e[1] - o[1]) + WIDTH + 1.5,
                    facecolor="#8ecbff",
                    alpha=0.45,
                    edgecolor="#1f77b4",
                    lw=1.5,
                    zorder=5,
                )
            )
            axes[1].plot(*centre, marker="x", color="#1f77b4", ms=9, mew=2, zorder=6)
            extra.append(Line2D([], [], marker="o", color="#8ecbff", mec="#1f77b4", ls="", ms=10, label="collision"))
        axes[1].legend(
            handles=_legend_handles(inflate, sigma, k_sigma, extra),
            loc="upper left",
            ncol=3,
            bbox_to_anchor=(0.0, -0.3),
            framealpha=0.9,
        )
        fig.tight_layout()
        _save(fig, path)
    return {
        "scenario": comp.scenario,
        "candidate": comp.candidate,
        "s": round(comp.s, 4),
        "s_res_second_pass": round(comp.s_pass, 4),
        "nominal_speed_mps": round(comp.nominal_speed, 3),
        "desired_speed_mps": comp.desired_speed,
        "v0_mps": comp.v0,
        "scaled": {
            "collision": sc.crashed,
            "success": sc.success,
            "duration_s": round(sc.duration, 2),
            "min_bumper_gap_m": round(min_bumper_gap(sc), 3),
        },
        "unscaled": {
            "collision": un.crashed,
            "collision_time_s": None if not un.crashed else round(t_c, 2),
            "collided_with": None
            if un.collided_with is None
            else ("front" if un.collided_with == _front_index(un) else "side"),
            "collision_point_m": None if not un.crashed else [round(float(v), 2) for v in un.ego[-1, :2]],
            "time_scaling_status": comp.unscaled_status,
        },
    }


def plot_fig10(comp: ScalingComparison, path: Path) -> dict[str, Any]:
    """Fig. 10: velocity profile of the chosen candidate, unscaled (s = 1, black) vs scaled (blue), eqs. 8-15."""
    plt = _pyplot()
    with plt.rc_context(_RC):
        fig, ax = plt.subplots(figsize=(8, 4.4))
        ax.plot(comp.unscaled.t, comp.unscaled.v, color="black", lw=1.8, label="unscaled (s = 1), planned")
        ax.plot(comp.scaled.t, comp.scaled.v, color=EGO_BLUE, lw=1.8, label=f"scaled (s = {comp.s:.3f}), planned")
        ax.plot(
            comp.unscaled_run.t, comp.unscaled_run.ego[:, 3], color="black", lw=0.8, ls=":", label="unscaled, driven"
        )
        ax.plot(comp.scaled_run.t, comp.scaled_run.ego[:, 3], color=EGO_BLUE, lw=0.8, ls=":", label="scaled, driven")
        for v, c in ((comp.desired_speed, "black"), (comp.s * comp.desired_speed, EGO_BLUE)):
            ax.axhline(v, color=c, lw=0.5, ls="--", alpha=0.6)
        if comp.unscaled_run.crashed:
            t_c = comp.unscaled_run.collision_time
            ax.plot(
                t_c,
                comp.unscaled_run.ego[-1, 3],
                marker="x",
                color=SIDE_RED,
                ms=9,
                mew=2,
                ls="",
                label=f"collision of the unscaled run (t = {t_c:.1f} s)",
            )
        ax.set_xlabel("time [s]")
        ax.set_ylabel("speed [m/s]")
        ax.set_title(
            f"Velocity profiles of candidate {comp.candidate} from the time scaling "
            f"(v_target = s x {comp.desired_speed:g} m/s, v0 = {comp.v0:g} m/s)"
        )
        ax.legend(loc="upper left", bbox_to_anchor=(0.0, -0.16), ncol=3, framealpha=0.9)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        _save(fig, path)
    return {
        "unscaled_duration_s": round(comp.unscaled.duration, 3),
        "scaled_duration_s": round(comp.scaled.duration, 3),
        "unscaled_final_speed_mps": round(float(comp.unscaled.v[-1]), 3),
        "scaled_final_speed_mps": round(float(comp.scaled.v[-1]), 3),
        "unscaled_max_speed_mps": round(float(comp.unscaled.v.max()), 3),
        "scaled_max_speed_mps": round(float(comp.scaled.v.max()), 3),
    }


def candidate_class(comp: ScalingComparison, m: int = DEFAULT_CLASS_SIZE) -> tuple[np.ndarray, str]:
    """Family indices of the blue class of Fig. 1 and its label (section III-B): the SVM-predicted
    class when a selector ran, else the class of ``m`` adjacent candidates holding the selected one."""
    from planners.primitives import OVERTAKE, class_members, class_of

    plan = comp.plan
    family = plan.family
    if comp.predicted_class is not None:
        note = "" if len(comp.predicted_class) else " (none: no overtake predicted)"
        return comp.predicted_class, f"class predicted by the SVM selector{note}"
    overtaking = np.flatnonzero(family.kind == OVERTAKE)
    if plan.candidate < 1 or family.kind[plan.candidate] != OVERTAKE:
        return np.array([], dtype=int), "class of the selected candidate (none: not an overtaking candidate)"
    j = int(plan.candidate) - int(overtaking[0])  # overtaking index of the family index
    members = class_members(int(class_of(j, m)), m, len(overtaking)) + int(overtaking[0])
    return members, f"class of the selected candidate (m = {m} adjacent; no selector model)"


def plot_fig1(comp: ScalingComparison, path: Path, selector_note: str, sigma: float = FIGURE_SIGMA) -> dict[str, Any]:
    """Fig. 1: all candidates (black), the selector's class (blue) and the selected trajectory (red)."""
    from matplotlib.lines import Line2D

    plt = _pyplot()
    plan = comp.plan
    x0 = float(comp.scenario["ego"]["x"])
    xy = plan.family.derivatives(np.linspace(0.0, 1.0, 150), 0)[0] + np.array([x0, 0.0])  # (N, k, 2)
    members, class_label = candidate_class(comp)
    k_sigma = _k_sigma()
    inflate = k_sigma * sigma
    run = comp.scaled_run
    with plt.rc_context(_RC):
        fig, ax = plt.subplots(figsize=(10, 4.3))
        x_range = (x0 - 8.0, float(xy[..., 0].max()) + 5.0)
        _draw_road(ax, 2, x_range)
        ax.plot(xy[..., 0].T, xy[..., 1].T, color="black", lw=0.5, alpha=0.55, zorder=2)
        if len(members):
            ax.plot(xy[members, :, 0].T, xy[members, :, 1].T, color="#1f77ff", lw=1.1, zorder=3)
        ax.plot(xy[plan.candidate, :, 0], xy[plan.candidate, :, 1], color=SIDE_RED, lw=2.4, zorder=4)
        colors = _traffic_colors(run)
        _draw_vehicle(ax, run.ego[0, :3], EGO_BLUE, None, 0.0, 1.0)
        for j, color in enumerate(colors):
            row = run.traffic[0, j]
            _draw_vehicle(
                ax, np.array([row[0], row[1], 0.0]), color if color == FRONT_GREEN else "#ff9896", None, inflate, -1.0
            )
        handles = [
            Line2D(
                [],
                [],
                color="black",
                lw=0.8,
                label=f"heuristic perturbation: all {len(plan.family)} candidates "
                f"({len(plan.family) - 1} overtaking + lane keeping)",
            ),
            Line2D([], [], color="#1f77ff", lw=1.2, label=f"{class_label} ({len(members)})"),
            Line2D([], [], color=SIDE_RED, lw=2.4, label=f"selected (candidate {plan.candidate}, s = {comp.s:.3f})"),
            *_legend_handles(inflate, sigma, k_sigma)[:3],
        ]
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(0.0, -0.25), ncol=2, framealpha=0.9)
        ax.set_title(
            f"Candidate overtaking trajectories at T0 (ego x = {x0:g} m, v = {comp.v0:g} m/s)\n{selector_note}"
        )
        fig.tight_layout()
        _save(fig, path)
    return {
        "n_candidates": len(plan.family),
        "class_members": [int(i) for i in members],
        "class_label": class_label,
        "selected": int(plan.candidate),
        "selector": selector_note,
        "selector_label": comp.selector_label,
        "searched_count": int(len(plan.searched)),
    }


def _round(d: dict[str, float], digits: int = 4) -> dict[str, float]:
    return {k: round(float(v), digits) for k, v in d.items()}


# --------------------------------------------------------------------------------------------
# Videos
# --------------------------------------------------------------------------------------------


def road_to_pixels(surface: Any, xy: np.ndarray) -> np.ndarray:
    """Road coordinates (k, 2) [m] -> pixel (column, row) (k, 2) of a highway-env ``WorldSurface``:
    its ``pos2pix`` vectorised, ``int((world - origin) * scaling)`` (truncation as ``int()`` does)."""
    xy = np.asarray(xy, dtype=float)
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise ValueError(f"xy must have shape (k, 2), got {xy.shape}")
    return np.trunc((xy - np.asarray(surface.origin, dtype=float)) * float(surface.scaling)).astype(int)


def _frame_with_plan(env: Any, plan_entry: tuple[int, float, Any], state: str, t: float) -> np.ndarray:
    """Render the env and draw the current plan (red polyline, road coordinates -> pixels) and a caption."""
    import pygame

    env.render()
    viewer = env.unwrapped.viewer
    surface = viewer.sim_surface
    _, x0, plan = plan_entry
    if plan is not None:
        traj = plan.trajectory
        px = road_to_pixels(surface, np.stack([traj.x + x0, traj.y], axis=1))
        if len(px) >= 2:
            pygame.draw.lines(surface, PLAN_COLOR, False, px.tolist(), 2)
    if not pygame.font.get_init():
        pygame.font.init()
    font = pygame.font.Font(None, 20)
    text = f"t = {t:4.1f} s   {state}   plan: {getattr(plan, 'kind', '-')}"
    surface.blit(font.render(text, True, (10, 10, 10)), (6, 4))
    return viewer.get_image()


def write_video(frames: Sequence[np.ndarray], path: Path, fps: int = 10) -> Path:
    """H.264 MP4 (yuv420p, CRF 30, bit-exact flags) of RGB frames."""
    import imageio.v2 as imageio

    if not frames:
        raise ValueError("write_video needs at least one frame")
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = imageio.get_writer(
        str(path),
        format="FFMPEG",
        mode="I",
        fps=fps,
        codec="libx264",
        pixelformat="yuv420p",
        macro_block_size=8,
        quality=None,
        output_params=[
            "-crf",
            "30",
            "-preset",
            "medium",
            "-threads",
            "1",
            "-fflags",
            "+bitexact",
            "-flags:v",
            "+bitexact",
            "-map_metadata",
            "-1",
        ],
    )
    try:
        for frame in frames:
            writer.append_data(np.ascontiguousarray(frame))
    finally:
        writer.close()
    return path


# --------------------------------------------------------------------------------------------
# Entry points
# --------------------------------------------------------------------------------------------

FIGURE_NAMES = ("fig7", "fig8", "fig9", "fig10", "fig1")


def reproduce(
    out_dir: Path | str = DEFAULT_OUT,
    *,
    figures: Sequence[str] = FIGURE_NAMES,
    videos: bool = True,
    video_env_ids: Sequence[str] | None = None,
    video_max_time: float = VIDEO_MAX_TIME,
    use_selector: bool = True,
    write_summary: bool = True,
) -> dict[str, Any]:
    """Write the figures (and videos) under ``out_dir``; returns ``{"files": {name: path}, "summary":
    {numbers, as in figures.json}, "data": {"fig7"/"fig8": EpisodeRecord, "comparison":
    ScalingComparison, "video_<id>": EpisodeRecord}}``.

    ``figures`` picks a subset of :data:`FIGURE_NAMES`; ``use_selector=False`` ignores a trained
    selector model (Fig. 1 then shows the class of the selected candidate).
    """
    unknown = set(figures) - set(FIGURE_NAMES)
    if unknown:
        raise ValueError(f"unknown figure(s) {sorted(unknown)}; expected a subset of {list(FIGURE_NAMES)}")
    if isinstance(video_max_time, bool) or not isinstance(video_max_time, (int, float)) or not video_max_time > 0:
        raise ValueError(f"video_max_time must be a positive number of seconds, got {video_max_time!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    factory, selector_note = resolve_planner(use_selector)
    files: dict[str, Path] = {}
    data: dict[str, Any] = {}
    summary: dict[str, Any] = {
        "command": COMMAND,
        "sigma_m": FIGURE_SIGMA,
        "seed": FIGURE_SEED,
        "selector": selector_note,
    }
    try:
        from overtake_env import __version__

        summary["version"] = __version__
    except ImportError:
        pass
    if "fig7" in figures:
        rec = data["fig7"] = record_episode("overtake-v0", OVERTAKE_SCENARIO, factory=factory)
        files["fig7"] = out / "fig7_overtake.png"
        summary["fig7"] = plot_fig7(rec, files["fig7"])
    if "fig8" in figures:
        rec = data["fig8"] = record_episode("overtake-slowdown-v0", SLOWDOWN_SCENARIO, factory=factory)
        files["fig8"] = out / "fig8_slowdown.png"
        summary["fig8"] = plot_fig8(rec, files["fig8"])
    if {"fig9", "fig10", "fig1"} & set(figures):
        comp = data["comparison"] = scaling_comparison(OVERTAKE_SCENARIO, factory=factory)
        if "fig9" in figures:
            files["fig9"] = out / "fig9_velocity_scaling.png"
            summary["fig9"] = plot_fig9(comp, files["fig9"])
        if "fig10" in figures:
            files["fig10"] = out / "fig10_velocity_profiles.png"
            summary["fig10"] = plot_fig10(comp, files["fig10"])
        if "fig1" in figures:
            files["fig1"] = out / "fig1_candidates.png"
            summary["fig1"] = plot_fig1(comp, files["fig1"], selector_note)
    if videos:
        from overtake_env import ENV_IDS

        summary["videos"] = {}
        for env_id in video_env_ids or list(ENV_IDS):
            if env_id not in ENV_IDS:
                raise ValueError(f"unknown env id {env_id!r} for a video; expected one of {list(ENV_IDS)}")
            rec = record_episode(
                env_id, VIDEO_SCENARIOS.get(env_id), factory=factory, max_time=video_max_time, render=True
            )
            name = f"video_{env_id}"
            data[name] = rec
            files[name] = write_video(rec.frames, out / f"{name}.mp4")
            summary["videos"][env_id] = {
                "file": files[name].name,
                "frames": len(rec.frames),
                "fps": 10,
                "success": rec.success,
                "collision": rec.crashed,
                "duration_s": round(rec.duration, 2),
                "scenario": rec.scenario,
                "states": [s for s, _, _ in state_intervals(rec)],
            }
    if write_summary:
        files["summary"] = out / "figures.json"
        files["summary"].write_text(json.dumps(_jsonable(summary), indent=2, sort_keys=True) + "\n")
    return {"files": files, "summary": summary, "data": data}


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else str(v)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, (np.bool_,)):
        return bool(value)
    if isinstance(value, Path):
        return str(value)
    return value


def main(argv: Sequence[str] | None = None) -> int:
    """CLI: ``python -m benchmarks.figures [--out DIR] [--figures fig7 ...] [--no-videos]``."""
    parser = argparse.ArgumentParser(
        prog="overtake-bench reproduce",
        description="Reproduce the paper's Fig. 1, 7, 8, 9, 10 and one episode video per env id.",
    )
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder (default results/figures)")
    parser.add_argument(
        "--figures", nargs="+", choices=FIGURE_NAMES, default=list(FIGURE_NAMES), help="subset of figures to draw"
    )
    parser.add_argument("--no-videos", action="store_true", help="skip the episode videos")
    parser.add_argument("--video-max-time", type=float, default=VIDEO_MAX_TIME, help="video length cap [s]")
    parser.add_argument("--no-selector", action="store_true", help="ignore a trained selector model")
    args = parser.parse_args(argv)
    result = reproduce(
        args.out,
        figures=args.figures,
        videos=not args.no_videos,
        video_max_time=args.video_max_time,
        use_selector=not args.no_selector,
    )
    for name, path in result["files"].items():
        size = Path(path).stat().st_size
        print(f"{name:>28s}  {path}  ({size / 1024:.1f} KiB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
