"""Tests of the learned primitive selector (planners.selector, sections III-B/C) and its data set
(planners.selector_training): labels, features, split, model files, widening, safety."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest

import overtake_env  # noqa: F401
import planners.search as search
from planners import HeuristicPerturbationPlanner, PaperPlanner, PlannerConfig
from planners import selector_training as training
from planners.primitives import PrimitiveConfig, candidate_family
from planners.selector import (
    DEFAULT_MODEL_PATH,
    ClassLayout,
    RbfSvm,
    SvmPrimitiveSelector,
    family_context,
    feature_count,
    lane_features,
    load_model_arrays,
    optimal_labels,
    overtake_feasible,
)
from planners.trajectory import EgoState

CLEAR = {"ego": {"lane": 1, "x": 60.0, "speed": 14.0}, "vehicles": [{"lane": 1, "x": 95.0, "speed": 6.0}]}
N_FEATURES = 25  # 4 n + 1 with the default n = 6


def constant_model(label: int, other: int, n_features: int = N_FEATURES) -> RbfSvm:
    """A two-class RbfSvm that always predicts ``label`` (zero dual coefficients, signed intercept)."""
    classes = np.array(sorted([label, other]))
    return RbfSvm(mean=np.zeros(n_features), scale=np.ones(n_features), support_vectors=np.zeros((2, n_features)),
                  dual_coef=np.zeros((1, 2)), intercept=np.array([1.0 if classes[0] == label else -1.0]),
                  n_support=np.array([1, 1]), classes=classes, gamma=0.1)


def fixed_selector(label: int, other: int | None = None) -> SvmPrimitiveSelector:
    layout = ClassLayout()
    if other is None:
        other = layout.none_label if label != layout.none_label else 0
    return SvmPrimitiveSelector(constant_model(label, other), layout)


def _metadata(**overrides) -> dict:
    cfg = PrimitiveConfig()
    meta = {"n": 6, "max_distance": 150.0, "lateral_span": cfg.lateral_span,
            "lane_change_length_range": list(cfg.lane_change_length_range)}
    return meta | overrides


# ------------------------------------------------------------------------------ labels and features


def test_optimal_labels_match_brute_force_with_ties_and_none():
    rng = np.random.default_rng(1)
    s = np.round(rng.uniform(0.6, 1.4, size=(200, 80)), 1)  # coarse values: many exact ties
    s[rng.uniform(size=s.shape) < 0.2] = np.nan
    ok = rng.uniform(size=s.shape) < 0.5
    ok[:10] = False  # no feasible candidate: the none label
    for m in (10, 5, 7):
        layout = ClassLayout(m=m)
        labels = optimal_labels(s, ok, layout)
        for r in range(len(s)):
            best, dist = -1, np.inf
            for j in range(80):
                if ok[r, j] and not np.isnan(s[r, j]) and abs(s[r, j] - 1.0) < dist:
                    best, dist = j, abs(s[r, j] - 1.0)
            assert labels[r] == (layout.none_label if best < 0 else best // m)
    assert ClassLayout(m=7).c == 12 and ClassLayout(m=7).none_label == 12
    with pytest.raises(ValueError, match="shape"):
        optimal_labels(s[:, :40], ok[:, :40], ClassLayout())


def test_feasibility_rule_and_dataset_row_on_a_hand_built_scenario():
    env = gym.make("overtake-v0")
    planner = training._recording_planner(env)
    obs, _ = env.reset(seed=0, options={"scenario": CLEAR})
    planner.predict(obs)
    row = training._row(planner, obs, scenario=3, seed=7, env_id="overtake-v0", step=0, replan=0)
    ev = planner.last_search[1]
    assert [row[f"f{k}"] for k in range(N_FEATURES)] == pytest.approx(obs[:N_FEATURES].astype(float).tolist())
    assert row["front_speed"] == pytest.approx(6.0, abs=0.5) and ev.best_overtake is not None
    s = np.array([[row[f"s{j}"] for j in range(80)]])
    ok = np.array([[row[f"ok{j}"] for j in range(80)]])
    # independent check of the rule: s_res >= 0.9 and s_res * v_nom >= v_front + 2.5, and a time scaling not infeasible
    timed = np.array([[row[f"ts{j}"] for j in range(80)]])
    expect = (s >= 0.9) & (s * row["nominal_speed"] >= row["front_speed"] + 2.5) & (timed != 0)
    assert np.array_equal(ok, expect) and ok.any()
    assert optimal_labels(s, ok, ClassLayout())[0] == (ev.best_overtake - 1) // 10 == row["best"] // 10
    # same rule as the planner's CandidateEvaluation on the public evaluate_candidates view
    ev2 = HeuristicPerturbationPlanner(env).evaluate_candidates(obs)
    j = overtake_feasible(ev2.s_res[1:], ev2.nominal_speed, row["front_speed"], planner.config)
    assert np.flatnonzero(j).size and ev2.best_overtake - 1 in np.flatnonzero(j)


def test_family_context_reads_ego_offset_side_and_course():
    ego = EgoState(x=5.0, y=3.4, heading=0.05, speed=14.0)
    fam = candidate_family(ego, 4.0, 0.0, 60.0, PrimitiveConfig())
    ctx = family_context(fam)
    assert ctx == pytest.approx([-0.6, -4.0, 0.05])
    fam_right = candidate_family(EgoState(x=0.0, y=4.0, heading=0.0, speed=14.0), 4.0, 8.0, 60.0, PrimitiveConfig())
    assert family_context(fam_right)[1] == pytest.approx(4.0)


def test_lane_features_match_a_per_vehicle_loop():
    rng = np.random.default_rng(3)
    n, k, big = 6, 300, 150.0
    x = rng.uniform(-60, 60, size=(k, n))
    y = rng.choice([-8.0, -4.0, 0.0, 4.0, 8.0], size=(k, n)) + rng.normal(0, 0.3, size=(k, n))
    v = rng.uniform(-8, 9, size=(k, n))
    empty = rng.uniform(size=(k, n)) < 0.3
    x[empty], y[empty], v[empty] = big, 0.0, 0.0
    paper = np.concatenate([np.stack([x, y], 2).reshape(k, -1), np.hypot(x, y), rng.uniform(10, 15, (k, 1)), v], 1)
    ctx = np.stack([rng.uniform(-4.5, 4.5, k), rng.choice([-8.0, -4.0, 4.0, 8.0], k), rng.normal(0, 0.05, k)], 1)
    got = lane_features(paper, ctx, big)
    assert got.shape == (k, 14)
    for r in range(k):
        v0 = paper[r, 3 * n]
        lanes = [round((y[r, i] + ctx[r, 0]) / 4.0) if not empty[r, i] else None for i in range(n)]
        side = round(ctx[r, 1] / 4.0)  # the passing lane, one or two lanes over

        def nearest(lane, sign, rank, r=r, lanes=lanes, v0=v0):
            cands = sorted((abs(x[r, i]), i) for i in range(n)
                           if lanes[i] == lane and ((x[r, i] > 0) if sign > 0 else (x[r, i] <= 0)))
            if len(cands) <= rank:
                return [big * sign, 0.0]
            i = cands[rank][1]
            return [x[r, i], v[r, i] - v0]

        expect = [v0, *ctx[r], *nearest(0, 1, 0), *nearest(0, -1, 0), *nearest(side, 1, 0), *nearest(side, -1, 0),
                  *nearest(side, 1, 1)]
        assert got[r] == pytest.approx(expect)


# ------------------------------------------------------------------------------ split and data set


def test_split_is_by_scenario_seed_and_seeds_stay_below_evaluation_range():
    table = training.scenario_table(680, 0)
    seeds = [s for _, s, _ in table]
    assert len(set(seeds)) == 680 and max(seeds) < training.TRAINING_SEED_LIMIT
    assert {e for _, _, e in table} == set(training.ENV_IDS)
    test = training.split_scenarios(680, 0, 0.2)
    assert test.sum() == 136
    assert np.array_equal(test, training.split_scenarios(680, 0, 0.2))
    assert not np.array_equal(test, training.split_scenarios(680, 1, 0.2))
    with pytest.raises(ValueError, match="reserved for evaluation"):
        training.scenario_table(100, 9950)


def test_generated_rows_never_share_a_seed_across_splits():
    df, episodes = training.generate_dataset(scenarios=2, seed=5, stride=4, max_states=2, test_fraction=0.5,
                                                workers=1, progress=False)
    train, test = set(df.seed[df.split == "train"]), set(df.seed[df.split == "test"])
    assert train and test and not train & test and train | test == {5, 6}
    assert len(episodes) == 2 and (df.N == 80).all() and (df.c == 8).all() and (df.m == 10).all()
    s, ok = training.candidate_table(df, ClassLayout())
    assert np.array_equal(df.label.to_numpy(), optimal_labels(s, ok, ClassLayout()))


def test_evaluate_selector_metrics_on_synthetic_rows():
    rows = []
    for kind in ("class0", "class3", "none"):
        s = np.full(80, 1.0)
        ok = np.zeros(80, bool)
        if kind == "class0":
            ok[:] = True
        elif kind == "class3":
            ok[30:40] = True
        row = {f"f{k}": 0.0 for k in range(N_FEATURES)} | {f"ctx{k}": 0.0 for k in range(3)}
        row |= {f"s{j}": s[j] for j in range(80)} | {f"ok{j}": ok[j] for j in range(80)}
        row |= {"best": 0 if kind == "class0" else (30 if kind == "class3" else -1), "n": 6}
        rows.append(row)
    metrics = training.evaluate_selector(fixed_selector(0), pd.DataFrame(rows))
    assert metrics["top1"] == pytest.approx(1 / 3)  # only the class-0 row
    assert metrics["equivalence_class"] == pytest.approx(2 / 3)  # class 3 is missed without widening
    assert metrics["equivalence_widened"] == pytest.approx(1.0)  # ... and found at level 2 (all N)
    assert metrics["same_class_widened"] == pytest.approx(1.0)
    assert metrics["widened_rows"] == pytest.approx(2 / 3)  # the class-3 row and the none row widen
    assert metrics["mean_searched"] == pytest.approx((10 + 80 + 80) / 3)
    # trivial baselines: labels 0, 3, none once each; only the class-3 row is non-trivial (every class
    # of the class-0 row holds the optimum, a none row is trivial)
    assert metrics["nontrivial_rows"] == pytest.approx(1 / 3) and metrics["nontrivial_top1"] == 0.0
    assert metrics["majority_label"] == 0 and metrics["majority_top1"] == pytest.approx(1 / 3)
    assert metrics["lane_keeping_top1"] == pytest.approx(1 / 3) and metrics["lane_keeping_nontrivial_top1"] == 0.0
    assert metrics["balanced_top1"] == pytest.approx(1 / 3)
    with_majority = training.evaluate_selector(fixed_selector(0), pd.DataFrame(rows), majority=3)
    assert with_majority["majority_top1"] == pytest.approx(1 / 3) and with_majority["majority_nontrivial_top1"] == 1.0


def test_balanced_accuracy_matches_sklearn():
    from sklearn.metrics import balanced_accuracy_score

    rng = np.random.default_rng(3)
    y, pred = rng.integers(0, 5, 300), rng.integers(0, 5, 300)
    y[:100] = 2  # unbalanced
    assert training.balanced_accuracy(y, pred) == pytest.approx(balanced_accuracy_score(y, pred))


# ------------------------------------------------------------------------------ model


def test_numpy_svm_matches_sklearn_pipeline():
    from sklearn.pipeline import Pipeline
    from sklearn.preprocessing import StandardScaler
    from sklearn.svm import SVC

    rng = np.random.default_rng(0)
    x = rng.normal(size=(240, 6))
    y = (x[:, 0] > 0).astype(int) + 2 * (x[:, 1] > 0.4) + 5 * (x[:, 2] > 1.0)
    pipe = Pipeline([("scaler", StandardScaler()), ("svc", SVC(kernel="rbf", C=10.0, gamma=0.3))]).fit(x, y)
    model = RbfSvm.from_sklearn(pipe)
    xt = rng.normal(size=(300, 6)) * 1.5
    assert np.array_equal(model.predict(xt), pipe.predict(xt))
    assert np.allclose(model.scores(xt), pipe.decision_function(xt), atol=1e-9)
    ranking = model.ranking(xt)
    assert np.array_equal(ranking[:, 0], pipe.predict(xt)) and (np.sort(ranking, axis=1) == model.classes).all()
    again = RbfSvm.from_arrays(model.to_arrays())
    assert np.array_equal(again.predict(xt), model.predict(xt))


def test_model_round_trip_and_metadata_mismatch_raises(tmp_path):
    path = tmp_path / "sel.npz"
    fixed_selector(2).save(path, _metadata())
    meta = json.loads(path.with_suffix(".json").read_text())
    assert (meta["N"], meta["c"], meta["m"], meta["P"], meta["Q"]) == (80, 8, 10, 8, 10)
    ok = SvmPrimitiveSelector.load(path, primitives=PrimitiveConfig(), observed_vehicles=6, max_distance=150.0)
    assert ok.model.predict(np.zeros((1, N_FEATURES)))[0] == 2
    with pytest.raises(ValueError, match="P: model 8 != planner 4"):
        SvmPrimitiveSelector.load(path, primitives=PrimitiveConfig(P=4, Q=5))
    with pytest.raises(ValueError, match="lane_change_length_range"):
        SvmPrimitiveSelector.load(path, primitives=PrimitiveConfig(lane_change_length_range=(30.0, 70.0)))
    with pytest.raises(ValueError, match="observed vehicles"):
        SvmPrimitiveSelector.load(path, observed_vehicles=5)
    with pytest.raises(ValueError, match="max_distance"):
        SvmPrimitiveSelector.load(path, max_distance=100.0)
    with pytest.raises(ValueError, match="does not match the planner"):
        config = PlannerConfig(primitives=PrimitiveConfig(P=6, Q=10))
        PaperPlanner(gym.make("overtake-v0"), config=config, model_path=path)
    with pytest.raises(FileNotFoundError):
        SvmPrimitiveSelector.load(tmp_path / "missing.npz")
    with pytest.raises(ValueError, match=".npz"):
        fixed_selector(2).save(tmp_path / "sel.joblib", _metadata())


class _Exploit:
    """Pickling this runs ``touch <marker>`` when the pickle is loaded."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        import os

        return os.system, (f"touch {self.marker}",)


