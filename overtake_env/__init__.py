"""overtake-env: Gymnasium overtaking environments on highway-env (Duggal et al.'s scenario).

Importing this package registers the environments, so ``gym.make("overtake-v0")`` works, and
``gym.make("overtake_env:overtake-v0")`` imports and registers it in a fresh process. It also
adds itself to the modules that multiprocessing's forkserver preloads, so the workers of SB3's
``SubprocVecEnv`` (forkserver by default on Linux) know the bare ids too; with the ``spawn``
start method, or a forkserver started before this import, use the ``overtake_env:`` form.
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

from overtake_env.collisions import CollisionType, VehicleBox, at_fault_collision, classify_collision
from overtake_env.env import (
    OvertakeDenseEnv,
    OvertakeDenseReactiveEnv,
    OvertakeEnv,
    OvertakeReactiveEnv,
    OvertakeSlowdownEnv,
    OvertakeTwoWayEnv,
    present_traffic,
)
from overtake_env.features import DecodedObservation, FeatureLayout

__version__ = "0.1.0"

ENV_IDS = {
    "overtake-v0": "overtake_env.env:OvertakeEnv",
    "overtake-slowdown-v0": "overtake_env.env:OvertakeSlowdownEnv",
    "overtake-dense-v0": "overtake_env.env:OvertakeDenseEnv",
    "overtake-twoway-v0": "overtake_env.env:OvertakeTwoWayEnv",
    "overtake-reactive-v0": "overtake_env.env:OvertakeReactiveEnv",
    "overtake-dense-reactive-v0": "overtake_env.env:OvertakeDenseReactiveEnv",
}
"""Every registered id and its entry point."""


def register_envs() -> None:
    """Register every overtake id with Gymnasium (idempotent; also the plugin entry point)."""
    for env_id, entry_point in ENV_IDS.items():
        if env_id not in registry:
            register(id=env_id, entry_point=entry_point)


def _preload_in_forkserver() -> None:
    """Make forkserver children import this package (registering the ids) before they unpickle
    an env factory; the preload list is kept, this package appended (no effect once it runs)."""
    try:
        from multiprocessing import forkserver

        modules = list(getattr(forkserver._forkserver, "_preload_modules", ["__main__"]))
    except (ImportError, AttributeError):  # no forkserver on this platform
        return
    if __name__ not in modules:
        forkserver.set_forkserver_preload([*modules, __name__])


register_envs()
_preload_in_forkserver()

__all__ = [
    "ENV_IDS",
    "CollisionType",
    "DecodedObservation",
    "FeatureLayout",
    "OvertakeDenseEnv",
    "OvertakeDenseReactiveEnv",
    "OvertakeEnv",
    "OvertakeReactiveEnv",
    "OvertakeSlowdownEnv",
    "OvertakeTwoWayEnv",
    "VehicleBox",
    "at_fault_collision",
    "classify_collision",
    "present_traffic",
    "register_envs",
]
