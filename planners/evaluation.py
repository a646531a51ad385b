"""The search's result type, shared by the search (:mod:`planners.search`), the timing stage
(:mod:`planners.timing`) and the rules (:mod:`planners.rules`) without an import between them."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from planners.primitives import CandidateSet
from planners.trajectory import TimedTrajectory

__all__ = ["CandidateEvaluation", "Profile"]

Profile = tuple[TimedTrajectory, bool]
"""A verified plan and whether it is the creep start-up profile."""


@dataclass(frozen=True)
class CandidateEvaluation:
    """The modular control's view of one observation (sections III-A to III-D)."""

    family: CandidateSet  # lane keeping at index 0, then the N overtaking candidates
    searched: np.ndarray  # family indices that went through the velocity obstacle
    s_res: np.ndarray  # (len(family),) resultant scale, NaN where not searched / not admissible
    nominal_speed: float  # [m/s] speed of the nominal timing the s_res refer to
    best_overtake: int | None  # family index of the optimal feasible overtaking candidate
    front: int | None  # index (among present traffic) of the vehicle to overtake
    assessment: Any  # planners.behaviour.Assessment
    pass_lane: int = 0  # lane index the overtaking candidates pass in
    time_feasible: np.ndarray | None = None  # (len(family),) int8: 1/0 time scaling feasible or not, -1 not time-scaled
    profiles: dict[int, Profile] = field(default_factory=dict)  # feasible ones: (plan, creep)

    @property
    def feasible(self) -> bool:
        """A collision-free overtaking candidate exists (the Behaviour Specialist's flag)."""
        return self.best_overtake is not None
