"""Tests of the figure reproduction (benchmarks.figures): files, PNG stability, and the claims the
figures make, checked on the data behind them (collision with / without velocity scaling,
continuity of v, a and yaw rate, snapshot ordering, the plan overlay of the videos)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from benchmarks import figures as F

PNGS = {"fig7": "fig7_overtake.png", "fig8": "fig8_slowdown.png", "fig9": "fig9_velocity_scaling.png",
        "fig10": "fig10_velocity_profiles.png", "fig1": "fig1_candidates.png"}


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    out = tmp_path_factory.mktemp("figures")
    return F.reproduce(out, videos=False)


def _pixels(path):
    import matplotlib.image as mpimg

    return mpimg.imread(str(path))[..., :3]


def test_every_figure_is_written_and_not_blank(result):
    files = result["files"]
    for name, filename in PNGS.items():
        path = files[name]
        assert path.name == filename and path.is_file() and path.stat().st_size > 10_000
        img = _pixels(path)
        assert img.shape[0] > 300 and img.shape[1] > 800
        assert img.std() > 0.05, f"{filename} looks blank"
    assert files["summary"].is_file()
    assert result["summary"]["command"] == F.COMMAND


def test_png_is_byte_stable(result, tmp_path):
    comp = result["data"]["comparison"]
    a = F.plot_fig10(comp, tmp_path / "a.png")
    b = F.plot_fig10(comp, tmp_path / "b.png")
    assert a == b
    assert (tmp_path / "a.png").read_bytes() == (tmp_path / "b.png").read_bytes()
    assert b"Software" not in (tmp_path / "a.png").read_bytes()[:4096]  # no version-carrying tag


def _boxes_overlap(ego, other, slack=0.5):
    # road-aligned 5 m x 2 m boxes (headings are small): an independent check of highway-env's flag
    return abs(ego[0] - other[0]) < F.LENGTH + slack and abs(ego[1] - other[1]) < F.WIDTH + slack


def test_fig9_collision_without_scaling_and_none_with_it(result):
    comp = result["data"]["comparison"]
    assert comp.plan.kind == "overtake"
    assert comp.s < 0.95, "the scenario must need a real velocity scale"
    sc, un = comp.scaled_run, comp.unscaled_run
    # without scaling: the env reports a collision, the boxes really touch, and it is the side vehicle
    assert un.crashed and math.isfinite(un.collision_time)
    assert un.collision_time < comp.unscaled.duration
    assert _boxes_overlap(un.ego[-1], un.traffic[-1, un.collided_with])
    assert un.collided_with != F._front_index(un)
    # with scaling: no collision over the whole plan (or until the overtake completes), a real gap left
    assert not sc.crashed
    assert sc.success or sc.duration >= comp.scaled.duration - F.DT - 1e-9
    assert F.min_bumper_gap(sc) > 0.5
    # s = 1 is the cruise speed and the scaled plan drives slower all along (same path)
    assert comp.unscaled.v.max() <= comp.desired_speed + 1e-6
    assert comp.scaled.v[-1] == pytest.approx(comp.s * comp.desired_speed, abs=0.3)
    np.testing.assert_allclose([comp.scaled.x[-1], comp.scaled.y[-1]], [comp.unscaled.x[-1], comp.unscaled.y[-1]])
    assert comp.scaled.duration > comp.unscaled.duration
    s = result["summary"]["fig9"]
    assert s["unscaled"]["collision"] and not s["scaled"]["collision"] and s["unscaled"]["collided_with"] == "side"


@pytest.mark.parametrize("name", ["fig7", "fig8"])
def test_executed_profiles_are_continuous(result, name):
    rec = result["data"][name]
    assert not rec.crashed and F.min_bumper_gap(rec) > 0.5
    # the recorded acceleration is the env's finite difference of the speed (consistent data)
    np.testing.assert_allclose(rec.acceleration, np.diff(rec.ego[:, 3]) / F.DT, atol=1e-6)
    assert len(rec.emergency) == len(rec.acceleration)
    jumps = F.continuity_jumps(rec)
    acc = np.concatenate([[0.0], rec.acceleration])
    if not rec.emergency.any():
        assert jumps["acceleration_mps2"] == pytest.approx(np.abs(np.diff(acc)).max())
    # per step |delta a| <= 0.413 m/s^2 (|jerk| <= 4.13 m/s^3) and a continuous yaw rate
    for key, tol in F.CONTINUITY_TOLERANCE.items():
        assert jumps[key] <= tol, f"{name} {key}: max step change {jumps[key]:.3f} > {tol}"
    # the time-scaled references are continuous too, across replans (eq. 13 + the start jerk)
    calm = ~(rec.emergency[1:] | rec.emergency[:-1])
    assert np.abs(np.diff(rec.planned["v"]))[calm].max() <= F.CONTINUITY_TOLERANCE["speed_mps"]
    assert np.abs(np.diff(rec.planned["a"]))[calm].max() <= F.CONTINUITY_TOLERANCE["acceleration_mps2"]


def test_fig7_overtakes_and_returns(result):
    rec = result["data"]["fig7"]
    assert rec.success and not rec.crashed
    # the ego really leaves the lane (an overtake, not lane keeping) and comes back
    assert rec.ego[:, 1].min() < 1.0 and abs(rec.ego[-1, 1] - 4.0) < 1.0


def test_continuity_jumps_detects_a_jump_and_leaves_out_emergency_steps():
    t = np.arange(6) * F.DT
    ego = np.zeros((6, 4))
    ego[:, 3] = 10.0 + np.array([0.0, 0.1, 0.2, 0.3, 0.9, 1.0])
    rec = F.EpisodeRecord("x", None, t, ego, np.zeros((6, 0, 5)), np.diff(ego[:, 3]) / F.DT,
                          np.array([0.0, 0.0, 0.3, 0.0, 0.0]), ["s"] * 5, [], False, False)
    j = F.continuity_jumps(rec)
    assert j["speed_mps"] == pytest.approx(0.6)
    assert j["acceleration_mps2"] == pytest.approx(5.0)  # 1 -> 6 m/s^2
    assert j["yaw_rate_radps"] == pytest.approx(0.3)
    rec.emergency = np.array([False, False, False, True, False])  # the 6 m/s^2 step was an emergency brake
    j = F.continuity_jumps(rec)
    assert j["acceleration_mps2"] == pytest.approx(1.0) and j["speed_mps"] == pytest.approx(0.1)


@pytest.mark.parametrize("name", ["fig7", "fig8"])
def test_snapshots_are_ordered_in_time_and_along_the_road(result, name):
    rec = result["data"][name]
    idx = F.snapshot_indices(rec.t, 5)
    assert len(idx) == 5 and idx[0] == 0 and idx[-1] == len(rec.t) - 1
    assert np.all(np.diff(rec.t[idx]) > 0)
    assert np.all(np.diff(rec.ego[idx, 0]) > 0)
    assert np.all(np.diff(rec.traffic[idx, :, 0], axis=0) > 0)  # same-direction traffic moves forward
    assert result["summary"][name]["snapshot_times_s"] == [round(float(rec.t[k]), 2) for k in idx]


def test_fig8_slows_down_without_collision(result):
    rec = result["data"]["fig8"]
    assert not rec.crashed and F.min_bumper_gap(rec) > 0.5
    slow = sum(b - a for s, a, b in F.state_intervals(rec) if s.endswith("SLOW-DOWN"))
    assert slow >= 2.0
    v_front = rec.traffic[0, F._front_index(rec), 2]
    assert rec.ego[:, 3].min() <= v_front + 0.5  # slowed to (below) the front vehicle's speed
    assert result["summary"]["fig8"]["slow_down_s"] == pytest.approx(slow, abs=0.01)


def test_fig1_class_holds_the_selected_candidate(result):
    comp = result["data"]["comparison"]
    members, label = F.candidate_class(comp)
    family = comp.plan.family
    assert len(family) == 81
    assert len(members) > 0 and set(members) <= set(range(1, len(family)))
    if comp.predicted_class is None:
        assert comp.candidate in members and len(members) == F.DEFAULT_CLASS_SIZE
        assert "selected candidate" in label
    s = result["summary"]["fig1"]
    assert s["selected"] == comp.candidate and s["class_members"] == [int(i) for i in members]


def test_snapshot_indices_validates():
    with pytest.raises(ValueError, match="count"):
        F.snapshot_indices(np.arange(10.0), 1)
    with pytest.raises(ValueError, match="1-D"):
        F.snapshot_indices(np.zeros((3, 3)), 2)
    np.testing.assert_array_equal(F.snapshot_indices(np.arange(11) * 0.1, 3), [0, 5, 10])


def test_reproduce_rejects_unknown_figures(tmp_path):
    with pytest.raises(ValueError, match="fig99"):
        F.reproduce(tmp_path, figures=["fig99"], videos=False)
    with pytest.raises(ValueError, match="video_max_time"):
        F.reproduce(tmp_path, figures=[], video_max_time=0.0)


def test_main_writes_the_requested_figure(tmp_path, capsys):
    assert F.main(["--out", str(tmp_path), "--figures", "fig10", "--no-videos"]) == 0
    assert (tmp_path / "fig10_velocity_profiles.png").is_file() and (tmp_path / "figures.json").is_file()
    assert "fig10_velocity_profiles.png" in capsys.readouterr().out


def test_video_frames_show_the_plan_and_the_file_is_small(tmp_path):
    rec = F.record_episode("overtake-v0", F.OVERTAKE_SCENARIO, max_time=1.0, render=True)
    assert len(rec.frames) == len(rec.t)
    frame = rec.frames[0]
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.std() > 10  # not a black frame
    red = np.all(frame == np.array(F.PLAN_COLOR, dtype=frame.dtype), axis=-1)
    assert red.sum() > 100, "the planned trajectory is not drawn"
    # the plan starts at the ego: its first pixels lie at the ego's pixel position (highway-env
    # centres the view at centering_position = (0.3, 0.5) of the 800 x 200 frame)
    rows, cols = np.nonzero(red)
    left = cols.argmin()
    assert abs(cols[left] - 0.3 * frame.shape[1]) <= 6 and abs(rows[left] - 0.5 * frame.shape[0]) <= 6
    path = F.write_video(rec.frames, tmp_path / "v.mp4")
    assert path.is_file() and 1_000 < path.stat().st_size < 2_000_000


def test_resolve_planner_without_or_with_a_broken_model(tmp_path):
    factory, note = F.resolve_planner(model_path=tmp_path / "missing.npz")
    assert factory is F.plain_planner and "no selector model" in note
    bad = tmp_path / "svm_selector.npz"
    bad.write_bytes(b"not a model")
    factory, note = F.resolve_planner(model_path=bad)
    assert factory is F.plain_planner and "unusable" in note
    factory, note = F.resolve_planner(use_selector=False)
    assert factory is F.plain_planner and "disabled" in note


def test_fig1_draws_the_class_the_selector_predicts(tmp_path):
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler
    from sklearn.svm import SVC

    from planners import PaperPlanner
    from planners.selector import ClassLayout, RbfSvm, SvmPrimitiveSelector

    # a toy SVM trained around this scene's feature vector: class 0 (family indices 1..10) near it,
    # classes 3 and 5 far from it (three classes: RbfSvm's sklearn export is checked for multi-class)
    env = F._make_env("overtake-v0", F.FIGURE_SIGMA, render=False)
    obs, _ = env.reset(seed=F.FIGURE_SEED, options={"scenario": F.OVERTAKE_SCENARIO})
    features = F.plain_planner(env).layout.paper_features(obs)
    rng = np.random.default_rng(0)
    x = features + rng.normal(scale=1.0, size=(40, features.shape[0]))
    y = np.zeros(40, dtype=int)
    y[20:30], y[30:] = 3, 5
    x[20:30] += 30.0
    x[30:] -= 30.0
    model = RbfSvm.from_sklearn(make_pipeline(StandardScaler(), SVC(kernel="rbf")).fit(x, y))
    selector = SvmPrimitiveSelector(model, ClassLayout())
    comp = F.scaling_comparison(factory=lambda env: PaperPlanner(env, selector=selector))
    assert comp.selector_label == 0
    np.testing.assert_array_equal(comp.predicted_class, np.arange(1, 11))
    members, label = F.candidate_class(comp)
    assert "SVM" in label and list(members) == list(range(1, 11))
    summary = F.plot_fig1(comp, tmp_path / "fig1.png", "toy selector")
    assert summary["class_members"] == list(range(1, 11)) and summary["selector_label"] == 0
    assert _pixels(tmp_path / "fig1.png").std() > 0.05


def test_road_to_pixels_matches_highway_env_pos2pix():
    env = F._make_env("overtake-v0", None, render=True)
    try:
        env.reset(seed=0)
        env.render()
        surface = env.unwrapped.viewer.sim_surface
        xy = np.array([[60.0, 4.0], [73.37, -0.61], [140.2, 2.5], [10.0, 0.0]])
        expected = np.array([surface.pos2pix(x, y) for x, y in xy])
        np.testing.assert_array_equal(F.road_to_pixels(surface, xy), expected)
        with pytest.raises(ValueError, match="shape"):
            F.road_to_pixels(surface, np.zeros(3))
    finally:
        env.close()