@pytest.mark.parametrize("container", ["pickle", "joblib", "object-npz"])
def test_a_pickled_model_file_is_refused_without_running_it(tmp_path, container):
    """A model file is read with numpy.load(allow_pickle=False): a crafted pickle (plain, joblib, or an
    object array inside an .npz) given as model_path raises a clear ValueError and never executes."""
    import pickle

    import joblib

    marker = tmp_path / "executed"
    path = tmp_path / "evil.npz"
    payload = {"format": "rbf-svm-ovo-arrays/1", "mean": _Exploit(marker)}
    if container == "pickle":
        path.write_bytes(pickle.dumps(payload))
    elif container == "joblib":
        joblib.dump(payload, path)
    else:
        np.savez(path, mean=np.array([_Exploit(marker)], dtype=object))
    path.with_suffix(".json").write_text(json.dumps(_metadata(P=8, Q=10, m=10, N=80, c=8, feature_set="paper")))
    with pytest.raises(ValueError, match="pickled models .* are refused"):
        load_model_arrays(path)
    with pytest.raises(ValueError, match="pickled models .* are refused"):
        PaperPlanner(gym.make("overtake-v0"), model_path=path)
    assert not marker.exists()


@pytest.mark.skipif(not DEFAULT_MODEL_PATH.is_file(), reason="shipped model not trained yet")
def test_shipped_npz_model_predicts_as_the_joblib_model_it_was_converted_from():
    """tests/data/svm_selector_reference.npz holds the decision values, rankings and predictions of the
    former pickled model (svm_selector.joblib) on 200 inputs (150 seen by the planner, 50 random): the
    .npz converted from it has the same numbers, so the same predictions. A model trained since is
    written as .npz directly (its sklearn equivalence: the test of the arrays against the pipeline's
    decision_function above), so the check applies to the converted model only."""
    from pathlib import Path

    selector = SvmPrimitiveSelector.load()
    if "converted" not in selector.metadata:
        pytest.skip("the shipped model was trained as .npz, not converted from the joblib reference")
    ref = np.load(Path(__file__).parent / "data" / "svm_selector_reference.npz", allow_pickle=False)
    model = selector.model
    np.testing.assert_array_equal(model.pairwise_decision(ref["inputs"]), ref["decision"])
    np.testing.assert_array_equal(model.ranking(ref["inputs"]), ref["ranking"])
    np.testing.assert_array_equal(model.predict(ref["inputs"]), ref["predict"])


