"""The policy registry of the benchmark harness: name -> factory(env_id, env_config) -> policy.

Every policy has the SB3 shape ``predict(obs, state=None, episode_start=None,
deterministic=True) -> (action, state)``, may have ``reset()`` (the runner calls it at every
episode start) and may expose a ``last_info`` dict (the runner reads ``fallbacks`` from it).
Policies see only the observation; a factory may read the env's public *config* (lanes,
control period, action bounds) from an env it builds itself.

Each entry also records the action config it needs (merged into the env config by
:func:`policy_env_config`): ``dqn`` drives highway-env's DiscreteMetaAction, ``ppo``/``sac`` the
normalised [-1, 1] box, every other policy the default physical box.

Registered names: ``constant-speed``, ``idm-mobil``, ``frenet`` (:mod:`benchmarks.baselines`),
``heuristic``, ``paper``, ``paper-only`` (``planners.HeuristicPerturbationPlanner`` / ``planners.PaperPlanner``;
``paper-only`` is ``PaperPlanner(env, rules="paper")``, the paper's method without the situation rules,
imported lazily), ``ppo``, ``sac``, ``dqn`` (SB3 checkpoints, loaded lazily).

RL checkpoints: ``<models_dir>/<algo>-<env_id>-seed<k>.zip`` with ``models_dir`` =
``$OVERTAKE_MODELS_DIR`` or ``results/models`` of the repository; ``k`` is the training seed.
Every ``k`` present is a separate agent: :func:`policy_train_seeds` lists them and
``make_policy(name, env_id, train_seed=k)`` loads one (the lowest ``k`` when ``train_seed`` is
None); the leaderboard evaluates each and pools them into one row. Optional files next to it:
``<stem>.json`` (metadata; if it has ``"env_id"`` or ``"action"`` keys they must match what the
leaderboard runs) and ``<stem>.vecnormalize.pkl`` (SB3 ``VecNormalize`` statistics, applied to the
observation before ``model.predict``). :func:`train_command` names the command that trains a
missing checkpoint. The reactive ids run zero-shot on the checkpoints of the constant-traffic id of
the same layout while they have none of their own (:data:`ZERO_SHOT_SOURCES`, :func:`zero_shot_source`).
"""

from __future__ import annotations

import json
import os
import re
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.code_hash import distribution_versions, files_fingerprint, imported_files, third_party_distributions

ACTION_CONTINUOUS = {"action": {"type": "continuous", "normalized": False}}
"""The env's default physical box [acceleration m/s^2, steering rad]."""
ACTION_NORMALIZED = {"action": {"type": "continuous", "normalized": True}}
"""The same box scaled to [-1, 1]^2 (what SB3's continuous agents expect)."""
ACTION_DISCRETE_META = {"action": {"type": "discrete_meta"}}
"""highway-env's DiscreteMetaAction (LANE_LEFT, IDLE, LANE_RIGHT, FASTER, SLOWER)."""

REPO_ROOT = Path(__file__).resolve().parents[1]
TRAIN_STEPS = {"ppo": 300_000, "sac": 100_000, "dqn": 800_000}
"""Training budget per algorithm that the shipped checkpoints used (``steps`` in their metadata),
except where :data:`TRAIN_STEPS_PER_ENV` says otherwise. DQN at 500k had not flattened on any id
(overtake-v0 still climbing out of its dip, slowdown's reward falling, dense at 400k-600k with
earlier learning rates, twoway's seeds still moving -0.05 / +0.06 / +0.08)."""
TRAIN_STEPS_PER_ENV = {("sac", "overtake-dense-v0"): 200_000}
"""(algo, env id) pairs whose shipped checkpoints trained longer (SAC's reward on dense still rose
at 100k)."""
TRAIN_COMMAND = "python -m benchmarks.train --algo {algo} --env {env_id} --steps {steps} --seed {seed}"
"""How to produce a missing RL checkpoint (quoted in error messages; see :func:`train_command`)."""
MIN_TRAIN_SEEDS = 3
"""Training seeds an RL leaderboard row should pool (issue 5); the report flags rows with fewer."""
HARNESS_MODULES = ("overtake_env", "benchmarks.runner")
"""Modules every policy's rows depend on (the env, the runner and what it imports: metrics,
backends, file IO, this registry): their import closure is part of every :func:`policy_code_hash`."""

