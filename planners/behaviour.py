"""RCS Intelligent Planning: Situation Assessment, Behaviour Specialist and Decision Broker
(paper section II-A Supervisor module, II-B Maneuver module, Fig. 2 and Fig. 3).

One control cycle::

    findings = assess(decoded_obs, lane_width, lanes_count)         # II-B 1), Situation Assessment
    rec      = recommend(findings, overtake_feasible)                 # II-B 2), Behaviour Specialist
    state    = broker.step(rec)                                       # II-B 3) + Fig. 3, Decision Broker

``overtake_feasible`` comes from the Modular Control (section III): a collision-free overtaking
candidate exists according to the velocity obstacle. The broker also takes the control-side events
``overtake_complete``, ``abort_safe``/``abort_unsafe``, ``emergency`` and ``resume``.

Frame and units: the road frame of :mod:`overtake_env.features` (x along the road, y across it,
lane ``i`` centred at ``y = i * lane_width``), SI units. A lane index is ``floor(y / w + 1/2)``
(the nearest lane centre, ties towards the higher index, unlike ``np.round``'s ties-to-even).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, fields
from enum import Enum
from typing import Any, NamedTuple

import numpy as np

from overtake_env.features import DecodedObservation
from planners._config import FromDictMixin, check_number

__all__ = [
    "Finding",
    "Recommendation",
    "SystemState",
    "RunState",
    "BrokerState",
    "Event",
    "AssessmentConfig",
    "Assessment",
    "assess",
    "SituationAssessment",
    "recommend",
    "BehaviourSpecialist",
    "abort_event",
    "abort_is_safe",
    "Transition",
    "DecisionBroker",
    "ONCOMING_SPEED",
    "is_oncoming",
]


# ----------------------------------------------------------------------------- vocabularies
class _Label(str, Enum):
    """A string-valued enum whose members compare, print and format as their paper label."""

    def __str__(self) -> str:
        return str(self.value)

    def __format__(self, spec: str) -> str:
        return format(str(self.value), spec)


class Finding(_Label):
    """Situation Assessment findings (section II-B 1))."""

    CLEAR_VIEW = "CLEAR-VIEW"
    FRONT_VEHICLE_DETECTED = "FRONT-VEHICLE-DETECTED"
    SIDE_VEHICLE_DETECTED = "SIDE-VEHICLE-DETECTED"


class Recommendation(_Label):
    """Behaviour Specialist recommendations (section II-B 2))."""

    FOLLOW_LANE = "FOLLOW-LANE"
    SLOW_DOWN = "SLOW-DOWN"
    OVERTAKE = "OVERTAKE"


class SystemState(_Label):
    """Highest-level states of the nested hybrid automaton (section II-A, Fig. 3)."""

    SYSTEM_RUN = "SYSTEM-RUN"
    SYSTEM_STOP = "SYSTEM-STOP"


class RunState(_Label):
    """Sub-automaton nested inside SYSTEM-RUN (Fig. 3)."""

    FOLLOW_LANE = "FOLLOW-LANE"
    SLOW_DOWN = "SLOW-DOWN"
    OVERTAKE = "OVERTAKE"


class BrokerState(_Label):
    """A leaf of the nested automaton: ``SYSTEM-RUN/<RunState>`` or ``SYSTEM-STOP``."""

    RUN_FOLLOW_LANE = "SYSTEM-RUN/FOLLOW-LANE"
    RUN_SLOW_DOWN = "SYSTEM-RUN/SLOW-DOWN"
    RUN_OVERTAKE = "SYSTEM-RUN/OVERTAKE"
    STOP = "SYSTEM-STOP"

    @property
    def system(self) -> SystemState:
        """The top-level state containing this leaf."""
        return SystemState.SYSTEM_STOP if self is BrokerState.STOP else SystemState.SYSTEM_RUN

    @property
    def run(self) -> RunState | None:
        """The SYSTEM-RUN sub-state, or None in SYSTEM-STOP."""
        return None if self is BrokerState.STOP else RunState(self.value.split("/", 1)[1])


class Event(_Label):
    """Inputs of the Decision Broker: the specialist's recommendations plus control-side events."""

    FOLLOW_LANE = "FOLLOW-LANE"
    SLOW_DOWN = "SLOW-DOWN"
    OVERTAKE = "OVERTAKE"
    OVERTAKE_COMPLETE = "overtake_complete"  # manoeuvre finished, back in a lane
    ABORT_SAFE = "abort_safe"  # running overtake infeasible, guard "safe to abort" holds
    ABORT_UNSAFE = "abort_unsafe"  # running overtake infeasible, but aborting is not safe
    EMERGENCY = "emergency"  # imminent collision / no admissible plan at all
    RESUME = "resume"  # stopped and the way is clear again


