"""Traffic tracking across observations (planners.perception): the alpha-beta filter's noise against
its closed form, a lane change's lateral speed, association through re-sorted slots, the merge
prediction it feeds (Scene.collision_traffic) and the config checks."""

import numpy as np
import pytest

from overtake_env.features import DecodedObservation
from planners.config import PlannerConfig
from planners.perception import LateralFilter, PerceptionConfig, alpha_beta_noise_gains
from planners.scene import Scene

DT = 0.1


def _obs(rel_xy, vx, ego_lateral=0.0, ego_speed=10.0):
    rel = np.asarray(rel_xy, dtype=float).reshape(-1, 2)
    n = len(rel)
    return DecodedObservation(rel, np.hypot(rel[:, 0], rel[:, 1]), ego_speed, np.asarray(vx, dtype=float),
                              np.ones(n, dtype=bool), ego_lateral, 0.0)


def test_steady_state_noise_matches_the_alpha_beta_closed_form():
    rng = np.random.default_rng(0)
    sigma, steps = 0.3, 6000
    f = LateralFilter(PerceptionConfig(lateral_filter=True), DT)
    out = np.array([f.update(_obs([[20.0, 4.0 + sigma * rng.normal()]], [10.0]), 10.0 * DT)[0] for _ in range(steps)])
    pos_gain, vel_gain = alpha_beta_noise_gains(0.5, 0.2)
    settled = out[100:]
    assert np.std(settled[:, 0] - 4.0) == pytest.approx(pos_gain * sigma, rel=0.08)
    assert np.std(settled[:, 1]) == pytest.approx(vel_gain * sigma / DT, rel=0.08)
    assert pos_gain < 1.0  # the filter does reduce the position noise


def test_a_lane_change_at_constant_lateral_speed_is_tracked_without_lag_in_speed():
    f = LateralFilter(PerceptionConfig(lateral_filter=True), DT)
    vy = 2.0
    for k in range(40):  # the vehicle drives at the ego's speed, 15 m ahead, drifting across
        state = f.update(_obs([[15.0, vy * k * DT]], [10.0]), 10.0 * DT)
    assert state[0, 1] == pytest.approx(vy, abs=1e-3)
    assert state[0, 0] == pytest.approx(vy * 39 * DT, abs=1e-2)


def test_tracks_follow_the_vehicles_when_the_slots_are_re_sorted():
    f = LateralFilter(PerceptionConfig(lateral_filter=True), DT)
    # A (6 m ahead, faster than the ego, drifting across at 0.5 m/s) and B (12 m ahead in the next
    # lane, slower, steady): their distance order swaps, and the slots are sorted by distance.
    xa, xb, ya = 6.0, 12.0, 0.0
    orders, speed_a = [], []
    for _ in range(45):
        cars = {"A": (xa, ya), "B": (xb, 4.0)}
        order = sorted(cars, key=lambda c: np.hypot(*cars[c]))
        orders.append(tuple(order))
        state = f.update(_obs([cars[c] for c in order], [11.0 if c == "A" else 9.0 for c in order]), 10.0 * DT)
        lateral = dict(zip(order, state, strict=True))
        speed_a.append(lateral["A"][1])
        assert lateral["B"][1] == pytest.approx(0.0, abs=1e-9)
        xa, xb, ya = xa + 1.0 * DT, xb - 1.0 * DT, ya + 0.5 * DT
    assert orders[0] == ("A", "B") and orders[-1] == ("B", "A") and orders.index(("B", "A")) > 25
    np.testing.assert_allclose(speed_a[20:], 0.5, atol=0.01)  # converged before the swap, and kept through it


def test_a_vehicle_outside_the_gate_starts_a_new_track_at_rest():
    f = LateralFilter(PerceptionConfig(lateral_filter=True, gate=2.0), DT)
    f.update(_obs([[20.0, 0.0]], [10.0]), 1.0)
    state = f.update(_obs([[20.0, 3.0]], [10.0]), 1.0)  # 3 m across in one step: another vehicle
    np.testing.assert_allclose(state, [[3.0, 0.0]])
    assert f.update(_obs(np.zeros((0, 2)), []), 1.0).shape == (0, 2)


def test_merge_prediction_uses_the_filtered_lateral_state_ahead():
    # one car 0.6 m off the centre of lane 1 towards lane 2, filtered as moving on at 2 m/s
    position, velocity = np.array([[10.0, 4.6]]), np.array([[8.0, 0.0]])
    scene = Scene(position, velocity, 10.0, 0.0, 0.0, 3, lateral=np.array([[4.6, 2.0]]))
    p, v, src = scene.collision_traffic(1.0, lookahead=0.0)
    assert len(p) == 1  # 0.6 m < 1.0 m
    p, v, src = scene.collision_traffic(1.0, lookahead=0.3)  # 0.6 + 0.6 = 1.2 m: predicted in lane 2 too
    np.testing.assert_allclose(p, [[10.0, 4.6], [10.0, 8.0]])
    np.testing.assert_array_equal(src, [0, 0])
    np.testing.assert_allclose(v[1], velocity[0])
    still = Scene(position, velocity, 10.0, 0.0, 0.0, 3, lateral=np.array([[4.6, -0.1]]))
    assert len(still.collision_traffic(1.0, lookahead=0.3)[0]) == 1  # moving back to its centre
    # a car arriving from lane 2, 1.5 m off lane 1's centre: predicted where it arrives, not where it came from
    arriving = Scene(np.array([[10.0, 5.5]]), velocity, 10.0, 0.0, 0.0, 3, lateral=np.array([[5.5, -1.5]]))
    np.testing.assert_allclose(arriving.collision_traffic(1.0, lookahead=0.3)[0], [[10.0, 5.5], [10.0, 4.0]])
    # from one observation the direction is unknown: the side it is off towards
    np.testing.assert_allclose(Scene(np.array([[10.0, 5.5]]), velocity, 10.0, 0.0, 0.0, 3).collision_traffic(1.0)[0],
                               [[10.0, 5.5], [10.0, 8.0]])


def test_perception_config_rejects_bad_values():
    with pytest.raises(TypeError, match="lateral_filter"):
        PerceptionConfig(lateral_filter=1)
    with pytest.raises(ValueError, match="gate"):
        PerceptionConfig(gate=0.0)
    with pytest.raises(ValueError, match="alpha"):
        PerceptionConfig(alpha=1.5)
    with pytest.raises(ValueError, match="unknown PerceptionConfig"):
        PlannerConfig.from_dict({"perception": {"gain": 0.3}})
    with pytest.raises(ValueError, match="merge_lookahead"):
        PlannerConfig.from_dict({"extensions": {"merge_lookahead": -1.0}})
    with pytest.raises(ValueError, match="lateral must have shape"):
        Scene.from_observation(_obs([[10.0, 0.0]], [8.0]), 3, np.zeros(5), lateral=np.zeros((2, 2)))