__all__ = [
    "ACTION_CONTINUOUS",
    "ACTION_DISCRETE_META",
    "ACTION_NORMALIZED",
    "MIN_TRAIN_SEEDS",
    "PolicySpec",
    "PolicyUnavailable",
    "SB3Policy",
    "ZERO_SHOT_SOURCES",
    "check_planner_config",
    "check_train_seed",
    "checkpoint_env_id",
    "distribution_versions",
    "files_fingerprint",
    "find_checkpoint",
    "find_checkpoints",
    "get_policy_spec",
    "imported_sources",
    "list_policies",
    "load_sb3_model",
    "make_policy",
    "models_dir",
    "policy_availability",
    "policy_code_hash",
    "policy_env_config",
    "policy_train_seeds",
    "register_policy",
    "takes_planner_config",
    "train_command",
    "train_steps",
    "zero_shot_source",
]


class PolicyUnavailable(RuntimeError):
    """A registered policy that cannot be built here (missing checkpoint or module); the
    message says what is missing and how to get it."""


@dataclass(frozen=True)
class PolicySpec:
    """One registry entry: factory, the action config the policy needs, its kind
    (``baseline``, ``planner`` or ``rl``), a one-line description, an availability check,
    for trained policies the training seeds present per env (the factory then also takes a
    ``train_seed`` keyword), and ``sources``: (env_id, train_seed) -> the files the policy's
    behaviour depends on beyond :data:`HARNESS_MODULES` (its code, as :func:`imported_sources`
    derives it from the imports, model files, checkpoints), hashed into :func:`policy_code_hash`
    so cached leaderboard rows are recomputed when they change."""

    name: str
    factory: Callable[..., Any]
    description: str
    action_config: dict | None = None
    kind: str = "baseline"
    availability: Callable[[str], str | None] | None = None  # env_id -> None if ok, else the reason
    train_seeds: Callable[[str], list[int]] | None = None  # env_id -> training seeds present, ascending
    sources: Callable[[str, int | None], Sequence[str | Path]] | None = None  # (env_id, train_seed) -> paths


_REGISTRY: dict[str, PolicySpec] = {}


def register_policy(name: str, factory: Callable[..., Any], *, description: str,
                    action_config: dict | None = None, kind: str = "baseline",
                    availability: Callable[[str], str | None] | None = None,
                    train_seeds: Callable[[str], list[int]] | None = None,
                    sources: Callable[[str, int | None], Sequence[str | Path]] | None = None,
                    overwrite: bool = False) -> PolicySpec:
    """Add a policy to the registry (``ValueError`` if the name is taken and not ``overwrite``).

    ``train_seeds`` (env_id -> the training seeds present) marks a policy with one trained agent
    per seed; its factory is called as ``factory(env_id, env_config, train_seed=k)``.
    ``sources`` ((env_id, train_seed) -> files or folders, relative to the repository or absolute)
    names what the policy's behaviour depends on; without it the leaderboard cache cannot see a
    change of the policy's own code (rerun with ``--fresh`` then).
    """
    if not isinstance(name, str) or not re.fullmatch(r"[a-z0-9][a-z0-9_.-]*", name):
        raise ValueError(f"policy name must be lower-case letters, digits, '-', '_' or '.', got {name!r}")
    if name in _REGISTRY and not overwrite:
        raise ValueError(f"policy {name!r} is already registered")
    if not callable(factory):
        raise TypeError(f"factory of policy {name!r} must be callable, got {type(factory).__name__}")
    if kind not in ("baseline", "planner", "rl"):
        raise ValueError(f"policy kind must be 'baseline', 'planner' or 'rl', got {kind!r}")
    if train_seeds is not None and not callable(train_seeds):
        raise TypeError(f"train_seeds of policy {name!r} must be callable or None, got {type(train_seeds).__name__}")
    if sources is not None and not callable(sources):
        raise TypeError(f"sources of policy {name!r} must be callable or None, got {type(sources).__name__}")
    spec = PolicySpec(name, factory, description, action_config, kind, availability, train_seeds, sources)
    _REGISTRY[name] = spec
    return spec


