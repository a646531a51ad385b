"""Reactive traffic (issue 21): IDM/MOBIL traffic, the two reactive ids, traffic collisions and the
ego-collision info on every id."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.behavior import IDMVehicle

import overtake_env
from overtake_env.collisions import CollisionType, classify_collision
from overtake_env.env import LANE_WIDTH
from overtake_env.road import ReactiveRoad, axis_road_network, vehicle_box

CONSTANT_IDS = ("overtake-v0", "overtake-slowdown-v0", "overtake-dense-v0", "overtake-twoway-v0")
REACTIVE_IDS = ("overtake-reactive-v0", "overtake-dense-reactive-v0")
SAME_LAYOUT = {"overtake-reactive-v0": "overtake-v0", "overtake-dense-reactive-v0": "overtake-dense-v0"}
BRAKE = np.array([-5.0, 0.0], dtype=np.float32)


def _run(env, spec, action=BRAKE, steps=150):
    """Reset to ``spec``, apply ``action`` until the episode ends; the infos of every step."""
    _, info = env.reset(seed=0, options={"scenario": spec})
    infos = [info]
    for _ in range(steps):
        _, _, terminated, truncated, info = env.step(action)
        infos.append(info)
        if terminated or truncated:
            break
    return infos


STOPPED_EGO_FASTER_CAR_BEHIND = {"ego": {"lane": 1, "x": 100.0, "speed": 0.0},
                                 "vehicles": [{"lane": 1, "x": 70.0, "speed": 8.0}]}


@pytest.mark.parametrize("env_id", CONSTANT_IDS + REACTIVE_IDS)
def test_stopped_ego_is_rear_ended_only_by_constant_traffic(env_id):
    infos = _run(gym.make(env_id), STOPPED_EGO_FASTER_CAR_BEHIND)
    last = infos[-1]
    if env_id in CONSTANT_IDS:
        # 30 m - 5 m of bumper gap at 8 m/s: contact after about 3.1 s
        assert last["crashed"] and 28 <= len(infos) - 1 <= 33
        assert last["collided_with"] == 0 and last["collision_dx"] < 0 and abs(last["collision_dy"]) < 1e-9
        assert last["ego_keeping_lane"] and not last["at_fault_collision"]
    else:
        assert not any(i["crashed"] for i in infos) and last["time"] >= 15.0 - 1e-9
        assert last["collided_with"] == -1 and last["traffic_collisions"] == 0
        follower = overtake_env.present_traffic(last)[0]
        assert follower[0] < 100.0 - 5.0 or abs(follower[1] - LANE_WIDTH) > 2.0  # stopped behind, or went round


def test_ego_driving_into_slow_front_vehicle_is_at_fault():
    spec = {"ego": {"lane": 1, "x": 60.0, "speed": 14.0}, "vehicles": [{"lane": 1, "x": 90.0, "speed": 6.0}]}
    last = _run(gym.make("overtake-v0"), spec, action=np.zeros(2, dtype=np.float32))[-1]
    assert last["crashed"] and last["collided_with"] == 0 and last["at_fault_collision"]
    assert last["collision_dx"] == pytest.approx(5.0, abs=0.9) and last["ego_keeping_lane"]
    env = gym.make("overtake-v0")
    _run(env, spec, action=np.zeros(2, dtype=np.float32))
    hit = env.unwrapped.road.ego_collision
    assert classify_collision(hit.ego, hit.other) == CollisionType.ACTIVE_FRONT_COLLISION


def _lane_of(info, i):
    return int(round(overtake_env.present_traffic(info)[i, 1] / LANE_WIDTH))


def test_mobil_lane_change_on_dense_reactive_but_not_on_lane_keeping_ids():
    # a fast car closing on a slow one in the middle lane, both side lanes free: MOBIL passes it
    spec = {"ego": {"lane": 2, "x": 20.0, "speed": 0.0},
            "vehicles": [{"lane": 1, "x": 200.0, "speed": 4.0}, {"lane": 1, "x": 160.0, "speed": 14.0}]}
    infos = _run(gym.make("overtake-dense-reactive-v0"), spec, steps=100)
    assert _lane_of(infos[0], 1) == 1 and _lane_of(infos[-1], 1) != 1
    assert _lane_of(infos[-1], 0) == 1  # the slow car had no reason to move
    fast_x = [overtake_env.present_traffic(i)[1, 0] for i in infos]
    slow_x = [overtake_env.present_traffic(i)[0, 0] for i in infos]
    assert fast_x[-1] > slow_x[-1]  # it overtook
    assert not any(i["crashed"] for i in infos) and infos[-1]["traffic_collisions"] == 0
    spec2 = {"ego": {"lane": 0, "x": 20.0, "speed": 0.0},
             "vehicles": [{"lane": 1, "x": 200.0, "speed": 4.0}, {"lane": 1, "x": 160.0, "speed": 14.0}]}
    infos = _run(gym.make("overtake-reactive-v0"), spec2, steps=100)
    assert {_lane_of(i, 1) for i in infos} == {1}
    gap = [overtake_env.present_traffic(i)[0, 0] - overtake_env.present_traffic(i)[1, 0] for i in infos]
    assert min(gap) > 5.0 and infos[-1]["traffic_collisions"] == 0  # IDM follows, never hits


def test_traffic_collision_counted_once_and_episode_goes_on():
    # a car 5 m behind a crawling one at +24 m/s closing speed: IDM's 6 m/s^2 cannot stop it
    spec = {"ego": {"lane": 0, "x": 20.0, "speed": 0.0},
            "vehicles": [{"lane": 1, "x": 200.0, "speed": 1.0}, {"lane": 1, "x": 190.0, "speed": 25.0}]}
    infos = _run(gym.make("overtake-reactive-v0"), spec, steps=60)
    counts = [i["traffic_collisions"] for i in infos]
    assert counts[-1] == 1 and counts[0] == 0 and counts[10] == 1
    assert len(infos) == 61 and not infos[-1]["crashed"] and infos[-1]["collided_with"] == -1
    speeds = np.hypot(*overtake_env.present_traffic(infos[-1])[:, 2:4].T)
    assert np.all(speeds < 0.5)  # crashed cars brake to a stop (highway-env)


@pytest.mark.parametrize("env_id", REACTIVE_IDS)
def test_reactive_ids_draw_the_scenarios_of_their_constant_layout(env_id):
    reactive, constant = gym.make(env_id), gym.make(SAME_LAYOUT[env_id])
    for seed in range(5):
        reactive.reset(seed=seed)
        constant.reset(seed=seed)
        assert reactive.unwrapped.scenario == constant.unwrapped.scenario
    traffic = reactive.unwrapped.road.vehicles[1:]
    assert traffic and all(isinstance(v, IDMVehicle) for v in traffic)
    assert [v.target_speed for v in traffic] == [v["speed"] for v in reactive.unwrapped.scenario["vehicles"]]
    assert all(v.enable_lane_change == (env_id == "overtake-dense-reactive-v0") for v in traffic)


@pytest.mark.parametrize("env_id", REACTIVE_IDS)
def test_scenario_replay_is_deterministic_on_reactive_ids(env_id):
    rng = np.random.default_rng(5)
    actions = rng.uniform([-3, -0.03], [3, 0.03], size=(120, 2)).astype(np.float32)
    env = gym.make(env_id)
    env.reset(seed=11)
    spec = env.unwrapped.scenario

    def play(seed):
        obs, info = env.reset(seed=seed, options={"scenario": spec})
        out = [(obs, info["traffic"])]
        for a in actions:
            obs, reward, terminated, truncated, info = env.step(a)
            out.append((obs, info["traffic"], reward, terminated))
            if terminated or truncated:
                break
        return out

    first, again = play(3), play(3)
    assert len(first) == len(again) > 10
    for a, b in zip(first, again, strict=True):
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x, y)
    start = first[0][1][: len(spec["vehicles"])]
    expected = [[v["x"], LANE_WIDTH * v["lane"], v["speed"]] for v in spec["vehicles"]]
    np.testing.assert_array_equal(start[:, :3], expected)


@pytest.mark.parametrize("value", [
    "highway_env.vehicle.behavior.NoSuchVehicle", "no_such_module.Vehicle", "IDMVehicle",
    "highway_env.vehicle.kinematics.Vehicle", "numpy.ndarray", 3, None,
])
def test_other_vehicles_type_is_validated(value):
    with pytest.raises(ValueError, match="other_vehicles_type"):
        gym.make("overtake-v0", config={"other_vehicles_type": value})


def test_other_vehicles_type_accepts_idm_subclasses_and_refuses_oncoming_traffic():
    env = gym.make("overtake-v0", config={"other_vehicles_type": "highway_env.vehicle.behavior.LinearVehicle"})
    env.reset(seed=0)
    env.step(np.zeros(2, dtype=np.float32))
    assert type(env.unwrapped.road.vehicles[1]).__mro__[2].__name__ == "LinearVehicle"
    with pytest.raises(ValueError, match="other_vehicles_type"):
        gym.make("overtake-twoway-v0", config={"other_vehicles_type": "highway_env.vehicle.behavior.IDMVehicle"})
    spec = {"ego": {"lane": 1, "x": 60.0, "speed": 10.0},
            "vehicles": [{"lane": 0, "x": 300.0, "speed": 7.0, "oncoming": True}]}
    with pytest.raises(ValueError, match="oncoming"):
        gym.make("overtake-reactive-v0").reset(seed=0, options={"scenario": spec})


def _random_road(rng, lanes=3, n=9):
    network = RoadNetwork.straight_road_network(lanes, length=500.0, speed_limit=None)
    roads = []
    for road_cls in (Road, ReactiveRoad):
        road = road_cls(network=network, np_random=np.random.RandomState(0))
        roads.append(road)
    xs = np.round(rng.uniform(-10.0, 510.0, n), 0)  # rounded: ties in x happen
    ys = rng.choice([0.0, 1.5, 3.0, 4.0, 6.0, 8.0, 9.5, 11.5], n)  # on, between and off lanes
    for road in roads:
        for x, y in zip(xs, ys, strict=True):
            road.vehicles.append(IDMVehicle(road, [x, y], speed=10.0))
    return roads


def test_lane_bucketed_neighbour_search_equals_highway_env():
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(200):
        brute, fast = _random_road(rng)
        for vb, vf in zip(brute.vehicles, fast.vehicles, strict=True):
            for lane_id in range(3):
                lane_index = ("0", "1", lane_id)
                expected = brute.neighbour_vehicles(vb, lane_index)
                got = fast.neighbour_vehicles(vf, lane_index)
                as_index = [None if v is None else brute.vehicles.index(v) for v in expected]
                assert [None if v is None else fast.vehicles.index(v) for v in got] == as_index
                checked += 1
    assert checked == 200 * 9 * 3


def test_vehicle_box_is_highway_env_polygon():
    env = gym.make("overtake-reactive-v0")
    env.reset(seed=0)
    vehicle = env.unwrapped.road.vehicles[1]
    corners = vehicle_box(vehicle).corners()
    np.testing.assert_allclose(np.sort(corners, axis=0), np.sort(vehicle.polygon()[:4], axis=0), atol=1e-9)


def test_axis_lanes_and_closest_lane_equal_highway_env():
    rng = np.random.default_rng(2)
    reference = RoadNetwork.straight_road_network(3, length=2000.0, speed_limit=None)
    fast = axis_road_network(3, 2000.0, None)
    for _ in range(3000):
        position = np.array([rng.uniform(-50, 2050), rng.uniform(-4, 12)])
        heading = rng.normal(0, 0.5)
        assert fast.get_closest_lane_index(position, heading) == reference.get_closest_lane_index(position, heading)
        lane_id = int(rng.integers(0, 3))
        expected = reference.graph["0"]["1"][lane_id].local_coordinates(position)
        assert fast.graph["0"]["1"][lane_id].local_coordinates(position) == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize("env_id", ["overtake-v0", *REACTIVE_IDS])
def test_rgb_render_with_trajectories(env_id):
    # show_trajectories copies each vehicle (its colour included) into a history every frame
    env = gym.make(env_id, render_mode="rgb_array", config={"show_trajectories": True})
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.zeros(2, dtype=np.float32))
    frame = env.render()
    env.close()
    assert frame.shape == (200, 800, 3) and len(np.unique(frame.reshape(-1, 3), axis=0)) > 5