# ----------------------------------------------------------------------------- II-B 1) Situation Assessment
@dataclass(frozen=True)
class AssessmentConfig(FromDictMixin):
    """Thresholds of the Situation Assessment (SI units); ``from_dict`` rejects unknown keys."""

    time_headway: float = 3.0  # [s] desired time gap to the front vehicle
    standstill_distance: float = 5.0  # [m] desired bumper gap at zero speed
    vehicle_length: float = 5.0  # [m] centre distance - gap (ego and traffic are 5 m long)
    side_window_front: float = 10.0  # [m] adjacent-lane window ahead of the ego centre
    side_window_rear: float = 10.0  # [m] adjacent-lane window behind the ego centre
    side_time_window: float = 2.0  # [s] window grows by this time x the speed at which a vehicle approaches

    def __post_init__(self) -> None:
        for f in fields(self):
            check_number("AssessmentConfig", f.name, getattr(self, f.name), 0.0, f.name != "vehicle_length")

    def following_distance(self, speed: Any) -> Any:
        """The desired safety following distance ``standstill_distance + time_headway * speed`` [m]
        (bumper to bumper) at ``speed`` [m/s], a number or an array."""
        return self.standstill_distance + self.time_headway * speed


@dataclass(frozen=True)
class Assessment:
    """Findings of one Situation Assessment plus the facts behind them (section II-B 1))."""

    findings: frozenset[Finding]
    ego_lane: int  # lane index of the ego centre, clipped to the road
    vehicle_lane: np.ndarray  # (n,) int lane index per slot; -1 for an absent slot or a vehicle off the road
    front_index: int | None  # slot of the nearest vehicle ahead in the ego lane (None: none observed)
    front_gap: float  # [m] bumper gap to it (inf if none)
    front_closing_speed: float  # [m/s] rate at which that gap shrinks, ego v_x - V_i (0 if none)
    front_time_headway: float  # [s] gap / ego v_x (inf if none or ego not moving forward)
    front_time_to_collision: float  # [s] gap / closing speed (inf if not closing)
    front_oncoming: bool  # the front vehicle drives towards -x (two-way traffic)
    following_distance: float  # [m] desired safety following distance for the front vehicle
    side_indices: tuple[int, ...]  # slots of vehicles in an adjacent lane within the side window
    side_lanes: tuple[int, ...]  # their lane indices, same order

    @property
    def clear_view(self) -> bool:
        """CLEAR-VIEW: neither a front nor a side vehicle."""
        return Finding.CLEAR_VIEW in self.findings

    @property
    def front_detected(self) -> bool:
        """FRONT-VEHICLE-DETECTED."""
        return Finding.FRONT_VEHICLE_DETECTED in self.findings

    @property
    def side_detected(self) -> bool:
        """SIDE-VEHICLE-DETECTED."""
        return Finding.SIDE_VEHICLE_DETECTED in self.findings


ONCOMING_SPEED = -1.0
"""[m/s] a vehicle whose observed speed along the road is below this drives towards -x (oncoming
traffic on a two-way road); a slower backward reading is a stopped vehicle's perception noise (ten
sigmas of the env's default ``noise_velocity_std`` 0.1 m/s), not an oncoming car."""


def is_oncoming(vx: np.ndarray | float) -> np.ndarray:
    """Whether a vehicle with speed ``vx`` [m/s] along the road is oncoming (:data:`ONCOMING_SPEED`)."""
    return np.asarray(vx, dtype=float) < ONCOMING_SPEED