def list_policies() -> list[str]:
    """Registered policy names, in registration order."""
    return list(_REGISTRY)


def get_policy_spec(name: str) -> PolicySpec:
    """The registry entry of ``name``; ``ValueError`` naming the known policies otherwise."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown policy {name!r}; registered policies: {', '.join(_REGISTRY)}")
    return _REGISTRY[name]


def policy_env_config(name: str, env_config: dict | None = None) -> dict:
    """The env config a policy runs with: ``env_config`` plus the action config the policy needs.

    An ``env_config`` that sets a different action type than the policy needs raises ``ValueError``.
    """
    if env_config is not None and not isinstance(env_config, dict):
        raise TypeError(f"env_config must be a dict or None, got {type(env_config).__name__}")
    spec = get_policy_spec(name)
    config = dict(env_config or {})
    needed = spec.action_config
    if needed is None:
        return config
    given = config.get("action")
    if given is not None:
        g = {"normalized": False, **given}
        n = {"normalized": False, **needed["action"]}
        if str(g.get("type")).lower() != n["type"] or bool(g["normalized"]) != bool(n["normalized"]):
            raise ValueError(f"policy {name!r} needs action config {needed['action']}, but env_config sets {given}")
    config.update(needed)
    return config


def make_policy(name: str, env_id: str, env_config: dict | None = None, train_seed: int | None = None,
                planner_config: dict | None = None) -> Any:
    """Build policy ``name`` for ``env_id`` (``PolicyUnavailable`` if it cannot be built here).

    ``train_seed`` picks the agent of one training seed (policies registered with ``train_seeds``
    only; None: the lowest seed present); ``ValueError`` for a policy that is not trained.
    ``planner_config``: a nested dict of :class:`planners.config.PlannerConfig` fields that replace
    the defaults of a ``planner`` policy (``PlannerConfig.from_dict``, e.g. ``{"vo": {"k_sigma": 2.5}}``);
    ``ValueError`` for a policy of another kind (:func:`takes_planner_config`).
    """
    spec = get_policy_spec(name)
    config = policy_env_config(name, env_config)
    kwargs: dict[str, Any] = {}
    if planner_config is not None:
        if not takes_planner_config(name):
            raise ValueError(f"policy {name!r} is a {spec.kind} policy; planner_config applies to the planner "
                             f"policies only ({', '.join(n for n in _REGISTRY if takes_planner_config(n))})")
        kwargs["planner_config"] = check_planner_config(planner_config)
    if train_seed is None:
        return spec.factory(env_id, config, **kwargs)
    if spec.train_seeds is None:
        raise ValueError(f"policy {name!r} has no training seeds; train_seed must be None, got {train_seed!r}")
    return spec.factory(env_id, config, train_seed=check_train_seed(train_seed), **kwargs)


def takes_planner_config(name: str) -> bool:
    """Whether policy ``name`` is built from a :class:`planners.config.PlannerConfig` (its kind is ``planner``)."""
    return get_policy_spec(name).kind == "planner"


def check_planner_config(planner_config: Any) -> dict:
    """``planner_config`` if :meth:`planners.config.PlannerConfig.from_dict` accepts it (``TypeError`` /
    ``ValueError`` naming the bad field otherwise)."""
    from planners.config import PlannerConfig

    if not isinstance(planner_config, dict):
        raise TypeError(f"planner_config must be a dict, got {type(planner_config).__name__}")
    PlannerConfig.from_dict(planner_config)
    return planner_config


def policy_train_seeds(name: str, env_id: str) -> list[int] | None:
    """The training seeds of ``name`` present for ``env_id``, ascending (None: not a trained policy)."""
    spec = get_policy_spec(name)
    return None if spec.train_seeds is None else list(spec.train_seeds(env_id))


def check_train_seed(train_seed: Any) -> int:
    """``train_seed`` as an int; ``ValueError`` unless it is an integer >= 0 (not a bool)."""
    if isinstance(train_seed, bool) or not isinstance(train_seed, (int, np.integer)) or train_seed < 0:
        raise ValueError(f"train_seed must be an integer >= 0, got {train_seed!r}")
    return int(train_seed)


def policy_availability(name: str, env_id: str) -> str | None:
    """None if ``name`` can run on ``env_id`` here, else the reason (cheap: no model is loaded)."""
    spec = get_policy_spec(name)
    return spec.availability(env_id) if spec.availability is not None else None


# --------------------------------------------------------------------------- code fingerprints

def imported_sources(*modules: str) -> Callable[[str, int | None], list[Path]]:
    """A ``sources`` callable for :func:`register_policy`: the files of ``modules`` and of every
    module of this distribution they import, with their packages' data files
    (:func:`benchmarks.code_hash.imported_files`), for any env and training seed."""
    def sources(env_id: str, train_seed: int | None) -> list[Path]:
        return imported_files(modules)

    return sources


def policy_code_hash(name: str, env_id: str, train_seed: int | None = None) -> str:
    """Fingerprint of what the rows of ``name`` on ``env_id`` (and training seed) depend on: the
    files :data:`HARNESS_MODULES` import, the policy's own ``sources`` and the versions of the
    installed distributions those Python files import (with their requirements). The leaderboard
    cache reuses a row only while this is unchanged."""
    spec = get_policy_spec(name)
    own = list(spec.sources(env_id, train_seed)) if spec.sources is not None else []
    files = sorted({*imported_files(HARNESS_MODULES), *(Path(REPO_ROOT, p) for p in own)})
    return files_fingerprint(files, extra=distribution_versions(third_party_distributions(files)))


# --------------------------------------------------------------------------- helpers

def _config_env(env_id: str, env_config: dict) -> Any:
    """An unwrapped env of ``env_id`` built only to read its public config."""
    import gymnasium as gym

    import overtake_env  # noqa: F401  (registers the ids)

    return gym.make(env_id, config=env_config).unwrapped


# --------------------------------------------------------------------------- baselines

def _baseline_factory(cls_name: str) -> Callable[[str, dict], Any]:
    def factory(env_id: str, env_config: dict) -> Any:
        from benchmarks import baselines

        env = _config_env(env_id, env_config)
        try:
            context = baselines.DrivingContext.from_env(env)
        finally:
            env.close()
        return getattr(baselines, cls_name)(context)

    return factory


_baseline_sources = imported_sources("benchmarks.baselines")
"""The baselines package and what it imports (the Frenet lattice runs the paper planner's ellipse)."""
_frenet_sources = _baseline_sources


register_policy("constant-speed", _baseline_factory("ConstantSpeedPolicy"), sources=_baseline_sources,
                description="zero acceleration, lane keeping (the floor)")
register_policy("idm-mobil", _baseline_factory("IDMMobilPolicy"), sources=_baseline_sources,
                description="highway-env IDM + MOBIL on the observation (home-lane bias, oncoming check)")
register_policy("frenet", _baseline_factory("FrenetLatticePolicy"), sources=_frenet_sources,
                description="Werling et al. 2010 Frenet lattice (quintic d, quartic s), the paper planner's "
                            "collision ellipse on CV predictions")


# --------------------------------------------------------------------------- the paper's planners

def _import_planner(cls_name: str) -> Any:
    """``planners.<cls_name>`` (the package export; ``planners.policy`` as a fallback)."""
    errors = []
    for module in ("planners", "planners.policy"):
        try:
            mod = __import__(module, fromlist=[cls_name])
            return getattr(mod, cls_name)
        except (ImportError, AttributeError) as exc:
            errors.append(f"{module}: {type(exc).__name__}: {exc}")
    raise PolicyUnavailable(
        f"cannot import {cls_name} (tried `from planners import {cls_name}`): " + "; ".join(errors)
    )


def _planner_availability(cls_name: str) -> Callable[[str], str | None]:
    def check(env_id: str) -> str | None:
        try:
            _import_planner(cls_name)
        except PolicyUnavailable as exc:
            return str(exc)
        return None

    return check


def _planner_factory(cls_name: str, **kwargs: Any) -> Callable[..., Any]:
    def factory(env_id: str, env_config: dict, planner_config: dict | None = None) -> Any:
        cls = _import_planner(cls_name)
        if planner_config is None:
            return cls(_config_env(env_id, env_config), **kwargs)
        from planners.config import PlannerConfig

        return cls(_config_env(env_id, env_config), config=PlannerConfig.from_dict(planner_config), **kwargs)

    return factory


_planner_sources = imported_sources("planners.policy")
"""The planner (``planners/__init__.py`` imports its names lazily, so the roots are the planner's
module), everything it imports and planners/data (the SVM selector)."""


register_policy("heuristic", _planner_factory("HeuristicPerturbationPlanner"), kind="planner",
                description="paper's pipeline, heuristic perturbation search (Table I baseline)",
                availability=_planner_availability("HeuristicPerturbationPlanner"), sources=_planner_sources)
register_policy("paper", _planner_factory("PaperPlanner"), kind="planner",
                description="paper's planner: RCS + SVM-reduced Bezier primitives + VO + SCP time scaling",
                availability=_planner_availability("PaperPlanner"), sources=_planner_sources)
register_policy("paper-only", _planner_factory("PaperPlanner", rules="paper"), kind="planner",
                description="the paper's method alone: `paper` with every situation rule of planners.rules off",
                availability=_planner_availability("PaperPlanner"), sources=_planner_sources)


# --------------------------------------------------------------------------- SB3 agents

RL_ALGORITHMS = {"ppo": ("PPO", ACTION_NORMALIZED), "sac": ("SAC", ACTION_NORMALIZED),
                 "dqn": ("DQN", ACTION_DISCRETE_META)}
"""Registry name -> (stable-baselines3 class, action config it was trained with)."""


def models_dir() -> Path:
    """Where RL checkpoints live: ``$OVERTAKE_MODELS_DIR`` or ``<repo>/results/models``."""
    return Path(os.environ.get("OVERTAKE_MODELS_DIR", REPO_ROOT / "results" / "models"))


def check_rl_algo(algo: Any) -> str:
    """``algo`` if it names an SB3 agent of :data:`RL_ALGORITHMS`, else a ValueError naming it."""
    if algo not in RL_ALGORITHMS:
        raise ValueError(f"unknown RL algorithm {algo!r}; expected one of {sorted(RL_ALGORITHMS)}")
    return algo


def train_steps(algo: str, env_id: str) -> int:
    """The training budget of the shipped ``algo`` checkpoints on ``env_id``."""
    check_rl_algo(algo)
    return TRAIN_STEPS_PER_ENV.get((algo, env_id), TRAIN_STEPS[algo])


def train_command(algo: str, env_id: str, seed: int = 0) -> str:
    """The command that trains the checkpoint ``<algo>-<env_id>-seed<seed>.zip`` with the budget
    of the shipped checkpoints (:func:`train_steps`)."""
    steps = train_steps(algo, env_id)
    return TRAIN_COMMAND.format(algo=algo, env_id=env_id, steps=steps, seed=check_train_seed(seed))


ZERO_SHOT_SOURCES = {"overtake-reactive-v0": "overtake-v0", "overtake-dense-reactive-v0": "overtake-dense-v0"}
"""Env id -> the constant-traffic id of the same layout whose RL checkpoints it is evaluated with,
zero-shot, while it has no checkpoints of its own (reactive traffic, issue 21)."""


def checkpoint_env_id(algo: str, env_id: str, directory: Path | None = None) -> str:
    """The env id whose ``algo`` checkpoints run on ``env_id``: its own, or (when it has none) its
    :data:`ZERO_SHOT_SOURCES` entry."""
    if env_id in ZERO_SHOT_SOURCES and not find_checkpoints(algo, env_id, directory):
        return ZERO_SHOT_SOURCES[env_id]
    return env_id


def zero_shot_source(algo: str, env_id: str, directory: Path | None = None) -> str | None:
    """The env id ``algo`` was trained on when it runs zero-shot on ``env_id`` (None: trained on it)."""
    source = checkpoint_env_id(algo, env_id, directory)
    return None if source == env_id else source


def find_checkpoints(algo: str, env_id: str, directory: Path | None = None) -> dict[int, Path]:
    """Training seed k -> checkpoint ``<algo>-<env_id>-seed<k>.zip`` for every k present, ascending
    ({} if none or the folder does not exist)."""
    directory = Path(directory) if directory is not None else models_dir()
    if not directory.is_dir():
        return {}
    pattern = re.compile(rf"{re.escape(algo)}-{re.escape(env_id)}-seed(\d+)\.zip")
    found = ((m, p) for p in directory.glob(f"{algo}-{env_id}-seed*.zip") if (m := pattern.fullmatch(p.name)))
    return dict(sorted((int(m.group(1)), p) for m, p in found))


def find_checkpoint(algo: str, env_id: str, directory: Path | None = None, train_seed: int | None = None) -> Path:
    """The checkpoint of training seed ``train_seed`` (None: the lowest present); ``PolicyUnavailable``
    naming the expected file and the training command if there is none."""
    directory = Path(directory) if directory is not None else models_dir()
    found = find_checkpoints(algo, env_id, directory)
    if train_seed is None and found:
        return next(iter(found.values()))
    if train_seed is not None and check_train_seed(train_seed) in found:
        return found[int(train_seed)]
    seed = 0 if train_seed is None else int(train_seed)
    example = directory / f"{algo}-{env_id}-seed{seed}.zip"
    wanted = f"{directory / f'{algo}-{env_id}-seed<k>.zip'} (e.g. {example})" if train_seed is None else str(example)
    present = f"; training seeds present: {list(found)}" if found else ""
    raise PolicyUnavailable(
        f"no {algo.upper()} checkpoint for {env_id}{'' if train_seed is None else f' and training seed {seed}'}: "
        f"expected {wanted} with its metadata json next to it{present}; "
        f"train one with `{train_command(algo, env_id, seed)}`"
    )


class SB3Policy:
    """A loaded SB3 model behind the registry's policy interface (observation normalised with
    the checkpoint's VecNormalize statistics when they were saved next to it)."""

    def __init__(self, model: Any, obs_rms: Any = None, clip_obs: float = 10.0, epsilon: float = 1e-8,
                 metadata: dict | None = None, path: Path | None = None) -> None:
        self.model = model
        self.obs_rms = obs_rms
        self.clip_obs = clip_obs
        self.epsilon = epsilon
        self.metadata = metadata or {}
        self.path = path
        self.last_info: dict[str, Any] = {}

    def reset(self) -> None:
        """SB3 feed-forward policies keep no state between episodes."""

    def predict(self, obs: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """``model.predict`` on the (normalised) observation."""
        o = np.asarray(obs, dtype=np.float32)
        if self.obs_rms is not None:
            o = np.clip((o - self.obs_rms.mean) / np.sqrt(self.obs_rms.var + self.epsilon),
                        -self.clip_obs, self.clip_obs).astype(np.float32)
        return self.model.predict(o, state=state, episode_start=episode_start, deterministic=deterministic)


def _vecnormalize_path(checkpoint: Path) -> Path:
    """``<stem>.vecnormalize.pkl`` next to a checkpoint: its optional VecNormalize statistics."""
    return checkpoint.with_name(checkpoint.stem + ".vecnormalize.pkl")


def _rl_availability(algo: str) -> Callable[[str], str | None]:
    def check(env_id: str) -> str | None:
        try:
            find_checkpoint(algo, checkpoint_env_id(algo, env_id))
        except PolicyUnavailable as exc:
            return str(exc)
        return None

    return check


def load_rl_policy(algo: str, env_id: str, env_config: dict, directory: Path | None = None,
                   train_seed: int | None = None) -> SB3Policy:
    """Load the SB3 checkpoint of ``algo`` for ``env_id`` and training seed ``train_seed`` (None:
    the lowest present; see the module docstring for the files). An id of :data:`ZERO_SHOT_SOURCES`
    without checkpoints of its own loads its source's (``metadata["zero_shot_from"]`` names it)."""
    check_rl_algo(algo)
    trained_on = checkpoint_env_id(algo, env_id, directory)
    path = find_checkpoint(algo, trained_on, directory, train_seed)
    meta_path = path.with_suffix(".json")
    metadata: dict = {}
    if meta_path.is_file():
        metadata = json.loads(meta_path.read_text())
        if "env_id" in metadata and metadata["env_id"] != trained_on:
            raise ValueError(f"{meta_path} says env_id {metadata['env_id']!r}, but it is loaded for {trained_on!r}")
    if trained_on != env_id:
        metadata = {**metadata, "zero_shot_from": trained_on}
        want = RL_ALGORITHMS[algo][1]["action"]
        if "action" in metadata and {"normalized": False, **metadata["action"]}.get("type") != want["type"]:
            raise ValueError(f"{meta_path} says action {metadata['action']}, but {algo} runs with {want}")
    model = load_sb3_model(algo, path)
    obs_rms, clip_obs, epsilon = None, 10.0, 1e-8
    stats = _vecnormalize_path(path)
    if stats.is_file():
        import pickle

        with stats.open("rb") as fh:
            vecnorm = pickle.load(fh)  # SB3 VecNormalize.save pickles the wrapper without its venv
        obs_rms, clip_obs, epsilon = vecnorm.obs_rms, float(vecnorm.clip_obs), float(vecnorm.epsilon)
    return SB3Policy(model, obs_rms, clip_obs, epsilon, metadata, path)


def load_sb3_model(algo: str, path: str | Path) -> Any:
    """The SB3 model of ``algo`` saved at ``path``, on the CPU with one torch thread (one episode per
    worker process). Raises :class:`PolicyUnavailable` without stable-baselines3."""
    check_rl_algo(algo)
    try:
        import stable_baselines3
    except ImportError as exc:
        raise PolicyUnavailable(f"{algo} needs stable-baselines3 (`pip install stable-baselines3`): {exc}") from exc
    import torch

    torch.set_num_threads(1)  # avoid oversubscribing the cores
    with warnings.catch_warnings():
        # A checkpoint trained with n-step returns stores replay_buffer_class=NStepReplayBuffer with
        # its n_steps/gamma kwargs; SB3 then warns on load that n_steps "is ignored" (the buffer is
        # already set up right, and predict never uses it).
        warnings.filterwarnings("ignore", message=r"`n_steps=\d+` is ignored because a custom `replay_buffer_class`")
        return getattr(stable_baselines3, RL_ALGORITHMS[algo][0]).load(str(path), device="cpu")


def _rl_factory(algo: str) -> Callable[..., Any]:
    def factory(env_id: str, env_config: dict, train_seed: int | None = None) -> Any:
        return load_rl_policy(algo, env_id, env_config, train_seed=train_seed)

    return factory


def _rl_train_seeds(algo: str) -> Callable[[str], list[int]]:
    def seeds(env_id: str) -> list[int]:
        return list(find_checkpoints(algo, checkpoint_env_id(algo, env_id)))

    return seeds


def _rl_sources(algo: str) -> Callable[[str, int | None], list[Path | str]]:
    def sources(env_id: str, train_seed: int | None) -> list[Path | str]:
        try:
            path = find_checkpoint(algo, checkpoint_env_id(algo, env_id), train_seed=train_seed)
        except PolicyUnavailable:
            return []  # nothing to run: the hash of the common sources only
        # The policy network runs benchmarks.features_extractor; the shipped checkpoints import it
        # through benchmarks.train (the path they pickled): both modules' import closures are hashed.
        return [path, _vecnormalize_path(path), *imported_files(("benchmarks.features_extractor", "benchmarks.train"))]

    return sources


for _algo, (_cls, _action) in RL_ALGORITHMS.items():
    register_policy(_algo, _rl_factory(_algo), kind="rl", action_config=_action,
                    description=f"stable-baselines3 {_cls} checkpoints, one agent per training seed "
                                f"({_action['action']})",
                    availability=_rl_availability(_algo), train_seeds=_rl_train_seeds(_algo),
                    sources=_rl_sources(_algo))
