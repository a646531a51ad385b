"""The RL Baselines3 Zoo hyperparameter file (benchmarks/rl_zoo/ppo.yml, used by `./run.sh zoo`)
must stay in step with benchmarks/train.py and build a valid env. Needs only the project venv
(no rl_zoo3, no network)."""

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

import overtake_env  # noqa: F401  (registers the env ids)
from benchmarks.train import DEFAULT_N_ENVS, HYPERPARAMETERS, MONITOR_KEYWORDS, BoundsScaledExtractor, env_config_for

ZOO_PPO = Path(__file__).resolve().parents[1] / "benchmarks" / "rl_zoo" / "ppo.yml"
ZOO_ONLY_KEYS = {"env_kwargs", "policy", "n_envs", "n_timesteps", "policy_kwargs", "monitor_kwargs"}
"""rl_zoo3 keys that are not among train.py's plain PPO arguments (HYPERPARAMETERS["ppo"]):
zoo settings, and the policy/monitor kwargs, which are strings rl_zoo3 evaluates."""


def _zoo_eval(expression: str) -> object:
    """Evaluate a string value the way rl_zoo3's ExperimentManager does: in its own module
    namespace, which has none of this project's names (so builtins only here)."""
    return eval(expression, {"__builtins__": __builtins__})


@pytest.fixture(scope="module")
def zoo_ppo() -> dict:
    with open(ZOO_PPO) as f:
        return yaml.safe_load(f)


def test_zoo_ppo_matches_train_py(zoo_ppo: dict) -> None:
    entry = zoo_ppo["overtake-v0"]
    assert entry["policy"] == "MlpPolicy"
    assert entry["n_envs"] == DEFAULT_N_ENVS["ppo"]
    assert isinstance(entry["n_timesteps"], int) and entry["n_timesteps"] > 0
    expected = {k: v for k, v in HYPERPARAMETERS["ppo"].items() if k != "policy_kwargs"}
    assert {k: v for k, v in entry.items() if k not in ZOO_ONLY_KEYS} == expected
    assert entry["env_kwargs"] == {"config": env_config_for("ppo")}


def test_zoo_ppo_kwarg_strings_evaluate_like_train_py(zoo_ppo: dict) -> None:
    entry = zoo_ppo["overtake-v0"]
    expected = dict(HYPERPARAMETERS["ppo"]["policy_kwargs"], features_extractor_class=BoundsScaledExtractor)
    assert _zoo_eval(entry["policy_kwargs"]) == expected  # as benchmarks.train.build_model
    assert _zoo_eval(entry["monitor_kwargs"]) == {"info_keywords": MONITOR_KEYWORDS}


def test_zoo_ppo_env_kwargs_make_a_valid_env(zoo_ppo: dict) -> None:
    env = gym.make("overtake-v0", **zoo_ppo["overtake-v0"]["env_kwargs"])
    try:
        assert isinstance(env.action_space, gym.spaces.Box)
        np.testing.assert_array_equal(env.action_space.low, -1.0)
        np.testing.assert_array_equal(env.action_space.high, 1.0)
        BoundsScaledExtractor(env.observation_space)  # the policy's extractor accepts the space
        obs, _ = env.reset(seed=0)
        assert env.observation_space.contains(obs)
        obs, reward, terminated, truncated, _ = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        assert env.observation_space.contains(obs) and np.isfinite(reward)
    finally:
        env.close()
