"""Train a stable-baselines3 agent (PPO, SAC, DQN) on an overtaking env and evaluate it.

Run::

    python -m benchmarks.train --algo ppo --env overtake-v0 --steps 200000 --seed 0 [--n-envs 4] [--out results/models]

Writes, under ``--out`` (default ``results/models``):

* ``<algo>-<env_id>-seed<k>.zip``: the SB3 model (what ``benchmarks.policies`` loads),
* ``<algo>-<env_id>-seed<k>.json``: metadata (algo, env id, the env config the checkpoint needs
  as ``env_config`` and ``action``, steps, wall time, throughput, seeds, hyperparameters,
  package versions, the evaluation result),
* ``logs/<algo>-<env_id>-seed<k>/<rank>.monitor.csv``: SB3 Monitor logs of the training envs
  (columns r, l, t, is_success, crashed, offroad), read by :mod:`benchmarks.learning_curves`.

Action configs (the same as ``benchmarks.policies.RL_ALGORITHMS``): PPO and SAC drive the
normalised ``[-1, 1]^2`` box, DQN highway-env's DiscreteMetaAction. The observation is the env's
default feature vector; its entries range up to 150 m, so every policy scales it onto ``[-1, 1]``
with the observation space's own bounds inside the network
(:class:`benchmarks.features_extractor.BoundsScaledExtractor`, re-exported here for the
checkpoints that pickled this module's path; saved with the model, no running statistics and no
VecNormalize file), so ``model.predict`` takes the raw env observation.

Seeds: training env ``i`` of run seed ``k`` starts from ``reset(seed=100*k + i)`` (< 10_000, i.e.
``benchmarks.runner.TRAINING_SEED_LIMIT``) and then continues its own ``np_random`` stream; the
final deterministic evaluation runs on a separate env with the fixed seeds ``10_000 + i``
(``benchmarks.runner.EVAL_SEED_BASE``), which training never uses.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback

from benchmarks.features_extractor import BoundsScaledExtractor  # re-exported: old checkpoints pickle this path
from benchmarks.policies import RL_ALGORITHMS, check_rl_algo, distribution_versions

EVAL_SEED_BASE = 10_000
"""First evaluation seed (``benchmarks.runner.EVAL_SEED_BASE``); evaluation uses 10_000 + i."""
TRAINING_SEED_LIMIT = 10_000
"""Training env seeds stay below this (``benchmarks.runner.TRAINING_SEED_LIMIT``)."""
SEED_STRIDE = 100
"""Training env i of run seed k is seeded with SEED_STRIDE * k + i."""
REPO_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = REPO_ROOT / "results" / "models"
MONITOR_KEYWORDS = ("is_success", "crashed", "offroad")
"""Final-step info keys the Monitor logs per episode (for the learning curves)."""

DEFAULT_N_ENVS = {"ppo": 4, "sac": 1, "dqn": 1}
"""Parallel training envs per algorithm (PPO collects on-policy batches from several envs)."""

HYPERPARAMETERS: dict[str, dict[str, Any]] = {
    # On-policy: 4 envs x 512 steps = 2048 per update, 10 epochs of minibatch 128.
    # log_std_init -1 (std 0.37 on the [-1, 1] box): with std 1 almost every early episode
    # ends off-road within 2 s (steering noise of 0.5 rad), which starves the success signal.
    "ppo": {
        "n_steps": 512, "batch_size": 128, "n_epochs": 10, "gamma": 0.99, "gae_lambda": 0.95,
        "learning_rate": 3e-4, "clip_range": 0.2, "ent_coef": 0.0, "vf_coef": 0.5, "max_grad_norm": 0.5,
        "policy_kwargs": {"net_arch": {"pi": [128, 128], "vf": [128, 128]}, "log_std_init": -1.0},
    },
    # Off-policy, one gradient step per env step (SB3 defaults except nets 128x128 and batch 128:
    # an update measured 10.5 ms against 28 ms for 256x256/256 on the loaded 2-core machine, and
    # the checkpoint stays ~1 MB). 10-step returns (SB3's NStepReplayBuffer): the success bonus
    # comes ~40 steps after the lane change starts; measured on overtake-v0, run seed 1, 60k steps,
    # deterministic success on 50 evaluation seeds: n_steps 10 -> 0.36 (training 0.16), n_steps 1
    # (the earlier default) -> 0.00 even at 100k, n_steps 20 -> 0.00, gSDE (log_std_init -2, with
    # or without n_steps 10) -> 0.00-0.12.
    "sac": {
        "learning_rate": 3e-4, "buffer_size": 200_000, "learning_starts": 5_000, "batch_size": 128,
        "tau": 0.005, "gamma": 0.99, "train_freq": 1, "gradient_steps": 1, "ent_coef": "auto", "n_steps": 10,
        "policy_kwargs": {"net_arch": [128, 128]},
    },
    # Discrete meta-actions at 10 Hz: a lane change spans ~10-20 decisions, hence gamma 0.99.
    # Measured on overtake-v0, seed 0: lr 5e-4 / buffer 50k / target update 1000 / eps 0.3 -> 0.05
    # peaked at 0.63 training success near 50k steps and collapsed to 0.33 deterministic success
    # (150k steps); lr 1e-4 reached 0.73 (200k steps; seeds 1, 2: 0.42, 0.21). An lr falling
    # linearly from 2e-4 to 0 ("lin_2e-4", 400k steps, 600k on dense) reached 1.00 / 0.88 / 1.00
    # deterministic success on overtake-v0, 0.98 / 1.00 / 0.93 on slowdown, 0.83 / 0.89 / 0.94 on
    # dense, 0.98 / 0.96 / 0.96 on twoway, but no training curve had flattened (the exploring policy
    # settled only as the lr reached 0). The lr now falls from 2e-4 to a floor of 2e-5 over the
    # first half of the budget and stays there (retrained 2026-12-15; docs/rl.md has the
    # results and the plateau check). On overtake-v0 the exploring (eps 0.02) training policy of
    # every seed falls from 0.8-0.96 to ~0.4 training success after ~150k steps (time-outs: stuck in
    # the passing lane behind slower traffic, past the front vehicle; a 200k lr-1e-4 checkpoint
    # there rates every action 2.3-2.6, more than the <= ~2 a success from there pays) and climbs
    # back to 1.00 later; Double DQN targets (an ad-hoc SB3 DQN subclass, tried 2026-12-15, stopped
    # at 200-220k steps) fell the same way in seeds 0 and 2 (0.94 -> 0.22-0.46), so they are not used.
    "dqn": {
        "learning_rate": "lin_2e-4_2e-5_0.5", "buffer_size": 100_000, "learning_starts": 5_000, "batch_size": 64,
        "gamma": 0.99, "train_freq": 4, "gradient_steps": 1, "target_update_interval": 2_000,
        "exploration_fraction": 0.2, "exploration_initial_eps": 1.0, "exploration_final_eps": 0.02,
        "policy_kwargs": {"net_arch": [256, 256]},
    },
}
"""Per-algorithm SB3 keyword arguments (``features_extractor_class`` is added at build time)."""

__all__ = [
    "BoundsScaledExtractor",
    "DEFAULT_OUT",
    "EVAL_SEED_BASE",
    "HYPERPARAMETERS",
    "TRAINING_SEED_LIMIT",
    "build_model",
    "env_config_for",
    "evaluate",
    "learning_rate_schedule",
    "main",
    "make_training_env",
    "package_versions",
    "parse_overrides",
    "run_name",
    "train",
    "training_seeds",
]


def env_config_for(algo: str) -> dict:
    """The env config a checkpoint of ``algo`` is trained and must be run with (its action config)."""
    check_rl_algo(algo)
    return json.loads(json.dumps(RL_ALGORITHMS[algo][1]))  # a deep copy


def run_name(algo: str, env_id: str, seed: int) -> str:
    """``<algo>-<env_id>-seed<k>``: the checkpoint stem ``benchmarks.policies`` looks for."""
    return f"{algo}-{env_id}-seed{seed}"


def training_seeds(seed: int, n_envs: int) -> list[int]:
    """Initial reset seeds of the training envs (all < TRAINING_SEED_LIMIT)."""
    for name, value, low in (("seed", seed, 0), ("n_envs", n_envs, 1)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    if n_envs > SEED_STRIDE:
        raise ValueError(f"n_envs must be <= {SEED_STRIDE}, got {n_envs}")
    seeds = [SEED_STRIDE * int(seed) + i for i in range(int(n_envs))]
    if seeds[-1] >= TRAINING_SEED_LIMIT:
        raise ValueError(f"seed {seed} would give training env seeds up to {seeds[-1]} >= {TRAINING_SEED_LIMIT} "
                         f"(evaluation seeds); use seed < {TRAINING_SEED_LIMIT // SEED_STRIDE}")
    return seeds


def _gym_id(env_id: str) -> str:
    """The ``module:id`` form, so forkserver/spawn workers import and register the env themselves."""
    import overtake_env

    if env_id not in overtake_env.ENV_IDS:
        raise ValueError(f"unknown env id {env_id!r}; expected one of {sorted(overtake_env.ENV_IDS)}")
    return f"overtake_env:{env_id}"


def _use_subproc(vec: str, n_envs: int) -> bool:
    """SubprocVecEnv only with > 1 env and >= 4 cores: on 2 shared cores DummyVecEnv measured
    faster (PPO, 4 envs: 996 vs 755 steps/s, and ~25 s less start-up)."""
    return vec == "subproc" or (vec == "auto" and n_envs > 1 and (os.cpu_count() or 1) >= 4)


def make_training_env(env_id: str, env_config: dict, seed: int, n_envs: int, monitor_dir: Path,
                      vec: str = "auto") -> Any:
    """A Monitor-wrapped SB3 VecEnv of ``n_envs`` envs (SubprocVecEnv/forkserver or DummyVecEnv: ``_use_subproc``)."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    if vec not in ("auto", "subproc", "dummy"):
        raise ValueError(f"vec must be 'auto', 'subproc' or 'dummy', got {vec!r}")
    seeds = training_seeds(seed, n_envs)
    monitor_dir.mkdir(parents=True, exist_ok=True)
    for old in monitor_dir.glob("*.monitor.csv"):  # a re-run replaces the run's curve
        old.unlink()
    use_subproc = _use_subproc(vec, n_envs)
    return make_vec_env(
        _gym_id(env_id), n_envs=n_envs, seed=seeds[0], env_kwargs={"config": env_config},
        monitor_dir=str(monitor_dir), monitor_kwargs={"info_keywords": MONITOR_KEYWORDS},
        vec_env_cls=SubprocVecEnv if use_subproc else DummyVecEnv,
        vec_env_kwargs={"start_method": "forkserver"} if use_subproc else None,
    )