@pytest.mark.skipif(not DEFAULT_MODEL_PATH.is_file(), reason="shipped model not trained yet")
def test_shipped_model_matches_the_default_planner():
    planner = PaperPlanner(gym.make("overtake-v0"))
    meta = planner.selector.metadata
    assert (meta["P"], meta["Q"], meta["n"]) == (8, 10, 6) and DEFAULT_MODEL_PATH.stat().st_size < 5e6
    assert planner.selector.model.n_features == feature_count(meta["feature_set"], 6)
    assert meta["test_scores"]["top1"] > 0.5 and meta["train_rows"] > 0


# ------------------------------------------------------------------------------ widening


def test_tiers_widen_class_then_neighbours_then_all():
    layout = ClassLayout()
    tiers = layout.tiers(3)
    assert [t.tolist() for t in tiers[:2]] == [list(range(31, 41)), list(range(21, 51))]
    assert tiers[2].tolist() == list(range(1, 81))
    assert [t.tolist() for t in layout.tiers(0)[:2]] == [list(range(1, 11)), list(range(1, 21))]
    assert len(ClassLayout(P=2, Q=10, m=10).tiers(0)) == 2  # neighbours already are all N
    sel = fixed_selector(layout.none_label, other=5)
    none_tiers = sel.tiers_for(np.array([8, 5, 0]))  # 'none': the runner-up class, its neighbours, then all
    assert [t.tolist() for t in none_tiers] == [list(range(51, 61)), list(range(41, 71)), list(range(1, 81))]


