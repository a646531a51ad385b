"""Policies for the overtaking environments: the paper's planner and its components.

One module per paper component: :mod:`planners.bezier` (eq. 1), :mod:`planners.primitives`
(III-A), :mod:`planners.velocity_obstacle` (III-D, eqs. 2-5), :mod:`planners.time_scaling`
(III-E, eqs. 6-15), :mod:`planners.behaviour` (II, Fig. 3), :mod:`planners.tracker`, composed by
:mod:`planners.policy`; :mod:`planners.selector` adds the learned SVM primitive selector
(III-B/C), which :class:`PaperPlanner` loads by default (the paper's planner);
:class:`HeuristicPerturbationPlanner` searches all N candidates (Table I's baseline).
``SvmPaperPlanner`` / ``make_paper_planner(env)`` are the same planner under their older names.
"""

from __future__ import annotations

from planners.policy import HeuristicPerturbationPlanner, PaperPlanner, PlannerConfig
from planners.selector import SvmPaperPlanner, SvmPrimitiveSelector, make_paper_planner

__all__ = [
    "HeuristicPerturbationPlanner",
    "PaperPlanner",
    "PlannerConfig",
    "SvmPaperPlanner",
    "SvmPrimitiveSelector",
    "make_paper_planner",
]