def lane_index(y: np.ndarray | float, lane_width: float) -> np.ndarray:
    """Index of the lane whose centre (lane ``i`` at ``y = i * lane_width``) is nearest to ``y`` (halves round up)."""
    return np.floor(np.asarray(y, dtype=float) / lane_width + 0.5).astype(int)


def _check_observation(obs: Any) -> int:
    if not isinstance(obs, DecodedObservation):
        raise TypeError(
            f"decoded_obs must be an overtake_env.features.DecodedObservation, got {type(obs).__name__}"
        )
    if np.ndim(obs.present) != 1:
        raise ValueError(f"decoded_obs.present must be 1-D, got shape {np.shape(obs.present)}")
    n = int(np.shape(obs.present)[0])
    for name, want in (("rel_position", (n, 2)), ("distance", (n,)), ("velocity", (n,))):
        if np.shape(getattr(obs, name)) != want:
            raise ValueError(f"decoded_obs.{name} has shape {np.shape(getattr(obs, name))}, expected {want}")
    for name in ("rel_position", "velocity", "ego_speed", "ego_lateral", "ego_heading"):
        if not np.all(np.isfinite(np.asarray(getattr(obs, name), dtype=float))):
            raise ValueError(f"decoded_obs.{name} contains non-finite values")
    return n


def assess(
    decoded_obs: DecodedObservation,
    lane_width: float = 4.0,
    lanes_count: int = 2,
    config: AssessmentConfig | None = None,
) -> Assessment:
    """Situation Assessment (section II-B 1)): findings CLEAR-VIEW / FRONT- / SIDE-VEHICLE-DETECTED.

    * FRONT-VEHICLE-DETECTED: the nearest present vehicle ahead (``x_i > 0``) in the ego lane is
      within the desired safety following distance ``standstill_distance + time_headway * v``,
      bumper to bumper, with ``v`` the ego's forward speed, or for oncoming traffic the closing speed
      ``ego v_x - V_i`` (a time headway to a vehicle driving at you must count its speed too).
    * SIDE-VEHICLE-DETECTED: a present vehicle in a lane next to the ego lane has its centre within
      ``[-rear, +front]`` of the ego centre, each side widened by ``side_time_window`` times the speed
      at which the vehicle approaches from that side (oncoming traffic, faster traffic from behind).
    * CLEAR-VIEW: neither.

    Absent slots (presence flag 0) and vehicles whose lane falls outside ``[0, lanes_count)`` are
    ignored. The ego lane is the nearest lane centre to the ego's lateral position, clipped to the road.
    """
    config = AssessmentConfig() if config is None else config
    if not isinstance(config, AssessmentConfig):
        raise TypeError(f"config must be an AssessmentConfig, got {type(config).__name__}")
    check_number("assess", "lane_width", lane_width, 0.0, False)
    if isinstance(lanes_count, bool) or not isinstance(lanes_count, (int, np.integer)) or lanes_count < 1:
        raise ValueError(f"lanes_count must be an integer >= 1, got {lanes_count!r}")
    n = _check_observation(decoded_obs)

    rel = np.asarray(decoded_obs.rel_position, dtype=float).reshape(n, 2)
    v_i = np.asarray(decoded_obs.velocity, dtype=float)
    present = np.asarray(decoded_obs.present, dtype=bool)
    ego_lane = int(np.clip(lane_index(decoded_obs.ego_lateral, lane_width), 0, lanes_count - 1))
    lane = lane_index(decoded_obs.ego_lateral + rel[:, 1], lane_width)
    on_road = present & (lane >= 0) & (lane < lanes_count)
    vehicle_lane = np.where(on_road, lane, -1)

    ego_vx = decoded_obs.ego_speed * math.cos(decoded_obs.ego_heading)
    closing = ego_vx - v_i  # > 0: a vehicle ahead gets nearer (and one behind falls back)
    gap = rel[:, 0] - config.vehicle_length

    # Front vehicle: nearest ahead in the ego lane; following distance per eq. "s0 + T v".
    ahead = on_road & (vehicle_lane == ego_lane) & (rel[:, 0] > 0.0)
    following = config.following_distance(np.maximum(max(ego_vx, 0.0), closing))
    if np.any(ahead):
        k = int(np.argmin(np.where(ahead, rel[:, 0], np.inf)))
        front_index: int | None = k
        front_gap, front_closing = float(gap[k]), float(closing[k])
        headway = front_gap / ego_vx if ego_vx > 0.0 else math.inf
        ttc = front_gap / front_closing if front_closing > 0.0 else math.inf
        oncoming, follow_dist = bool(is_oncoming(v_i[k])), float(following[k])
        front = front_gap < follow_dist
    else:
        front_index, front_gap, front_closing, headway, ttc = None, math.inf, 0.0, math.inf, math.inf
        oncoming, front = False, False
        follow_dist = config.following_distance(max(ego_vx, 0.0))

    # Side vehicles: adjacent lane and inside the (approach-speed widened) longitudinal window.
    adjacent = on_road & (np.abs(vehicle_lane - ego_lane) == 1)
    window_front = config.side_window_front + config.side_time_window * np.maximum(closing, 0.0)
    window_rear = config.side_window_rear + config.side_time_window * np.maximum(-closing, 0.0)
    side = adjacent & (rel[:, 0] <= window_front) & (rel[:, 0] >= -window_rear)
    side_indices = tuple(int(i) for i in np.flatnonzero(side))

    findings: set[Finding] = set()
    if front:
        findings.add(Finding.FRONT_VEHICLE_DETECTED)
    if side_indices:
        findings.add(Finding.SIDE_VEHICLE_DETECTED)
    if not findings:
        findings.add(Finding.CLEAR_VIEW)
    return Assessment(
        findings=frozenset(findings),
        ego_lane=ego_lane,
        vehicle_lane=vehicle_lane,
        front_index=front_index,
        front_gap=front_gap,
        front_closing_speed=front_closing,
        front_time_headway=headway,
        front_time_to_collision=ttc,
        front_oncoming=oncoming,
        following_distance=follow_dist,
        side_indices=side_indices,
        side_lanes=tuple(int(vehicle_lane[i]) for i in side_indices),
    )