def _block_lateral(monkeypatch, blocked: set[int], sizes: list | None = None) -> None:
    """Make every candidate whose lateral index is in ``blocked`` inadmissible (s_res = NaN) in the real
    VO; ``sizes`` collects the number of overtaking candidates screened per call."""
    original = search.candidate_scales

    def scales(family, *args, **kwargs):
        if sizes is not None:
            sizes.append(len(family) - 1)
        s = original(family, *args, **kwargs)
        return np.where(np.isin(family.lateral_index, list(blocked)), np.nan, s)

    monkeypatch.setattr(search, "candidate_scales", scales)


def test_widening_order_and_counter_on_the_real_planner(monkeypatch):
    sizes = []
    _block_lateral(monkeypatch, {2, 3, 4}, sizes)
    env = gym.make("overtake-v0")
    selector = fixed_selector(3)
    planner = PaperPlanner(env, selector=selector)
    obs, _ = env.reset(seed=0, options={"scenario": CLEAR})
    planner.predict(obs)
    assert list(dict.fromkeys(sizes)) == [10, 30, 80]  # class 3 -> classes 2..4 -> all N
    assert planner.widenings == 2 and planner.last_info["widenings"] == 2 and planner.last_info["selector_level"] == 2
    chosen = planner.plan.candidate
    assert planner.broker.state.name.endswith("OVERTAKE") or chosen == 0
    ev = planner.evaluate_candidates(obs)  # side-effect free: the counter is untouched
    assert ev.feasible and (ev.best_overtake - 1) // 10 not in {2, 3, 4} and planner.widenings == 2


