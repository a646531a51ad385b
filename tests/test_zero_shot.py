"""RL agents on the reactive ids: zero-shot with the checkpoints of the same-layout constant id (issue 21)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import overtake_env
from benchmarks import policies


def test_every_reactive_id_has_a_zero_shot_source_of_the_same_layout():
    assert set(policies.ZERO_SHOT_SOURCES) == {i for i in overtake_env.ENV_IDS if "reactive" in i}
    for reactive, constant in policies.ZERO_SHOT_SOURCES.items():
        a, b = gym.make(reactive).unwrapped.config, gym.make(constant).unwrapped.config
        assert {k: v for k, v in a.items() if k != "other_vehicles_type"} == \
               {k: v for k, v in b.items() if k != "other_vehicles_type"}
        assert b["other_vehicles_type"] == "constant" != a["other_vehicles_type"]


def test_own_checkpoints_take_precedence(tmp_path):
    (tmp_path / "ppo-overtake-v0-seed0.zip").touch()
    (tmp_path / "ppo-overtake-v0-seed2.zip").touch()
    assert policies.checkpoint_env_id("ppo", "overtake-reactive-v0", tmp_path) == "overtake-v0"
    assert policies.zero_shot_source("ppo", "overtake-reactive-v0", tmp_path) == "overtake-v0"
    assert policies.zero_shot_source("ppo", "overtake-v0", tmp_path) is None
    assert policies.zero_shot_source("sac", "overtake-dense-reactive-v0", tmp_path) == "overtake-dense-v0"
    (tmp_path / "ppo-overtake-reactive-v0-seed0.zip").touch()
    assert policies.zero_shot_source("ppo", "overtake-reactive-v0", tmp_path) is None


@pytest.mark.parametrize("env_id", sorted(policies.ZERO_SHOT_SOURCES))
def test_shipped_agent_runs_zero_shot_on_a_reactive_id(env_id):
    source = policies.ZERO_SHOT_SOURCES[env_id]
    if not policies.find_checkpoints("ppo", source):
        pytest.skip(f"no shipped PPO checkpoint for {source}")
    assert policies.policy_train_seeds("ppo", env_id) == list(policies.find_checkpoints("ppo", source))
    policy = policies.make_policy("ppo", env_id, train_seed=0)
    assert policy.metadata["zero_shot_from"] == source
    assert policy.path == policies.find_checkpoint("ppo", source, train_seed=0)
    env = gym.make(env_id, config=policies.policy_env_config("ppo"))
    obs, _ = env.reset(seed=0)
    for _ in range(20):
        action, _ = policy.predict(obs)
        obs, _, terminated, truncated, _ = env.step(action)
        assert np.all(np.isfinite(obs))
        if terminated or truncated:
            break
