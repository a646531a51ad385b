"""Regression test: the four constant-traffic ids replay the episodes recorded before reactive
traffic was added (issue 21), bit for bit up to the last bits of another CPU's floating point.

The fixture ``tests/data/constant_episodes.npz`` was written by this module's ``record`` from the
code at bed18c6 (before any reactive-traffic change): ``python -m tests.test_env_regression``
rewrites it, which is only right when the constant ids are meant to change.

Integer and boolean fields (terminated, truncated, discrete observations) must be equal; float
fields equal to ``REPLAY_TOLERANCE`` relative (absolute below 1). NumPy dispatches its SIMD math
(sin, cos, exp, ...) by CPU at run time, and its AVX-512 and AVX2 kernels differ in the last bits:
the recording (made on an AVX-512 machine) replayed on an AVX2 one (NumPy's X86_V3 level, an AMD
EPYC, 2026-12-18) differs by at most 1.1e-15 in any field, where any change of the dynamics, a
step or an observation is many orders of magnitude above the tolerance.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import overtake_env  # noqa: F401  (registers the ids)

FIXTURE = Path(__file__).parent / "data" / "constant_episodes.npz"
CONSTANT_IDS = ("overtake-v0", "overtake-slowdown-v0", "overtake-dense-v0", "overtake-twoway-v0")
RUNS = (("continuous", 0), ("continuous", 1), ("continuous", 2), ("discrete_meta", 0))
"""(action type, seed) of each recorded run."""
STEPS = 200
REPLAY_TOLERANCE = 1e-12
"""Largest difference of a float field from the recording, relative to max(|recorded|, 1) (see above)."""


def _actions(action_type: str, seed: int) -> np.ndarray:
    """The fixed action sequence of a run: random accelerations, small random steering."""
    rng = np.random.default_rng(seed)
    if action_type == "discrete_meta":
        return rng.integers(0, 5, size=STEPS)
    return rng.uniform([-5.0, -0.08], [5.0, 0.08], size=(STEPS, 2)).astype(np.float32)


def run(env_id: str, action_type: str, seed: int) -> dict[str, np.ndarray]:
    """Play a run's actions from ``reset(seed=seed)``, resetting (unseeded) after each episode end."""
    env = gym.make(env_id, config={"action": {"type": action_type}})
    obs, info = env.reset(seed=seed)
    out: dict[str, list] = {"obs": [obs], "reward": [], "terminated": [], "truncated": []}
    out["ego_state"] = [info["ego_state"]]
    for action in _actions(action_type, seed):
        obs, reward, terminated, truncated, info = env.step(action)
        out["reward"].append(reward)
        out["terminated"].append(terminated)
        out["truncated"].append(truncated)
        out["ego_state"].append(info["ego_state"])
        if terminated or truncated:
            obs, info = env.reset()
        out["obs"].append(obs)
    env.close()
    return {key: np.asarray(value) for key, value in out.items()}


def _key(env_id: str, action_type: str, seed: int, field: str) -> str:
    return f"{env_id}/{action_type}/{seed}/{field}"


def record(path: Path = FIXTURE) -> None:
    """Write the fixture from the current code."""
    arrays = {}
    for env_id in CONSTANT_IDS:
        for action_type, seed in RUNS:
            for field, value in run(env_id, action_type, seed).items():
                arrays[_key(env_id, action_type, seed, field)] = value
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **arrays)


@pytest.mark.parametrize("env_id", CONSTANT_IDS)
@pytest.mark.parametrize(("action_type", "seed"), RUNS)
def test_constant_ids_replay_recorded_episodes(env_id, action_type, seed):
    recorded = np.load(FIXTURE)
    for field, value in run(env_id, action_type, seed).items():
        expected = recorded[_key(env_id, action_type, seed, field)]
        assert value.dtype == expected.dtype and value.shape == expected.shape, field
        message = f"{env_id} {action_type} seed {seed}: {field}"
        if np.issubdtype(value.dtype, np.floating):
            scale = np.maximum(np.abs(expected), 1.0)
            assert np.all(np.abs(value - expected) <= REPLAY_TOLERANCE * scale), (
                f"{message}: max scaled difference {np.max(np.abs(value - expected) / scale):.3g}")
        else:
            np.testing.assert_array_equal(value, expected, err_msg=message)


if __name__ == "__main__":
    record()