def test_no_widening_when_the_front_vehicle_is_not_slower(monkeypatch):
    _block_lateral(monkeypatch, set(range(8)))
    env = gym.make("overtake-v0")
    planner = PaperPlanner(env, selector=fixed_selector(3))
    fast_front = {"ego": {"lane": 1, "x": 60.0, "speed": 14.0}, "vehicles": [{"lane": 1, "x": 95.0, "speed": 15.0}]}
    obs, _ = env.reset(seed=0, options={"scenario": fast_front})
    planner.predict(obs)
    assert planner.widenings == 0


def _episode(env, planner, scenario):
    obs, info = env.reset(seed=0, options={"scenario": scenario})
    planner.reset()
    while True:
        action, _ = planner.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return info


def test_a_wrong_class_still_yields_a_safe_successful_plan(monkeypatch):
    _block_lateral(monkeypatch, {2, 3, 4})  # the predicted class and its neighbours are never admissible
    env = gym.make("overtake-v0")
    planner = PaperPlanner(env, selector=fixed_selector(3))
    info = _episode(env, planner, CLEAR)
    assert info["is_success"] and not info["crashed"] and planner.widenings >= 2


def test_a_wrong_none_prediction_widens_to_all_n_and_finds_the_pass(monkeypatch):
    _block_lateral(monkeypatch, {4, 5, 6})  # the runner-up class of a 'none' prediction and its neighbours are blocked
    env = gym.make("overtake-v0")
    planner = PaperPlanner(env, selector=fixed_selector(ClassLayout().none_label, other=5))
    info = _episode(env, planner, CLEAR)
    assert info["is_success"] and not info["crashed"] and planner.widenings >= 2


