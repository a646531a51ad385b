"""Classical baseline policies for the leaderboard: constant speed, IDM + MOBIL, Frenet lattice.

Every baseline is **observation-only**: it decodes the feature vector with
:class:`overtake_env.features.FeatureLayout` and reads nothing but the env's public config
(lanes, control period, action bounds). Each exposes the SB3 shape
``predict(obs, state=None, episode_start=None, deterministic=True) -> (action, state)``,
``reset()`` (called by the runner at every episode start) and ``last_info``.

One module per policy plus the shared observation decoding and lane keeping:

* :mod:`.common`: :class:`DrivingContext` (what a baseline may know about the env),
  :class:`Scene` (traffic decoded from the observation), highway-env's lane-keeping cascade.
* :mod:`.constant_speed`: ``constant-speed`` (:class:`ConstantSpeedPolicy`), the floor.
* :mod:`.idm_mobil`: ``idm-mobil`` (:class:`IDMMobilPolicy`), highway-env's IDM + MOBIL driver.
* :mod:`.frenet`: ``frenet`` (:class:`FrenetLatticePolicy`), a Werling et al. 2010 lattice.
"""

from benchmarks.baselines.common import DrivingContext, LaneKeepingGains, Scene, lane_keeping_steering, lane_of
from benchmarks.baselines.constant_speed import ConstantSpeedPolicy
from benchmarks.baselines.frenet import (
    FrenetConfig,
    FrenetLatticePolicy,
    check_candidates,
    jerk_cost,
    polynomial_states,
    quartic_coefficients,
    quintic_coefficients,
)
from benchmarks.baselines.idm_mobil import (
    IDMMobilConfig,
    IDMMobilPolicy,
    IDMParameters,
    idm_acceleration,
    idm_desired_gap,
    lane_neighbours,
    mobil_decision,
    oncoming_clear,
)

__all__ = [
    "ConstantSpeedPolicy",
    "DrivingContext",
    "FrenetConfig",
    "FrenetLatticePolicy",
    "IDMMobilConfig",
    "IDMMobilPolicy",
    "IDMParameters",
    "LaneKeepingGains",
    "Scene",
    "check_candidates",
    "idm_acceleration",
    "idm_desired_gap",
    "jerk_cost",
    "lane_keeping_steering",
    "lane_neighbours",
    "lane_of",
    "mobil_decision",
    "oncoming_clear",
    "polynomial_states",
    "quartic_coefficients",
    "quintic_coefficients",
]
