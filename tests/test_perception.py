"""Traffic tracking across observations (planners.perception): the alpha-beta filter's noise against
its closed form and a simulation, a lane change's lateral speed, association through re-sorted
slots, the merge prediction it feeds (Scene.collision_traffic), its noise-aware threshold and the
config checks."""

import gymnasium as gym
import numpy as np
import pytest

import overtake_env  # noqa: F401
from overtake_env.features import DecodedObservation
from planners import PaperPlanner
from planners.config import PlannerConfig
from planners.geometry import ellipse_semi_axes
from planners.perception import (
    LateralFilter,
    PerceptionConfig,
    alpha_beta_noise_gains,
    lateral_prediction_std,
    merge_threshold,
    position_estimate_std,
)
from planners.scene import Scene
from planners.timing import CandidateTiming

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


def test_lateral_prediction_std_matches_the_closed_form_and_a_simulation():
    """The Lyapunov steady state: at lookahead 0 the alpha-beta closed form (Kalata), ahead of it a
    simulation of the filter on a vehicle at its lane centre under white position noise."""
    cfg, sigma = PerceptionConfig(), 0.3
    pos_gain, _ = alpha_beta_noise_gains(cfg.alpha, cfg.beta)
    assert lateral_prediction_std(cfg, DT, sigma, 0.0) == pytest.approx(pos_gain * sigma, rel=1e-9)
    rng = np.random.default_rng(1)
    f = LateralFilter(cfg, DT)
    out = np.array([f.update(_obs([[20.0, 4.0 + sigma * rng.normal()]], [10.0]), 10.0 * DT)[0] for _ in range(8000)])
    for lookahead in (0.3, 1.0):
        predicted = out[100:, 0] + lookahead * out[100:, 1]
        assert np.std(predicted - 4.0) == pytest.approx(lateral_prediction_std(cfg, DT, sigma, lookahead), rel=0.06)
    assert lateral_prediction_std(PerceptionConfig(lateral_filter=False), DT, sigma, 0.3) == sigma
    with pytest.raises(ValueError, match="position_sigma"):
        lateral_prediction_std(cfg, DT, -0.1, 0.3)


def _merge_alarms(threshold, sigma, lateral_speed, steps, rng):
    """Per step, whether the merge prediction adds a copy of one vehicle 20 m ahead in lane 1 that
    drifts towards lane 2 at ``lateral_speed`` (its true offset from lane 1's centre, per step)."""
    f, alarms, offsets = LateralFilter(PerceptionConfig(), DT), [], []
    for k in range(steps):
        y = 4.0 + lateral_speed * k * DT
        state = f.update(_obs([[20.0, y + sigma * rng.normal()]], [10.0]), 10.0 * DT)
        scene = Scene(np.array([[20.0, state[0, 0]]]), np.array([[10.0, 0.0]]), 10.0, 0.0, 0.0, 3, lateral=state)
        alarms.append(len(scene.collision_traffic(threshold, lookahead=0.3)[0]) > 1)
        offsets.append(y - 4.0)
    return np.array(alarms), np.array(offsets)


def test_the_merge_threshold_keeps_noise_from_making_phantom_mergers_and_still_sees_a_lane_change():
    """extensions.merge_noise_sigmas: at sigma 0.3 m the plain 1.0 m offset is under 3 std of the
    predicted lateral position, so a vehicle at its lane centre is a 'merger' every few hundred
    steps; the noise-aware threshold (1.53 m) almost never, and still sees a slow lane change
    (1 m/s across) before the vehicle's centre crosses the lane line (2 m off its centre)."""
    sigma, rng = 0.3, np.random.default_rng(2)
    noise = lateral_prediction_std(PerceptionConfig(), DT, sigma, 0.3)
    threshold = merge_threshold(1.0, 4.0, noise)
    assert threshold == pytest.approx(4.0 * noise) and 1.5 < threshold < 1.6
    plain, _ = _merge_alarms(1.0, sigma, 0.0, 20000, rng)
    aware, _ = _merge_alarms(threshold, sigma, 0.0, 20000, rng)
    assert plain[50:].mean() > 5e-3 and aware[50:].sum() <= 2
    detected = []
    for _ in range(100):
        alarms, offsets = _merge_alarms(threshold, sigma, 1.0, 40, rng)
        detected.append(offsets[np.argmax(alarms)] if alarms.any() else np.inf)
    assert np.mean(np.array(detected) < 2.0) >= 0.95
    # at the default noise (0.1 m) the threshold is the configured offset
    assert merge_threshold(1.0, 4.0, lateral_prediction_std(PerceptionConfig(), DT, 0.1, 0.3)) == 1.0
    assert merge_threshold(1.0, None, noise) == 1.0 and merge_threshold(None, 4.0, noise) is None