def learning_rate_schedule(value: float | str) -> float | Any:
    """A learning rate as SB3 takes it: a number as is, or a linear schedule spelled as a string
    (so the hyperparameters stay JSON) and returned as SB3's ``LinearSchedule``:

    - ``"lin_<start>"`` (the RL Baselines3 Zoo spelling): ``start`` at the first step to 0 at the last;
    - ``"lin_<start>_<end>_<end_fraction>"``: ``start`` to ``end`` over the first ``end_fraction``
      of the budget, then ``end`` (a floor) to the last step.
    """
    from stable_baselines3.common.utils import LinearSchedule

    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if not value > 0:
            raise ValueError(f"learning_rate must be > 0, got {value!r}")
        return float(value)
    if isinstance(value, str) and value.startswith("lin_"):
        try:
            parts = [float(part) for part in value[len("lin_"):].split("_")]
        except ValueError:
            parts = []
        if len(parts) == 1:
            parts += [0.0, 1.0]
        if len(parts) != 3 or not (parts[0] > 0 and 0 <= parts[1] <= parts[0] and 0 < parts[2] <= 1):
            raise ValueError(f"learning_rate {value!r}: expected 'lin_<start>' or 'lin_<start>_<end>_<end_fraction>' "
                             "with start > 0, 0 <= end <= start and 0 < end_fraction <= 1, e.g. 'lin_2e-4_2e-5_0.5'")
        return LinearSchedule(*parts)
    raise TypeError(f"learning_rate must be a number or 'lin_<start>[_<end>_<end_fraction>]', got {value!r}")


