"""SB3 agents on the overtaking envs: training smoke tests, the observation scaling, seed hygiene,
learning-curve reading, and the shipped checkpoints under results/models."""

from __future__ import annotations

import base64
import json
import math
import pickletools
import re
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces

import overtake_env  # noqa: F401  (registers the ids)
from benchmarks import features_extractor, learning_curves, train
from benchmarks.policies import RL_ALGORITHMS, find_checkpoints, load_rl_policy, load_sb3_model, train_command

MODELS_DIR = Path(__file__).resolve().parents[1] / "results" / "models"
CHECKPOINT_RE = re.compile(r"(?P<algo>ppo|sac|dqn)-(?P<env_id>.+)-seed(?P<seed>\d+)\.zip")
CHECKPOINTS = sorted(p for p in MODELS_DIR.glob("*.zip") if CHECKPOINT_RE.fullmatch(p.name))  # [] without the folder
NO_CHECKPOINT_REASON = (f"no SB3 checkpoint <algo>-<env_id>-seed<k>.zip under {MODELS_DIR} yet; "
                        f"train one with `{train_command('ppo', 'overtake-v0')}`")


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


# --------------------------------------------------------------------------- observation scaling

def test_bounds_scaled_extractor_maps_bounds_onto_unit_box():
    env = gym.make("overtake-v0")
    space = env.observation_space
    ext = features_extractor.BoundsScaledExtractor(space)
    low, high = space.low.astype(np.float64), space.high.astype(np.float64)
    rng = np.random.default_rng(0)
    x = rng.uniform(low, high, size=(64, space.shape[0]))
    batch = torch.as_tensor(np.vstack([low, high, (low + high) / 2, x]), dtype=torch.float32)
    out = ext(batch).numpy().astype(np.float64)
    np.testing.assert_allclose(out[0], -1.0, atol=1e-6)
    np.testing.assert_allclose(out[1], 1.0, atol=1e-6)
    np.testing.assert_allclose(out[2], 0.0, atol=1e-6)
    # Independent formula: the affine map (x - low) / (high - low) * 2 - 1.
    np.testing.assert_allclose(out[3:], (x - low) / (high - low) * 2 - 1, atol=1e-5)
    assert not list(ext.parameters()), "the scaling must not be trainable"
    assert {"center", "half_range"} <= set(ext.state_dict()), "bounds must be saved with the model"
    env.close()


def test_bounds_scaled_extractor_rejects_unbounded_or_non_box_spaces():
    with pytest.raises(ValueError, match="finite bounds"):
        features_extractor.BoundsScaledExtractor(spaces.Box(-np.inf, np.inf, shape=(3,), dtype=np.float32))
    with pytest.raises(TypeError, match="1-D Box"):
        features_extractor.BoundsScaledExtractor(spaces.Discrete(3))


def _pickled_extractor_path(zip_path: Path) -> tuple[str, str]:
    """(module, class name) that an SB3 checkpoint's pickled policy_kwargs import the extractor from."""
    with zipfile.ZipFile(zip_path) as z:
        serialized = json.loads(z.read("data"))["policy_kwargs"][":serialized:"]
    strings: list[str] = []
    for op, arg, _ in pickletools.genops(base64.b64decode(serialized)):
        if isinstance(arg, str):
            strings.append(arg)
        if op.name == "STACK_GLOBAL" and strings[-1] == "BoundsScaledExtractor":
            return strings[-2], strings[-1]
    raise AssertionError(f"{zip_path.name}: no BoundsScaledExtractor global in the pickled policy_kwargs")


def _extractor_classes(model) -> set[type]:
    """Classes of the feature extractors inside an SB3 model's policy."""
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

    return {type(m) for m in model.policy.modules() if isinstance(m, BaseFeaturesExtractor)}


def test_extractor_has_one_class_at_the_stable_and_the_old_import_path():
    assert train.BoundsScaledExtractor is features_extractor.BoundsScaledExtractor
    assert features_extractor.BoundsScaledExtractor.__module__ == "benchmarks.features_extractor"


def test_new_checkpoints_pickle_the_stable_extractor_path(tmp_path):
    env = gym.make("overtake-v0", config=train.env_config_for("ppo"))
    train.build_model("ppo", env, seed=0).save(str(tmp_path / "m.zip"))
    env.close()
    assert _pickled_extractor_path(tmp_path / "m.zip") == ("benchmarks.features_extractor", "BoundsScaledExtractor")


