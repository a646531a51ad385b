"""Trace every ego collision of a policy: nuPlan's collision type and fault, the geometry at
contact, and what the ego, the policy and the other vehicle did in the seconds before.

Run: ``python -m benchmarks.collision_trace --policy paper --envs overtake-reactive-v0,overtake-dense-reactive-v0
--episodes 100 [--split test] [--all]`` (prints one markdown row per at-fault collision; ``--all``:
every collision). The seeds are the leaderboard's (:func:`benchmarks.runner.evaluation_seeds`).
"""

from __future__ import annotations

import argparse
from collections import deque
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

LOOKBACK_S = 2.0
"""How far back [s] the trace compares lanes, speeds and planner states."""


@dataclass(frozen=True)
class CollisionTrace:
    """One ego collision of one episode."""

    env_id: str
    seed: int
    time: float
    kind: str
    at_fault: bool
    ego_keeping_lane: bool
    dx: float
    dy: float
    ego_speed: float
    other_speed: float
    ego_lane_before: int
    ego_lane: int
    other_lane_before: int
    other_lane: int
    other_speed_change: float
    states: str


def _lane(y: float) -> int:
    from overtake_env.env import LANE_WIDTH

    return int(round(y / LANE_WIDTH))


def trace_episode(policy: Any, env: Any, env_id: str, seed: int) -> CollisionTrace | None:
    """Play one episode; the trace of the ego's collision (None if it had none)."""
    from overtake_env.collisions import classify_collision

    obs, info = env.reset(seed=seed)
    if hasattr(policy, "reset"):
        policy.reset()
    steps = int(round(LOOKBACK_S * env.unwrapped.config["policy_frequency"]))
    history: deque = deque([(info, "-")], maxlen=steps + 1)
    while True:
        action, _ = policy.predict(obs, deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        history.append((info, str(getattr(policy, "last_info", {}).get("state", "-"))))
        if terminated or truncated:
            break
    hit = env.unwrapped.road.ego_collision
    if hit is None:
        return None
    before, _ = history[0]
    states = " > ".join(dict.fromkeys(state for _, state in history))
    return CollisionTrace(
        env_id=env_id, seed=seed, time=float(info["time"]), kind=classify_collision(hit.ego, hit.other).name,
        at_fault=bool(info["at_fault_collision"]), ego_keeping_lane=bool(info["ego_keeping_lane"]),
        dx=float(info["collision_dx"]), dy=float(info["collision_dy"]), ego_speed=hit.ego.speed,
        other_speed=hit.other.speed, ego_lane_before=_lane(before["ego_state"][1]), ego_lane=_lane(hit.ego.y),
        other_lane_before=_lane(before["traffic"][hit.index, 1]), other_lane=_lane(hit.other.y),
        other_speed_change=float(hit.other.speed - np.hypot(*before["traffic"][hit.index, 2:4])), states=states,
    )


def trace(policy_name: str, env_ids: list[str], episodes: int, split: str, seed: int = 0) -> list[CollisionTrace]:
    """Every ego collision of ``policy_name`` on the leaderboard's episodes of ``env_ids``."""
    import gymnasium as gym

    import overtake_env  # noqa: F401  (registers the ids)
    from benchmarks.policies import make_policy, policy_env_config
    from benchmarks.runner import evaluation_seeds

    out = []
    for env_id in env_ids:
        env = gym.make(env_id, config=policy_env_config(policy_name))
        policy = make_policy(policy_name, env_id)
        for s in evaluation_seeds(episodes, seed, split):
            found = trace_episode(policy, env, env_id, s)
            if found is not None:
                out.append(found)
        env.close()
    return out


def markdown(traces: list[CollisionTrace]) -> str:
    """One table row per trace."""
    fields = list(asdict(traces[0])) if traces else [f for f in CollisionTrace.__dataclass_fields__]
    lines = ["| " + " | ".join(fields) + " |", "|" + "---|" * len(fields)]
    for t in traces:
        cells = [f"{v:.2f}" if isinstance(v, float) else str(v) for v in asdict(t).values()]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--policy", default="paper")
    parser.add_argument("--envs", default="overtake-reactive-v0,overtake-dense-reactive-v0")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--split", default="test", choices=["tuning", "test"])
    parser.add_argument("--seed", type=int, default=0, help="offset of the evaluation seeds")
    parser.add_argument("--all", action="store_true", help="every collision, not only the at-fault ones")
    args = parser.parse_args(argv)
    traces = trace(args.policy, args.envs.split(","), args.episodes, args.split, args.seed)
    shown = traces if args.all else [t for t in traces if t.at_fault]
    print(f"{len(traces)} collisions, {sum(t.at_fault for t in traces)} at fault "
          f"({args.policy}, {args.episodes} {args.split} episodes per env)")
    print(markdown(shown))


if __name__ == "__main__":
    main()
