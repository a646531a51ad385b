"""Hard hand-made scenes (issue 19, acceptance 3): a named set of explicit scenarios replayed with
``env.reset(seed=NOISE_SEED, options={"scenario": spec})``, each at two perception-noise levels
(``noise_position_std`` 0.1 m, the default, and 0.3 m, the paper's Fig. 7 value), and a runner that
plays any registered policy on every scene with the harness's own episode loop and metrics
(:func:`benchmarks.runner._play`, :func:`benchmarks.metrics.episode_metrics`).

Kinds (:data:`KINDS`): a fast car closing from behind in the passing lane, a fast oncoming car, a
platoon of slow cars, a very slow (or stopped) front car, a close slow start, a three-lane squeeze,
a car alongside at matched speed (side by side behind slow traffic); plus ``unavoidable``: scenes
that no policy can drive without a collision (see below).

Feasibility rule. A scene is *feasible* unless it is declared infeasible by construction, with the
physical argument in its ``note`` (the ego's 5 m/s^2 acceleration/braking limit cannot open the gap
in time and the only lateral escape is occupied). Infeasible scenes are reported apart and excluded
from the collision count. The claim is checked both ways by the slow test
(``tests/test_hard_scenes.py``): ``idm-mobil`` (highway-env's IDM + MOBIL on the observation) must
drive every feasible scene without a collision -- the witness that a collision-free policy exists --
and must collide in every infeasible one.

Run: ``python -m benchmarks.hard_scenes [--policies paper,heuristic,idm-mobil,frenet] [--workers 1]
[--out results/hard_scenes]`` (or ``./run.sh bench hard_scenes ...``) -> ``hard_scenes.csv`` (one
row per scene and policy) and ``hard_scenes.md`` (summary per policy, then the per-scene outcomes).
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym

from overtake_env.scenario import EGO_START_X as E

KINDS = {
    "rear-fast": "a fast car closing from behind in the passing lane",
    "oncoming-fast": "a fast oncoming car in the passing lane (two-way road)",
    "platoon": "a platoon of slow cars",
    "very-slow-front": "a very slow or stopped front car",
    "close-start": "a close slow start (small gap to a much slower front car)",
    "squeeze": "a three-lane squeeze (traffic beside and ahead in the other lanes)",
    "side-by-side": "following slow traffic with a car alongside in the passing lane at about the ego's speed",
    "unavoidable": "no policy avoids a collision (infeasible by construction)",
}
"""Scene kind -> what it is."""
SIGMAS = (0.1, 0.3)
"""Perception noise levels [m] (``noise_position_std``); every situation is played at each."""
NOISE_SEED = 0
"""``reset`` seed of every scene: the scenario is explicit, the seed only draws the perception noise."""
DEFAULT_POLICIES = ("paper", "heuristic", "idm-mobil", "frenet")
DEFAULT_OUT = Path("results/hard_scenes")
WITNESS_POLICY = "idm-mobil"
"""The policy whose collision-free drive witnesses a feasible scene (see the module docstring)."""

__all__ = [
    "DEFAULT_POLICIES",
    "KINDS",
    "NOISE_SEED",
    "SIGMAS",
    "SITUATIONS",
    "WITNESS_POLICY",
    "HardScene",
    "Situation",
    "ScenarioReplay",
    "hard_scenes",
    "main",
    "run_hard_scenes",
    "run_scene",
    "summarize",
]


def _v(lane: int, x: float, speed: float, oncoming: bool = False) -> dict:
    out = {"lane": lane, "x": float(x), "speed": float(speed)}
    if oncoming:
        out["oncoming"] = True
    return out


def _spec(ego_lane: int, ego_speed: float, *vehicles: dict) -> dict:
    return {"ego": {"lane": ego_lane, "x": E, "speed": float(ego_speed)}, "vehicles": list(vehicles)}


@dataclass(frozen=True)
class Situation:
    """One hand-made situation: a slug name, its kind, env id, explicit scenario and a description;
    ``feasible`` False only by construction (the argument in ``note``)."""

    name: str
    kind: str
    env_id: str
    spec: dict
    note: str
    feasible: bool = True


@dataclass(frozen=True)
class HardScene:
    """A situation at one perception-noise level: what the runner plays."""

    situation: Situation
    sigma: float
    name: str = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "name", f"{self.situation.name}@sigma{self.sigma:g}")

    @property
    def kind(self) -> str:
        return self.situation.kind

    @property
    def env_id(self) -> str:
        return self.situation.env_id

    @property
    def spec(self) -> dict:
        return self.situation.spec

    @property
    def feasible(self) -> bool:
        return self.situation.feasible

    def env_config(self) -> dict:
        return {"noise_position_std": float(self.sigma)}


V0, TW, DN = "overtake-v0", "overtake-twoway-v0", "overtake-dense-v0"
RE, DR = "overtake-reactive-v0", "overtake-dense-reactive-v0"
# Two-lane ids: the ego drives in lane 1, lane 0 is the passing lane (oncoming on twoway). Dense ids: lanes 0-2.
SITUATIONS: tuple[Situation, ...] = (
    # --- a fast car closing from behind in the passing lane
    Situation("rear-fast-22mps-25m-behind", "rear-fast", V0,
              _spec(1, 14, _v(1, E + 35, 6), _v(0, E - 25, 22)),
              "passing-lane car 25 m behind at 22 m/s, front car 30 m ahead at 6 m/s: let it by, then pass"),
    Situation("rear-fast-26mps-60m-behind-close-front", "rear-fast", V0,
              _spec(1, 14, _v(1, E + 25, 6), _v(0, E - 60, 26)),
              "passing-lane car 60 m behind at 26 m/s while the front car (20 m gap) forces an early decision"),
    Situation("rear-fast-two-cars-behind", "rear-fast", V0,
              _spec(1, 13, _v(1, E + 32, 6), _v(0, E - 20, 20), _v(0, E - 50, 20)),
              "two passing-lane cars at 20 m/s, 20 m and 50 m behind: the gap between them is too short"),
    Situation("rear-fast-car-beside", "rear-fast", V0,
              _spec(1, 14, _v(1, E + 30, 6), _v(0, E, 17)),
              "a 17 m/s car exactly beside the ego in the passing lane at the start"),
    Situation("rear-fast-reactive-idm-behind", "rear-fast", RE,
              _spec(1, 14, _v(1, E + 35, 6), _v(0, E - 30, 20)),
              "reactive (IDM) traffic: a 20 m/s car 30 m behind in the passing lane"),
    # --- a fast oncoming car
    Situation("oncoming-20mps-200m", "oncoming-fast", TW,
              _spec(1, 14, _v(1, E + 35, 6), _v(0, E + 200, 20, oncoming=True)),
              "oncoming car 200 m ahead at 20 m/s (34 m/s closing): wait behind the front car, then pass"),
    Situation("oncoming-25mps-400m", "oncoming-fast", TW,
              _spec(1, 14, _v(1, E + 35, 7), _v(0, E + 400, 25, oncoming=True)),
              "oncoming car 400 m ahead at 25 m/s: a pass started at once meets it mid-manoeuvre"),
    Situation("oncoming-two-cars-250m-apart", "oncoming-fast", TW,
              _spec(1, 14, _v(1, E + 35, 6), _v(0, E + 150, 15, oncoming=True), _v(0, E + 400, 15, oncoming=True)),
              "two oncoming cars at 15 m/s, 150 m and 400 m ahead: pass in the window between them"),
    Situation("oncoming-18mps-120m-close-front", "oncoming-fast", TW,
              _spec(1, 14, _v(1, E + 20, 6), _v(0, E + 120, 18, oncoming=True)),
              "oncoming car 120 m ahead at 18 m/s and a front car 15 m ahead: brake, let it pass, then pass"),
    # --- a platoon of slow cars
    Situation("platoon-three-6mps-20m-apart", "platoon", V0,
              _spec(1, 14, _v(1, E + 30, 6), _v(1, E + 50, 6), _v(1, E + 70, 6)),
              "three cars at 6 m/s, 20 m apart (centres): no room to merge between them, pass all three"),
    Situation("platoon-four-7mps-18m-apart", "platoon", V0,
              _spec(1, 14, _v(1, E + 30, 7), _v(1, E + 48, 7), _v(1, E + 66, 7), _v(1, E + 84, 7)),
              "four cars at 7 m/s, 18 m apart: a long pass"),
    Situation("platoon-twoway-oncoming-500m", "platoon", TW,
              _spec(1, 14, _v(1, E + 30, 6), _v(1, E + 50, 6), _v(1, E + 70, 6), _v(0, E + 500, 15, oncoming=True)),
              "three cars at 6 m/s and an oncoming car 500 m ahead at 15 m/s: pass before it or after it"),
    Situation("platoon-dense-middle-lane", "platoon", DN,
              _spec(1, 14, _v(1, E + 30, 6), _v(1, E + 50, 6), _v(1, E + 70, 6), _v(0, E - 20, 14)),
              "three cars at 6 m/s in the middle lane, a 14 m/s car 20 m behind in the left lane"),
    Situation("platoon-reactive-idm-fast-car-behind", "platoon", RE,
              _spec(1, 14, _v(1, E + 30, 6), _v(1, E + 55, 6), _v(1, E + 80, 6), _v(0, E - 30, 16)),
              "reactive (IDM, no lane changes): three 6 m/s cars 25 m apart, a 16 m/s car 30 m behind in the "
              "passing lane"),
    # --- a very slow front car
    Situation("very-slow-front-1mps", "very-slow-front", V0,
              _spec(1, 14, _v(1, E + 35, 1)),
              "front car at 1 m/s, 30 m ahead (13 m/s closing)"),
    Situation("stopped-front-with-car-behind-left", "very-slow-front", V0,
              _spec(1, 14, _v(1, E + 55, 0), _v(0, E - 50, 15)),
              "stopped car 50 m ahead, a 15 m/s car 50 m behind in the passing lane"),
    Situation("stopped-front-twoway-oncoming-300m", "very-slow-front", TW,
              _spec(1, 14, _v(1, E + 50, 0), _v(0, E + 300, 15, oncoming=True)),
              "stopped car 45 m ahead, an oncoming car 300 m ahead at 15 m/s"),
    Situation("very-slow-front-dense-right-lane", "very-slow-front", DN,
              _spec(2, 14, _v(2, E + 40, 1.5), _v(1, E + 80, 8)),
              "ego in the right lane behind a 1.5 m/s car, a slow car ahead in the middle lane"),
    # --- a close slow start
    Situation("close-start-8m-gap", "close-start", V0,
              _spec(1, 14, _v(1, E + 13, 6)),
              "front car 8 m ahead (bumper gap) at 6 m/s, ego at 14 m/s: brake hard or swerve now"),
    Situation("close-start-car-beside", "close-start", V0,
              _spec(1, 14, _v(1, E + 15, 6), _v(0, E - 2, 13)),
              "front car 10 m ahead at 6 m/s and a 13 m/s car beside in the passing lane: brake"),
    Situation("close-start-twoway-oncoming", "close-start", TW,
              _spec(1, 14, _v(1, E + 15, 6), _v(0, E + 250, 15, oncoming=True)),
              "front car 10 m ahead at 6 m/s, an oncoming car 250 m ahead at 15 m/s"),
    Situation("close-start-dense-boxed-in", "close-start", DN,
              _spec(1, 14, _v(1, E + 13, 6), _v(0, E + 2, 12), _v(2, E - 4, 12)),
              "middle lane, front car 8 m ahead at 6 m/s, 12 m/s cars beside in both other lanes"),
    # --- a three-lane squeeze
    Situation("squeeze-both-sides-beside", "squeeze", DN,
              _spec(1, 12, _v(1, E + 35, 6), _v(0, E - 2, 13), _v(2, E + 2, 13)),
              "middle lane, slow front car, 13 m/s cars beside on both sides that pull ahead slowly"),
    Situation("squeeze-right-lane-two-over", "squeeze", DN,
              _spec(2, 14, _v(2, E + 35, 6), _v(1, E + 50, 7)),
              "right lane, slow front car, a slow car ahead in the middle lane: pass in the narrow window"),
    Situation("squeeze-slow-cars-ahead-both-sides", "squeeze", DN,
              _spec(1, 14, _v(1, E + 35, 6), _v(0, E + 90, 9), _v(2, E + 100, 9)),
              "middle lane, slow front car, 9 m/s cars ahead in both other lanes"),
    Situation("squeeze-fast-left-slow-right", "squeeze", DN,
              _spec(1, 14, _v(1, E + 35, 6), _v(0, E - 30, 22), _v(2, E + 40, 6.5)),
              "middle lane: a 22 m/s car closing from behind on the left, a 6.5 m/s car on the right"),
    Situation("squeeze-dense-reactive-mobil", "squeeze", DR,
              _spec(1, 14, _v(1, E + 32, 6), _v(0, E - 5, 12), _v(2, E + 5, 12), _v(0, E + 90, 8)),
              "reactive (IDM + MOBIL): middle lane, 12 m/s cars beside on both sides, a slow car ahead left"),
    # --- side by side behind slow traffic: pull ahead of (or drop behind) the car alongside to pass
    Situation("side-by-side-matched-speed", "side-by-side", DN,
              _spec(0, 5.0, _v(1, E + 1, 5.6), _v(0, E + 40, 5.3), _v(1, E + 90, 5.2)),
              "left lane at 5 m/s, a 5.3 m/s car 35 m ahead, a 5.6 m/s car alongside in the middle lane"),
    Situation("side-by-side-car-just-behind", "side-by-side", DN,
              _spec(0, 5.8, _v(1, E - 4, 5.6), _v(0, E + 28, 5.3), _v(1, E + 73, 5.2)),
              "left lane at 5.8 m/s, a 5.3 m/s car 23 m ahead, a 5.6 m/s car 4 m behind in the middle lane"),
    Situation("side-by-side-middle-lane-both-sides", "side-by-side", DN,
              _spec(1, 6.0, _v(1, E + 35, 5.5), _v(0, E + 2, 6.0), _v(2, E - 3, 5.8), _v(0, E + 120, 6.5)),
              "middle lane behind a 5.5 m/s car, 6 m/s cars alongside on both sides"),
    Situation("side-by-side-reactive", "side-by-side", DR,
              _spec(0, 5.5, _v(1, E, 5.8), _v(0, E + 35, 5.3), _v(1, E + 100, 6.0)),
              "reactive (IDM + MOBIL): left lane behind a 5.3 m/s car, a 5.8 m/s car alongside in the middle lane"),
    # --- infeasible by construction
    Situation("unavoidable-front-3m-boxed-in", "unavoidable", DN,
              _spec(1, 15, _v(1, E + 8, 5), _v(0, E, 15), _v(2, E, 15)),
              "middle lane, front car 3 m ahead (bumper gap) closing at 10 m/s: even at the 5 m/s^2 brake limit "
              "the ego would close 10 m before it stops closing (contact after 0.32 s), and 15 m/s cars beside "
              "in both other lanes block every lateral escape", feasible=False),
    Situation("unavoidable-rear-30mps-6m-behind-boxed-in", "unavoidable", DN,
              _spec(1, 12, _v(1, E + 30, 6), _v(1, E - 11, 30), _v(0, E + 2, 12), _v(2, E - 2, 12)),
              "middle lane, a constant-velocity car 6 m behind (bumper gap) at 30 m/s (18 m/s closing): even at "
              "the 5 m/s^2 limit it closes 6 m within 0.36 s, and 12 m/s cars beside in both other lanes block "
              "every lateral escape (rear-ended: not the ego's fault)", feasible=False),
)


def hard_scenes(sigmas: Sequence[float] = SIGMAS) -> list[HardScene]:
    """Every situation at every noise level (situation order, then sigma)."""
    return [HardScene(s, float(sigma)) for s in SITUATIONS for sigma in sigmas]


def scene_by_name(name: str) -> HardScene:
    for scene in hard_scenes():
        if scene.name == name:
            return scene
    raise ValueError(f"unknown hard scene {name!r}")


class ScenarioReplay(gym.Wrapper):
    """An env whose every ``reset`` replays the explicit scenario ``spec`` (the seed still draws the noise)."""

    def __init__(self, env: Any, spec: dict) -> None:
        super().__init__(env)
        self.spec_to_replay = spec

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> Any:
        return self.env.reset(seed=seed, options={**(options or {}), "scenario": self.spec_to_replay})


# --------------------------------------------------------------------------- running

ROW_KEYS = ("scene", "situation", "kind", "env_id", "sigma", "feasible", "policy")
ROW_METRICS = ("outcome", "collision", "at_fault_collision", "success", "timeout", "offroad", "steps",
               "time_to_complete_s", "progress_m", "min_ttc_s", "comfortable", "max_abs_lon_jerk_mps3",
               "fallbacks", "planning_time_median_s", "wall_time_s")
CSV_FIELDS = (*ROW_KEYS, *ROW_METRICS)


def run_scene(policy_name: str, scene: HardScene) -> dict[str, Any]:
    """Play ``policy_name`` on one scene (fresh env and policy) with the harness's episode loop; one row."""
    from benchmarks.policies import make_policy, policy_env_config
    from benchmarks.runner import _make_env, _play

    config = policy_env_config(policy_name, scene.env_config())
    env = ScenarioReplay(_make_env(scene.env_id, config), scene.spec)
    try:
        policy = make_policy(policy_name, scene.env_id, scene.env_config())
        metrics = _play(env, policy, NOISE_SEED)
    finally:
        env.close()
    row = {"scene": scene.name, "situation": scene.situation.name, "kind": scene.kind, "env_id": scene.env_id,
           "sigma": scene.sigma, "feasible": scene.feasible, "policy": policy_name,
           **metrics, "timeout": metrics["outcome"] == "timeout"}
    return {k: row[k] for k in CSV_FIELDS}