@pytest.mark.skipif(not CHECKPOINTS, reason=NO_CHECKPOINT_REASON)
def test_shipped_checkpoints_pickle_a_path_that_gives_the_stable_extractor():
    """The shipped checkpoints were saved before the extractor moved: they name ``benchmarks.train``,
    which must keep re-exporting the class (each one's loaded class is checked further down)."""
    paths = {_pickled_extractor_path(p) for p in CHECKPOINTS}
    assert paths <= {("benchmarks.train", "BoundsScaledExtractor"),
                     ("benchmarks.features_extractor", "BoundsScaledExtractor")}
    assert ("benchmarks.train", "BoundsScaledExtractor") in paths, "no shipped checkpoint needs the re-export any more"


# --------------------------------------------------------------------------- seeds and configs

def test_training_seeds_are_disjoint_from_evaluation_seeds():
    from benchmarks.runner import EVAL_SEED_BASE, TRAINING_SEED_LIMIT

    assert train.EVAL_SEED_BASE == EVAL_SEED_BASE and train.TRAINING_SEED_LIMIT == TRAINING_SEED_LIMIT
    all_seeds = [s for k in range(TRAINING_SEED_LIMIT // train.SEED_STRIDE) for s in train.training_seeds(k, 4)]
    assert max(all_seeds) < TRAINING_SEED_LIMIT
    assert len(set(all_seeds)) == len(all_seeds), "two run seeds share a training env seed"
    assert train.training_seeds(2, 3) == [200, 201, 202]
    with pytest.raises(ValueError, match="seed"):
        train.training_seeds(TRAINING_SEED_LIMIT // train.SEED_STRIDE, 1)
    with pytest.raises(ValueError, match="n_envs"):
        train.training_seeds(0, 0)
    with pytest.raises(ValueError, match="evaluation seeds"):
        train.evaluate(None, "overtake-v0", {}, episodes=1, seed_base=0)


def test_train_command_matches_train_cli_and_shipped_budgets():
    """The suggested training command reproduces each shipped checkpoint's budget (PPO: 300k steps,
    rounded up by SB3 to whole 2048-step rollouts)."""
    assert "--steps 300000" in train_command("ppo", "overtake-v0")
    for path in CHECKPOINTS:
        m = CHECKPOINT_RE.fullmatch(path.name)
        meta = json.loads(path.with_suffix(".json").read_text())
        command = train_command(m["algo"], m["env_id"], int(m["seed"])).split()
        steps = int(command[command.index("--steps") + 1])
        assert steps <= meta["steps"] < steps + 2048, \
            f"{path.name}: trained {meta['steps']} steps, command says {steps}"
    with pytest.raises(ValueError, match="train_seed"):
        train_command("ppo", "overtake-v0", -1)


@pytest.mark.skipif(not CHECKPOINTS, reason=NO_CHECKPOINT_REASON)
def test_shipped_checkpoints_were_trained_with_the_current_hyperparameters():
    """train_command reproduces a checkpoint only if train.HYPERPARAMETERS still holds its recipe."""
    for path in CHECKPOINTS:
        algo = CHECKPOINT_RE.fullmatch(path.name)["algo"]
        meta = json.loads(path.with_suffix(".json").read_text())
        assert meta["hyperparameters"] == json.loads(json.dumps(train.HYPERPARAMETERS[algo])), path.name


def test_learning_rate_schedule_numbers_linear_decay_and_floor():
    assert train.learning_rate_schedule(3e-4) == 3e-4
    schedule = train.learning_rate_schedule("lin_2e-4")  # SB3 passes progress_remaining: 1 -> 0
    assert [schedule(p) for p in (1.0, 0.75, 0.5, 0.0)] == pytest.approx([2e-4, 1.5e-4, 1e-4, 0.0])
    floor = train.learning_rate_schedule("lin_2e-4_2e-5_0.5")  # 2e-4 -> 2e-5 over the first half, then 2e-5
    assert [floor(p) for p in (1.0, 0.75, 0.5, 0.25, 0.0)] == pytest.approx([2e-4, 1.1e-4, 2e-5, 2e-5, 2e-5])
    for bad in ("lin_", "lin_abc", "lin_-1e-4", "lin_2e-4_2e-5", "lin_2e-4_3e-4_0.5", "lin_2e-4_2e-5_0",
                "lin_2e-4_2e-5_1.5", "lin_2e-4_-1e-5_0.5", 0.0, -1e-3):
        with pytest.raises(ValueError, match="learning_rate"):
            train.learning_rate_schedule(bad)
    for bad in ("2e-4", None, True):
        with pytest.raises(TypeError, match="learning_rate"):
            train.learning_rate_schedule(bad)


def test_linear_learning_rate_reaches_the_optimizer():
    env = gym.make("overtake-v0", config=train.env_config_for("dqn"))
    hp = {**train.HYPERPARAMETERS["dqn"], "learning_rate": "lin_1e-3", "learning_starts": 10, "batch_size": 8,
          "train_freq": 1}
    from stable_baselines3.common.callbacks import BaseCallback

    class RecordLearningRate(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.lrs: list[float] = []

        def _on_step(self) -> bool:
            self.lrs.append(self.model.policy.optimizer.param_groups[0]["lr"])
            return True

    model = train.build_model("dqn", env, seed=0, hyperparameters=hp)
    recorder = RecordLearningRate()
    model.learn(100, callback=recorder)
    lrs = np.array(recorder.lrs)
    trained = lrs[lrs != 1e-3]  # the optimizer keeps its initial lr until the first gradient step
    assert len(trained) > 50 and np.all(np.diff(trained) < 0), "the lr must fall at every gradient step"
    # The callback at env step n (1-based) sees the lr of the gradient step after env step n - 1,
    # set at progress_remaining 1 - (n - 1)/100.
    steps = np.arange(1, 101)[lrs != 1e-3]
    np.testing.assert_allclose(trained, 1e-3 * (1 - (steps - 1) / 100), rtol=1e-9, atol=1e-12)
    env.close()


def test_env_config_matches_the_harness_registry():
    for algo, (_, action) in RL_ALGORITHMS.items():
        assert train.env_config_for(algo) == action
    with pytest.raises(ValueError, match="unknown RL algorithm 'a2c'"):
        train.env_config_for("a2c")
    assert train.run_name("ppo", "overtake-v0", 3) == "ppo-overtake-v0-seed3"


# --------------------------------------------------------------------------- training smoke tests

def test_ppo_smoke_train_save_reload_predict(tmp_path):
    """End to end, a few thousand steps: train() -> checkpoint + metadata + Monitor logs -> the harness
    loader predicts."""
    meta = train.train("ppo", "overtake-v0", steps=4096, seed=0, n_envs=2, out=tmp_path, eval_episodes=2,
                       vec="dummy", print_every=10**9)
    zip_path = tmp_path / "ppo-overtake-v0-seed0.zip"
    assert zip_path.is_file() and zip_path.stat().st_size < 5e6
    saved = json.loads((tmp_path / "ppo-overtake-v0-seed0.json").read_text())
    assert saved["env_config"] == {"action": {"type": "continuous", "normalized": True}}
    assert saved["algo"] == "ppo" and saved["env_id"] == "overtake-v0" and saved["seed"] == 0
    assert saved["steps"] >= 4096 and saved["wall_time_s"] > 0
    assert set(saved["versions"]) >= {"stable-baselines3", "torch", "gymnasium", "highway-env", "overtake-env"}
    ev = saved["eval"]
    assert ev["episodes"] == 2 and ev["seeds"] == [10_000, 10_001]
    rates = ev["success_rate"] + ev["collision_rate"] + ev["offroad_rate"] + ev["timeout_rate"]
    assert rates == pytest.approx(1.0)
    assert meta["eval"]["success_rate"] == ev["success_rate"] and meta["eval"]["mean_return"] == ev["mean_return"]
    monitors = sorted((tmp_path / "logs" / "ppo-overtake-v0-seed0").glob("*.monitor.csv"))
    assert len(monitors) == 2
    run = learning_curves.load_run(monitors[0].parent)
    assert run.steps[-1] <= saved["steps"] and len(run.reward) > 0

    from stable_baselines3 import PPO

    env = gym.make("overtake-v0", config=saved["env_config"])
    obs, _ = env.reset(seed=10_000)
    original, _ = PPO.load(str(zip_path), device="cpu").predict(obs, deterministic=True)
    policy = load_rl_policy("ppo", "overtake-v0", saved["env_config"], directory=tmp_path)
    action, _ = policy.predict(obs, deterministic=True)
    assert env.action_space.contains(np.asarray(action, dtype=np.float32))
    np.testing.assert_array_equal(action, original)
    env.step(action)
    env.close()


@pytest.mark.parametrize("algo", ["sac", "dqn"])
def test_off_policy_smoke_train_save_reload_predict(algo, tmp_path):
    """A few hundred steps with a tiny warm-up: learn, save, reload, same deterministic action."""
    cfg = train.env_config_for(algo)
    env = gym.make("overtake-v0", config=cfg)
    hp = {**train.HYPERPARAMETERS[algo], "learning_starts": 100, "batch_size": 32}
    if algo == "dqn":
        hp["target_update_interval"] = 100
    model = train.build_model(algo, env, seed=0, hyperparameters=hp)
    model.learn(200)
    model.save(str(tmp_path / "m.zip"))
    loaded = load_sb3_model(algo, tmp_path / "m.zip")
    for i in range(3):
        obs, _ = env.reset(seed=10_000 + i)
        a, _ = loaded.predict(obs, deterministic=True)
        b, _ = model.predict(obs, deterministic=True)
        np.testing.assert_array_equal(a, b)
        assert env.action_space.contains(a if algo == "sac" else int(a))
    env.close()


# --------------------------------------------------------------------------- learning curves

def _write_monitor(path: Path, rows: list[tuple[float, int, float, bool]]) -> None:
    lines = ['#{"t_start": 0.0, "env_id": "overtake_env:overtake-v0"}', "r,l,t,is_success,crashed,offroad"]
    lines += [f"{r},{length},{t},{s},False,False" for r, length, t, s in rows]
    path.write_text("\n".join(lines) + "\n")


def test_learning_curves_merge_workers_in_time_order_and_plot(tmp_path):
    run = tmp_path / "ppo-overtake-v0-seed0"
    run.mkdir()
    _write_monitor(run / "0.monitor.csv", [(1.0, 10, 1.0, True), (2.0, 20, 3.0, False)])
    _write_monitor(run / "1.monitor.csv", [(3.0, 30, 2.0, True)])
    curve = learning_curves.load_run(run)
    np.testing.assert_array_equal(curve.steps, [10, 40, 60])  # episodes ordered by end time t
    np.testing.assert_array_equal(curve.reward, [1.0, 3.0, 2.0])
    np.testing.assert_array_equal(curve.success, [1.0, 1.0, 0.0])
    started = tmp_path / "sac-overtake-v0-seed1"  # a run in progress: no finished episode yet
    started.mkdir()
    _write_monitor(started / "0.monitor.csv", [])
    runs = learning_curves.load_runs(tmp_path)
    assert [(r.algo, r.seed) for r in runs] == [("ppo", 0)]
    out = learning_curves.plot_learning_curves(runs, tmp_path / "lc.png", window=2)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="seed<k>"):
        learning_curves.load_run(tmp_path)


def test_rolling_mean_matches_brute_force():
    v = np.random.default_rng(1).normal(size=57)
    for w in (1, 5, 100):
        expected = [v[max(0, i + 1 - w): i + 1].mean() for i in range(len(v))]
        np.testing.assert_allclose(learning_curves.rolling_mean(v, w), expected, rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match="window"):
        learning_curves.rolling_mean(v, 0)


# --------------------------------------------------------------------------- shipped checkpoints

@pytest.mark.skipif(not CHECKPOINTS, reason=NO_CHECKPOINT_REASON)
@pytest.mark.parametrize("path", CHECKPOINTS, ids=[p.stem for p in CHECKPOINTS])
def test_checkpoint_loads_and_predicts_valid_actions(path):
    """Every checkpoint loads with its metadata's env config and predicts valid actions on its env."""
    m = CHECKPOINT_RE.fullmatch(path.name)
    algo, env_id = m["algo"], m["env_id"]
    meta_path = path.with_suffix(".json")
    assert meta_path.is_file(), f"{path.name} has no metadata json next to it"
    meta = json.loads(meta_path.read_text())
    assert meta["algo"] == algo and meta["env_id"] == env_id and meta["seed"] == int(m["seed"])
    assert meta["env_config"] == RL_ALGORITHMS[algo][1], "the harness runs this algo with another action config"
    assert path.stat().st_size < 5e6, "checkpoints must stay small"
    assert find_checkpoints(algo, env_id, path.parent)[int(m["seed"])] == path
    policy = load_rl_policy(algo, env_id, meta["env_config"], directory=path.parent, train_seed=int(m["seed"]))
    assert policy.path == path
    assert _extractor_classes(policy.model) == {features_extractor.BoundsScaledExtractor}
    env = gym.make(env_id, config=meta["env_config"])
    assert policy.model.observation_space == env.observation_space
    assert policy.model.action_space == env.action_space
    for i in range(3):
        obs, _ = env.reset(seed=10_000 + i)
        for _ in range(5):
            action, _ = policy.predict(obs, deterministic=True)
            a = np.asarray(action)
            assert env.action_space.contains(a.astype(np.float32) if algo != "dqn" else int(a))
            obs, _, terminated, truncated, _ = env.step(a if algo != "dqn" else int(a))
            if terminated or truncated:
                break
    env.close()


def test_evaluation_table_reads_the_checkpoint_metadata(tmp_path):
    import json

    from benchmarks.learning_curves import evaluation_table

    meta = {"algo": "ppo", "env_id": "overtake-v0", "seed": 2, "steps": 1000, "wall_time_s": 90.0,
            "eval": {"success_rate": 0.5, "collision_rate": 0.25}}
    (tmp_path / "ppo-overtake-v0-seed2.json").write_text(json.dumps(meta))
    (tmp_path / "notes.json").write_text("{}")  # not a checkpoint's metadata: ignored
    table = evaluation_table(tmp_path)
    assert table.splitlines()[2] == "| ppo | overtake-v0 | 2 | 1000 | 1.5 | 0.50 | 0.25 |"
    assert len(table.splitlines()) == 3


def test_plateau_check_compares_the_last_stretch_with_the_one_before():
    steps = np.arange(1, 101) * 10  # 100 episodes of 10 steps, budget 1000 steps
    rising = (np.arange(100) >= 70).astype(float)  # successes from episode 70 on
    last, previous = learning_curves.plateau_change(steps, rising, 0.2)
    # last 20 %: steps in (800, 1000] = episodes 80..99, all successes; before: (600, 800] = 60..79, half.
    assert (last, previous) == (1.0, 0.5)
    assert learning_curves.plateau_change(steps, np.full(100, 0.3), 0.2) == pytest.approx((0.3, 0.3))
    nan_last, nan_prev = learning_curves.plateau_change(np.array([1000.0]), np.array([1.0]), 0.2)
    assert nan_last == 1.0 and math.isnan(nan_prev)  # no episode in the earlier stretch
    for bad in (0.0, 0.6):
        with pytest.raises(ValueError, match="fraction"):
            learning_curves.plateau_change(steps, rising, bad)
    with pytest.raises(ValueError, match="equal-length"):
        learning_curves.plateau_change(steps, rising[:-1])
    flat = learning_curves.RunCurve("ppo", "overtake-v0", 0, steps, np.zeros(100), np.full(100, 0.5))
    flat2 = learning_curves.RunCurve("ppo", "overtake-v0", 1, steps, np.zeros(100), np.full(100, 0.52))
    up = learning_curves.RunCurve("dqn", "overtake-v0", 0, steps, np.zeros(100), rising)
    down = learning_curves.RunCurve("sac", "overtake-v0", 0, steps, np.zeros(100), 1.0 - rising)
    # success stuck at 0 while the reward still climbs (1.0 before, 1.2 in the last stretch): not flat
    climbing = learning_curves.RunCurve("sac", "overtake-twoway-v0", 0, steps, rising * 0.4 + 0.8, np.zeros(100))
    table = learning_curves.plateau_table([up, flat, flat2, down, climbing]).splitlines()
    assert table[2] == ("| dqn | overtake-v0 | 0 | 1k | 1.00 | 0.50 | +0.50 | +0.00 | no (success rising) "
                        "| +0.50 | 0/1 |")
    assert table[3] == "| ppo | overtake-v0 | 0,1 | 1k | 0.51 | 0.51 | +0.00 | +0.00 | yes | +0.00 +0.00 | 2/2 |"
    assert table[4] == ("| sac | overtake-twoway-v0 | 0 | 1k | 0.00 | 0.00 | +0.00 | +0.20 | no (reward rising) "
                        "| +0.00 | 0/1 |")
    assert table[5] == ("| sac | overtake-v0 | 0 | 1k | 0.00 | 0.50 | -0.50 | +0.00 | no (success falling) "
                        "| -0.50 | 0/1 |")
