"""The envs in the Gymnasium / SB3 ecosystem (issue 22): vector envs, SubprocVecEnv with the bare id,
RecordVideo, validation of nested configs and of config edits."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest

import overtake_env

ENV_IDS = list(overtake_env.ENV_IDS)
OFFROAD = np.array([0.0, 0.3], dtype=np.float32)
"""Steering hard right: every episode ends off the road within about a second."""


@pytest.mark.parametrize("mode", ["sync", "async"])
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_make_vec_stacks_infos_and_autoresets(env_id, mode):
    envs = gym.make_vec(env_id, num_envs=4, vectorization_mode=mode)
    try:
        obs, info = envs.reset(seed=[0, 1, 2, 3])
        assert obs.shape == (4, *envs.single_observation_space.shape)
        assert info["traffic"].shape == (4, 16, 5) and info["traffic_present"].shape == (4, 16)
        actions = np.tile(OFFROAD, (4, 1))
        done_before = np.zeros(4, dtype=bool)
        autoreset_seen = False
        for _ in range(40):
            obs, reward, terminated, truncated, info = envs.step(actions)
            if done_before.any():
                # gymnasium's next-step autoreset: the step after an episode end is a reset
                assert np.all(reward[done_before] == 0.0) and not terminated[done_before].any()
                assert np.all(info["time"][done_before] == 0.0)
                autoreset_seen = True
            done_before = terminated | truncated
            assert info["collided_with"].shape == (4,) and info["at_fault_collision"].dtype == bool
            assert info["rewards"]["progress"].shape == (4,)
        assert autoreset_seen
    finally:
        envs.close()


def test_subproc_vec_env_with_the_bare_id():
    # a fresh interpreter without a main file: nothing registers the ids in the workers but the
    # forkserver preload that importing overtake_env sets up
    script = textwrap.dedent("""
        import numpy as np
        import overtake_env
        from stable_baselines3.common.env_util import make_vec_env
        from stable_baselines3.common.vec_env import SubprocVecEnv

        vec = make_vec_env("overtake-v0", n_envs=2, seed=0, vec_env_cls=SubprocVecEnv)
        obs = vec.reset()
        obs, rewards, dones, infos = vec.step(np.zeros((2, 2), dtype=np.float32))
        vec.close()
        print("ok", obs.shape, len(infos))
    """)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.split() == ["ok", "(2,", "33)", "2"]


def test_record_video_writes_an_episode(tmp_path):
    pytest.importorskip("moviepy")
    env = gym.make("overtake-v0", render_mode="rgb_array", config={"duration": 1.0})
    env = gym.wrappers.RecordVideo(env, video_folder=str(tmp_path / "videos"), episode_trigger=lambda episode: True,
                                   disable_logger=True)
    env.reset(seed=0)
    while True:
        _, _, terminated, truncated, _ = env.step(np.zeros(2, dtype=np.float32))
        if terminated or truncated:
            break
    env.close()
    videos = list((tmp_path / "videos").glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 1000


@pytest.mark.parametrize(("config", "fragment"), [
    ({"observation": {"type": "kinematics", "vehicles_cnt": 3}}, r"observation\.vehicles_cnt"),
    ({"observation": {"type": "kinematics", "vehicles_count": 0}}, r"observation\.vehicles_count"),
    ({"observation": {"type": "kinematics", "features": ["x", "speed"]}}, r"observation\.features"),
    ({"observation": {"type": "kinematics", "order": "random"}}, r"observation\.order"),
    ({"observation": {"type": "features", "max_distanc": 100.0}}, r"observation\.max_distanc"),
    ({"action": {"type": "continuous", "normalised": True}}, r"action\.normalised"),
])
def test_nested_configs_are_validated(config, fragment):
    with pytest.raises(ValueError, match=fragment):
        gym.make("overtake-v0", config=config)


def test_kinematics_options_are_passed_on():
    env = gym.make("overtake-v0", config={"observation": {"type": "kinematics", "vehicles_count": 3,
                                                          "features": ["presence", "x", "y"]}})
    obs, _ = env.reset(seed=0)
    assert obs.shape == (3, 3)


@pytest.mark.parametrize(("key", "value"), [
    ("duration", -1.0), ("lanes_cont", 2), ("other_vehicles_type", "nowhere.Vehicle"),
    ("observation", {"type": "kinematics", "vehicles_cnt": 3}),
])
def test_config_edits_are_validated_at_the_next_reset(key, value):
    env = gym.make("overtake-v0")
    env.reset(seed=0)
    env.unwrapped.config[key] = value
    with pytest.raises(ValueError, match=key):
        env.reset(seed=0)


def test_valid_config_edits_apply_at_the_next_reset():
    env = gym.make("overtake-v0")
    env.reset(seed=0)
    env.unwrapped.config["other_vehicles_type"] = "highway_env.vehicle.behavior.IDMVehicle"
    env.unwrapped.config["observation"] = {"type": "features", "observed_vehicles": 3}
    obs, _ = env.reset(seed=0)
    assert obs.shape == (5 * 3 + 3,) and env.observation_space.shape == obs.shape
    assert type(env.unwrapped.road).__name__ == "ReactiveRoad"
