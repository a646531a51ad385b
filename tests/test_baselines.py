"""Tests of the classical baselines (the benchmarks/baselines package): full episodes on every env,
behaviour in explicit scenarios, the Werling polynomials against independent solutions, and the
IDM / MOBIL reconstruction against highway-env's own IDMVehicle on the same traffic."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.behavior import IDMVehicle

import overtake_env
from benchmarks import baselines as B
from benchmarks.policies import make_policy
from benchmarks.runner import ROW_FIELDS, run_episode

BASELINES = ("constant-speed", "idm-mobil", "frenet")


def _play_scenario(policy_name: str, env_id: str, scenario: dict, config: dict | None = None) -> dict:
    """Run one episode from an explicit scenario; return the final info plus a collision flag."""
    env = gym.make(env_id, config=config or {})
    policy = make_policy(policy_name, env_id, config)
    obs, _ = env.reset(seed=0, options={"scenario": scenario})
    policy.reset()
    crashed = False
    while True:
        action, _ = policy.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        crashed |= info["crashed"]
        if terminated or truncated:
            env.close()
            return {**info, "any_crash": crashed}


# --------------------------------------------------------------------------- package layout

def test_package_reexports_each_policy_from_its_own_module() -> None:
    from benchmarks.baselines import common, constant_speed, frenet, idm_mobil

    modules = (common, constant_speed, frenet, idm_mobil)
    for name in B.__all__:
        assert [m for m in modules if getattr(m, name, None) is getattr(B, name)], name
    assert B.ConstantSpeedPolicy.__module__ == "benchmarks.baselines.constant_speed"
    assert B.IDMMobilPolicy.__module__ == "benchmarks.baselines.idm_mobil"
    assert B.FrenetLatticePolicy.__module__ == "benchmarks.baselines.frenet"


# --------------------------------------------------------------------------- full episodes

@pytest.mark.parametrize("env_id", list(overtake_env.ENV_IDS))
@pytest.mark.parametrize("policy_name", BASELINES)
def test_baseline_runs_full_episode(policy_name: str, env_id: str) -> None:
    row = run_episode(policy_name, env_id, seed=10_001)
    assert list(row) == ROW_FIELDS
    assert row["steps"] >= 1 and row["outcome"] in ("success", "collision", "offroad", "timeout")
    assert row["policy"] == policy_name and row["env_id"] == env_id


def test_constant_speed_collides_with_front_vehicle() -> None:
    for seed in (10_000, 10_001, 10_002):
        row = run_episode("constant-speed", "overtake-v0", seed)
        assert row["collision"] and not row["success"], row
        # Zero acceleration: the speed never changes before the crash.
        assert row["max_abs_jerk_mps3"] == pytest.approx(0.0, abs=1e-9)


EASY = {"ego": {"lane": 1, "x": 60.0, "speed": 14.0}, "vehicles": [{"lane": 1, "x": 95.0, "speed": 6.0}]}
"""A slow front vehicle and an empty passing lane."""
BLOCKED = {"ego": {"lane": 1, "x": 60.0, "speed": 14.0},
           "vehicles": [{"lane": 1, "x": 95.0, "speed": 6.0}, {"lane": 0, "x": 96.0, "speed": 6.0}]}
"""The passing lane holds a vehicle beside the front vehicle at its speed: no pass is ever possible."""
ONCOMING = {"ego": {"lane": 1, "x": 60.0, "speed": 14.0},
            "vehicles": [{"lane": 1, "x": 95.0, "speed": 6.0}]
            + [{"lane": 0, "x": 180.0 + 45.0 * k, "speed": 8.0, "oncoming": True} for k in range(14)]}
"""Two-way road whose passing lane carries a dense oncoming stream (a car every ~2 s)."""


@pytest.mark.parametrize("policy_name", ("idm-mobil", "frenet"))
def test_overtakes_in_easy_scenario(policy_name: str) -> None:
    info = _play_scenario(policy_name, "overtake-v0", EASY)
    assert info["is_success"] and not info["any_crash"] and not info["offroad"]
    assert info["time"] < 20.0


@pytest.mark.parametrize("policy_name", ("idm-mobil", "frenet"))
def test_no_collision_when_pass_is_blocked(policy_name: str) -> None:
    info = _play_scenario(policy_name, "overtake-v0", BLOCKED)
    assert not info["any_crash"] and not info["offroad"] and not info["is_success"]
    assert info["time"] == pytest.approx(30.0)  # followed until the end


@pytest.mark.parametrize("policy_name", ("idm-mobil", "frenet"))
def test_no_pass_into_oncoming_stream(policy_name: str) -> None:
    info = _play_scenario(policy_name, "overtake-twoway-v0", ONCOMING, {"duration": 15.0})
    assert not info["any_crash"] and not info["offroad"]
    assert info["lane_index"] == 1  # never left its lane for the oncoming one at the end


# --------------------------------------------------------------------------- Werling polynomials

def test_quintic_meets_boundary_conditions_and_matches_linear_solve() -> None:
    rng = np.random.default_rng(0)
    n = 50
    x0, v0, a0, x1, v1, a1 = rng.normal(size=(6, n)) * np.array([[4], [3], [1], [4], [3], [1]])
    T = rng.uniform(0.5, 8.0, size=n)
    c = B.quintic_coefficients(x0, v0, a0, x1, v1, a1, T)
    for k in range(n):
        t = T[k]
        # Independent: the full 6x6 system of the six boundary conditions.
        M = np.array([
            [1, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0], [0, 0, 2, 0, 0, 0],
            [1, t, t**2, t**3, t**4, t**5], [0, 1, 2 * t, 3 * t**2, 4 * t**3, 5 * t**4],
            [0, 0, 2, 6 * t, 12 * t**2, 20 * t**3],
        ])
        expected = np.linalg.solve(M, [x0[k], v0[k], a0[k], x1[k], v1[k], a1[k]])
        np.testing.assert_allclose(c[k], expected, rtol=1e-9, atol=1e-9)
    # Boundary values through the evaluator: t = 0 and t = T (numpy.polyder as the derivative).
    s0 = B.polynomial_states(c, T, np.array([0.0]))[..., 0]
    np.testing.assert_allclose(s0[:, :3], np.stack([x0, v0, a0], 1), atol=1e-9)
    for k in range(n):
        p = np.poly1d(c[k][::-1])
        end = [p(T[k]), np.polyder(p, 1)(T[k]), np.polyder(p, 2)(T[k])]
        np.testing.assert_allclose(end, [x1[k], v1[k], a1[k]], atol=1e-7)
        sT = B.polynomial_states(c[k], np.asarray(T[k]), np.array([T[k]]))[:3, 0]
        np.testing.assert_allclose(sT, [x1[k], v1[k], a1[k]], atol=1e-7)


def test_quartic_meets_boundary_conditions_and_matches_linear_solve() -> None:
    rng = np.random.default_rng(1)
    n = 50
    x0, v0, a0, v1, a1 = rng.normal(size=(5, n)) * np.array([[5], [4], [1], [4], [1]])
    T = rng.uniform(0.5, 8.0, size=n)
    c = B.quartic_coefficients(x0, v0, a0, v1, a1, T)
    assert np.all(c[:, 5] == 0.0)
    for k in range(n):
        t = T[k]
        M = np.array([[1, 0, 0, 0, 0], [0, 1, 0, 0, 0], [0, 0, 2, 0, 0],
                      [0, 1, 2 * t, 3 * t**2, 4 * t**3], [0, 0, 2, 6 * t, 12 * t**2]])
        expected = np.linalg.solve(M, [x0[k], v0[k], a0[k], v1[k], a1[k]])
        np.testing.assert_allclose(c[k, :5], expected, rtol=1e-9, atol=1e-9)
        # End conditions by differentiating the polynomial independently (numpy.polyder).
        p = np.poly1d(c[k][::-1])
        assert np.polyder(p, 1)(t) == pytest.approx(v1[k], abs=1e-8)
        assert np.polyder(p, 2)(t) == pytest.approx(a1[k], abs=1e-8)


def test_polynomial_states_derivatives_and_continuation() -> None:
    c = B.quintic_coefficients(1.0, 2.0, -0.5, 4.0, 1.5, 0.0, 3.0)
    t = np.linspace(0.0, 5.0, 5001)
    s = B.polynomial_states(c, np.asarray(3.0), t)
    dt = t[1] - t[0]
    # Finite differences of position/velocity/acceleration give the next derivative.
    for k in range(3):
        fd = np.gradient(s[k], dt)
        inner = (t > 0.01) & (np.abs(t - 3.0) > 0.01) & (t < 4.99)
        np.testing.assert_allclose(fd[inner], s[k + 1][inner], atol=2e-4)
    after = t > 3.0
    np.testing.assert_allclose(s[1][after], 1.5)  # constant end velocity
    np.testing.assert_allclose(s[0][after], 4.0 + 1.5 * (t[after] - 3.0))
    assert np.all(s[2][after] == 0.0) and np.all(s[3][after] == 0.0)


def test_jerk_cost_closed_form_matches_quadrature() -> None:
    rng = np.random.default_rng(2)
    T = rng.uniform(1.0, 6.0, 10)
    c = B.quintic_coefficients(*rng.normal(size=(6, 10)), T)
    closed = B.jerk_cost(c, T)
    for k in range(10):
        t = np.linspace(0.0, T[k], 20001)
        jerk = B.polynomial_states(c[k], np.asarray(T[k]), t)[3]
        numeric = np.trapezoid(jerk**2, t)
        assert closed[k] == pytest.approx(numeric, rel=1e-6)
    # Rest-to-rest lane change of 4 m in T seconds: 720 * 16 / T^5 (textbook minimum-jerk value).
    rest = B.quintic_coefficients(0.0, 0.0, 0.0, 4.0, 0.0, 0.0, 5.0)
    assert B.jerk_cost(rest, 5.0) == pytest.approx(720 * 16 / 5.0**5)


def test_polynomial_bad_horizon_raises() -> None:
    with pytest.raises(ValueError, match="T must be > 0"):
        B.quintic_coefficients(0, 0, 0, 1, 0, 0, 0.0)
    with pytest.raises(ValueError, match="T must be > 0"):
        B.quartic_coefficients(0, 0, 0, 1, 0, -1.0)


def test_collision_check_against_brute_force() -> None:
    cfg = B.FrenetConfig()
    t = np.arange(0.0, 4.0 + 1e-9, 0.1)
    lat = B.quintic_coefficients(4.0, 0.0, 0.0, np.array([0.0, 4.0]), 0.0, 0.0, np.array([3.0, 3.0]))
    lon = B.quartic_coefficients(0.0, 12.0, 0.0, np.array([6.0, 12.0, 15.0]), 0.0, np.array([3.0, 3.0, 3.0]))
    D, S = B.polynomial_states(lat, np.array([3.0, 3.0]), t), B.polynomial_states(lon, np.array([3.0] * 3), t)
    scene = B.Scene(x=np.array([25.0, -20.0]), y=np.array([4.0, 0.0]), v=np.array([6.0, 7.0]),
                    lane=np.array([1, 0]), ego_y=4.0, ego_heading=0.0, ego_speed=12.0, ego_lane=1)
    semi_axes = np.array([5.0, 2.0]) * math.sqrt(2.0) + cfg.k_sigma * 0.1  # the paper planner's VO ellipse
    first, hits, headway = B.check_candidates(S, D, scene, t, cfg, semi_axes)
    for i in range(2):
        for j in range(3):
            hit_times = []
            for k, tk in enumerate(t):
                for m in range(2):
                    dx = scene.x[m] + scene.v[m] * tk - S[j, 0, k]
                    dy = scene.y[m] - D[i, 0, k]
                    if (dx / semi_axes[0]) ** 2 + (dy / semi_axes[1]) ** 2 < 1.0:
                        hit_times.append(tk)
                        break
            assert hits[i, j] == len(hit_times)
            assert first[i, j] == (hit_times[0] if hit_times else math.inf)
    # Staying in lane behind the slow vehicle at 12-15 m/s collides; changing lane does not.
    assert np.isfinite(first[1, 1]) and np.isfinite(first[1, 2])
    assert np.all(np.isinf(first[0]))
    assert np.all(headway >= 0) and headway[1, 2] > headway[1, 0]


# --------------------------------------------------------------------------- IDM / MOBIL vs highway-env

def _hw_road(specs: list[tuple[int, float, float]], ego: tuple[int, float, float], target_speed: float):
    """highway-env road with IDMVehicles (traffic target speed = its speed, like our reconstruction)."""
    network = RoadNetwork.straight_road_network(2, length=2000.0, speed_limit=30)
    road = Road(network=network, np_random=np.random.default_rng(0))
    me = IDMVehicle(road, [ego[1], 4.0 * ego[0]], 0.0, ego[2], target_speed=target_speed)
    road.vehicles.append(me)
    for lane, x, v in specs:
        road.vehicles.append(IDMVehicle(road, [x, 4.0 * lane], 0.0, v, target_speed=v))
    return road, me


def test_idm_acceleration_matches_highway_env() -> None:
    rng = np.random.default_rng(3)
    for _ in range(100):
        v, v0, vf = rng.uniform(0, 20), rng.uniform(5, 25), rng.uniform(0, 20)
        gap = rng.uniform(6, 100)
        road, me = _hw_road([(1, 100.0 + gap, vf)], (1, 100.0, v), v0)
        front = road.vehicles[1]
        expected = me.acceleration(me, front)
        assert B.idm_acceleration(v, v0, gap, vf) == pytest.approx(expected, rel=1e-9, abs=1e-9)
        assert B.idm_acceleration(v, v0) == pytest.approx(me.acceleration(me, None), rel=1e-9, abs=1e-9)


def test_mobil_decision_matches_highway_env() -> None:
    rng = np.random.default_rng(4)
    agree = 0
    for trial in range(300):
        traffic = [(1, 100.0 + rng.uniform(8, 60), rng.uniform(3, 12))]
        for _ in range(rng.integers(0, 4)):
            traffic.append((int(rng.integers(0, 2)), 100.0 + rng.uniform(-60, 80), rng.uniform(3, 15)))
        # Keep vehicles of one lane apart (a valid scene).
        traffic = [t for i, t in enumerate(traffic) if all(abs(t[1] - o[1]) > 6 or t[0] != o[0] for o in traffic[:i])]
        traffic = [t for t in traffic if not (t[0] == 1 and abs(t[1] - 100.0) < 6)]
        road, me = _hw_road(traffic, (1, 100.0, rng.uniform(8, 16)), 15.0)
        expected = me.mobil(("0", "1", 0))
        scene = B.Scene(
            x=np.array([t[1] - 100.0 for t in traffic]), y=np.array([4.0 * t[0] for t in traffic]),
            v=np.array([t[2] for t in traffic]), lane=np.array([t[0] for t in traffic]),
            ego_y=4.0, ego_heading=0.0, ego_speed=me.speed, ego_lane=1,
        )
        got, _ = B.mobil_decision(scene, 0, 15.0)
        assert got == expected, (trial, traffic)
        agree += 1
    assert agree == 300


def test_oncoming_check() -> None:
    scene = B.Scene(x=np.array([120.0, -30.0]), y=np.array([0.0, 0.0]), v=np.array([-7.0, -7.0]),
                    lane=np.array([0, 0]), ego_y=4.0, ego_heading=0.0, ego_speed=13.0, ego_lane=1)
    # (120 - 5) / (13 + 7) = 5.75 s to meet; the one behind drives away.
    assert B.oncoming_clear(scene, 0, 5.0)
    assert not B.oncoming_clear(scene, 0, 6.0)
    assert B.oncoming_clear(scene, 1, 100.0)


def test_lane_keeping_matches_highway_env_controller() -> None:
    road, me = _hw_road([], (1, 100.0, 12.0), 12.0)
    for y, psi in ((4.7, 0.02), (3.1, -0.05), (5.5, 0.1)):
        me.position = np.array([100.0, y])
        me.heading = psi
        me.on_state_update()
        expected = me.steering_control(("0", "1", 1))
        assert B.lane_keeping_steering(y - 4.0, psi, 12.0) == pytest.approx(expected, abs=1e-12)


def test_bad_inputs_raise() -> None:
    ctx = B.DrivingContext(layout=overtake_env.FeatureLayout(), lanes_count=2, dt=0.1)
    policy = B.FrenetLatticePolicy(ctx)
    with pytest.raises(ValueError, match="observation must have shape"):
        policy.predict(np.zeros(7))
    with pytest.raises(ValueError, match="NaN"):
        policy.predict(np.full(ctx.layout.size, np.nan))
    with pytest.raises(ValueError, match="replan_every"):
        B.FrenetConfig(replan_every=0)
    with pytest.raises(ValueError, match="lateral_horizons"):
        B.FrenetConfig(lateral_horizons=(0.0,))
    with pytest.raises(TypeError, match="DrivingContext"):
        B.IDMMobilPolicy("not a context")  # type: ignore[arg-type]
    env = gym.make("overtake-v0", config={"action": {"type": "discrete_meta"}})
    with pytest.raises(ValueError, match="continuous action"):
        B.DrivingContext.from_env(env)


def test_frenet_collision_ellipse_is_the_paper_planners() -> None:
    from planners.policy import PaperPlanner

    for sigma in (0.1, 0.5):
        env = gym.make("overtake-v0", config={"noise_position_std": sigma})
        ctx = B.DrivingContext.from_env(env)
        assert ctx.position_sigma == sigma
        frenet = B.FrenetLatticePolicy(ctx)
        # the VO ellipse of the paper planner on the same env: 5 sqrt2 x 2 sqrt2 m + k_sigma sigma
        np.testing.assert_allclose(frenet.semi_axes, PaperPlanner(env).semi_axes)
        np.testing.assert_allclose(frenet.semi_axes, np.array([5.0, 2.0]) * math.sqrt(2.0) + 2.0 * sigma)
        env.close()
    with pytest.raises(ValueError, match="position_sigma"):
        B.DrivingContext(layout=ctx.layout, lanes_count=2, dt=0.1, position_sigma=-1.0)


def test_normalized_action_space_is_respected() -> None:
    env = gym.make("overtake-v0", config={"action": {"type": "continuous", "normalized": True}})
    ctx = B.DrivingContext.from_env(env)
    assert ctx.normalized
    np.testing.assert_allclose(ctx.to_action(-5.0, 0.5), [-1.0, 1.0])
    np.testing.assert_allclose(ctx.to_action(0.0, 0.0), [0.0, 0.0], atol=1e-7)
    obs, _ = env.reset(seed=0, options={"scenario": EASY})
    policy = B.FrenetLatticePolicy(ctx)
    for _ in range(200):
        action, _ = policy.predict(obs)
        assert np.all(np.abs(action) <= 1.0)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    assert info["is_success"]


def test_frenet_reports_its_planning_time() -> None:
    """Each step's planning time is in ``last_info`` (its speed is measured by ``benchmarks.planner_speed``
    against the paper planner in one run, not by a timed unit test)."""
    env = gym.make("overtake-dense-v0")
    ctx = B.DrivingContext.from_env(env)
    policy = B.FrenetLatticePolicy(ctx)
    obs, _ = env.reset(seed=10_003)
    times = []
    for _ in range(20):
        action, _ = policy.predict(obs)
        times.append(policy.last_info["planning_time"])
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break
    assert all(isinstance(t, float) and 0.0 < t < 10.0 for t in times)