def test_the_planner_judges_merges_with_the_threshold_of_its_env_noise():
    for sigma, expected in ((0.1, 1.0), (0.3, 4.0 * lateral_prediction_std(PerceptionConfig(), DT, 0.3, 0.3))):
        env = gym.make("overtake-v0", config={"noise_position_std": sigma})
        assert PaperPlanner(env).timing.merge_offset == pytest.approx(expected)
        env.close()
    assert CandidateTiming(PlannerConfig.from_dict({"extensions": {"merge_noise_sigmas": None}}), np.ones(2),
                           0.3).merge_offset == 1.0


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


def test_arrival_offset_predicts_a_car_ending_its_lane_change_at_the_lane_centre():
    """A car 1.2 m past lane 1's centre towards lane 2 and moving back to it (arriving from lane 2,
    as in the dense-reactive tuning collisions at sigma 0.3): below the 1.53 m merge offset it is
    predicted only where it is; with ``arrival_offset`` also at lane 1's centre. Moving away from the
    centre, or within the offset of it, it is not (that is the merge offset's case)."""
    velocity = np.array([[6.0, 0.0]])

    def traffic(y, vy, arrival):
        scene = Scene(np.array([[6.0, y]]), velocity, 14.0, 1.7, 0.0, 3, lateral=np.array([[y, vy]]))
        return scene.collision_traffic(1.53, lookahead=0.3, arrival_offset=arrival)

    assert len(traffic(5.2, -1.5, None)[0]) == 1
    p, v, src = traffic(5.2, -1.5, 0.5)
    np.testing.assert_allclose(p, [[6.0, 5.2], [6.0, 4.0]])
    np.testing.assert_array_equal(src, [0, 0])
    np.testing.assert_allclose(v, [velocity[0], velocity[0]])
    assert len(traffic(5.2, +0.4, 0.5)[0]) == 1  # drifting away (not past the merge offset ahead)
    assert len(traffic(4.3, -1.5, 0.5)[0]) == 1  # 0.3 m off: within the arrival offset
    np.testing.assert_allclose(traffic(2.9, +1.5, 0.5)[0], [[6.0, 2.9], [6.0, 4.0]])  # arriving from below
    with pytest.raises(ValueError, match="arrival_offset"):
        PlannerConfig.from_dict({"extensions": {"arrival_offset": -0.1}})


def test_arrival_min_speed_keeps_only_a_car_still_moving_across():
    """With ``arrival_min_speed`` the arrival copy needs the car to close on its lane centre faster than
    that: 1.2 m off at 2.5 m/s (still ending its change) is copied, at 0.5 m/s (settling, or noise) not."""
    def copies(vy, min_speed):
        scene = Scene(np.array([[6.0, 5.2]]), np.array([[6.0, 0.0]]), 14.0, 1.7, 0.0, 3,
                      lateral=np.array([[5.2, vy]]))
        return len(scene.collision_traffic(1.53, lookahead=0.3, arrival_offset=0.5, arrival_speed=min_speed)[0]) - 1

    assert (copies(-2.5, 2.0), copies(-0.5, 2.0), copies(-0.5, 0.0)) == (1, 0, 1)
    timing = CandidateTiming(PlannerConfig.from_dict({"extensions": {"arrival_offset": 0.5}}), np.ones(2))  # 2.0 m/s
    slow = Scene(np.array([[6.0, 4.9]]), np.array([[6.0, 0.0]]), 14.0, 1.7, 0.0, 3, lateral=np.array([[4.9, -0.5]]))
    assert len(timing.collision_traffic(slow)[0]) == 1  # the planner passes the settings on
    ungated = PlannerConfig.from_dict({"extensions": {"arrival_offset": 0.5, "arrival_min_speed": 0.0}})
    ungated = CandidateTiming(ungated, np.ones(2))
    assert len(ungated.collision_traffic(slow)[0]) == 2
    with pytest.raises(ValueError, match="arrival_min_speed"):
        PlannerConfig.from_dict({"extensions": {"arrival_min_speed": -1.0}})