@dataclass(frozen=True)
class SituationAssessment:
    """The Situation Assessment component (section II-B 1)) bound to a road and its thresholds."""

    lane_width: float = 4.0
    lanes_count: int = 2
    config: AssessmentConfig = AssessmentConfig()

    def assess(self, decoded_obs: DecodedObservation) -> Assessment:
        """Findings for one observation (section II-B 1)); see :func:`assess`."""
        return assess(decoded_obs, self.lane_width, self.lanes_count, self.config)


# ----------------------------------------------------------------------------- II-B 2) Behaviour Specialist
def recommend(assessment: Assessment, overtake_feasible: bool) -> Recommendation:
    """Behaviour Specialist (section II-B 2)): findings + overtake feasibility -> recommendation.

    Truth table (F = FRONT-VEHICLE-DETECTED, feasible = a collision-free overtaking candidate exists):

    ==========================  ===========  =============
    findings                    feasible     recommendation
    ==========================  ===========  =============
    CLEAR-VIEW                  any          FOLLOW-LANE
    SIDE only (no F)            any          FOLLOW-LANE   (a side vehicle alone does not block the lane)
    F, front vehicle same-dir   True         OVERTAKE      (side vehicles are the VO's job, section III-D)
    F, front vehicle same-dir   False        SLOW-DOWN     (follow the front vehicle)
    F, front vehicle oncoming   any          SLOW-DOWN     (an oncoming vehicle cannot be overtaken)
    ==========================  ===========  =============
    """
    if not isinstance(assessment, Assessment):
        raise TypeError(f"assessment must be an Assessment, got {type(assessment).__name__}")
    if not isinstance(overtake_feasible, (bool, np.bool_)):
        raise TypeError(f"overtake_feasible must be a bool, got {type(overtake_feasible).__name__}")
    if not assessment.front_detected:
        return Recommendation.FOLLOW_LANE
    if overtake_feasible and not assessment.front_oncoming:
        return Recommendation.OVERTAKE
    return Recommendation.SLOW_DOWN