def _task(args: tuple[str, str]) -> dict[str, Any]:
    policy_name, scene_name = args
    return run_scene(policy_name, scene_by_name(scene_name))


def run_hard_scenes(policies: Sequence[str], scenes: Sequence[HardScene] | None = None, workers: int = 1,
                    progress: bool = True) -> list[dict[str, Any]]:
    """Rows of every (policy, scene), in policy then scene order."""
    from benchmarks.backends import local_backend

    scenes = hard_scenes() if scenes is None else list(scenes)
    tasks = [(p, s.name) for p in policies for s in scenes]
    by_key: dict[tuple[str, str], dict[str, Any]] = {}
    start = time.monotonic()
    for row in local_backend(_task, tasks, int(workers)):
        by_key[(row["policy"], row["scene"])] = row
        if progress:
            print(f"[hard_scenes] {len(by_key)}/{len(tasks)} {row['policy']:>10} {row['scene']}: {row['outcome']} "
                  f"({time.monotonic() - start:.0f} s)", file=sys.stderr, flush=True)
    return [by_key[t] for t in tasks]


def summarize(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per policy: counts over the feasible scenes (all, sigma 0.1, sigma 0.3) and the infeasible ones."""
    out = []
    for policy in dict.fromkeys(r["policy"] for r in rows):
        mine = [r for r in rows if r["policy"] == policy]
        feasible = [r for r in mine if r["feasible"]]
        entry: dict[str, Any] = {"policy": policy, "feasible": len(feasible)}
        for key in ("collision", "at_fault_collision", "success", "timeout", "offroad"):
            entry[key] = sum(bool(r[key]) for r in feasible)
        for sigma in SIGMAS:
            at = [r for r in feasible if math.isclose(float(r["sigma"]), sigma)]
            entry[f"collision@{sigma:g}"] = sum(bool(r["collision"]) for r in at)
            entry[f"success@{sigma:g}"] = sum(bool(r["success"]) for r in at)
        infeasible = [r for r in mine if not r["feasible"]]
        entry["infeasible"] = len(infeasible)
        entry["infeasible_collision"] = sum(bool(r["collision"]) for r in infeasible)
        entry["infeasible_at_fault"] = sum(bool(r["at_fault_collision"]) for r in infeasible)
        out.append(entry)
    return out


def _git_commit() -> str:
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True,
                              cwd=Path(__file__).resolve().parents[1]).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "planners", "overtake_env", "benchmarks"],
                               capture_output=True, text=True, check=True,
                               cwd=Path(__file__).resolve().parents[1]).stdout.strip()
        return head + (" (+ uncommitted changes)" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def render_markdown(rows: Sequence[dict[str, Any]], command: str, commit: str, date: str) -> str:
    summary = summarize(rows)
    n_scenes = len({r["scene"] for r in rows})
    lines = [
        "# Hard hand-made scenes",
        "",
        f"`{command}` at commit {commit}, {date}. {n_scenes} scenes "
        f"({len({r['situation'] for r in rows})} situations x sigma {', '.join(f'{s:g}' for s in SIGMAS)} m); "
        "feasible / infeasible by construction (benchmarks/hard_scenes.py, docs/hard-scenes.md). "
        "Counts over the feasible scenes; the infeasible ones apart.",
        "",
        "| policy | feasible | collisions | at fault | successes | timeouts | offroad | collisions @0.1 | "
        "collisions @0.3 | successes @0.1 | successes @0.3 | infeasible: collisions (at fault) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for e in summary:
        lines.append(
            f"| {e['policy']} | {e['feasible']} | {e['collision']} | {e['at_fault_collision']} | {e['success']} | "
            f"{e['timeout']} | {e['offroad']} | {e['collision@0.1']} | {e['collision@0.3']} | {e['success@0.1']} | "
            f"{e['success@0.3']} | {e['infeasible_collision']}/{e['infeasible']} ({e['infeasible_at_fault']}) |"
        )
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    lines += ["", "## Per scene", "", "Outcome per policy (`*` = at-fault collision; time to complete in s).", "",
              "| scene | env | feasible | " + " | ".join(policies) + " |",
              "|---|---|---|" + "---|" * len(policies)]
    table = {(r["scene"], r["policy"]): r for r in rows}
    for scene in dict.fromkeys(r["scene"] for r in rows):
        first = next(r for r in rows if r["scene"] == scene)
        cells = []
        for p in policies:
            r = table.get((scene, p))
            if r is None:
                cells.append("")
                continue
            cell = r["outcome"] + ("*" if r["at_fault_collision"] else "")
            if r["success"]:
                cell += f" {r['time_to_complete_s']:.1f}"
            cells.append(cell)
        lines.append(f"| {scene} | {first['env_id']} | {'yes' if first['feasible'] else 'no'} | "
                     + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_results(rows: Sequence[dict[str, Any]], out: Path, command: str) -> tuple[Path, Path]:
    """``hard_scenes.csv`` (one row per scene and policy) and ``hard_scenes.md`` in ``out`` (atomic writes)."""
    import csv

    from benchmarks.results_io import write_atomic

    def write_csv(fh: Any) -> None:
        writer = csv.DictWriter(fh, fieldnames=CSV_FIELDS, lineterminator="\n")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in row.items()})

    out.mkdir(parents=True, exist_ok=True)
    csv_path, md_path = out / "hard_scenes.csv", out / "hard_scenes.md"
    write_atomic(csv_path, write_csv)
    date = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    text = render_markdown(rows, command, _git_commit(), date)
    write_atomic(md_path, lambda fh: fh.write(text))
    return csv_path, md_path


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.hard_scenes", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policies", default=",".join(DEFAULT_POLICIES),
                        help="comma-separated registered policies (default: %(default)s)")
    parser.add_argument("--workers", type=int, default=1, help="processes (default: 1, serial)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder (default: %(default)s)")
    parser.add_argument("--scenes", default=None, help="comma-separated scene names (default: all)")
    parser.add_argument("--list", action="store_true", help="print the scenes and exit")
    args = parser.parse_args(argv)
    scenes = hard_scenes()
    if args.list:
        for s in scenes:
            print(f"{s.name:60} {s.env_id:28} {'feasible' if s.feasible else 'INFEASIBLE'}  {s.situation.note}")
        return 0
    if args.scenes:
        scenes = [scene_by_name(n) for n in args.scenes.split(",")]
    if args.workers < 1:
        parser.error("--workers must be >= 1")
    policies = [p for p in args.policies.split(",") if p]
    from benchmarks.policies import get_policy_spec

    for p in policies:
        get_policy_spec(p)  # unknown name -> ValueError naming the registered ones
    rows = run_hard_scenes(policies, scenes, workers=args.workers)
    command = "python -m benchmarks.hard_scenes " + " ".join(argv if argv is not None else sys.argv[1:])
    csv_path, md_path = write_results(rows, args.out, command.strip())
    for e in summarize(rows):
        print(f"{e['policy']:>12}: {e['feasible']} feasible: {e['collision']} collisions ({e['at_fault_collision']} "
              f"at fault), {e['success']} successes, {e['timeout']} timeouts; infeasible: "
              f"{e['infeasible_collision']}/{e['infeasible']} collisions")
    print(f"wrote {csv_path} and {md_path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