def build_model(algo: str, env: Any, seed: int, hyperparameters: dict | None = None) -> Any:
    """The SB3 model of ``algo`` on ``env`` (MLP policy behind :class:`BoundsScaledExtractor`)."""
    import stable_baselines3

    check_rl_algo(algo)
    kwargs = json.loads(json.dumps(hyperparameters if hyperparameters is not None else HYPERPARAMETERS[algo]))
    if "learning_rate" in kwargs:
        kwargs["learning_rate"] = learning_rate_schedule(kwargs["learning_rate"])
    policy_kwargs = kwargs.pop("policy_kwargs", {})
    policy_kwargs["features_extractor_class"] = BoundsScaledExtractor
    cls = getattr(stable_baselines3, RL_ALGORITHMS[algo][0])
    return cls("MlpPolicy", env, seed=seed, device="cpu", verbose=0, policy_kwargs=policy_kwargs, **kwargs)


class ProgressPrinter(BaseCallback):
    """Print steps, throughput and the recent success rate every ``every`` env steps."""

    def __init__(self, every: int, total: int) -> None:
        super().__init__()
        self.every = every
        self.total = total
        self.next_print = every
        self.start = time.perf_counter()
        self.outcomes: list[tuple[float, bool, bool]] = []

    def _on_step(self) -> bool:
        for info in self.locals.get("infos", []):
            episode = info.get("episode")
            if episode is not None:
                self.outcomes.append((float(episode["r"]), bool(info.get("is_success")), bool(info.get("crashed"))))
        if self.num_timesteps >= self.next_print:
            self.next_print += self.every
            recent = self.outcomes[-100:]
            rate = self.num_timesteps / (time.perf_counter() - self.start)
            if recent:
                r, s, c = (np.mean([o[i] for o in recent]) for i in range(3))
                stats = f"last {len(recent)} eps: return {r:+.3f} success {s:.2f} collision {c:.2f}"
            else:
                stats = "no finished episode yet"
            print(f"[train] {self.num_timesteps}/{self.total} steps {rate:.0f} steps/s; {stats}", flush=True)
        return True