def test_perception_config_rejects_bad_values():
    with pytest.raises(TypeError, match="lateral_filter"):
        PerceptionConfig(lateral_filter=1)
    with pytest.raises(ValueError, match="gate"):
        PerceptionConfig(gate=0.0)
    with pytest.raises(ValueError, match="alpha"):
        PerceptionConfig(alpha=1.5)
    with pytest.raises(ValueError, match="unknown PerceptionConfig"):
        PlannerConfig.from_dict({"perception": {"gain": 0.3}})
    with pytest.raises(TypeError, match="PlannerConfig.perception must be a dict of PerceptionConfig"):
        PlannerConfig.from_dict({"perception": True})
    assert PlannerConfig.from_dict({"perception": PerceptionConfig(alpha=0.4)}).perception.alpha == 0.4
    with pytest.raises(ValueError, match="merge_lookahead"):
        PlannerConfig.from_dict({"extensions": {"merge_lookahead": -1.0}})
    with pytest.raises(ValueError, match="merge_noise_sigmas"):
        PlannerConfig.from_dict({"extensions": {"merge_noise_sigmas": 0.0}})
    with pytest.raises(ValueError, match="lateral must have shape"):
        Scene.from_observation(_obs([[10.0, 0.0]], [8.0]), 3, np.zeros(5), lateral=np.zeros((2, 2)))