class BehaviourSpecialist:
    """The Behaviour Specialist component (section II-B 2)); stateless, see :func:`recommend`."""

    @staticmethod
    def recommend(assessment: Assessment, overtake_feasible: bool) -> Recommendation:
        """Recommendation for one cycle (section II-B 2)); see :func:`recommend`."""
        return recommend(assessment, overtake_feasible)


# ----------------------------------------------------------------------------- II-B 3) Decision Broker
def abort_is_safe(
    gap: float | np.ndarray,
    closing_speed: float | np.ndarray,
    max_deceleration: float = 5.0,
    min_gap: float = 2.0,
) -> bool | np.ndarray:
    """Guard of the ``abort`` transition (Fig. 3): can the ego still fall back behind the overtaken vehicle?

    ``gap`` is the bumper gap from the ego's front to the overtaken vehicle's rear (> 0 while the
    ego is still behind it), ``closing_speed`` = ego speed - its speed. Braking at
    ``max_deceleration`` removes the closing speed within ``closing^2 / (2 b)`` of relative travel;
    the abort is safe if at least ``min_gap`` remains. Once alongside or ahead (gap <= min_gap)
    braking back behind a vehicle in the target lane is the more dangerous option, so the
    overtake continues.
    """
    check_number("abort_is_safe", "max_deceleration", max_deceleration, 0.0, False)
    check_number("abort_is_safe", "min_gap", min_gap, 0.0, True)
    gap = np.asarray(gap, dtype=float)
    closing = np.maximum(np.asarray(closing_speed, dtype=float), 0.0)
    if not (np.all(np.isfinite(gap)) and np.all(np.isfinite(closing))):
        raise ValueError("abort_is_safe: gap and closing_speed must be finite")
    safe = gap - closing**2 / (2.0 * max_deceleration) >= min_gap
    return bool(safe) if safe.ndim == 0 else safe


def abort_event(safe_to_abort: bool) -> Event:
    """The abort event with its guard resolved: ABORT_SAFE or ABORT_UNSAFE (Fig. 3)."""
    if not isinstance(safe_to_abort, (bool, np.bool_)):
        raise TypeError(f"safe_to_abort must be a bool, got {type(safe_to_abort).__name__}")
    return Event.ABORT_SAFE if safe_to_abort else Event.ABORT_UNSAFE


class Transition(NamedTuple):
    """One recorded step of the Decision Broker."""

    source: BrokerState
    event: Event
    target: BrokerState
    defined: bool  # False: (source, event) is not in TRANSITIONS and the state was kept


_FL, _SD, _OT, _STOP = (
    BrokerState.RUN_FOLLOW_LANE,
    BrokerState.RUN_SLOW_DOWN,
    BrokerState.RUN_OVERTAKE,
    BrokerState.STOP,
)


