"""The paper's planner as a policy for the overtaking environments, and its components.

The planner (:class:`PaperPlanner`, :mod:`planners.policy`) is an SB3 ``predict`` adapter around
the RCS behaviour layer (:mod:`planners.behaviour`, II and Fig. 3) and the modular control's
stages over a :class:`Scene` (:mod:`planners.scene`), one module each:

1. candidates    :mod:`planners.primitives` (III-A, Bezier curves of eq. 1 in :mod:`planners.bezier`)
2. selection     :mod:`planners.selector` (III-B/C, the SVM-RBF selector and its widening tiers;
                 its data set and training in :mod:`planners.selector_training`)
3. screening     :mod:`planners.screening` (III-D, the velocity obstacle of eqs. 2-5 in
                 :mod:`planners.velocity_obstacle`)
4. time scaling  :mod:`planners.time_scaling` (III-E, eqs. 6-15), per candidate in :mod:`planners.timing`
5. verification  :mod:`planners.verification`
6. fallback      :mod:`planners.fallback` (SLOW-DOWN, creep, SYSTEM-STOP)
   tracking      :mod:`planners.tracker`

Stages 1-4 run as one search over passing sides and widening tiers (:mod:`planners.search`).
The situation rules this implementation adds are named pure functions in :mod:`planners.rules`,
switched by :class:`RulesConfig` (``PaperPlanner(env, rules="paper")``: the paper's method alone).
Shared geometry and the observation batch helper: :mod:`planners.geometry`. Configuration:
:mod:`planners.config`. :class:`HeuristicPerturbationPlanner` searches all N candidates (Table I).
"""

from __future__ import annotations

import importlib
import warnings
from typing import Any

_EXPORTS = {
    "ExtensionConfig": "planners.config",
    "HeuristicPerturbationPlanner": "planners.policy",
    "PaperPlanner": "planners.policy",
    "PlannerConfig": "planners.config",
    "RulesConfig": "planners.config",
    "Scene": "planners.scene",
    "SvmPrimitiveSelector": "planners.selector",
}
"""Public name -> defining module, imported on first use: importing one stage (e.g. the baselines'
``planners.geometry``) does not load the whole planner."""
_DEPRECATED = {"SvmPaperPlanner", "make_paper_planner"}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    """The public names (lazily); the removed aliases ``SvmPaperPlanner`` / ``make_paper_planner``
    give ``PaperPlanner`` with a DeprecationWarning."""
    if name in _DEPRECATED:
        warnings.warn(f"planners.{name} is deprecated; use planners.PaperPlanner(env, model_path=...)",
                      DeprecationWarning, stacklevel=2)
        name = "PaperPlanner"
    if name not in _EXPORTS:
        raise AttributeError(f"module 'planners' has no attribute {name!r}")
    return getattr(importlib.import_module(_EXPORTS[name]), name)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