def test_a_wrong_none_prediction_with_nothing_admissible_stays_safe(monkeypatch):
    _block_lateral(monkeypatch, set(range(8)))  # no overtaking candidate is ever admissible
    env = gym.make("overtake-v0", config={"duration": 8.0})
    planner = PaperPlanner(env, selector=fixed_selector(ClassLayout().none_label, other=5))
    info = _episode(env, planner, CLEAR)
    assert not info["crashed"] and not info["is_success"] and planner.widenings > 0
    assert planner.last_info["selector_level"] == 2  # widened to all N before giving up
    assert info["front_distance"] > 1.0


def test_a_wrong_none_prediction_finds_a_pass_in_the_neighbouring_classes(monkeypatch):
    _block_lateral(monkeypatch, {5})  # the runner-up class is blocked, its neighbours are not
    env = gym.make("overtake-v0")
    planner = PaperPlanner(env, selector=fixed_selector(ClassLayout().none_label, other=5))
    info = _episode(env, planner, CLEAR)
    assert info["is_success"] and not info["crashed"] and planner.widenings > 0


def test_paper_planner_loads_the_shipped_selector_by_default():
    from planners import PaperPlanner

    env = gym.make("overtake-v0")
    planner = PaperPlanner(env)
    assert isinstance(planner.selector, SvmPrimitiveSelector)
    obs, _ = env.reset(seed=10_003)
    planner.predict(obs)
    assert 1 < len(planner.plan.searched) < 81 and "selector_label" in planner.last_info
    assert PaperPlanner(env, selector=None).selector is None
    with pytest.raises(ValueError, match="selector=None"):
        PaperPlanner(env, config=PlannerConfig(primitives=PrimitiveConfig(P=4, Q=5)))
    with pytest.raises(ValueError, match="not match"):
        PaperPlanner(
            env, config=PlannerConfig(primitives=PrimitiveConfig(P=4, Q=5)), selector=SvmPrimitiveSelector.load()
        )
    with pytest.raises(TypeError, match="callable"):
        PaperPlanner(env, selector=3)
    with pytest.raises(ValueError, match="'svm'"):
        PaperPlanner(env, selector="knn")


def test_lanes_a0_features_carry_the_planners_last_acceleration():
    """'lanes+a0' = the lane-sorted features plus the ego's last commanded acceleration (eq. 13's
    a0), which the planner hands to the selector with every call (search_tiers)."""
    from planners.selector import N_LANE_FEATURES, lane_features, selector_features

    env = gym.make("overtake-v0")
    obs, _ = env.reset(seed=3)
    planner = HeuristicPerturbationPlanner(env)
    paper = planner.layout.paper_features(obs)[None]
    ctx = np.array([[0.3, -4.0, 0.01]])
    x = selector_features(paper, ctx, "lanes+a0", acceleration=-1.25)
    assert x.shape == (1, N_LANE_FEATURES + 1) and feature_count("lanes+a0", 6) == N_LANE_FEATURES + 1
    np.testing.assert_array_equal(x[:, :-1], lane_features(paper, ctx))
    assert x[0, -1] == -1.25
    with pytest.raises(ValueError, match="acceleration"):
        selector_features(paper, ctx, "lanes+a0")

    seen = []
    selector = SvmPrimitiveSelector(constant_model(3, 8, N_LANE_FEATURES + 1), ClassLayout(), "lanes+a0")
    original = selector.classify

    def spy(inputs):
        seen.append(float(inputs[0, -1]))
        return original(inputs)

    selector.classify = spy
    planner = PaperPlanner(env, selector=selector)
    planner.last_action = np.array([1.5, 0.0])
    planner.predict(obs)
    assert seen and set(seen) == {1.5}
