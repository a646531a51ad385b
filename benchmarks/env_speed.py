"""Env-only speed: steps/s (random actions, no rendering) of every overtake id (the reactive-traffic
ids included) against highway-env's ``highway-fast-v0``, measured side by side in one process, and
reset time.

Run: ``python -m benchmarks.env_speed [--seconds 5] [--repeats 3] [--envs id,id,...]``. Prints
medians over the repeats and the ratio to ``highway-fast-v0``. Target (issues 2 and 21): ratio
>= 20 for every id, reset < 2 ms. Measure on an otherwise idle machine: the repeats are
interleaved, so load hits every id alike, but the ratio still moves with it.
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import highway_env  # noqa: F401  (registers highway-fast-v0)
import numpy as np

import overtake_env

BASELINE_ID = "highway-fast-v0"


def steps_per_second(env_id: str, seconds: float, seed: int = 0) -> float:
    """Random-action steps per second of ``env_id`` over about ``seconds`` of wall time."""
    env = gym.make(env_id)
    env.action_space.seed(seed)
    env.reset(seed=seed)
    steps, episode = 0, 0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        steps += 1
        if terminated or truncated:
            episode += 1
            env.reset(seed=seed + episode)
    rate = steps / (time.perf_counter() - start)
    env.close()
    return rate


def reset_milliseconds(env_id: str, resets: int = 200) -> float:
    """Median wall time of one ``reset(seed=...)`` [ms]."""
    env = gym.make(env_id)
    times = []
    for seed in range(resets):
        start = time.perf_counter()
        env.reset(seed=seed)
        times.append(time.perf_counter() - start)
    env.close()
    return 1e3 * float(np.median(times))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=5.0, help="wall time per measurement")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved repeats (median reported)")
    parser.add_argument("--envs", default=",".join(overtake_env.ENV_IDS),
                        help="comma-separated overtake ids (default: every registered one)")
    args = parser.parse_args(argv)
    unknown = sorted(set(args.envs.split(",")) - set(overtake_env.ENV_IDS))
    if unknown:
        parser.error(f"unknown env ids {unknown}; expected some of {list(overtake_env.ENV_IDS)}")
    ids = [BASELINE_ID, *args.envs.split(",")]
    rates: dict[str, list[float]] = {env_id: [] for env_id in ids}
    for _ in range(args.repeats):  # interleave so machine noise hits every id alike
        for env_id in ids:
            rates[env_id].append(steps_per_second(env_id, args.seconds))
    base = statistics.median(rates[BASELINE_ID])
    print(f"{'env id':<24} {'steps/s (median)':>17} {'x highway-fast-v0':>18} {'reset ms (median)':>18}")
    for env_id in ids:
        rate = statistics.median(rates[env_id])
        reset = reset_milliseconds(env_id, resets=20 if env_id == BASELINE_ID else 200)
        print(f"{env_id:<24} {rate:>17.1f} {rate / base:>18.1f} {reset:>18.3f}")


if __name__ == "__main__":
    main()