def evaluate(model: Any, env_id: str, env_config: dict, episodes: int = 100,
             seed_base: int = EVAL_SEED_BASE) -> dict[str, Any]:
    """Deterministic rollouts on a fresh env with the fixed seeds ``seed_base + i``: outcome rates and mean return."""
    import overtake_env  # noqa: F401  (registers the ids)

    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be an integer >= 1, got {episodes!r}")
    if seed_base < TRAINING_SEED_LIMIT:
        raise ValueError(f"evaluation seeds must be >= {TRAINING_SEED_LIMIT} (disjoint from training), got {seed_base}")
    env = gym.make(env_id, config=env_config)
    outcomes, returns, lengths, times = [], [], [], []
    start = time.perf_counter()
    try:
        for i in range(episodes):
            obs, _ = env.reset(seed=seed_base + i)
            total, steps, crashed = 0.0, 0, False
            while True:
                action, _ = model.predict(obs, deterministic=True)
                obs, reward, terminated, truncated, info = env.step(action)
                total += float(reward)
                steps += 1
                crashed = crashed or bool(info["crashed"])
                if terminated or truncated:
                    break
            outcome = ("collision" if crashed else "offroad" if info["offroad"]
                       else "success" if info["is_success"] else "timeout")
            outcomes.append(outcome)
            returns.append(total)
            lengths.append(steps)
            if outcome == "success":
                times.append(float(info["time"]))
    finally:
        env.close()
    rate = lambda name: outcomes.count(name) / episodes  # noqa: E731
    return {
        "episodes": episodes,
        "seeds": [seed_base, seed_base + episodes - 1],
        "deterministic": True,
        "success_rate": rate("success"),
        "collision_rate": rate("collision"),
        "offroad_rate": rate("offroad"),
        "timeout_rate": rate("timeout"),
        "mean_return": float(np.mean(returns)),
        "mean_length_steps": float(np.mean(lengths)),
        "mean_time_to_complete_s": float(np.mean(times)) if times else math.nan,
        "wall_time_s": time.perf_counter() - start,
    }


