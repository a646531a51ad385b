"""Contract tests of the overtaking environments (issue: environments)."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import overtake_env
from overtake_env.config import ENV_RULES
from overtake_env.env import LANE_WIDTH

ENV_IDS = list(overtake_env.ENV_IDS)
ACTIONS = [{"type": "continuous"}, {"type": "continuous", "normalized": True}, {"type": "discrete_meta"}]
PHYSICAL_BOX_WARNING = "symmetric and normalized"


def _scripted(env, seed, actions):
    obs, info = env.reset(seed=seed)
    out = [(obs, 0.0, False, False, info)]
    for a in actions:
        out.append(env.step(a))
        if out[-1][2] or out[-1][3]:
            break
    return out


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("action", ACTIONS, ids=["physical", "normalized", "discrete_meta"])
def test_check_env_passes(env_id, action):
    env = gym.make(env_id, config={"action": action})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env.unwrapped)
    messages = [str(w.message) for w in caught]
    if action == {"type": "continuous"}:
        # The physical-unit box is the documented default; its only warning is SB3's advice to
        # normalise, which the "normalized" option follows.
        messages = [m for m in messages if PHYSICAL_BOX_WARNING not in m]
    assert messages == []


def test_entry_point_id_form_and_subproc_worker():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    env = gym.make("overtake_env:overtake-v0")
    assert env.unwrapped.__class__.__name__ == "OvertakeEnv"
    vec = make_vec_env("overtake_env:overtake-v0", n_envs=2, seed=0, vec_env_cls=SubprocVecEnv)
    try:
        obs = vec.reset()
        assert obs.shape == (2, env.observation_space.shape[0])
        obs, rewards, dones, infos = vec.step(np.zeros((2, 2), dtype=np.float32))
        assert np.all(np.isfinite(obs)) and len(infos) == 2
    finally:
        vec.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_determinism_same_seed_same_episode(env_id):
    rng = np.random.default_rng(3)
    actions = rng.uniform([-3, -0.05], [3, 0.05], size=(60, 2)).astype(np.float32)
    a = _scripted(gym.make(env_id), 7, actions)
    b = _scripted(gym.make(env_id), 7, actions)
    assert len(a) == len(b)
    for (oa, ra, ta, tra, ia), (ob, rb, tb, trb, ib) in zip(a, b, strict=True):
        np.testing.assert_array_equal(oa, ob)
        assert ra == rb and ta == tb and tra == trb
        assert ia.keys() == ib.keys()
        for key in ia:
            if isinstance(ia[key], np.ndarray):
                np.testing.assert_array_equal(ia[key], ib[key])
            else:
                assert ia[key] == ib[key], key
    c = _scripted(gym.make(env_id), 8, actions)
    assert not np.array_equal(a[0][0], c[0][0])


def test_observation_is_paper_feature_vector():
    env = gym.make("overtake-v0", config={"noise_position_std": 0.0, "noise_velocity_std": 0.0})
    spec = {"ego": {"lane": 1, "x": 100.0, "speed": 14.0},
            "vehicles": [{"lane": 1, "x": 130.0, "speed": 6.0}, {"lane": 0, "x": 90.0, "speed": 7.0}]}
    obs, info = env.reset(seed=0, options={"scenario": spec})
    layout = env.unwrapped.feature_layout
    d = layout.decode(obs)
    assert obs.shape == (5 * 6 + 3,) and obs.dtype == np.float32
    np.testing.assert_allclose(d.rel_position[:2], [[-10.0, -4.0], [30.0, 0.0]], atol=1e-5)
    np.testing.assert_allclose(d.distance[:2], [math.hypot(10, 4), 30.0], atol=1e-5)
    np.testing.assert_allclose(d.velocity[:2], [7.0, 6.0], atol=1e-5)
    assert d.ego_speed == pytest.approx(14.0) and d.ego_lateral == pytest.approx(4.0)
    assert d.present.tolist() == [True, True, False, False, False, False]
    assert np.all(d.rel_position[2:, 0] == layout.max_distance)
    np.testing.assert_array_equal(layout.paper_features(obs), obs[: 4 * 6 + 1])
    assert env.observation_space.contains(obs)


def test_perception_noise_is_gaussian_and_truth_kept():
    env = gym.make("overtake-v0", config={"noise_position_std": 0.5, "noise_velocity_std": 0.3})
    spec = {"ego": {"lane": 1, "x": 100.0, "speed": 10.0}, "vehicles": [{"lane": 1, "x": 160.0, "speed": 10.0}]}
    env.reset(seed=1, options={"scenario": spec})
    samples = []
    for _ in range(400):
        obs, _, term, trunc, info = env.step(np.zeros(2, dtype=np.float32))
        truth_rel = info["traffic"][0, :2] - info["ego_state"][:2]
        d = env.unwrapped.feature_layout.decode(obs)
        samples.append([d.rel_position[0, 0] - truth_rel[0], d.rel_position[0, 1] - truth_rel[1], d.velocity[0] - 10.0])
        if term or trunc:
            env.reset(seed=len(samples), options={"scenario": spec})
    err = np.array(samples)
    np.testing.assert_allclose(err.std(axis=0), [0.5, 0.5, 0.3], rtol=0.15)
    np.testing.assert_allclose(err.mean(axis=0), 0.0, atol=0.1)


def test_kinematics_observation_option():
    env = gym.make("overtake-v0", config={"observation": {"type": "kinematics"}})
    obs, _ = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape and obs.ndim == 2
    obs, *_ = env.step(np.zeros(2, dtype=np.float32))
    assert env.observation_space.contains(obs)


def test_physics_constant_speed_collision_time():
    env = gym.make("overtake-v0")
    v_ego, v_front, gap = 14.0, 6.0, 25.0
    spec = {"ego": {"lane": 1, "x": 60.0, "speed": v_ego},
            "vehicles": [{"lane": 1, "x": 60.0 + 5.0 + gap, "speed": v_front}]}
    env.reset(seed=0, options={"scenario": spec})
    predicted_steps = gap / (v_ego - v_front) / 0.1  # bumpers touch when centres are LENGTH apart
    for step in range(1, 200):  # noqa: B007 (the step count is checked after the loop)
        _, reward, terminated, truncated, info = env.step(np.zeros(2, dtype=np.float32))
        if terminated:
            break
    assert info["crashed"] and not info["is_success"]
    assert abs(step - predicted_steps) <= 1.0
    assert info["rewards"]["collision"] == pytest.approx(-2.0)


def _lane_controller(obs, layout, target_y, accel):
    d = layout.decode(obs)
    steer = np.clip(-0.08 * (d.ego_lateral - target_y) - 0.9 * d.ego_heading, -0.5, 0.5)
    return np.array([accel, steer], dtype=np.float32)


def test_success_after_scripted_pass_and_return():
    env = gym.make("overtake-v0", config={"noise_position_std": 0.0, "noise_velocity_std": 0.0})
    spec = {"ego": {"lane": 1, "x": 60.0, "speed": 14.0}, "vehicles": [{"lane": 1, "x": 90.0, "speed": 6.0}]}
    obs, info = env.reset(seed=0, options={"scenario": spec})
    layout = env.unwrapped.feature_layout
    total = 0.0
    for _ in range(300):
        ahead = info["traffic"][0, 0] - info["ego_state"][0]
        target = 0.0 if ahead > -16.0 else 4.0
        obs, reward, terminated, truncated, info = env.step(_lane_controller(obs, layout, target, 0.0))
        total += reward
        assert not info["crashed"]
        if terminated or truncated:
            break
    assert terminated and info["is_success"]
    assert info["ego_state"][0] - info["traffic"][0, 0] >= 15.0
    assert abs(info["ego_state"][1] - 4.0) <= 1.0
    assert info["rewards"]["success"] > 1.0 and total > 1.0


def test_reward_not_hackable_by_stopping_or_weaving():
    spec = {"ego": {"lane": 1, "x": 60.0, "speed": 12.0}, "vehicles": [{"lane": 1, "x": 400.0, "speed": 12.0}]}
    env = gym.make("overtake-v0", config={"duration": 10.0})

    def episode(policy):
        obs, info = env.reset(seed=0, options={"scenario": spec})
        total, t = 0.0, 0
        while True:
            obs, r, term, trunc, info = env.step(policy(t))
            total, t = total + r, t + 1
            if term or trunc:
                return total, info

    cruise, _ = episode(lambda t: np.array([0.0, 0.0], dtype=np.float32))
    stop, info_stop = episode(lambda t: np.array([-5.0, 0.0], dtype=np.float32))
    weave, _ = episode(lambda t: np.array([0.0, 0.04 * math.sin(t / 3.0)], dtype=np.float32))
    assert info_stop["speed"] == 0.0 and stop < cruise
    assert weave < cruise
    assert cruise == pytest.approx(12.0 * 10.0 / (15.0 * 10.0), rel=0.02)


def test_offroad_terminates():
    env = gym.make("overtake-v0")
    env.reset(seed=0)
    for _ in range(100):
        _, _, terminated, _, info = env.step(np.array([0.0, 0.3], dtype=np.float32))
        if terminated:
            break
    assert terminated and info["offroad"] and info["rewards"]["offroad"] < 0


def test_truncation_at_duration():
    spec = {"ego": {"lane": 1, "x": 60.0, "speed": 10.0}, "vehicles": []}
    env = gym.make("overtake-v0", config={"duration": 3.0})
    env.reset(seed=0, options={"scenario": spec})
    steps = 0
    while True:
        _, _, terminated, truncated, info = env.step(np.zeros(2, dtype=np.float32))
        steps += 1
        if terminated or truncated:
            break
    assert truncated and not terminated and steps == 30 and not info["is_success"]


def test_info_keys_every_step():
    env = gym.make("overtake-dense-v0")
    _, info = env.reset(seed=0)
    keys = {"crashed", "is_success", "speed", "acceleration", "jerk", "lateral_acceleration", "yaw_rate",
            "min_ttc", "front_distance", "traffic", "traffic_present", "ego_state", "offroad", "progress", "rewards",
            "collided_with", "collision_dx", "collision_dy", "ego_keeping_lane", "at_fault_collision",
            "traffic_collisions"}
    assert keys <= set(info)
    _, _, _, _, info = env.step(np.array([1.0, 0.01], dtype=np.float32))
    assert keys <= set(info)
    assert info["acceleration"] == pytest.approx(1.0)
    assert info["jerk"] == pytest.approx(10.0)
    assert info["min_ttc"] > 0
    assert info["traffic"].shape == (16, 5) and info["collided_with"] == -1 and info["ego_keeping_lane"]


def test_min_ttc_matches_kinematics():
    spec = {"ego": {"lane": 1, "x": 60.0, "speed": 14.0}, "vehicles": [{"lane": 1, "x": 95.0, "speed": 6.0}]}
    env = gym.make("overtake-v0")
    env.reset(seed=0, options={"scenario": spec})
    _, _, _, _, info = env.step(np.zeros(2, dtype=np.float32))
    gap = 95.0 + 0.6 - (60.0 + 1.4) - 5.0
    assert info["min_ttc"] == pytest.approx(gap / 8.0, rel=1e-6)
    assert info["front_distance"] == pytest.approx(gap, rel=1e-6)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_variant_scenarios(env_id):
    env = gym.make(env_id)
    cfg = env.unwrapped.config
    for seed in range(30):
        env.reset(seed=seed)
        spec = env.unwrapped.scenario
        ego = spec["ego"]
        assert cfg["ego_speed_range"][0] <= ego["speed"] <= cfg["ego_speed_range"][1]
        assert env.unwrapped.front_vehicle is not None
        assert 1 <= len(spec["vehicles"]) <= cfg["vehicles_count"]
        front = env.unwrapped.front_vehicle
        assert front.position[1] == ego["lane"] * LANE_WIDTH and front.speed < ego["speed"]
    if env_id == "overtake-twoway-v0":
        assert any(v["oncoming"] for v in spec["vehicles"])
    if env_id == "overtake-dense-v0":
        assert cfg["vehicles_count"] == 6 and cfg["lanes_count"] == 3


@pytest.mark.parametrize("key", sorted(set(ENV_RULES) - {"observation", "action", "other_vehicles_type"}))
def test_every_config_key_rejects_bad_values(key):
    bad_values = ["nonsense", float("nan"), -1e9, 1e9, [1e9, -1e9]]
    default = overtake_env.OvertakeEnv.default_config()[key]
    rejected = 0
    for bad in bad_values:
        if bad == default:
            continue
        try:
            gym.make("overtake-v0", config={key: bad})
        except ValueError as err:
            assert key in str(err)
            rejected += 1
    assert rejected >= 3


@pytest.mark.parametrize("config,fragment", [
    ({"lanes_cont": 2}, "lanes_cont"),
    ({"observation": {"type": "pixels"}}, "observation.type"),
    ({"observation": {"type": "features", "observed_vehicles": 0}}, "observed_vehicles"),
    ({"observation": {"type": "features", "colour": 1}}, "observation.colour"),
    ({"action": {"type": "joystick"}}, "action.type"),
    ({"action": {"type": "discrete_meta", "normalized": True}}, "action.normalized"),
    ({"policy_frequency": 20}, "policy_frequency"),
    ({"simulation_frequency": 15}, "simulation_frequency"),
    ({"ego_speed_range": [15.0, 12.0]}, "ego_speed_range"),
])
def test_bad_config_raises_naming_key(config, fragment):
    with pytest.raises(ValueError, match=fragment.replace(".", r"\.")):
        gym.make("overtake-v0", config=config)


def test_reset_config_option_is_validated_and_applied():
    env = gym.make("overtake-v0")
    env.reset(seed=0, options={"config": {"duration": 5.0}})
    assert env.unwrapped.config["duration"] == 5.0
    with pytest.raises(ValueError, match="duration"):
        env.reset(seed=0, options={"config": {"duration": -5.0}})
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(seed=0, options={"scenery": {}})


@pytest.mark.parametrize("spec,fragment", [
    ({"ego": {"lane": 1, "x": 60.0}, "vehicles": []}, "missing keys"),
    ({"ego": {"lane": 5, "x": 60.0, "speed": 10.0}, "vehicles": []}, r"ego\.lane"),
    ({"ego": {"lane": 1, "x": float("nan"), "speed": 10.0}, "vehicles": []}, r"ego\.x"),
    ({"ego": {"lane": 1, "x": 60.0, "speed": -3.0}, "vehicles": []}, r"ego\.speed"),
    ({"ego": {"lane": 1, "x": 60.0, "speed": 10.0}, "vehicles": [{"lane": 1, "x": 62.0, "speed": 5.0}]}, "overlap"),
    ({"ego": {"lane": 1, "x": 60.0, "speed": 10.0}, "vehicles": [{"lane": 0, "x": 90.0, "speed": 5.0, "colour": 1}]},
     "unknown keys"),
    ({"ego": {"lane": 1, "x": 60.0, "speed": 10.0}}, "exactly the keys"),
    ({"ego": {"lane": 1, "x": 60.0, "speed": 10.0},
      "vehicles": [{"lane": 0, "x": 90.0, "speed": 5.0, "oncoming": "yes"}]}, "oncoming"),
])
def test_malformed_scenario_raises(spec, fragment):
    env = gym.make("overtake-v0")
    with pytest.raises(ValueError, match=fragment):
        env.reset(seed=0, options={"scenario": spec})


def test_explicit_scenario_is_placed_exactly():
    spec = {"ego": {"lane": 1, "x": 70.0, "speed": 13.0},
            "vehicles": [{"lane": 1, "x": 100.0, "speed": 5.0},
                         {"lane": 0, "x": 300.0, "speed": 7.0, "oncoming": True}]}
    env = gym.make("overtake-twoway-v0")
    _, info = env.reset(seed=0, options={"scenario": spec})
    np.testing.assert_allclose(info["ego_state"], [70.0, 4.0, 0.0, 13.0])
    np.testing.assert_allclose(overtake_env.present_traffic(info)[:, :3], [[100.0, 4.0, 5.0], [300.0, 0.0, -7.0]],
                               atol=1e-9)
    assert info["traffic"].shape == (16, 5) and info["traffic_present"].tolist() == [True, True] + [False] * 14


@pytest.mark.parametrize("action", [
    np.array([np.nan, 0.0], dtype=np.float32), np.array([0.0, np.inf], dtype=np.float32), np.zeros(3, dtype=np.float32),
])
def test_nan_or_misshaped_action_raises_and_state_is_untouched(action):
    env = gym.make("overtake-v0")
    _, info = env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(action)
    obs, _, _, _, info2 = env.step(np.zeros(2, dtype=np.float32))
    assert np.all(np.isfinite(obs)) and info2["time"] == pytest.approx(0.1)


def test_out_of_space_action_is_clipped():
    env = gym.make("overtake-v0")
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([50.0, 0.0], dtype=np.float32))
    assert info["acceleration"] == pytest.approx(5.0)
    env_d = gym.make("overtake-v0", config={"action": {"type": "discrete_meta"}})
    env_d.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env_d.step(7)
    with pytest.raises(ValueError, match="action"):
        env_d.step(1.5)
    env_d.step(1)


def test_normalized_action_maps_to_physical_range():
    env = gym.make("overtake-v0", config={"action": {"type": "continuous", "normalized": True}})
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([1.0, 0.0], dtype=np.float32))
    assert info["acceleration"] == pytest.approx(5.0)
    _, _, _, _, info = env.step(np.array([-0.5, 0.0], dtype=np.float32))
    assert info["acceleration"] == pytest.approx(-2.5)


def test_rgb_array_render_is_not_blank():
    env = gym.make("overtake-v0", render_mode="rgb_array")
    env.reset(seed=0)
    env.step(np.zeros(2, dtype=np.float32))
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 5.0 and len(np.unique(frame.reshape(-1, 3), axis=0)) > 5
    env.close()