class DecisionBroker:
    """The Decision Broker (section II-B 3)) running the nested hybrid automaton of Fig. 3.

    States: SYSTEM-RUN {FOLLOW-LANE, SLOW-DOWN, OVERTAKE} and SYSTEM-STOP, flattened to the four
    leaves of :class:`BrokerState`; the nesting shows in :attr:`TRANSITIONS` as the superstate
    transition SYSTEM-RUN --emergency--> SYSTEM-STOP written out for each sub-state.

    Undefined (state, event) pairs (e.g. ``overtake_complete`` while following a lane, ``resume``
    while running) keep the state: the broker is fed a stream of events every control cycle and a
    stale event must not stop the vehicle controller. They are recorded in :attr:`history` with
    ``defined=False`` and counted in :attr:`ignored_count`; pass ``strict=True`` to raise
    ``ValueError`` instead.
    """

    TRANSITIONS: dict[tuple[BrokerState, Event], BrokerState] = {
        # SYSTEM-RUN/FOLLOW-LANE: follow the specialist.
        (_FL, Event.FOLLOW_LANE): _FL,
        (_FL, Event.SLOW_DOWN): _SD,
        (_FL, Event.OVERTAKE): _OT,
        (_FL, Event.EMERGENCY): _STOP,
        # SYSTEM-RUN/SLOW-DOWN: follow the specialist.
        (_SD, Event.FOLLOW_LANE): _FL,
        (_SD, Event.SLOW_DOWN): _SD,
        (_SD, Event.OVERTAKE): _OT,
        (_SD, Event.EMERGENCY): _STOP,
        # SYSTEM-RUN/OVERTAKE: hysteresis, a running overtake ignores new recommendations and ends
        # only when complete or aborted; an abort that is no longer safe keeps overtaking.
        (_OT, Event.FOLLOW_LANE): _OT,
        (_OT, Event.SLOW_DOWN): _OT,
        (_OT, Event.OVERTAKE): _OT,
        (_OT, Event.OVERTAKE_COMPLETE): _FL,
        (_OT, Event.ABORT_SAFE): _SD,
        (_OT, Event.ABORT_UNSAFE): _OT,
        (_OT, Event.EMERGENCY): _STOP,
        # SYSTEM-STOP: brake to stand still; recommendations cannot restart the car, only resume.
        (_STOP, Event.FOLLOW_LANE): _STOP,
        (_STOP, Event.SLOW_DOWN): _STOP,
        (_STOP, Event.OVERTAKE): _STOP,
        (_STOP, Event.EMERGENCY): _STOP,
        (_STOP, Event.RESUME): _FL,
    }

    def __init__(
        self,
        initial: BrokerState | str = BrokerState.RUN_FOLLOW_LANE,
        strict: bool = False,
        history_size: int = 1000,
    ) -> None:
        self._initial = self._coerce_state(initial)
        if not isinstance(strict, bool):
            raise TypeError(f"strict must be a bool, got {type(strict).__name__}")
        if isinstance(history_size, bool) or not isinstance(history_size, int) or history_size < 0:
            raise ValueError(f"history_size must be an integer >= 0, got {history_size!r}")
        self._strict = strict
        self._history: deque[Transition] = deque(maxlen=history_size)
        self.reset()

    @staticmethod
    def _coerce_state(state: Any) -> BrokerState:
        try:
            return BrokerState(state)
        except ValueError:
            raise ValueError(
                f"unknown broker state {state!r}; allowed: {[s.value for s in BrokerState]}"
            ) from None

    @staticmethod
    def _coerce_event(event: Any) -> Event:
        if not isinstance(event, str):  # Event and Recommendation members are str
            raise TypeError(f"event must be an Event, a Recommendation or its string, got {type(event).__name__}")
        try:
            return Event(str(event))
        except ValueError:
            raise ValueError(f"unknown event {event!r}; allowed: {[e.value for e in Event]}") from None

    def reset(self, initial: BrokerState | str | None = None) -> BrokerState:
        """Back to the initial state (or ``initial``), clearing history and counters."""
        self._state = self._initial if initial is None else self._coerce_state(initial)
        self._history.clear()
        self.step_count = 0  # events processed since reset
        self.transition_count = 0  # events that changed the state
        self.ignored_count = 0  # undefined (state, event) pairs seen
        self.steps_in_state = 0  # events processed since the last state change
        return self._state

    def step(self, event: Event | Recommendation | str) -> BrokerState:
        """Apply one event (Fig. 3 transition table) and return the new state."""
        event = self._coerce_event(event)
        source = self._state
        target = self.TRANSITIONS.get((source, event))
        defined = target is not None
        if not defined:
            if self._strict:
                raise ValueError(f"no transition from {source.value} on event {event.value!r}")
            target = source
            self.ignored_count += 1
        self._history.append(Transition(source, event, target, defined))
        self.step_count += 1
        if target is source:
            self.steps_in_state += 1
        else:
            self.transition_count += 1
            self.steps_in_state = 0
        self._state = target
        return target

    @property
    def state(self) -> BrokerState:
        """Current leaf state; a ``str`` such as ``"SYSTEM-RUN/OVERTAKE"`` or ``"SYSTEM-STOP"``."""
        return self._state

    @property
    def system_state(self) -> SystemState:
        """Current top-level state (SYSTEM-RUN or SYSTEM-STOP)."""
        return self._state.system

    @property
    def run_state(self) -> RunState | None:
        """Current SYSTEM-RUN sub-state, None in SYSTEM-STOP."""
        return self._state.run

    @property
    def history(self) -> tuple[Transition, ...]:
        """The last ``history_size`` steps, oldest first."""
        return tuple(self._history)