def package_versions() -> dict[str, str]:
    """Installed versions of the packages a checkpoint depends on."""
    return {"python": platform.python_version(),
            **distribution_versions(
                ("stable-baselines3", "torch", "gymnasium", "highway-env", "overtake-env", "numpy"))}


def _json_safe(value: Any) -> Any:
    """NaN/inf -> None so the metadata is strict JSON."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def train(algo: str, env_id: str, steps: int, seed: int = 0, n_envs: int | None = None,
          out: Path = DEFAULT_OUT, eval_episodes: int = 100, vec: str = "auto",
          print_every: int = 10_000, command: str | None = None,
          overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """Train, save ``<out>/<run>.zip``, evaluate on the fixed evaluation seeds and write ``<out>/<run>.json``.

    ``overrides`` replace entries of :data:`HYPERPARAMETERS` for this run (recorded in the metadata).
    """
    check_rl_algo(algo)
    hyperparameters = {**HYPERPARAMETERS[algo], **(overrides or {})}
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ValueError(f"steps must be an integer >= 1, got {steps!r}")
    n_envs = DEFAULT_N_ENVS[algo] if n_envs is None else n_envs
    env_config = env_config_for(algo)
    out = Path(out)
    name = run_name(algo, env_id, seed)
    monitor_dir = out / "logs" / name
    torch.set_num_threads(1)  # two shared cores: the env workers need the other one
    env = make_training_env(env_id, env_config, seed, n_envs, monitor_dir, vec)
    try:
        model = build_model(algo, env, seed, hyperparameters)
        start = time.perf_counter()
        model.learn(total_timesteps=steps, callback=ProgressPrinter(print_every, steps))
        wall = time.perf_counter() - start
        trained_steps = int(model.num_timesteps)
    finally:
        env.close()
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}.zip"
    model.save(str(path))
    result = evaluate(model, env_id, env_config, episodes=eval_episodes)
    meta = {
        "algo": algo,
        "sb3_class": RL_ALGORITHMS[algo][0],
        "env_id": env_id,
        "env_config": env_config,
        "action": env_config["action"],
        "observation": "env default feature vector (raw); scaled onto [-1, 1] by the observation-space bounds "
                       "inside the policy (benchmarks.features_extractor.BoundsScaledExtractor); no VecNormalize",
        "steps": trained_steps,
        "wall_time_s": wall,
        "steps_per_s": trained_steps / wall,
        "seed": seed,
        "n_envs": n_envs,
        "vec_env": "SubprocVecEnv(forkserver)" if _use_subproc(vec, n_envs) else "DummyVecEnv",
        "training_env_seeds": training_seeds(seed, n_envs),
        "torch_threads": torch.get_num_threads(),
        "hyperparameters": hyperparameters,
        "hyperparameter_overrides": overrides or {},
        "versions": package_versions(),
        "eval": result,
        "checkpoint": path.name,
        "checkpoint_bytes": path.stat().st_size,
        "monitor_logs": str(monitor_dir.relative_to(out)),
        "command": command,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    path.with_suffix(".json").write_text(json.dumps(_json_safe(meta), indent=2) + "\n")
    return meta


def parse_overrides(algo: str, items: Sequence[str]) -> dict[str, Any]:
    """``["key=literal", ...]`` -> dict; keys must be known hyperparameters of ``algo`` (``ValueError`` otherwise)."""
    import ast

    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or key not in HYPERPARAMETERS[algo]:
            raise ValueError(f"--hp {item!r}: expected KEY=VALUE with KEY one of {sorted(HYPERPARAMETERS[algo])}")
        try:
            out[key] = ast.literal_eval(text)
        except (ValueError, SyntaxError) as exc:
            raise ValueError(f"--hp {item!r}: {text!r} is not a Python literal") from exc
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point (see the module docstring)."""
    import overtake_env

    parser = argparse.ArgumentParser(prog="python -m benchmarks.train", description=__doc__.split("\n")[0])
    parser.add_argument("--algo", required=True, choices=sorted(RL_ALGORITHMS))
    parser.add_argument("--env", required=True, choices=sorted(overtake_env.ENV_IDS), help="env id")
    parser.add_argument("--steps", type=int, default=200_000, help="training env steps (default 200000)")
    parser.add_argument("--seed", type=int, default=0, help=f"run seed k < {TRAINING_SEED_LIMIT // SEED_STRIDE}")
    parser.add_argument("--n-envs", type=int, default=None, help=f"parallel training envs (default {DEFAULT_N_ENVS})")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder (default results/models)")
    parser.add_argument("--eval-episodes", type=int, default=100, help="evaluation episodes, seeds 10000+i")
    parser.add_argument("--vec", choices=["auto", "subproc", "dummy"], default="auto",
                        help="auto: SubprocVecEnv (forkserver) when n-envs > 1 and >= 4 CPU cores, else DummyVecEnv")
    parser.add_argument("--print-every", type=int, default=10_000, help="progress line every N steps")
    parser.add_argument("--hp", action="append", default=[], metavar="KEY=VALUE",
                        help="override a hyperparameter (Python literal), e.g. --hp learning_rate=1e-4; repeatable")
    args = parser.parse_args(argv)
    try:  # bad input -> a usage error before any env or model is built
        overrides = parse_overrides(args.algo, args.hp)
        training_seeds(args.seed, DEFAULT_N_ENVS[args.algo] if args.n_envs is None else args.n_envs)
    except ValueError as exc:
        parser.error(str(exc))
    command = "python -m benchmarks.train " + " ".join(sys.argv[1:] if argv is None else argv)
    meta = train(args.algo, args.env, args.steps, args.seed, args.n_envs, args.out, args.eval_episodes,
                 args.vec, args.print_every, command, overrides)
    ev = meta["eval"]
    print(f"[train] saved {args.out / meta['checkpoint']} ({meta['checkpoint_bytes'] / 1e6:.2f} MB) after "
          f"{meta['steps']} steps in {meta['wall_time_s']:.0f} s ({meta['steps_per_s']:.0f} steps/s)")
    print(f"[train] eval {ev['episodes']} episodes (seeds {ev['seeds'][0]}..{ev['seeds'][1]}, deterministic): "
          f"success {ev['success_rate']:.2f} collision {ev['collision_rate']:.2f} offroad {ev['offroad_rate']:.2f} "
          f"timeout {ev['timeout_rate']:.2f} mean return {ev['mean_return']:+.3f}")
    return 0


if __name__ == "__main__":
    # Re-import under the package name so that nothing pickled refers to ``__main__``.
    from benchmarks.train import main as _main

    os.environ.setdefault("OMP_NUM_THREADS", "1")
    raise SystemExit(_main())