def _filtered_position_errors(sigma, sigma_v, steps, rng, acceleration=0.0):
    """Errors (steps', 2) of LateralFilter.position (filtered_positions) on one car 20-120 m ahead in
    lane 1, closing on the ego at 15 m/s (or braking and accelerating at +-``acceleration`` in turns,
    moved by the Euler step of the simulator: position with the old speed, then the speed), observed
    with white noise ``sigma`` on x and y and ``sigma_v`` on its speed; 30 steps after each (re)start
    of the track are dropped."""
    f = LateralFilter(PerceptionConfig(filtered_positions=True), DT)
    x_true, speed, ego_speed, errors, age = 120.0, 10.0, 15.0, [], 0
    for k in range(steps):
        accel = acceleration * (1.0 if (k // 20) % 2 else -1.0)
        x_true += (speed - ego_speed) * DT
        speed += accel * DT
        if x_true < 20.0:
            x_true, age = 120.0, 0
            f.reset()
        observed = [[x_true + sigma * rng.normal(), 4.0 + sigma * rng.normal()]]
        f.update(_obs(observed, [speed + sigma_v * rng.normal()]), ego_speed * DT)
        age += 1
        if age > 30:
            errors.append(f.position[0] - [x_true, 4.0])
    return np.array(errors)


def test_filtered_positions_match_their_closed_form_noise_and_follow_a_closing_car():
    """perception.filtered_positions: the tracks' x (alpha filter on the prediction from the last
    observed speed) and y (alpha-beta) against position_estimate_std, by simulation with white noise
    on the observed positions (sigma) and speed (sigma_v): position noise dominating, speed noise
    dominating; unbiased on a car closing in, also while it brakes and accelerates."""
    cfg, rng = PerceptionConfig(filtered_positions=True), np.random.default_rng(3)
    for sigma, sigma_v in ((0.3, 0.1), (0.05, 2.0)):
        errors = _filtered_position_errors(sigma, sigma_v, 8000, rng)
        np.testing.assert_allclose(np.std(errors, axis=0), position_estimate_std(cfg, DT, sigma, sigma_v), rtol=0.06)
    expected = position_estimate_std(cfg, DT, 0.3, 0.1)
    assert expected[0] < 0.5 * 0.3 and expected[1] < 0.7 * 0.3  # both axes well below one observation's noise
    # the prediction uses the speed the simulator moved the car with (the last observation's): no bias
    errors = _filtered_position_errors(0.3, 0.1, 8000, rng, acceleration=3.0)
    assert np.all(np.abs(np.mean(errors, axis=0)) < 0.02)
    np.testing.assert_allclose(np.std(errors, axis=0), expected, rtol=0.06)
    # without the option: the observed positions and the observation's noise on both axes
    plain = LateralFilter(PerceptionConfig(), DT)
    plain.update(_obs([[20.0, 4.0]], [10.0]), 1.0)
    plain.update(_obs([[20.5, 4.0]], [10.0]), 1.0)
    np.testing.assert_allclose(plain.position, [[20.5, 4.0]])
    np.testing.assert_array_equal(position_estimate_std(PerceptionConfig(), DT, 0.3, 0.1), [0.3, 0.3])


def test_the_planner_inflates_its_collision_geometry_by_the_std_of_the_positions_it_uses():
    env = gym.make("overtake-v0", config={"noise_position_std": 0.3})
    default = PaperPlanner(env)
    filtered = PaperPlanner(env, config=PlannerConfig.from_dict({"perception": {"filtered_positions": True}}))
    k = default.config.vo.k_sigma
    np.testing.assert_allclose(default.semi_axes, ellipse_semi_axes(0.3, k))
    sigma_v = env.unwrapped.config["noise_velocity_std"]
    estimate = position_estimate_std(filtered.config.perception, filtered.dt, 0.3, sigma_v)
    np.testing.assert_allclose(filtered.semi_axes, ellipse_semi_axes(estimate, k))
    assert np.all(filtered.semi_axes < default.semi_axes)
    assert filtered.footprint_sigma == pytest.approx(max(estimate)) and default.footprint_sigma == 0.3
    assert filtered.timing.footprint_sigma == filtered.footprint_sigma and default.timing.footprint_sigma == 0.3
    # in closed loop the replans plan on the tracks' estimates
    obs, _ = env.reset(seed=0)
    filtered.reset()
    for _ in range(3):
        filtered.predict(obs)
        obs, *_ = env.step(filtered.last_action)
    filtered.predict(obs)  # a replan (every 3rd step)
    assert filtered.last_info["replanned"]
    np.testing.assert_array_equal(filtered.last_search[0].scene.position, filtered.lateral_filter.position)
    # the Scene takes the tracks' estimates when given, of the observation's shape
    obs, _ = env.reset(seed=0)
    d = filtered.layout.decode(obs)
    estimated = np.column_stack([np.arange(int(d.present.sum()), dtype=float), np.zeros(int(d.present.sum()))])
    scene = Scene.from_observation(d, 3, filtered.layout.paper_features(obs), estimated_position=estimated)
    np.testing.assert_array_equal(scene.position, estimated)
    with pytest.raises(ValueError, match="estimated_position"):
        Scene.from_observation(d, 3, filtered.layout.paper_features(obs), estimated_position=np.zeros((1, 3)))
    env.close()


def test_filtered_positions_config_is_checked():
    with pytest.raises(ValueError, match="filtered_positions needs lateral_filter"):
        PerceptionConfig(lateral_filter=False, filtered_positions=True)
    with pytest.raises(TypeError, match="filtered_positions"):
        PerceptionConfig(filtered_positions=1)
    for bad in (0.0, 1.5, float("nan")):
        with pytest.raises(ValueError, match="longitudinal_alpha"):
            PerceptionConfig(longitudinal_alpha=bad)
    with pytest.raises(ValueError, match="velocity_sigma"):
        position_estimate_std(PerceptionConfig(filtered_positions=True), DT, 0.3, -1.0)
    for bad in (np.ones(3), -0.1, [0.1, float("nan")]):
        with pytest.raises(ValueError, match="position_sigma"):
            ellipse_semi_axes(bad, 2.0)
