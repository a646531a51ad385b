"""Tests of the selector report's baselines section (``svm-train --evaluate-only``, issue 18): a saved
model evaluated without refitting, beside the majority-class and always-lane-keeping predictors."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from sklearn.metrics import balanced_accuracy_score
from sklearn.pipeline import Pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC

from planners import selector_training as training
from planners.primitives import PrimitiveConfig
from planners.selector import ClassLayout, RbfSvm, SvmPrimitiveSelector

LAYOUT = ClassLayout()  # m = 10: class k holds overtaking candidates 10k .. 10k + 9; label 8 = none
N_FEATURES = 25  # 4 n + 1 paper features, n = 6
EXISTING = "# Training report\n\nThe grid table.\n\n| a | b |\n|---|---|\n| 1 | 2 |\n"


def _row(label: int, seed: int, split: str, rng: np.random.Generator) -> dict:
    """One data-set row whose exhaustive label is ``label``: class 0 rows have every candidate feasible
    (trivial: every class holds the optimum), class 3 rows only class 3's (non-trivial), none rows none."""
    ok = np.zeros(LAYOUT.n_overtaking, bool)
    if label == 0:
        ok[:] = True
    elif label == 3:
        ok[30:40] = True
    best = {0: 0, 3: 30}.get(label, -1)
    feats = rng.normal(size=N_FEATURES)
    feats[:4] += 0.6 * label  # a noisy signal: the model is right on most rows, not all
    row = {f"f{k}": float(v) for k, v in enumerate(feats)} | {f"ctx{k}": 0.0 for k in range(3)}
    row |= {f"s{j}": 1.0 for j in range(LAYOUT.n_overtaking)} | {f"ok{j}": bool(v) for j, v in enumerate(ok)}
    return row | {"best": best, "n": 6, "seed": seed, "split": split, "env_id": "overtake-v0", "a0": 0.0}


def _labels(split: str, rows: int) -> np.ndarray:
    """Training rows mostly class 0, test rows mostly class 3 (so the majority must come from training)."""
    mix = [0, 0, 0, 3, 8] if split == "train" else [3, 3, 0, 8, 8]
    return np.array([mix[k % len(mix)] for k in range(rows)])


@pytest.fixture
def saved(tmp_path):
    """(data path, model path, test labels, sklearn test predictions, training labels) of a tiny data set."""
    rng = np.random.default_rng(7)
    y_train, y_test = _labels("train", 60), _labels("test", 40)
    rows = [_row(int(y), 100 + k // 3, "train", rng) for k, y in enumerate(y_train)]
    rows += [_row(int(y), 500 + k // 4, "test", rng) for k, y in enumerate(y_test)]
    df = pd.DataFrame(rows)
    data = tmp_path / "data.parquet"
    training.write_dataset(df, data)
    x = df[[f"f{k}" for k in range(N_FEATURES)]].to_numpy()
    train = (df["split"] == "train").to_numpy()
    pipe = Pipeline([("scaler", StandardScaler()), ("svc", SVC(kernel="rbf", C=3.0, gamma=0.05))])
    pipe.fit(x[train], y_train)
    cfg = PrimitiveConfig()
    meta = {"n": 6, "max_distance": 150.0, "lateral_span": cfg.lateral_span,
            "lane_change_length_range": list(cfg.lane_change_length_range), "data_hash": training.data_hash(df),
            "test_scores": {"top1": float(np.mean(pipe.predict(x[~train]) == y_test))}}
    model = tmp_path / "model.npz"
    SvmPrimitiveSelector(RbfSvm.from_sklearn(pipe), LAYOUT, "paper").save(model, meta)
    return data, model, y_test, pipe.predict(x[~train]), y_train


def test_baselines_equal_an_independent_computation(saved, tmp_path):
    data, model, y, pred, y_train = saved
    result = training.write_baselines_report(data, model, tmp_path / "report.md", "cmd")
    t = result["test"]
    majority = int(np.bincount(y_train).argmax())
    assert majority == 0 and int(np.bincount(y).argmax()) == 3  # the training split's, not the test's
    assert 0.5 < np.mean(pred == y) < 1.0  # the model is neither trivial nor perfect here
    nontrivial = y == 3
    assert t["rows"] == len(y) and t["nontrivial_rows"] == pytest.approx(np.mean(nontrivial))
    assert t["top1"] == pytest.approx(np.mean(pred == y))
    assert t["balanced_top1"] == pytest.approx(balanced_accuracy_score(y, pred))
    assert t["nontrivial_top1"] == pytest.approx(np.mean(pred[nontrivial] == 3))
    assert t["majority_label"] == majority
    for prefix, constant in (("majority_", majority), ("lane_keeping_", LAYOUT.none_label)):
        always = np.full(len(y), constant)
        assert t[f"{prefix}top1"] == pytest.approx(np.mean(y == constant))
        assert t[f"{prefix}balanced_top1"] == pytest.approx(balanced_accuracy_score(y, always))
        assert t[f"{prefix}nontrivial_top1"] == pytest.approx(np.mean(y[nontrivial] == constant))
    assert result["train"]["rows"] == len(y_train) and result["train"]["majority_label"] == majority
    assert result["recorded_test_top1"] == pytest.approx(t["top1"])


def test_evaluate_only_writes_the_section_once_and_keeps_the_report(saved, tmp_path):
    data, model, y, pred, _ = saved
    report = tmp_path / "report.md"
    report.write_text(EXISTING)
    argv = ["--data", str(data), "--model", str(model), "--report", str(report), "--evaluate-only"]
    assert training.main_train(argv) == 0
    first = report.read_text()
    assert first.startswith(EXISTING) and first.count(training.BASELINES_HEADING) == 1
    assert "--evaluate-only" in first and "equals the" in first  # the command and the consistency check
    model_row = next(line for line in first.splitlines() if line.startswith("| test") and "| model |" in line)
    assert f"| {np.mean(pred == y):.3f} | {balanced_accuracy_score(y, pred):.3f} |" in model_row
    assert f"test ({len(y)}, {int(np.sum(y == 3))} non-trivial)" in model_row
    assert training.main_train(argv) == 0
    assert report.read_text() == first  # idempotent


def test_replace_section_keeps_what_follows_the_section():
    text = EXISTING + "\n## Old baselines\n\nstale\n\n## Later\n\nkept\n"
    section = "## Old baselines\n\nfresh\n"
    out = training.replace_section(text, section)
    assert out == EXISTING + "\n## Old baselines\n\nfresh\n\n## Later\n\nkept\n"
    assert training.replace_section(out, section) == out
    assert training.replace_section(EXISTING, section) == EXISTING + "\n" + section


def test_a_model_trained_on_other_data_and_refit_options_are_refused(saved, tmp_path):
    data, model, *_ = saved
    df = training.read_dataset(data)
    df.loc[0, "f0"] += 1.0
    other = tmp_path / "other.parquet"
    training.write_dataset(df, other)
    with pytest.raises(ValueError, match="data hash"):
        training.evaluate_shipped(other, model)
    with pytest.raises(SystemExit):
        training.main_train(["--data", str(data), "--model", str(model), "--evaluate-only", "--ship", "paper:10"])
